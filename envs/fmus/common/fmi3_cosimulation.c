/* The FMI 3.0 co-simulation interface over the model interface of model.h: what FMI 3.0
 * alone decides (signatures, the log message callback, the terminate request at the stop
 * time) on top of fmu_core.c, which does the phase and argument checks, Float64 access and
 * FMU state snapshots for both FMI versions. The FMI 3.0 functions of features the models
 * do not have (other variable types, clocks, event mode, model exchange, scheduled
 * execution, derivatives, configuration mode) are exported too, because importers load
 * them all, and they fail with a log message that says why. */
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "fmu_core.h"

/* model.h's ModelInstance, which the model sees, plus what only FMI 3.0 needs. Its
 * fmi2 callbacks stay empty: messages go to log_message. */
typedef struct {
    ModelInstance model;     /* first, so that fmu_log_message can cast back to the Instance */
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log_message; /* may be NULL: no logging */
    bool stop_time_defined;
    double stop_time;
} Instance;

#define CHECK_INSTANCE(instance)                                                         \
    if ((instance) == NULL) return fmi3Error;                                            \
    ModelInstance *m = &((Instance *)(instance))->model

/* The model and the core report FMI 2.0 status codes; FMI 3.0 numbers OK to Fatal alike. */
static fmi3Status fmi3_status(fmi2Status status) {
    return status <= fmi2Fatal ? (fmi3Status)status : fmi3Error;
}

void fmu_log_message(const ModelInstance *m, fmi2Status status, const char *category,
                     const char *message) {
    const Instance *instance = (const Instance *)m;
    if (instance->log_message == NULL) return;
    instance->log_message(instance->environment, fmi3_status(status), category, message);
}

/* fmu_fail with the FMI 3.0 status */
#define fail(...) fmi3_status(fmu_fail(__VA_ARGS__))

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    CHECK_INSTANCE(instance);
    (void)nCategories;
    (void)categories;
    m->logging_on = loggingOn;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    /* steps never return early and there is no intermediate update mode to serve */
    (void)resourcePath; (void)visible; (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables; (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    Instance probe = {.model = {.instance_name = (char *)(instanceName ? instanceName : "?"),
                                .logging_on = loggingOn},
                      .environment = instanceEnvironment,
                      .log_message = logMessage};
    if (eventModeUsed) {
        model_log(&probe.model, fmi2Error, "logStatusError",
                  "fmi3InstantiateCoSimulation: this FMU has no event mode");
        return NULL;
    }
    if (instantiationToken == NULL || strcmp(instantiationToken, MODEL_GUID) != 0) {
        model_log(&probe.model, fmi2Error, "logStatusError",
                  "fmi3InstantiateCoSimulation: instantiation token %s does not match the "
                  "model's %s", instantiationToken ? instantiationToken : "(null)", MODEL_GUID);
        return NULL;
    }
    Instance *instance = calloc(1, sizeof(Instance));
    if (instance == NULL) return NULL;
    instance->environment = instanceEnvironment;
    instance->log_message = logMessage;
    if (!fmu_init_instance(&instance->model, instanceName, loggingOn)) {
        free(instance);
        return NULL;
    }
    return instance;
}

void fmi3FreeInstance(fmi3Instance instance) {
    if (instance == NULL) return;
    free(((Instance *)instance)->model.instance_name);
    free(instance);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    CHECK_INSTANCE(instance);
    (void)toleranceDefined; (void)tolerance;
    if (!fmu_phase_allows(m, "fmi3EnterInitializationMode", IN(PHASE_INSTANTIATED)))
        return fmi3Error;
    Instance *self = instance;
    self->stop_time_defined = stopTimeDefined;
    self->stop_time = stopTime;
    m->data.time = startTime;
    m->data.last_successful_time = startTime;
    m->data.phase = PHASE_INITIALIZATION;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    CHECK_INSTANCE(instance);
    return fmi3_status(fmu_exit_initialization_mode(m, "fmi3ExitInitializationMode"));
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    CHECK_INSTANCE(instance);
    return fmi3_status(fmu_terminate(m, "fmi3Terminate"));
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    CHECK_INSTANCE(instance);
    ((Instance *)instance)->stop_time_defined = false;
    fmu_reset(m);
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    CHECK_INSTANCE(instance);
    if (!fmu_valid_references(m, "fmi3GetFloat64", "valueReferences", "Float64", valueReferences,
                              nValueReferences, nValues))
        return fmi3Error;
    fmu_get_reals(m, valueReferences, nValueReferences, values);
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    CHECK_INSTANCE(instance);
    if (!fmu_valid_references(m, "fmi3SetFloat64", "valueReferences", "Float64", valueReferences,
                              nValueReferences, nValues))
        return fmi3Error;
    return fmi3_status(fmu_set_reals(m, "fmi3SetFloat64", valueReferences, nValueReferences,
                                     values));
}

/* FMU state */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    CHECK_INSTANCE(instance);
    return fmi3_status(fmu_get_state(m, "fmi3GetFMUState", "FMUState", FMUState));
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    CHECK_INSTANCE(instance);
    return fmi3_status(fmu_set_state(m, "fmi3SetFMUState", "FMUState", FMUState));
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    if (instance == NULL) return fmi3Error;
    fmu_free_state(FMUState);
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState,
                                      size_t *size) {
    CHECK_INSTANCE(instance);
    (void)FMUState;
    if (size == NULL) return fail(m, "fmi3SerializedFMUStateSize", "size is NULL");
    *size = sizeof(ModelData);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    CHECK_INSTANCE(instance);
    return fmi3_status(
        fmu_serialize_state(m, "fmi3SerializeFMUState", FMUState, serializedState, size));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState) {
    CHECK_INSTANCE(instance);
    return fmi3_status(
        fmu_deserialize_state(m, "fmi3DeserializeFMUState", serializedState, size, FMUState));
}

