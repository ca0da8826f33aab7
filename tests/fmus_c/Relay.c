/* A relay with hysteresis and typed ports (test FMU).
 *
 * Reals: 0 u (input), 1 y (output), 2 lo, 3 hi, 4 level (parameters).
 * Integers: 0 bias (input), 1 count (output: switchings). Booleans: 0 enable (input),
 * 1 on (output). Strings: 0 mode (parameter, "normal" or "inverted").
 * At each step, with w = u + 0.1 * bias held over the step: off -> on when
 * w >= hi, on -> off when w <= lo, always off while enable is false;
 * y = level when on ("normal") or when off ("inverted"), else 0.
 */
#define NR 5
#define NI 2
#define NB 2
#define NS 1
#define MODEL_GUID "{8c4e810f-3df3-4a00-8276-176fa3c9f004}"
#include "testfmu.h"

static void output(Model *m)
{
    int inverted = strcmp(m->s[0], "inverted") == 0;
    m->r[1] = (m->b[1] != inverted) ? m->r[4] : 0.0;
}

static void model_start(Model *m)
{
    m->r[2] = 0.3;
    m->r[3] = 0.7;
    m->r[4] = 2.0;
    m->b[0] = fmi2True;
    snprintf(m->s[0], sizeof m->s[0], "normal");
}

static void model_init(Model *m)
{
    m->b[1] = fmi2False;
    m->i[1] = 0;
    output(m);
}

static fmi2Status model_step(Model *m, double t, double h)
{
    double w = m->r[0] + 0.1 * (double)m->i[0];
    fmi2Boolean on = m->b[1];
    if (!m->b[0])
        on = fmi2False;
    else if (on)
        on = w > m->r[2];
    else
        on = w >= m->r[3];
    if (on != m->b[1]) {
        char msg[96];
        m->i[1] += 1;
        snprintf(msg, sizeof msg, "switched %s at t = %g s", on ? "on" : "off", t + h);
        say(m, fmi2OK, "logEvents", msg);
    }
    m->b[1] = on;
    output(m);
    return fmi2OK;
}
