/* The FMI 3.0 FMU's binaries/x86_64-linux/<Model>.so (formation-cosim, compiled by fmus/native.py):
   the loader of fmus/loader.c for pythonfmu3's library. At the first fmi3Instantiate* it finds a
   libpython and makes its symbols global (fmus/loader_common.h, the same order of places as the
   FMI 2.0 loader), opens pythonfmu3's library (REAL, beside this file) and forwards every fmi3
   call to it. FMI 3.0's logger takes text (no format), so no message is relayed. Nothing found:
   the instantiation logs one line saying what was tried and returns NULL. */
#define _GNU_SOURCE
#include "fmi3Functions.h" /* the standard's declarations: every definition below is checked against them */

#define FUNCTIONS(X) X(fmi3GetVersion) X(fmi3SetDebugLogging) X(fmi3InstantiateModelExchange) X(fmi3InstantiateCoSimulation) \
    X(fmi3InstantiateScheduledExecution) X(fmi3FreeInstance) X(fmi3EnterInitializationMode) \
    X(fmi3ExitInitializationMode) X(fmi3EnterEventMode) X(fmi3Terminate) X(fmi3Reset) X(fmi3GetFloat32) \
    X(fmi3GetFloat64) X(fmi3GetInt8) X(fmi3GetUInt8) X(fmi3GetInt16) X(fmi3GetUInt16) X(fmi3GetInt32) \
    X(fmi3GetUInt32) X(fmi3GetInt64) X(fmi3GetUInt64) X(fmi3GetBoolean) X(fmi3GetString) X(fmi3GetBinary) \
    X(fmi3GetClock) X(fmi3SetFloat32) X(fmi3SetFloat64) X(fmi3SetInt8) X(fmi3SetUInt8) X(fmi3SetInt16) \
    X(fmi3SetUInt16) X(fmi3SetInt32) X(fmi3SetUInt32) X(fmi3SetInt64) X(fmi3SetUInt64) X(fmi3SetBoolean) \
    X(fmi3SetString) X(fmi3SetBinary) X(fmi3SetClock) X(fmi3GetNumberOfVariableDependencies) \
    X(fmi3GetVariableDependencies) X(fmi3GetFMUState) X(fmi3SetFMUState) X(fmi3FreeFMUState) \
    X(fmi3SerializedFMUStateSize) X(fmi3SerializeFMUState) X(fmi3DeserializeFMUState) \
    X(fmi3GetDirectionalDerivative) X(fmi3GetAdjointDerivative) X(fmi3EnterConfigurationMode) \
    X(fmi3ExitConfigurationMode) X(fmi3GetIntervalDecimal) X(fmi3GetIntervalFraction) X(fmi3GetShiftDecimal) \
    X(fmi3GetShiftFraction) X(fmi3SetIntervalDecimal) X(fmi3SetIntervalFraction) X(fmi3SetShiftDecimal) \
    X(fmi3SetShiftFraction) X(fmi3EvaluateDiscreteStates) X(fmi3UpdateDiscreteStates) \
    X(fmi3EnterContinuousTimeMode) X(fmi3CompletedIntegratorStep) X(fmi3SetTime) X(fmi3SetContinuousStates) \
    X(fmi3GetContinuousStateDerivatives) X(fmi3GetEventIndicators) X(fmi3GetContinuousStates) \
    X(fmi3GetNominalsOfContinuousStates) X(fmi3GetNumberOfEventIndicators) X(fmi3GetNumberOfContinuousStates) \
    X(fmi3EnterStepMode) X(fmi3GetOutputDerivatives) X(fmi3DoStep) X(fmi3ActivateModelPartition)

#include "loader_common.h"

EXPORT const char *fmi3GetVersion(void) { return fmi3Version; }

static int loaded(fmi3InstanceEnvironment env, fmi3LogMessageCallback log) {
    pthread_once(&once, load);
    if (p_fmi3InstantiateCoSimulation)
        return 1;
    if (log)
        log(env, fmi3Fatal, "logStatusFatal", problem);
    else
        fprintf(stderr, "%s\n", problem);
    return 0;
}

EXPORT fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String resources,
                                                 fmi3Boolean visible, fmi3Boolean logging,
                                                 fmi3InstanceEnvironment env, fmi3LogMessageCallback log) {
    if (!loaded(env, log) || !p_fmi3InstantiateModelExchange)
        return NULL;
    fmi3Instance c = p_fmi3InstantiateModelExchange(name, token, resources, visible, logging, env, log);
    pin_thread_state();
    return c;
}

EXPORT fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resources,
                                                fmi3Boolean visible, fmi3Boolean logging, fmi3Boolean event_mode,
                                                fmi3Boolean early_return, const fmi3ValueReference required[],
                                                size_t n_required, fmi3InstanceEnvironment env,
                                                fmi3LogMessageCallback log, fmi3IntermediateUpdateCallback update) {
    if (!loaded(env, log))
        return NULL;
    fmi3Instance c = p_fmi3InstantiateCoSimulation(name, token, resources, visible, logging, event_mode, early_return,
                                                   required, n_required, env, log, update);
    pin_thread_state();
    return c;
}

