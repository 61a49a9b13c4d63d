/* Integrates its input and asks to end the simulation at t = stop_at: the step that reaches it
 * stops there, returns fmi2Discard, and fmi2GetBooleanStatus(fmi2Terminated) answers true. */
#define NR 4
#define NI 1
#define NB 0
#define NS 0
#define MODEL_GUID "{5a0c1f7e-stopper-0004}"
#include "fmu_base.h"

enum { STOP_AT, U, Y, INTEGRAL };  /* Real */
enum { STEPS };                    /* Integer */

static void model_defaults(M *m) { m->r[STOP_AT] = 1.0; m->r[U] = 1.0; m->r[INTEGRAL] = 0.0; m->i[STEPS] = 0; }
static void model_initialize(M *m) { m->r[INTEGRAL] = 0.0; m->i[STEPS] = 0; }
static void model_evaluate(M *m) { m->r[Y] = m->time; }
static fmi2Status model_step(M *m, double t, double h) {
    double end = t + h;
    if (end >= m->r[STOP_AT] - 1e-12) {
        double part = m->r[STOP_AT] - t > 0.0 ? m->r[STOP_AT] - t : 0.0;
        m->r[INTEGRAL] += m->r[U] * part;
        m->i[STEPS] += 1;
        m->last_time = t + part;
        m->terminated = 1;
        LOG(m, fmi2OK, "stop_at reached: the simulation ends at t=%.17g", m->last_time);
        return fmi2Discard;
    }
    m->r[INTEGRAL] += m->r[U] * h;
    m->i[STEPS] += 1;
    return fmi2OK;
}
