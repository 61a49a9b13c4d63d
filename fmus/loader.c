/* The FMU's binaries/linux64/<Model>.so (formation-cosim, compiled by fmus/native.py).

   pythonfmu's library calls the Python C API but is not linked to libpython, and no library of
   an FMU may record where libpython was on the machine that built it. So this small library is
   what the host loads: at the first fmi2Instantiate it finds a libpython, makes its symbols
   global (Python's own extension modules, numpy's among them, find libpython's symbols only in
   the global scope), then opens pythonfmu's library (REAL, beside this file) and forwards
   every fmi2 call to it. The libpython, in this order:
     1. the one the process already has (a Python host: fmpy, an embedded interpreter);
     2. FORMATION_LIBPYTHON, the path of a libpython, when it is set;
     3. the one of FORMATION_PYTHON_ENV, if that environment has one: <env>/lib/LIBPYTHON, or for
        a venv <home>/../lib/LIBPYTHON with the `home` of its pyvenv.cfg (numpy then runs on the
        runtime it was installed for);
     4. LIBPYTHON (the building Python's soname, e.g. libpython3.11.so.1.0) on the loader's
        path (LD_LIBRARY_PATH, ldconfig's cache, the system folders).
   A libpython this library opens is started with its own installation's standard library
   (Py_SetPythonHome, when PYTHONHOME is not set and <prefix>/lib/pythonX.Y/os.py is there):
   an embedded interpreter otherwise takes the prefix of whichever `python3` is first on PATH. Nothing found: fmi2Instantiate logs one line saying what was tried and returns NULL. */
#define _GNU_SOURCE
#include "fmi2Functions.h" /* the standard's declarations: every definition below is checked against them */

#define FUNCTIONS(X) X(fmi2SetDebugLogging) X(fmi2Instantiate) X(fmi2FreeInstance) X(fmi2SetupExperiment) \
    X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode) X(fmi2Terminate) X(fmi2Reset) X(fmi2GetReal) \
    X(fmi2GetInteger) X(fmi2GetBoolean) X(fmi2GetString) X(fmi2SetReal) X(fmi2SetInteger) X(fmi2SetBoolean) \
    X(fmi2SetString) X(fmi2GetFMUstate) X(fmi2SetFMUstate) X(fmi2FreeFMUstate) X(fmi2SerializedFMUstateSize) \
    X(fmi2SerializeFMUstate) X(fmi2DeSerializeFMUstate) X(fmi2GetDirectionalDerivative) \
    X(fmi2SetRealInputDerivatives) X(fmi2GetRealOutputDerivatives) X(fmi2DoStep) X(fmi2CancelStep) \
    X(fmi2GetStatus) X(fmi2GetRealStatus) X(fmi2GetIntegerStatus) X(fmi2GetBooleanStatus) X(fmi2GetStringStatus)

#include "loader_common.h"

/* pythonfmu's library logs a failed instantiation with a NULL category (OMSimulator's logger
   then dies of SIGSEGV) and passes its text as the printf format of the host's logger (a `%`
   in a message is read as a conversion). Each instance gets a copy of the host's callbacks
   whose logger relays a category named after the status and the text with `%` doubled. */
struct relay {
    fmi2CallbackFunctions mine;
    const fmi2CallbackFunctions *host;
    fmi2Component instance;
    struct relay *next;
};
static struct relay *relays;
static pthread_mutex_t relays_lock = PTHREAD_MUTEX_INITIALIZER;

static const char *category_of(fmi2Status status) {
    static const char *names[] = {"logAll", "logStatusWarning", "logStatusDiscard", "logStatusError",
                                  "logStatusFatal", "logStatusPending"};
    return status >= fmi2OK && status <= fmi2Pending ? names[status] : "logAll";
}

static void relay_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                         fmi2String message, ...) {
    const struct relay *r = env;
    const char *text = message ? message : "";
    char *escaped = malloc(2 * strlen(text) + 1);
    if (!r->host->logger || !escaped) {
        free(escaped);
        return;
    }
    char *q = escaped;
    for (const char *p = text; *p; p++) {
        if (*p == '%')
            *q++ = '%';
        *q++ = *p;
    }
    *q = 0;
    r->host->logger(r->host->componentEnvironment, name, status, category ? category : category_of(status), escaped);
    free(escaped);
}

static struct relay *unlink_relay(fmi2Component c) {
    struct relay *r = NULL;
    pthread_mutex_lock(&relays_lock);
    for (struct relay **p = &relays; *p; p = &(*p)->next) {
        if ((*p)->instance == c) {
            r = *p;
            *p = r->next;
            break;
        }
    }
    pthread_mutex_unlock(&relays_lock);
    return r;
}

