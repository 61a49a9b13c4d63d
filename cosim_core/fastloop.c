/* The master's per-step FMI calls, executed in C (cosim_core/fastloop.py plans them).

   The Python master plans a run (cosim_core/planner.py) and, at every communication point,
   makes the same calls on every FMU: set inputs gathered from the value buffer, read outputs
   into it, step. Here those calls are a list of operations made once per run and executed
   over the FMUs' own fmi2SetReal / fmi2GetReal / fmi2DoStep, with the value buffer the same
   Python list the master's observers and recorder read. An FMI 3.0 FMU's calls are
   fmi3SetFloat64 / fmi3GetFloat64 (scalars: as many values as references) / fmi3DoStep, whose
   flags (eventHandlingNeeded, terminateSimulation, earlyReturn) hand back to Python when set. The values, the calls and their order
   are those of the Python loop (cosim_core/master.py, partition.py), the skipped repeated
   sets included (component.py: a set of the values an FMU holds is not made).

   Loaded with ctypes.PyDLL: called holding the GIL, as the Python loop is. A call into an FMU
   that does not run in this interpreter releases it (as fmpy's calls do); a pythonfmu FMU's
   call keeps it (its library takes it anyway).

   fl_run returns at the first call whose status is not fmi2OK or after which the FMU holds a
   logged error (its flag, set by the logger callback, as LocalFMU looks at its ``errors``
   after each call): the caller reads the status, decides as the Python loop does, and goes
   on from the next operation. A buffer shorter than the positions the operations name
   (``need``, checked again after every call that released the GIL), or a value in it that is
   not a number, sets a Python exception (ctypes raises it) and returns -1. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdbool.h>

typedef int (*fl_set_fn)(void *, const unsigned *, size_t, const double *);
typedef int (*fl_get_fn)(void *, const unsigned *, size_t, double *);
typedef int (*fl_do_fn)(void *, double, double, int);
typedef int (*fl_set3_fn)(void *, const unsigned *, size_t, const double *, size_t);
typedef int (*fl_get3_fn)(void *, const unsigned *, size_t, double *, size_t);
typedef int (*fl_do3_fn)(void *, double, double, bool, bool *, bool *, bool *, double *);

enum { FL_SET = 0, FL_GET = 1, FL_DO = 2, FL_FETCH = 3 };

/* what a set remembers: the values it set last, valid while no set of the other kind (a
   subset's after a full one, a full one's after a subset) reached the same FMU: the rule of
   LocalFMU.set_inputs / _set_some */
typedef struct {
    double *val;       /* the values last set */
    long long seen;    /* the FMU's counter of sets of the other kind then; -1: nothing set */
} fl_memory;

typedef struct {
    int kind;
    int release;       /* release the GIL around the call */
    int n;             /* values */
    int lo;            /* GET / FETCH: first position in the buffer (and in the shared array) */
    int publish;       /* GET: 0 no, 1 into shared buffer k, 2 into k + 1; FETCH: 1 or 2 */
    volatile int *logged;  /* the FMU's flag: an error logged and not yet looked at */
    long long *mine;   /* SET: the FMU's counter of sets of this kind */
    long long *other;  /* SET: the FMU's counter of sets of the other kind */
    fl_memory *mem;    /* SET */
    void *fn;
    void *comp;
    const unsigned *vr;
    const Py_ssize_t *pos;  /* SET: the buffer positions of the values */
    double *val;       /* GET: the values read; SET: scratch */
    int fmi3;          /* the FMU's calls are FMI 3.0's */
    bool *flags;       /* FMI 3.0 DO: eventHandlingNeeded, terminateSimulation, earlyReturn */
    double *last;      /* FMI 3.0 DO: lastSuccessfulTime */
} fl_op;

