/* A clock with a fixed internal step of 0.05 s (test FMU).
 *
 * Reals: 0 rate (input, start 1), 1 x (output, x += rate * 0.05 per internal step).
 * Integers: 0 ticks (output: internal steps done). Booleans: 0 phase (output: ticks is odd).
 * fmi2DoStep refuses (fmi2Error, logged) a communication step that is not a whole
 * number of internal steps.
 */
#define NR 2
#define NI 1
#define NB 1
#define MODEL_GUID "{8c4e810f-3df3-4a00-8276-176fa3c9f002}"
#include "testfmu.h"

#define DT 0.05

static void model_start(Model *m) { m->r[0] = 1.0; }

static void model_init(Model *m)
{
    m->r[1] = 0.0;
    m->i[0] = 0;
    m->b[0] = fmi2False;
}

static fmi2Status model_step(Model *m, double t, double h)
{
    double n = h / DT;
    long k = lround(n);
    if (k < 1 || fabs(n - (double)k) > 1e-9 * (double)k) {
        char msg[160];
        snprintf(msg, sizeof msg, "doStep(%g, %g): the communication step is not a multiple of the internal step %g s",
                 t, h, DT);
        say(m, fmi2Error, "logStatusError", msg);
        return fmi2Error;
    }
    for (long j = 0; j < k; j++) {
        m->r[1] += m->r[0] * DT;
        m->i[0] += 1;
    }
    m->b[0] = (m->i[0] % 2) ? fmi2True : fmi2False;
    return fmi2OK;
}
