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
#include <dlfcn.h>
#include <link.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <wchar.h>

#include "fmi2Functions.h" /* the standard's declarations: every definition below is checked against them */

#ifndef MODEL
#error "MODEL, LIBPYTHON, STDLIB and REAL are defined by the build (fmus/native.py)"
#endif

#define EXPORT __attribute__((visibility("default")))

static char problem[4096];
static void *real;
static pthread_once_t once = PTHREAD_ONCE_INIT;

#define FUNCTIONS(X) X(fmi2SetDebugLogging) X(fmi2Instantiate) X(fmi2FreeInstance) X(fmi2SetupExperiment) \
    X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode) X(fmi2Terminate) X(fmi2Reset) X(fmi2GetReal) \
    X(fmi2GetInteger) X(fmi2GetBoolean) X(fmi2GetString) X(fmi2SetReal) X(fmi2SetInteger) X(fmi2SetBoolean) \
    X(fmi2SetString) X(fmi2GetFMUstate) X(fmi2SetFMUstate) X(fmi2FreeFMUstate) X(fmi2SerializedFMUstateSize) \
    X(fmi2SerializeFMUstate) X(fmi2DeSerializeFMUstate) X(fmi2GetDirectionalDerivative) \
    X(fmi2SetRealInputDerivatives) X(fmi2GetRealOutputDerivatives) X(fmi2DoStep) X(fmi2CancelStep) \
    X(fmi2GetStatus) X(fmi2GetRealStatus) X(fmi2GetIntegerStatus) X(fmi2GetBooleanStatus) X(fmi2GetStringStatus)

#define POINTER(f) static f##TYPE *p_##f;
FUNCTIONS(POINTER)

static void note(const char *fmt, const char *a, const char *b) {
    size_t n = strlen(problem);
    if (n < sizeof problem - 1)
        snprintf(problem + n, sizeof problem - n, fmt, a, b ? b : "");
}

static int find_loaded(struct dl_phdr_info *info, size_t size, void *name) {
    (void)size;
    const char *base = strrchr(info->dlpi_name, '/');
    base = base ? base + 1 : info->dlpi_name;
    if (strncmp(base, "libpython3", 10) != 0)
        return 0;
    snprintf(name, 4096, "%s", info->dlpi_name); /* opened after the walk: no dlopen under its lock */
    return 1;
}

/* PYTHONHOME for the libpython `lib`: the installation prefix above its folder (one level up,
   or two for a multiarch folder such as Debian's /usr/lib/x86_64-linux-gnu) that holds the
   standard library (<prefix>/lib/STDLIB/os.py, e.g. python3.11) */
static void set_home(void *lib) {
    static wchar_t home[4096];
    char dir[4096], prefix[4096], landmark[4200];
    struct stat st;
    struct link_map *map = NULL;
    void (*sethome)(const wchar_t *) = (void (*)(const wchar_t *))dlsym(lib, "Py_SetPythonHome");
    int (*initialized)(void) = (int (*)(void))dlsym(lib, "Py_IsInitialized");
    if (getenv("PYTHONHOME") || !sethome || !initialized || initialized() || dlinfo(lib, RTLD_DI_LINKMAP, &map) ||
        !map || !map->l_name || !realpath(map->l_name, dir))
        return;
    for (int up = 0; up < 3; up++) { /* the file's folder, its parent, their parent */
        char *slash = strrchr(dir, '/');
        if (!slash || slash == dir)
            return;
        *slash = 0;
        snprintf(prefix, sizeof prefix, "%s", dir);
        snprintf(landmark, sizeof landmark, "%s/lib/%s/os.py", prefix, STDLIB);
        if (stat(landmark, &st) == 0) {
            if (mbstowcs(home, prefix, sizeof home / sizeof home[0] - 1) != (size_t)-1)
                sethome(home);
            return;
        }
    }
}

static int try_open(const char *path, const char *why) {
    void *lib = dlopen(path, RTLD_NOW | RTLD_GLOBAL);
    if (lib) {
        set_home(lib);
        return 1;
    }
    note("; %s: %s", why, dlerror());
    return 0;
}