/* the operation's FMI call (no Python object touched: made with or without the GIL) */
static int fl_call(const fl_op *op, double t, double h) {
    size_t n = (size_t)op->n;
    if (op->kind == FL_SET)
        return op->fmi3 ? ((fl_set3_fn)op->fn)(op->comp, op->vr, n, op->val, n)
                        : ((fl_set_fn)op->fn)(op->comp, op->vr, n, op->val);
    if (op->kind == FL_GET)
        return op->fmi3 ? ((fl_get3_fn)op->fn)(op->comp, op->vr, n, op->val, n)
                        : ((fl_get_fn)op->fn)(op->comp, op->vr, n, op->val);
    if (op->fmi3)
        return ((fl_do3_fn)op->fn)(op->comp, t, h, true, &op->flags[0], &op->flags[1], &op->flags[2], op->last);
    return ((fl_do_fn)op->fn)(op->comp, t, h, 1);
}

static int fl_set(fl_op *op, PyObject *buf) {
    fl_memory *m = op->mem;
    int same = m->seen == *op->other;
    for (int i = 0; i < op->n; i++) {
        PyObject *o = PyList_GET_ITEM(buf, op->pos[i]);
        double v = PyFloat_CheckExact(o) ? PyFloat_AS_DOUBLE(o) : PyFloat_AsDouble(o);
        if (v == -1.0 && PyErr_Occurred())
            return -1;
        if (!(v == m->val[i]))
            same = 0;
        op->val[i] = v;
    }
    if (same)
        return -2;  /* the values the FMU holds: not set */
    memcpy(m->val, op->val, sizeof(double) * (size_t)op->n);
    m->seen = *op->other;
    *op->mine += 1;
    return 0;
}

static int fl_store(PyObject *buf, Py_ssize_t at, double v) {
    PyObject *f = PyFloat_FromDouble(v);
    if (f == NULL)
        return -1;
    PyObject *old = PyList_GET_ITEM(buf, at);
    PyList_SET_ITEM(buf, at, f);
    Py_XDECREF(old);
    return 0;
}

static int fl_buffer_ok(PyObject *buf, Py_ssize_t need) {
    if (PyList_CheckExact(buf) && PyList_GET_SIZE(buf) >= need)  /* every position an operation names */
        return 1;
    PyErr_Format(PyExc_ValueError, "the value buffer is not a list of %zd values", need);
    return 0;
}

int fl_run(fl_op *ops, int start, int end, PyObject *buf, Py_ssize_t need, double *shared_k, double *shared_k1,
           double t, double h, int *status) {
    if (!fl_buffer_ok(buf, need))
        return -1;
    for (int i = start; i < end; i++) {
        fl_op *op = &ops[i];
        int st = 0;
        if (op->kind == FL_FETCH) {  /* another worker's values, published before the barrier both passed */
            const double *src = (op->publish == 1 ? shared_k : shared_k1) + op->lo;
            for (int j = 0; j < op->n; j++)
                if (fl_store(buf, op->lo + j, src[j]) < 0)
                    return -1;
            continue;
        }
        if (op->kind == FL_SET) {
            int r = fl_set(op, buf);
            if (r == -1)
                return -1;
            if (r == -2)
                continue;
        }
        if (op->release) {
            Py_BEGIN_ALLOW_THREADS
            st = fl_call(op, t, h);
            Py_END_ALLOW_THREADS
            if (!fl_buffer_ok(buf, need))  /* another thread ran meanwhile */
                return -1;
        } else {
            st = fl_call(op, t, h);
        }
        if (op->kind == FL_GET) {
            for (int j = 0; j < op->n; j++)
                if (fl_store(buf, op->lo + j, op->val[j]) < 0)
                    return -1;
            if (op->publish) {
                double *dst = (op->publish == 1 ? shared_k : shared_k1) + op->lo;
                memcpy(dst, op->val, sizeof(double) * (size_t)op->n);
            }
        } else if (op->kind == FL_DO && op->fmi3 && (op->flags[0] || op->flags[1] || op->flags[2])) {
            *status = st;  /* FMI 3.0: an event, a request to end, an early return: Python decides */
            return i;
        }
        if (st != 0 || *op->logged) {
            *status = st;
            return i;
        }
    }
    return end;
}