EXPORT const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
EXPORT const char *fmi2GetVersion(void) { return fmi2Version; }

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                                     const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    pthread_once(&once, load);
    if (!p_fmi2Instantiate) {
        if (cb && cb->logger)
            cb->logger(cb->componentEnvironment, name, fmi2Fatal, "logStatusFatal", "%s", problem);
        else
            fprintf(stderr, "%s\n", problem);
        return NULL;
    }
    struct relay *r = cb ? calloc(1, sizeof *r) : NULL;
    if (!r)
        return p_fmi2Instantiate(name, type, guid, resources, cb, visible, logging);
    r->host = cb;
    r->mine = *cb;
    r->mine.logger = relay_logger;
    r->mine.componentEnvironment = r;
    fmi2Component c = p_fmi2Instantiate(name, type, guid, resources, &r->mine, visible, logging);
    if (!c) {
        free(r);
        return NULL;
    }
    r->instance = c;
    pin_thread_state();
    pthread_mutex_lock(&relays_lock);
    r->next = relays;
    relays = r;
    pthread_mutex_unlock(&relays_lock);
    return c;
}

/* every other call needs an instance, which only a loaded library gave (NULL: fmi2Error) */
#define CALL(f, c, ...)                     \
    if (!p_##f || !c)                     \
        return fmi2Error;                 \
    pin_thread_state();                   \
    return p_##f(c, ##__VA_ARGS__)
EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    CALL(fmi2SetDebugLogging, c, on, n, cat);
}
EXPORT void fmi2FreeInstance(fmi2Component c) {
    if (!c || !p_fmi2FreeInstance)
        return;
    /* out of the list first: an instance made meanwhile may get the same address */
    struct relay *r = unlink_relay(c);
    pin_thread_state();
    p_fmi2FreeInstance(c); /* may still log through the relay */
    free(r);
}
EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_on, fmi2Real tol, fmi2Real t0,
                                      fmi2Boolean stop_on, fmi2Real stop) {
    CALL(fmi2SetupExperiment, c, tol_on, tol, t0, stop_on, stop);
}
EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) { CALL(fmi2EnterInitializationMode, c); }
EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) { CALL(fmi2ExitInitializationMode, c); }
EXPORT fmi2Status fmi2Terminate(fmi2Component c) { CALL(fmi2Terminate, c); }
EXPORT fmi2Status fmi2Reset(fmi2Component c) { CALL(fmi2Reset, c); }
#define GETSET(T, V)                                                                                     \
    EXPORT fmi2Status fmi2Get##T(fmi2Component c, const fmi2ValueReference vr[], size_t n, V value[]) { \
        CALL(fmi2Get##T, c, vr, n, value);                                                               \
    }                                                                                                    \
    EXPORT fmi2Status fmi2Set##T(fmi2Component c, const fmi2ValueReference vr[], size_t n,              \
                                 const V value[]) {                                                      \
        CALL(fmi2Set##T, c, vr, n, value);                                                               \
    }
GETSET(Real, fmi2Real)
GETSET(Integer, fmi2Integer)
GETSET(Boolean, fmi2Boolean)
GETSET(String, fmi2String)
EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { CALL(fmi2GetFMUstate, c, s); }
EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { CALL(fmi2SetFMUstate, c, s); }
EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { CALL(fmi2FreeFMUstate, c, s); }
EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    CALL(fmi2SerializedFMUstateSize, c, s, n);
}
EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    CALL(fmi2SerializeFMUstate, c, s, b, n);
}
EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    CALL(fmi2DeSerializeFMUstate, c, b, n, s);
}
EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                               const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                               fmi2Real dz[]) {
    CALL(fmi2GetDirectionalDerivative, c, u, nu, z, nz, dv, dz);
}
EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                              const fmi2Integer order[], const fmi2Real value[]) {
    CALL(fmi2SetRealInputDerivatives, c, vr, n, order, value);
}
EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                               const fmi2Integer order[], fmi2Real value[]) {
    CALL(fmi2GetRealOutputDerivatives, c, vr, n, order, value);
}
EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean discard) {
    CALL(fmi2DoStep, c, t, h, discard);
}
EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { CALL(fmi2CancelStep, c); }
EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    CALL(fmi2GetStatus, c, k, v);
}
EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    CALL(fmi2GetRealStatus, c, k, v);
}
EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    CALL(fmi2GetIntegerStatus, c, k, v);
}
EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    CALL(fmi2GetBooleanStatus, c, k, v);
}
EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    CALL(fmi2GetStringStatus, c, k, v);
}
