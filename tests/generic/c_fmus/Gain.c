/* y = k u + b: direct feedthrough, no state. */
#define NR 4
#define NI 0
#define NB 0
#define NS 0
#define MODEL_GUID "{5a0c1f7e-gain-0002}"
#include "fmu_base.h"

enum { K, B, U, Y };

static void model_defaults(M *m) { m->r[K] = 2.0; m->r[B] = 0.0; m->r[U] = 0.0; }
static void model_initialize(M *m) {}
static void model_evaluate(M *m) { m->r[Y] = m->r[K] * m->r[U] + m->r[B]; }
static fmi2Status model_step(M *m, double t, double h) { return fmi2OK; }
