/* T dy/dt = k u - y, y(0) = x0; the step is the exact solution for u held over the step. */
#define NR 5
#define NI 0
#define NB 0
#define NS 0
#define MODEL_GUID "{5a0c1f7e-first-order-0001}"
#include "fmu_base.h"

enum { X0, T, K, U, Y };

static void model_defaults(M *m) { m->r[X0] = 0.0; m->r[T] = 1.0; m->r[K] = 1.0; m->r[U] = 0.0; }
static void model_initialize(M *m) { m->state[0] = m->r[X0]; }
static void model_evaluate(M *m) { m->r[Y] = m->state[0]; }
static fmi2Status model_step(M *m, double t, double h) {
    if (!(m->r[T] > 0.0)) {
        LOG(m, fmi2Error, "time constant T must be > 0, got %g", m->r[T]);
        return fmi2Error;
    }
    double ku = m->r[K] * m->r[U];
    m->state[0] = ku + (m->state[0] - ku) * exp(-h / m->r[T]);
    return fmi2OK;
}
