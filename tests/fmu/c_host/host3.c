/* The FMI 3.0 host of tests/fmu/test_c_host.py, as host.c is for FMI 2.0: loads one FMU's
 * binary with dlopen (not linked to libpython, nothing preloaded), instantiates it twice for
 * co-simulation, runs both for N steps on the same inputs with the FMU state calls
 * (get/set/serialize/deserialize/free) in the middle, then terminates and frees them. Exit 0
 * only if every call returned fmi3OK, no flag of fmi3DoStep was set, the two instances agree
 * bit for bit and the restored state gives the saved output.
 *
 *   host3 <binary.so> <resources dir> <instantiation token> <steps> <float64 vr to set, or -> <float64 vr to read>
 * prints: last output, output at the saved step, output after restoring, state size; and on
 * stderr one line "libpython: <file>" for every libpython file mapped into the process
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    fprintf(stderr, "[%s %d %s] %s\n", env ? (const char *)env : "", (int)status, category ? category : "",
            message ? message : "");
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

#define LOAD(f) f##TYPE *f = (f##TYPE *)dlsym(lib, #f); if (!f) { fprintf(stderr, "missing %s\n", #f); return 3; }
#define CHECK(call) do { fmi3Status s_ = (call); if (s_ != fmi3OK) { \
    fprintf(stderr, "%s returned %d\n", #call, (int)s_); return 4; } } while (0)

int main(int argc, char **argv) {
    if (argc != 7) { fprintf(stderr, "usage: host3 lib resources token steps vr_in vr_out\n"); return 2; }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 3; }
    LOAD(fmi3GetVersion)
    LOAD(fmi3InstantiateCoSimulation)
    LOAD(fmi3EnterInitializationMode)
    LOAD(fmi3ExitInitializationMode)
    LOAD(fmi3DoStep)
    LOAD(fmi3SetFloat64)
    LOAD(fmi3GetFloat64)
    LOAD(fmi3GetFMUState)
    LOAD(fmi3SetFMUState)
    LOAD(fmi3FreeFMUState)
    LOAD(fmi3SerializedFMUStateSize)
    LOAD(fmi3SerializeFMUState)
    LOAD(fmi3DeserializeFMUState)
    LOAD(fmi3Terminate)
    LOAD(fmi3FreeInstance)
    if (strcmp(fmi3GetVersion(), "3.0") != 0) { fprintf(stderr, "fmi3GetVersion: %s\n", fmi3GetVersion()); return 4; }

    char resources[4096];
    snprintf(resources, sizeof resources, "%s/", argv[2]);
    fmi3Instance c[2];
    for (int i = 0; i < 2; i++) {
        c[i] = fmi3InstantiateCoSimulation(i ? "c_host_2" : "c_host_1", argv[3], resources, fmi3False, fmi3True,
                                           fmi3False, fmi3False, NULL, 0, i ? "c_host_2" : "c_host_1", logger, NULL);
        if (!c[i]) { fprintf(stderr, "fmi3InstantiateCoSimulation failed\n"); return 4; }
    }
    int steps = atoi(argv[4]);
    int has_in = strcmp(argv[5], "-") != 0;
    fmi3ValueReference vin = has_in ? (fmi3ValueReference)atoi(argv[5]) : 0;
    fmi3ValueReference vout = (fmi3ValueReference)atoi(argv[6]);
    const double h = 0.01;
    for (int i = 0; i < 2; i++) {
        CHECK(fmi3EnterInitializationMode(c[i], fmi3False, 0.0, 0.0, fmi3True, h * steps));
        CHECK(fmi3ExitInitializationMode(c[i]));
    }
    fmi3FMUState saved = NULL, restored = NULL;
    double at_save = 0.0, y[2] = {0.0, 0.0}, replay = 0.0;
    for (int k = 0; k < steps; k++) {
        double u = 0.5 + 0.1 * (k % 7);
        for (int i = 0; i < 2; i++) {
            fmi3Boolean event = fmi3True, terminate = fmi3True, early = fmi3True;  /* the FMU must write them */
            fmi3Float64 last = -1.0;
            if (has_in) CHECK(fmi3SetFloat64(c[i], &vin, 1, &u, 1));
            CHECK(fmi3DoStep(c[i], k * h, h, fmi3True, &event, &terminate, &early, &last));
            if (event || terminate || early) { fprintf(stderr, "doStep flags %d %d %d\n", event, terminate, early); return 7; }
            CHECK(fmi3GetFloat64(c[i], &vout, 1, &y[i], 1));
        }
        if (y[0] != y[1]) { fprintf(stderr, "instances differ at step %d: %.17g %.17g\n", k, y[0], y[1]); return 6; }
        if (k == steps / 2) {
            CHECK(fmi3GetFMUState(c[0], &saved));
            at_save = y[0];
        }
    }
    /* serialize the saved state, read it back into the other instance, restore it: the output
     * is the saved one */
    size_t size = 0;
    CHECK(fmi3SerializedFMUStateSize(c[0], saved, &size));
    fmi3Byte *bytes = malloc(size);
    CHECK(fmi3SerializeFMUState(c[0], saved, bytes, size));
    CHECK(fmi3DeserializeFMUState(c[1], bytes, size, &restored));
    free(bytes);
    CHECK(fmi3SetFMUState(c[1], restored));
    CHECK(fmi3GetFloat64(c[1], &vout, 1, &replay, 1));
    CHECK(fmi3SetFMUState(c[0], saved));
    CHECK(fmi3FreeFMUState(c[0], &saved));
    CHECK(fmi3FreeFMUState(c[1], &restored));
    for (int i = 0; i < 2; i++) {
        CHECK(fmi3Terminate(c[i]));
        fmi3FreeInstance(c[i]);
    }
    printf("%.17g %.17g %.17g %zu\n", y[0], at_save, replay, size);
    mapped_libpythons();
    dlclose(lib);
    return at_save == replay ? 0 : 5;
}
