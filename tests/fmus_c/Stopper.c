/* Integrates its input and ends the simulation at t_end (test FMU).
 *
 * Reals: 0 u (input, start 1), 1 y (output, y' = u, u held over a step), 2 t_end (parameter).
 * A step that would pass t_end integrates up to t_end, sets fmi2Terminated and
 * fmi2LastSuccessfulTime = t_end, and returns fmi2Discard.
 */
#define NR 3
#define MODEL_GUID "{8c4e810f-3df3-4a00-8276-176fa3c9f003}"
#include "testfmu.h"

static void model_start(Model *m)
{
    m->r[0] = 1.0;
    m->r[2] = 0.55;
}

static void model_init(Model *m) { m->r[1] = 0.0; }

static fmi2Status model_step(Model *m, double t, double h)
{
    double t_end = m->r[2];
    if (t + h > t_end + 1e-12) {
        char msg[128];
        m->r[1] += m->r[0] * (t_end - t);
        m->terminated = 1;
        m->last_time = t_end;
        snprintf(msg, sizeof msg, "end of the simulation at t = %g s", t_end);
        say(m, fmi2Discard, "logStatusDiscard", msg);
        return fmi2Discard;
    }
    m->r[1] += m->r[0] * h;
    return fmi2OK;
}