/* Co-simulation */

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    CHECK_INSTANCE(instance);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime)
        return fail(m, "fmi3DoStep", "an output argument is NULL");
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = m->data.last_successful_time;
    if (fmu_begin_step(m, "fmi3DoStep", currentCommunicationPoint, communicationStepSize) !=
        fmi2OK)
        return fmi3Error;
    double tolerance = fmu_time_tolerance(currentCommunicationPoint);
    const Instance *self = instance;
    /* the standard makes computing past a defined stop time an error */
    if (self->stop_time_defined &&
        m->data.time + communicationStepSize > self->stop_time + tolerance)
        return fail(m, "fmi3DoStep", "a step to t = %.17g s passes the stop time %.17g s",
                    m->data.time + communicationStepSize, self->stop_time);
    fmi2Status status = fmu_step(m, communicationStepSize);
    *lastSuccessfulTime = m->data.last_successful_time;
    if (status <= fmi2Warning && self->stop_time_defined &&
        m->data.time >= self->stop_time - tolerance) {
        model_log(m, fmi2OK, "logEvents", "stop time %g s reached: requesting termination",
                  self->stop_time);
        *terminateSimulation = fmi3True;
    }
    return fmi3_status(status);
}

/* ------------------------------------------------------------------------------------
 * Everything below belongs to FMI 3.0 features the models do not have. */

/* An empty access is valid for any type, as in the FMI 2.0 layer. */
static fmi3Status no_variables(fmi3Instance instance, const char *function, size_t nvr) {
    CHECK_INSTANCE(instance);
    if (nvr == 0) return fmi3OK;
    return fail(m, function, "the model has only Float64 variables");
}

static fmi3Status unsupported(fmi3Instance instance, const char *function, const char *why) {
    CHECK_INSTANCE(instance);
    return fail(m, function, "%s", why);
}

#define UNSUPPORTED(why) return unsupported(instance, __func__, why)

