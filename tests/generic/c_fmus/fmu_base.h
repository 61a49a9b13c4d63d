/* A minimal FMI 2.0 co-simulation slave, shared by the test FMUs of this folder.
 *
 * A model file defines NR, NI, NB, NS (how many Real, Integer, Boolean and String variables;
 * value reference = index in its type's array), MODEL_ID, and the functions
 *   model_defaults(M *m)            start values
 *   model_initialize(M *m)          at fmi2ExitInitializationMode
 *   model_evaluate(M *m)            outputs from state and inputs (before every get)
 *   model_step(M *m, t, h)          one communication step; fmi2OK, or fmi2Discard after
 *                                   setting m->terminated and m->last_time
 * then includes this file. Written for the master's tests: every call checks its arguments and
 * logs what is wrong through the host's logger.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define ALLOC(n) ((n) > 0 ? (n) : 1)

typedef struct {
    double r[ALLOC(NR)];
    int i[ALLOC(NI)];
    int b[ALLOC(NB)];
    char s[ALLOC(NS)][256];
    double time, last_time;
    int terminated;
    double state[4];
    fmi2CallbackFunctions cb;
    char name[128];
} M;

static void model_defaults(M *m);
static void model_initialize(M *m);
static void model_evaluate(M *m);
static fmi2Status model_step(M *m, double t, double h);

#define LOG(m, status, ...) \
    do { if ((m)->cb.logger) (m)->cb.logger((m)->cb.componentEnvironment, (m)->name, status, "log", __VA_ARGS__); } while (0)

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) { return fmi2OK; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    if (type != fmi2CoSimulation || !cb) return NULL;
    M *m = calloc(1, sizeof(M));
    if (!m) return NULL;
    m->cb = *cb;
    snprintf(m->name, sizeof m->name, "%s", name ? name : "?");
    if (!guid || strcmp(guid, MODEL_GUID) != 0) {
        LOG(m, fmi2Error, "wrong GUID %s, expected %s", guid ? guid : "(null)", MODEL_GUID);
        free(m);
        return NULL;
    }
    model_defaults(m);
    return m;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stop_defined, fmi2Real stop) {
    ((M *)c)->time = start;
    return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { model_initialize((M *)c); return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) {
    M *m = c;
    model_defaults(m);
    m->terminated = 0;
    return fmi2OK;
}

#define CHECK_VR(m, kind, n_of_kind)                                                     \
    for (size_t j = 0; j < nvr; j++)                                                     \
        if (vr[j] >= (n_of_kind)) {                                                      \
            LOG(m, fmi2Error, "%s value reference %u does not exist", kind, vr[j]);      \
            return fmi2Error;                                                            \
        }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real v[]) {
    M *m = c; CHECK_VR(m, "Real", NR); model_evaluate(m);
    for (size_t j = 0; j < nvr; j++) v[j] = m->r[vr[j]];
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer v[]) {
    M *m = c; CHECK_VR(m, "Integer", NI); model_evaluate(m);
    for (size_t j = 0; j < nvr; j++) v[j] = m->i[vr[j]];
    return fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean v[]) {
    M *m = c; CHECK_VR(m, "Boolean", NB); model_evaluate(m);
    for (size_t j = 0; j < nvr; j++) v[j] = m->b[vr[j]];
    return fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String v[]) {
    M *m = c; CHECK_VR(m, "String", NS); model_evaluate(m);
    for (size_t j = 0; j < nvr; j++) v[j] = m->s[vr[j]];
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real v[]) {
    M *m = c; CHECK_VR(m, "Real", NR);
    for (size_t j = 0; j < nvr; j++) m->r[vr[j]] = v[j];
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer v[]) {
    M *m = c; CHECK_VR(m, "Integer", NI);
    for (size_t j = 0; j < nvr; j++) m->i[vr[j]] = v[j];
    return fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean v[]) {
    M *m = c; CHECK_VR(m, "Boolean", NB);
    for (size_t j = 0; j < nvr; j++) {
        if (v[j] != fmi2True && v[j] != fmi2False) {
            LOG(m, fmi2Error, "Boolean value reference %u: %d is neither fmi2True nor fmi2False", vr[j], v[j]);
            return fmi2Error;
        }
        m->b[vr[j]] = v[j];
    }
    return fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String v[]) {
    M *m = c; CHECK_VR(m, "String", NS);
    for (size_t j = 0; j < nvr; j++) snprintf(m->s[vr[j]], sizeof m->s[0], "%s", v[j] ? v[j] : "");
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { return fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { return fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { return fmi2Error; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) { return fmi2Error; }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) { return fmi2Error; }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) { return fmi2Error; }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    return fmi2Error;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[]) { return fmi2Error; }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[]) { return fmi2Error; }

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    M *m = c;
    if (m->terminated) {
        LOG(m, fmi2Error, "doStep after the FMU asked to terminate at t=%g", m->last_time);
        return fmi2Error;
    }
    if (fabs(t - m->time) > 1e-9 * (1.0 + fabs(t))) {
        LOG(m, fmi2Error, "doStep from t=%.17g but the FMU is at t=%.17g", t, m->time);
        return fmi2Error;
    }
    fmi2Status st = model_step(m, t, h);
    if (st == fmi2OK) m->time = t + h;
    else if (st == fmi2Discard) m->time = m->last_time;
    return st;
}
fmi2Status fmi2CancelStep(fmi2Component c) { return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) { return fmi2Discard; }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    M *m = c;
    if (k != fmi2LastSuccessfulTime) return fmi2Discard;
    *v = m->terminated ? m->last_time : m->time;
    return fmi2OK;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) { return fmi2Discard; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    M *m = c;
    if (k != fmi2Terminated) return fmi2Discard;
    *v = m->terminated ? fmi2True : fmi2False;
    return fmi2OK;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) { return fmi2Discard; }
