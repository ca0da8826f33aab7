/* Bouncing ball (test FMU): exact ballistic flight with the impacts found inside fmi2DoStep.
 *
 * Reals: 0 h [m] (output), 1 v [m/s] (output), 2 g, 3 e (restitution), 4 h0 (parameters).
 * Integers: 0 bounces (output). Between impacts h(s) = h + v s - g s^2 / 2 exactly; an
 * impact (state event h = 0 while falling) reverses v scaled by e and is logged
 * (category logEvents). A ball whose rebound speed is below 1e-9 m/s rests.
 */
#define NR 5
#define NI 1
#define MODEL_GUID "{8c4e810f-3df3-4a00-8276-176fa3c9f001}"
#include "testfmu.h"

static void model_start(Model *m)
{
    m->r[2] = 9.81;
    m->r[3] = 0.8;
    m->r[4] = 1.0;
}

static void model_init(Model *m)
{
    m->r[0] = m->r[4];
    m->r[1] = 0.0;
    m->i[0] = 0;
}

static fmi2Status model_step(Model *m, double t, double h)
{
    double g = m->r[2], e = m->r[3];
    double x = m->r[0], v = m->r[1], done = 0.0;
    char msg[128];
    while (done < h) {
        double rem = h - done;
        if (x <= 0.0 && v <= 0.0) { /* resting */
            x = 0.0;
            v = 0.0;
            break;
        }
        double tau = (v + sqrt(v * v + 2.0 * g * x)) / g; /* time to the next impact */
        if (tau >= rem) {
            x = x + v * rem - 0.5 * g * rem * rem;
            v = v - g * rem;
            break;
        }
        done += tau;
        v = -e * (v - g * tau);
        x = 0.0;
        m->i[0] += 1;
        snprintf(msg, sizeof msg, "bounce %d at t = %.9g s", (int)m->i[0], t + done);
        say(m, fmi2OK, "logEvents", msg);
        if (v < 1e-9) v = 0.0;
    }
    m->r[0] = x;
    m->r[1] = v;
    return fmi2OK;
}