#define NO_VARIABLES_OF_TYPE(Type, CType)                                                \
    fmi3Status fmi3Get##Type(fmi3Instance instance, const fmi3ValueReference vr[],         \
                             size_t nvr, CType values[], size_t nValues) {                \
        (void)vr; (void)values; (void)nValues;                                             \
        return no_variables(instance, "fmi3Get" #Type, nvr);                             \
    }                                                                                      \
    fmi3Status fmi3Set##Type(fmi3Instance instance, const fmi3ValueReference vr[],         \
                             size_t nvr, const CType values[], size_t nValues) {          \
        (void)vr; (void)values; (void)nValues;                                             \
        return no_variables(instance, "fmi3Set" #Type, nvr);                             \
    }

NO_VARIABLES_OF_TYPE(Float32, fmi3Float32)
NO_VARIABLES_OF_TYPE(Int8, fmi3Int8)
NO_VARIABLES_OF_TYPE(UInt8, fmi3UInt8)
NO_VARIABLES_OF_TYPE(Int16, fmi3Int16)
NO_VARIABLES_OF_TYPE(UInt16, fmi3UInt16)
NO_VARIABLES_OF_TYPE(Int32, fmi3Int32)
NO_VARIABLES_OF_TYPE(UInt32, fmi3UInt32)
NO_VARIABLES_OF_TYPE(Int64, fmi3Int64)
NO_VARIABLES_OF_TYPE(UInt64, fmi3UInt64)
NO_VARIABLES_OF_TYPE(Boolean, fmi3Boolean)
NO_VARIABLES_OF_TYPE(String, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)vr; (void)valueSizes; (void)values; (void)nValues;
    return no_variables(instance, "fmi3GetBinary", nvr);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)vr; (void)valueSizes; (void)values; (void)nValues;
    return no_variables(instance, "fmi3SetBinary", nvr);
}

/* The remaining stubs ignore their arguments. */
#if defined(__GNUC__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif

#define NO_MODEL_EXCHANGE "this FMU supports co-simulation only, not model exchange"
#define NO_CLOCKS "the model has no clocks"
#define NO_EVENT_MODE "the model has no event mode (hasEventMode is false)"

static void log_without_instance(fmi3InstanceEnvironment environment,
                                 fmi3LogMessageCallback logMessage, const char *message) {
    if (logMessage != NULL) logMessage(environment, fmi3Error, "logStatusError", message);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName,
                                          fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    log_without_instance(instanceEnvironment, logMessage,
                         "fmi3InstantiateModelExchange: " NO_MODEL_EXCHANGE);
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    log_without_instance(instanceEnvironment, logMessage,
                         "fmi3InstantiateScheduledExecution: this FMU supports co-simulation "
                         "only, not scheduled execution");
    return NULL;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) { UNSUPPORTED(NO_EVENT_MODE); }

fmi3Status fmi3EnterStepMode(fmi3Instance instance) { UNSUPPORTED(NO_EVENT_MODE); }

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) { UNSUPPORTED(NO_EVENT_MODE); }

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    UNSUPPORTED(NO_EVENT_MODE);
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[]) {
    UNSUPPORTED(NO_CLOCKS);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[]) {
    UNSUPPORTED(NO_CLOCKS);
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance,
                                  const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    UNSUPPORTED(NO_CLOCKS);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]) {
    UNSUPPORTED(NO_CLOCKS);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[]) {
    UNSUPPORTED(NO_CLOCKS);
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[]) {
    UNSUPPORTED(NO_CLOCKS);
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance,
                                  const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[]) {
    UNSUPPORTED(NO_CLOCKS);
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    UNSUPPORTED(NO_CLOCKS);
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[]) {
    UNSUPPORTED(NO_CLOCKS);
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[]) {
    UNSUPPORTED(NO_CLOCKS);
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    UNSUPPORTED(NO_CLOCKS);
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    UNSUPPORTED("variable dependencies are not provided (see ModelStructure)");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    UNSUPPORTED("variable dependencies are not provided (see ModelStructure)");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity) {
    UNSUPPORTED("directional derivatives are not provided");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    UNSUPPORTED("adjoint derivatives are not provided");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance,
                                    const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues) {
    UNSUPPORTED("output derivatives are not provided");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    UNSUPPORTED("the model has no structural parameters to configure");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    UNSUPPORTED("the model has no structural parameters to configure");
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) { UNSUPPORTED(NO_MODEL_EXCHANGE); }

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    UNSUPPORTED(NO_MODEL_EXCHANGE);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) { UNSUPPORTED(NO_MODEL_EXCHANGE); }

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    UNSUPPORTED(NO_MODEL_EXCHANGE);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    UNSUPPORTED(NO_MODEL_EXCHANGE);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators) {
    UNSUPPORTED(NO_MODEL_EXCHANGE);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    UNSUPPORTED(NO_MODEL_EXCHANGE);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    UNSUPPORTED(NO_MODEL_EXCHANGE);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    UNSUPPORTED(NO_MODEL_EXCHANGE);
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    UNSUPPORTED(NO_MODEL_EXCHANGE);
}

#if defined(__GNUC__)
#pragma GCC diagnostic pop
#endif
