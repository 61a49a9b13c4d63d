/* What the FMUs' loaders share (fmus/loader.c for FMI 2.0, fmus/loader3.c for FMI 3.0):
   finding a libpython, making its symbols global, opening pythonfmu's library (REAL, beside
   the loader) and binding its functions (the includer's FUNCTIONS list, each with its
   standard <name>TYPE), one thread state per calling thread. See fmus/loader.c. */
#ifndef _GNU_SOURCE
#error "the includer defines _GNU_SOURCE before any header (dladdr1, dlinfo)"
#endif
#include <dlfcn.h>
#include <link.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <wchar.h>

#ifndef MODEL
#error "MODEL, LIBPYTHON, STDLIB and REAL are defined by the build (fmus/native.py)"
#endif

#define EXPORT __attribute__((visibility("default")))

static char problem[4096];
static void *real;
static pthread_once_t once = PTHREAD_ONCE_INIT;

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

__attribute__((destructor)) static void unload(void) {
    if (real)
        dlclose(real);  /* as if the host had closed pythonfmu's library itself */
}
