/* A counter: each step adds `inc` to `count` when `enable`; `tick` is true when count is a
 * multiple of `period`; `text` is "<label>:<count>". Integer, Boolean and String variables. */
#define NR 1
#define NI 3
#define NB 2
#define NS 2
#define MODEL_GUID "{5a0c1f7e-counter-0003}"
#include "fmu_base.h"

enum { RATIO };                /* Real */
enum { INC, PERIOD, COUNT };   /* Integer */
enum { ENABLE, TICK };         /* Boolean */
enum { LABEL, TEXT };          /* String */

static void model_defaults(M *m) {
    m->i[INC] = 1; m->i[PERIOD] = 3; m->i[COUNT] = 0;
    m->b[ENABLE] = fmi2True;
    snprintf(m->s[LABEL], sizeof m->s[0], "counter");
}
static void model_initialize(M *m) { m->i[COUNT] = 0; }
static void model_evaluate(M *m) {
    int p = m->i[PERIOD];
    m->b[TICK] = (p > 0 && m->i[COUNT] % p == 0) ? fmi2True : fmi2False;
    m->r[RATIO] = p > 0 ? (double)m->i[COUNT] / p : 0.0;
    snprintf(m->s[TEXT], sizeof m->s[0], "%.200s:%d", m->s[LABEL], m->i[COUNT]);
}
static fmi2Status model_step(M *m, double t, double h) {
    if (m->b[ENABLE]) m->i[COUNT] += m->i[INC];
    return fmi2OK;
}