static int from_env(const char *env) {
    char path[4096], line[4096];
    snprintf(path, sizeof path, "%s/lib/%s", env, LIBPYTHON);
    if (try_open(path, "FORMATION_PYTHON_ENV"))
        return 1;
    snprintf(path, sizeof path, "%s/pyvenv.cfg", env);
    FILE *f = fopen(path, "r");
    if (!f)
        return 0;
    int ok = 0;
    while (!ok && fgets(line, sizeof line, f)) {
        char *eq = strchr(line, '=');
        if (strncmp(line, "home", 4) != 0 || !eq)
            continue;
        char *home = eq + 1 + strspn(eq + 1, " \t");
        home[strcspn(home, "\r\n")] = 0;
        snprintf(path, sizeof path, "%s/../lib/%s", home, LIBPYTHON);
        ok = try_open(path, "FORMATION_PYTHON_ENV's pyvenv.cfg home");
    }
    fclose(f);
    return ok;
}

static int find_libpython(void) {
    char loaded[4096] = "";
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized"))
        return 1; /* a Python host: its interpreter's symbols are global already */
    if (dl_iterate_phdr(find_loaded, loaded) && dlopen(loaded, RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD))
        return 1; /* loaded by the host, not global: made global */
    const char *lib = getenv("FORMATION_LIBPYTHON");
    if (lib && *lib && try_open(lib, "FORMATION_LIBPYTHON"))
        return 1;
    const char *env = getenv("FORMATION_PYTHON_ENV");
    if (env && *env && from_env(env))
        return 1;
    if (!env || !*env)
        note("; %s%s", "FORMATION_PYTHON_ENV is not set", NULL);
    return try_open(LIBPYTHON, "the loader's path");
}

/* pythonfmu takes the GIL with PyGILState_Ensure/Release around every call. A thread with no
   Python thread state of its own (a C host that calls from a thread other than the one that
   started the interpreter) then gets a new one at each call and loses it after, with an mmap
   and a munmap of its frame stack each time: OMSimulator spent most of its time there. Where
   pythonfmu starts the interpreter, each calling thread keeps one thread state (taken once,
   the GIL released again), so a call only takes the GIL. */
static int embedded;
static int (*gil_check)(void), (*gil_ensure)(void), (*initialized)(void);
static void (*gil_release)(int);
static void *(*save_thread)(void);
static pthread_key_t pin_key;
static __thread int pinned;

static void unpin(void *unused) { /* the thread ends: its thread state goes, while Python runs */
    (void)unused;
    if (initialized && initialized()) {
        gil_ensure();
        gil_release(0); /* PyGILState_LOCKED: the count taken by pin_thread_state */
        gil_release(1); /* PyGILState_UNLOCKED: the last one deletes the thread state */
    }
}

static void pin_thread_state(void) {
    if (!embedded || pinned || !initialized || !initialized() || gil_check())
        return; /* a thread that holds the GIL (a callback into the FMU) keeps it */
    pinned = 1;
    gil_ensure();
    save_thread();
    pthread_setspecific(pin_key, &pinned);
}

static void load(void) {
    Dl_info info;
    char path[4200], tried[3072];
    problem[0] = 0;
    if (!find_libpython()) {
        snprintf(tried, sizeof tried, "%s", problem);
        snprintf(problem, sizeof problem, "%s FMU: no %s: none in this process%s (docs/tutorial/another-tool.md)", MODEL, LIBPYTHON, tried);
        return;
    }
    struct link_map *self = NULL;
    char origin[4096];
    if (!dladdr1((void *)&load, &info, (void **)&self, RTLD_DL_LINKMAP) || !self ||
        dlinfo(self, RTLD_DI_ORIGIN, origin)) {
        snprintf(problem, sizeof problem, "%s FMU: cannot tell which folder this library is in", MODEL);
        return;
    }
    snprintf(path, sizeof path, "%s/%s", origin, REAL); /* the folder, whatever the host's cwd now */
    real = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!real) {
        snprintf(problem, sizeof problem, "%s FMU: cannot open pythonfmu's library: %s", MODEL, dlerror());
        return;
    }
#define BIND(f) p_##f = (f##TYPE *)dlsym(real, #f);
    FUNCTIONS(BIND)
    initialized = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    gil_check = (int (*)(void))dlsym(RTLD_DEFAULT, "PyGILState_Check");
    gil_ensure = (int (*)(void))dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
    gil_release = (void (*)(int))dlsym(RTLD_DEFAULT, "PyGILState_Release");
    save_thread = (void *(*)(void))dlsym(RTLD_DEFAULT, "PyEval_SaveThread");
    embedded = initialized && gil_check && gil_ensure && gil_release && save_thread && !initialized() &&
               pthread_key_create(&pin_key, unpin) == 0;
}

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

__attribute__((destructor)) static void unload(void) {
    if (real)
        dlclose(real);  /* as if the host had closed pythonfmu's library itself */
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
