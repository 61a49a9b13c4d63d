/* A small FMI 2.0 co-simulation host: loads one FMU's binary with dlopen (the binary brings
 * its own dependencies: no LD_PRELOAD, not linked to libpython), instantiates it twice, runs
 * both instances for N steps on the same inputs with the FMU state calls
 * (get/set/serialize/deserialize/free) in the middle, then terminates and frees them.
 * Used by tests/fmu/test_c_host.py; exit 0 only if every call returned fmi2OK, the two
 * instances agree bit for bit and the restored state gives the saved output.
 *
 *   host <binary.so> <resources dir> <guid> <steps> <real vr to set, or -> <real vr to read>
 * prints: last output, output at the saved step, output after restoring, state size; and on
 * stderr one line "libpython: <file>" for every libpython file mapped into the process
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    va_list ap;
    va_start(ap, message);
    fprintf(stderr, "[%s %d %s] ", name, (int)status, category ? category : "");
    vfprintf(stderr, message, ap);
    fputc('\n', stderr);
    va_end(ap);
}

static void mapped_libpythons(void) {  /* distinct files, as /proc/self/maps lists them */
    char line[4096], seen[16][1024];
    int n = 0;
    FILE *f = fopen("/proc/self/maps", "r");
    while (f && fgets(line, sizeof line, f)) {
        char *path = strchr(line, '/');
        if (!path || !strstr(path, "libpython"))
            continue;
        path[strcspn(path, "\n")] = 0;
        int known = 0;
        for (int i = 0; i < n; i++)
            known |= strcmp(seen[i], path) == 0;
        if (!known && n < 16) {
            snprintf(seen[n++], sizeof seen[0], "%s", path);
            fprintf(stderr, "libpython: %s\n", path);
        }
    }
    if (f)
        fclose(f);
}

#define LOAD(T, f) T f = (T)dlsym(lib, #f); if (!f) { fprintf(stderr, "missing %s\n", #f); return 3; }
#define CHECK(call) do { fmi2Status s_ = (call); if (s_ != fmi2OK) { \
    fprintf(stderr, "%s returned %d\n", #call, (int)s_); return 4; } } while (0)

int main(int argc, char **argv) {
    if (argc != 7) { fprintf(stderr, "usage: host lib resources guid steps vr_in vr_out\n"); return 2; }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 3; }
    LOAD(fmi2InstantiateTYPE *, fmi2Instantiate)
    LOAD(fmi2SetupExperimentTYPE *, fmi2SetupExperiment)
    LOAD(fmi2EnterInitializationModeTYPE *, fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationModeTYPE *, fmi2ExitInitializationMode)
    LOAD(fmi2DoStepTYPE *, fmi2DoStep)
    LOAD(fmi2SetRealTYPE *, fmi2SetReal)
    LOAD(fmi2GetRealTYPE *, fmi2GetReal)
    LOAD(fmi2GetFMUstateTYPE *, fmi2GetFMUstate)
    LOAD(fmi2SetFMUstateTYPE *, fmi2SetFMUstate)
    LOAD(fmi2FreeFMUstateTYPE *, fmi2FreeFMUstate)
    LOAD(fmi2SerializedFMUstateSizeTYPE *, fmi2SerializedFMUstateSize)
    LOAD(fmi2SerializeFMUstateTYPE *, fmi2SerializeFMUstate)
    LOAD(fmi2DeSerializeFMUstateTYPE *, fmi2DeSerializeFMUstate)
    LOAD(fmi2TerminateTYPE *, fmi2Terminate)
    LOAD(fmi2FreeInstanceTYPE *, fmi2FreeInstance)

    char uri[4096];
    snprintf(uri, sizeof uri, "file://%s", argv[2]);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c[2];
    for (int i = 0; i < 2; i++) {
        c[i] = fmi2Instantiate(i ? "c_host_2" : "c_host_1", fmi2CoSimulation, argv[3], uri, &cb, fmi2False,
                               fmi2True);
        if (!c[i]) { fprintf(stderr, "fmi2Instantiate failed\n"); return 4; }
    }
    int steps = atoi(argv[4]);
    int has_in = strcmp(argv[5], "-") != 0;
    fmi2ValueReference vin = has_in ? (fmi2ValueReference)atoi(argv[5]) : 0;
    fmi2ValueReference vout = (fmi2ValueReference)atoi(argv[6]);
    const double h = 0.01;
    for (int i = 0; i < 2; i++) {
        CHECK(fmi2SetupExperiment(c[i], fmi2False, 0.0, 0.0, fmi2True, h * steps));
        CHECK(fmi2EnterInitializationMode(c[i]));
        CHECK(fmi2ExitInitializationMode(c[i]));
    }
    fmi2FMUstate saved = NULL, restored = NULL;
    double at_save = 0.0, y[2] = {0.0, 0.0}, replay = 0.0;
    for (int k = 0; k < steps; k++) {
        double u = 0.5 + 0.1 * (k % 7);
        for (int i = 0; i < 2; i++) {
            if (has_in) CHECK(fmi2SetReal(c[i], &vin, 1, &u));
            CHECK(fmi2DoStep(c[i], k * h, h, fmi2True));
            CHECK(fmi2GetReal(c[i], &vout, 1, &y[i]));
        }
        if (y[0] != y[1]) { fprintf(stderr, "instances differ at step %d: %.17g %.17g\n", k, y[0], y[1]); return 6; }
        if (k == steps / 2) {
            CHECK(fmi2GetFMUstate(c[0], &saved));
            at_save = y[0];
        }
    }
    /* serialize the saved state, read it back into the other instance, restore it: the output
     * is the saved one */
    size_t size = 0;
    CHECK(fmi2SerializedFMUstateSize(c[0], saved, &size));
    fmi2Byte *bytes = malloc(size);
    CHECK(fmi2SerializeFMUstate(c[0], saved, bytes, size));
    CHECK(fmi2DeSerializeFMUstate(c[1], bytes, size, &restored));
    free(bytes);
    CHECK(fmi2SetFMUstate(c[1], restored));
    CHECK(fmi2GetReal(c[1], &vout, 1, &replay));
    CHECK(fmi2SetFMUstate(c[0], saved));
    CHECK(fmi2FreeFMUstate(c[0], &saved));
    CHECK(fmi2FreeFMUstate(c[1], &restored));
    for (int i = 0; i < 2; i++) {
        CHECK(fmi2Terminate(c[i]));
        fmi2FreeInstance(c[i]);
    }
    printf("%.17g %.17g %.17g %zu\n", y[0], at_save, replay, size);
    mapped_libpythons();
    dlclose(lib);
    return at_save == replay ? 0 : 5;
}
