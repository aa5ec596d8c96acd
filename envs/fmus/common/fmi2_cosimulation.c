/* The FMI 2.0 co-simulation interface over the model interface of model.h: what FMI 2.0
 * alone decides (signatures, the importer's callbacks, the status getters) on top of
 * fmu_core.c, which does the phase and argument checks, variable access and FMU state
 * snapshots for both FMI versions. Nothing here knows the model's equations. */
#include <stdlib.h>
#include <string.h>

#include "fmu_core.h"

#define CHECK_INSTANCE(c)                                                                \
    if ((c) == NULL) return fmi2Error;                                                   \
    ModelInstance *m = (ModelInstance *)(c)

void fmu_log_message(const ModelInstance *m, fmi2Status status, const char *category,
                     const char *message) {
    if (m->callbacks.logger == NULL) return;
    m->callbacks.logger(m->callbacks.componentEnvironment, m->instance_name, status, category,
                        "%s", message);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    CHECK_INSTANCE(c);
    (void)nCategories;
    (void)categories;
    m->logging_on = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL || functions->logger == NULL) return NULL;
    ModelInstance probe = {.instance_name = (char *)(instanceName ? instanceName : "?"),
                           .callbacks = *functions,
                           .logging_on = loggingOn};
    if (fmuType != fmi2CoSimulation) {
        model_log(&probe, fmi2Error, "logStatusError",
                  "fmi2Instantiate: this FMU supports co-simulation only");
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        model_log(&probe, fmi2Error, "logStatusError",
                  "fmi2Instantiate: GUID %s does not match the model's %s",
                  fmuGUID ? fmuGUID : "(null)", MODEL_GUID);
        return NULL;
    }
    /* calloc, not the importer's allocator: FMI 2.0 lets importers pass none for CS */
    ModelInstance *m = calloc(1, sizeof(ModelInstance));
    if (m == NULL) return NULL;
    m->callbacks = *functions;
    if (!fmu_init_instance(m, instanceName, loggingOn)) {
        free(m);
        return NULL;
    }
    return m;
}

void fmi2FreeInstance(fmi2Component c) {
    if (c == NULL) return;
    ModelInstance *m = (ModelInstance *)c;
    free(m->instance_name);
    free(m);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    CHECK_INSTANCE(c);
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    if (!fmu_phase_allows(m, "fmi2SetupExperiment", IN(PHASE_INSTANTIATED))) return fmi2Error;
    m->data.time = startTime;
    m->data.last_successful_time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    CHECK_INSTANCE(c);
    if (!fmu_phase_allows(m, "fmi2EnterInitializationMode", IN(PHASE_INSTANTIATED)))
        return fmi2Error;
    m->data.phase = PHASE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    CHECK_INSTANCE(c);
    return fmu_exit_initialization_mode(m, "fmi2ExitInitializationMode");
}

fmi2Status fmi2Terminate(fmi2Component c) {
    CHECK_INSTANCE(c);
    return fmu_terminate(m, "fmi2Terminate");
}

fmi2Status fmi2Reset(fmi2Component c) {
    CHECK_INSTANCE(c);
    fmu_reset(m);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    CHECK_INSTANCE(c);
    if (!fmu_valid_references(m, "fmi2GetReal", "vr", "Real", vr, nvr, nvr)) return fmi2Error;
    fmu_get_reals(m, vr, nvr, value);
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    CHECK_INSTANCE(c);
    if (!fmu_valid_references(m, "fmi2SetReal", "vr", "Real", vr, nvr, nvr)) return fmi2Error;
    return fmu_set_reals(m, "fmi2SetReal", vr, nvr, value);
}

static fmi2Status no_variables(fmi2Component c, const char *function, size_t nvr) {
    CHECK_INSTANCE(c);
    if (nvr == 0) return fmi2OK;
    return fmu_fail(m, function, "the model has only Real variables");
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    (void)vr; (void)value;
    return no_variables(c, "fmi2GetInteger", nvr);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    (void)vr; (void)value;
    return no_variables(c, "fmi2GetBoolean", nvr);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    (void)vr; (void)value;
    return no_variables(c, "fmi2GetString", nvr);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    (void)vr; (void)value;
    return no_variables(c, "fmi2SetInteger", nvr);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    (void)vr; (void)value;
    return no_variables(c, "fmi2SetBoolean", nvr);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    (void)vr; (void)value;
    return no_variables(c, "fmi2SetString", nvr);
}

/* FMU state */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK_INSTANCE(c);
    return fmu_get_state(m, "fmi2GetFMUstate", "FMUstate", FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    CHECK_INSTANCE(c);
    return fmu_set_state(m, "fmi2SetFMUstate", "FMUstate", FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    if (c == NULL) return fmi2Error;
    fmu_free_state(FMUstate);
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    if (c == NULL) return fmi2Error;
    (void)FMUstate;
    *size = sizeof(ModelData);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size) {
    CHECK_INSTANCE(c);
    return fmu_serialize_state(m, "fmi2SerializeFMUstate", FMUstate, serializedState, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate) {
    CHECK_INSTANCE(c);
    return fmu_deserialize_state(m, "fmi2DeSerializeFMUstate", serializedState, size, FMUstate);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    CHECK_INSTANCE(c);
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown;
    (void)dvUnknown;
    return fmu_fail(m, "fmi2GetDirectionalDerivative", "directional derivatives are not provided");
}

/* Co-simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    CHECK_INSTANCE(c);
    (void)vr; (void)nvr; (void)order; (void)value;
    return fmu_fail(m, "fmi2SetRealInputDerivatives", "input derivatives are not supported");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    CHECK_INSTANCE(c);
    (void)vr; (void)nvr; (void)order; (void)value;
    return fmu_fail(m, "fmi2GetRealOutputDerivatives", "output derivatives are not supported");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    CHECK_INSTANCE(c);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (fmu_begin_step(m, "fmi2DoStep", currentCommunicationPoint, communicationStepSize) !=
        fmi2OK)
        return fmi2Error;
    return fmu_step(m, communicationStepSize);
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    CHECK_INSTANCE(c);
    return fmu_fail(m, "fmi2CancelStep", "steps are synchronous and cannot be cancelled");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    CHECK_INSTANCE(c);
    if (s != fmi2DoStepStatus)
        return fmu_fail(m, "fmi2GetStatus", "status kind %d not provided", s);
    *value = (m->data.phase == PHASE_DISCARDED) ? fmi2Discard : fmi2OK;
    return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    CHECK_INSTANCE(c);
    if (s != fmi2LastSuccessfulTime)
        return fmu_fail(m, "fmi2GetRealStatus", "status kind %d not provided", s);
    *value = m->data.last_successful_time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    CHECK_INSTANCE(c);
    (void)s; (void)value;
    return fmu_fail(m, "fmi2GetIntegerStatus", "no integer status is provided");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    CHECK_INSTANCE(c);
    if (s != fmi2Terminated)
        return fmu_fail(m, "fmi2GetBooleanStatus", "status kind %d not provided", s);
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    CHECK_INSTANCE(c);
    (void)s; (void)value;
    return fmu_fail(m, "fmi2GetStringStatus", "no string status is provided");
}