EXPORT fmi3Instance fmi3InstantiateScheduledExecution(fmi3String name, fmi3String token, fmi3String resources,
                                                      fmi3Boolean visible, fmi3Boolean logging,
                                                      fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                                      fmi3ClockUpdateCallback clock, fmi3LockPreemptionCallback lock,
                                                      fmi3UnlockPreemptionCallback unlock) {
    if (!loaded(env, log) || !p_fmi3InstantiateScheduledExecution)
        return NULL;
    fmi3Instance c = p_fmi3InstantiateScheduledExecution(name, token, resources, visible, logging, env, log, clock,
                                                         lock, unlock);
    pin_thread_state();
    return c;
}

EXPORT void fmi3FreeInstance(fmi3Instance instance) {
    if (!instance || !p_fmi3FreeInstance)
        return;
    pin_thread_state();
    p_fmi3FreeInstance(instance);
}

/* every other call needs an instance, which only a loaded library gave (NULL: fmi3Error) */
#define CALL(f, c, ...)                     \
    if (!p_##f || !c)                     \
        return fmi3Error;                 \
    pin_thread_state();                   \
    return p_##f(c, ##__VA_ARGS__)

EXPORT fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories, const fmi3String categories[]) { CALL(fmi3SetDebugLogging, instance, loggingOn, nCategories, categories); }
EXPORT fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance, fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) { CALL(fmi3EnterInitializationMode, instance, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime); }
EXPORT fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) { CALL(fmi3ExitInitializationMode, instance); }
EXPORT fmi3Status fmi3EnterEventMode(fmi3Instance instance) { CALL(fmi3EnterEventMode, instance); }
EXPORT fmi3Status fmi3Terminate(fmi3Instance instance) { CALL(fmi3Terminate, instance); }
EXPORT fmi3Status fmi3Reset(fmi3Instance instance) { CALL(fmi3Reset, instance); }
EXPORT fmi3Status fmi3GetFloat32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float32 values[], size_t nValues) { CALL(fmi3GetFloat32, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 values[], size_t nValues) { CALL(fmi3GetFloat64, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3GetInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int8 values[], size_t nValues) { CALL(fmi3GetInt8, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3GetUInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt8 values[], size_t nValues) { CALL(fmi3GetUInt8, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3GetInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int16 values[], size_t nValues) { CALL(fmi3GetInt16, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3GetUInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt16 values[], size_t nValues) { CALL(fmi3GetUInt16, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int32 values[], size_t nValues) { CALL(fmi3GetInt32, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3GetUInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt32 values[], size_t nValues) { CALL(fmi3GetUInt32, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3GetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int64 values[], size_t nValues) { CALL(fmi3GetInt64, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3GetUInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 values[], size_t nValues) { CALL(fmi3GetUInt64, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Boolean values[], size_t nValues) { CALL(fmi3GetBoolean, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3String values[], size_t nValues) { CALL(fmi3GetString, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, size_t valueSizes[], fmi3Binary values[], size_t nValues) { CALL(fmi3GetBinary, instance, valueReferences, nValueReferences, valueSizes, values, nValues); }
EXPORT fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Clock values[]) { CALL(fmi3GetClock, instance, valueReferences, nValueReferences, values); }
EXPORT fmi3Status fmi3SetFloat32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float32 values[], size_t nValues) { CALL(fmi3SetFloat32, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float64 values[], size_t nValues) { CALL(fmi3SetFloat64, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3SetInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int8 values[], size_t nValues) { CALL(fmi3SetInt8, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3SetUInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt8 values[], size_t nValues) { CALL(fmi3SetUInt8, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3SetInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int16 values[], size_t nValues) { CALL(fmi3SetInt16, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3SetUInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt16 values[], size_t nValues) { CALL(fmi3SetUInt16, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int32 values[], size_t nValues) { CALL(fmi3SetInt32, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3SetUInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt32 values[], size_t nValues) { CALL(fmi3SetUInt32, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3SetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int64 values[], size_t nValues) { CALL(fmi3SetInt64, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3SetUInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 values[], size_t nValues) { CALL(fmi3SetUInt64, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Boolean values[], size_t nValues) { CALL(fmi3SetBoolean, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3String values[], size_t nValues) { CALL(fmi3SetString, instance, valueReferences, nValueReferences, values, nValues); }
EXPORT fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const size_t valueSizes[], const fmi3Binary values[], size_t nValues) { CALL(fmi3SetBinary, instance, valueReferences, nValueReferences, valueSizes, values, nValues); }
EXPORT fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Clock values[]) { CALL(fmi3SetClock, instance, valueReferences, nValueReferences, values); }
EXPORT fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference, size_t* nDependencies) { CALL(fmi3GetNumberOfVariableDependencies, instance, valueReference, nDependencies); }
EXPORT fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent, size_t elementIndicesOfDependent[], fmi3ValueReference independents[], size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[], size_t nDependencies) { CALL(fmi3GetVariableDependencies, instance, dependent, elementIndicesOfDependent, independents, elementIndicesOfIndependents, dependencyKinds, nDependencies); }
EXPORT fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState* FMUState) { CALL(fmi3GetFMUState, instance, FMUState); }
EXPORT fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) { CALL(fmi3SetFMUState, instance, FMUState); }
EXPORT fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState* FMUState) { CALL(fmi3FreeFMUState, instance, FMUState); }
EXPORT fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t* size) { CALL(fmi3SerializedFMUStateSize, instance, FMUState, size); }
EXPORT fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[], size_t size) { CALL(fmi3SerializeFMUState, instance, FMUState, serializedState, size); }
EXPORT fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size, fmi3FMUState* FMUState) { CALL(fmi3DeserializeFMUState, instance, serializedState, size, FMUState); }
EXPORT fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) { CALL(fmi3GetDirectionalDerivative, instance, unknowns, nUnknowns, knowns, nKnowns, seed, nSeed, sensitivity, nSensitivity); }
EXPORT fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) { CALL(fmi3GetAdjointDerivative, instance, unknowns, nUnknowns, knowns, nKnowns, seed, nSeed, sensitivity, nSensitivity); }
EXPORT fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) { CALL(fmi3EnterConfigurationMode, instance); }
EXPORT fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) { CALL(fmi3ExitConfigurationMode, instance); }
EXPORT fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) { CALL(fmi3GetIntervalDecimal, instance, valueReferences, nValueReferences, intervals, qualifiers); }
EXPORT fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]) { CALL(fmi3GetIntervalFraction, instance, valueReferences, nValueReferences, counters, resolutions, qualifiers); }
EXPORT fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 shifts[]) { CALL(fmi3GetShiftDecimal, instance, valueReferences, nValueReferences, shifts); }
EXPORT fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]) { CALL(fmi3GetShiftFraction, instance, valueReferences, nValueReferences, counters, resolutions); }
EXPORT fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float64 intervals[]) { CALL(fmi3SetIntervalDecimal, instance, valueReferences, nValueReferences, intervals); }
EXPORT fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) { CALL(fmi3SetIntervalFraction, instance, valueReferences, nValueReferences, counters, resolutions); }
EXPORT fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float64 shifts[]) { CALL(fmi3SetShiftDecimal, instance, valueReferences, nValueReferences, shifts); }
EXPORT fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) { CALL(fmi3SetShiftFraction, instance, valueReferences, nValueReferences, counters, resolutions); }
EXPORT fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) { CALL(fmi3EvaluateDiscreteStates, instance); }
EXPORT fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean* discreteStatesNeedUpdate, fmi3Boolean* terminateSimulation, fmi3Boolean* nominalsOfContinuousStatesChanged, fmi3Boolean* valuesOfContinuousStatesChanged, fmi3Boolean* nextEventTimeDefined, fmi3Float64* nextEventTime) { CALL(fmi3UpdateDiscreteStates, instance, discreteStatesNeedUpdate, terminateSimulation, nominalsOfContinuousStatesChanged, valuesOfContinuousStatesChanged, nextEventTimeDefined, nextEventTime); }
EXPORT fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) { CALL(fmi3EnterContinuousTimeMode, instance); }
EXPORT fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean* enterEventMode, fmi3Boolean* terminateSimulation) { CALL(fmi3CompletedIntegratorStep, instance, noSetFMUStatePriorToCurrentPoint, enterEventMode, terminateSimulation); }
EXPORT fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) { CALL(fmi3SetTime, instance, time); }
EXPORT fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[], size_t nContinuousStates) { CALL(fmi3SetContinuousStates, instance, continuousStates, nContinuousStates); }
EXPORT fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[], size_t nContinuousStates) { CALL(fmi3GetContinuousStateDerivatives, instance, derivatives, nContinuousStates); }
EXPORT fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) { CALL(fmi3GetEventIndicators, instance, eventIndicators, nEventIndicators); }
EXPORT fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) { CALL(fmi3GetContinuousStates, instance, continuousStates, nContinuousStates); }
EXPORT fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates) { CALL(fmi3GetNominalsOfContinuousStates, instance, nominals, nContinuousStates); }
EXPORT fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t* nEventIndicators) { CALL(fmi3GetNumberOfEventIndicators, instance, nEventIndicators); }
EXPORT fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t* nContinuousStates) { CALL(fmi3GetNumberOfContinuousStates, instance, nContinuousStates); }
EXPORT fmi3Status fmi3EnterStepMode(fmi3Instance instance) { CALL(fmi3EnterStepMode, instance); }
EXPORT fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) { CALL(fmi3GetOutputDerivatives, instance, valueReferences, nValueReferences, orders, values, nValues); }
EXPORT fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean* eventHandlingNeeded, fmi3Boolean* terminateSimulation, fmi3Boolean* earlyReturn, fmi3Float64* lastSuccessfulTime) { CALL(fmi3DoStep, instance, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint, eventHandlingNeeded, terminateSimulation, earlyReturn, lastSuccessfulTime); }
EXPORT fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference, fmi3Float64 activationTime) { CALL(fmi3ActivateModelPartition, instance, clockReference, activationTime); }
