/* A small FMI 2.0 co-simulation host: loads one FMU's binary, runs it for N steps with the
 * FMU state calls (get/set/serialize/deserialize/free) in the middle, then terminates and
 * frees it. Used by tests/fmu/test_c_host.py; exit 0 only if every call returned fmi2OK.
 *
 *   host <binary.so> <resources dir> <guid> <steps> <real vr to set> <real vr to read>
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
    fmi2Component c = fmi2Instantiate("c_host", fmi2CoSimulation, argv[3], uri, &cb, fmi2False, fmi2True);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 4; }
    int steps = atoi(argv[4]);
    fmi2ValueReference vin = (fmi2ValueReference)atoi(argv[5]), vout = (fmi2ValueReference)atoi(argv[6]);
    const double h = 0.01;
    CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2True, h * steps));
    CHECK(fmi2EnterInitializationMode(c));
    CHECK(fmi2ExitInitializationMode(c));
    fmi2FMUstate saved = NULL, restored = NULL;
    double at_save = 0.0, y = 0.0, replay = 0.0;
    for (int k = 0; k < steps; k++) {
        double u = 0.5 + 0.1 * (k % 7);
        CHECK(fmi2SetReal(c, &vin, 1, &u));
        CHECK(fmi2DoStep(c, k * h, h, fmi2True));
        CHECK(fmi2GetReal(c, &vout, 1, &y));
        if (k == steps / 2) {
            CHECK(fmi2GetFMUstate(c, &saved));
            at_save = y;
        }
    }
    /* serialize the saved state, read it back, restore it: the output is the saved one */
    size_t size = 0;
    CHECK(fmi2SerializedFMUstateSize(c, saved, &size));
    fmi2Byte *bytes = malloc(size);
    CHECK(fmi2SerializeFMUstate(c, saved, bytes, size));
    CHECK(fmi2DeSerializeFMUstate(c, bytes, size, &restored));
    free(bytes);
    CHECK(fmi2SetFMUstate(c, restored));
    CHECK(fmi2GetReal(c, &vout, 1, &replay));
    CHECK(fmi2FreeFMUstate(c, &saved));
    CHECK(fmi2FreeFMUstate(c, &restored));
    CHECK(fmi2Terminate(c));
    fmi2FreeInstance(c);
    printf("%.17g %.17g %.17g %zu\n", y, at_save, replay, size);
    dlclose(lib);
    return at_save == replay ? 0 : 5;
}
