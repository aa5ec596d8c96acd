/* The FMI 2.0 co-simulation interface over the model interface of model.h: instance
 * life cycle, argument and phase checks, variable access, FMU state snapshots and
 * logging. Nothing here knows the model's equations. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model.h"

#define CHECK_INSTANCE(c)                                                                \
    if ((c) == NULL) return fmi2Error;                                                   \
    ModelInstance *m = (ModelInstance *)(c)

static const char *phase_name(Phase phase) {
    switch (phase) {
    case PHASE_INSTANTIATED: return "instantiated";
    case PHASE_INITIALIZATION: return "initialization mode";
    case PHASE_STEPPING: return "step mode";
    case PHASE_DISCARDED: return "discarded";
    case PHASE_TERMINATED: return "terminated";
    case PHASE_ERROR: return "error";
    }
    return "unknown";
}

void model_log(const ModelInstance *m, fmi2Status status, const char *category,
               const char *format, ...) {
    if (m->callbacks.logger == NULL || (status == fmi2OK && !m->logging_on)) return;
    char message[1024];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    m->callbacks.logger(m->callbacks.componentEnvironment, m->instance_name, status, category,
                        "%s", message);
}

static fmi2Status fail(ModelInstance *m, const char *function, const char *format, ...) {
    char message[768];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    model_log(m, fmi2Error, "logStatusError", "%s: %s", function, message);
    return fmi2Error;
}

static bool phase_allows(const ModelInstance *m, const char *function, unsigned allowed) {
    if (allowed & (1u << m->data.phase)) return true;
    model_log(m, fmi2Error, "logStatusError", "%s must not be called in %s", function,
              phase_name(m->data.phase));
    return false;
}

#define IN(phase) (1u << (phase))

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
    const char *name = instanceName ? instanceName : "";
    m->instance_name = malloc(strlen(name) + 1);
    if (m->instance_name == NULL) {
        free(m);
        return NULL;
    }
    strcpy(m->instance_name, name);
    m->callbacks = *functions;
    m->logging_on = loggingOn;
    model_set_start_values(&m->data);
    m->data.phase = PHASE_INSTANTIATED;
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
    if (!phase_allows(m, "fmi2SetupExperiment", IN(PHASE_INSTANTIATED))) return fmi2Error;
    m->data.time = startTime;
    m->data.last_successful_time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    CHECK_INSTANCE(c);
    if (!phase_allows(m, "fmi2EnterInitializationMode", IN(PHASE_INSTANTIATED))) return fmi2Error;
    m->data.phase = PHASE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    CHECK_INSTANCE(c);
    if (!phase_allows(m, "fmi2ExitInitializationMode", IN(PHASE_INITIALIZATION)))
        return fmi2Error;
    fmi2Status status = model_initialize(m);
    m->data.phase = (status <= fmi2Warning) ? PHASE_STEPPING : PHASE_ERROR;
    return status;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    CHECK_INSTANCE(c);
    if (!phase_allows(m, "fmi2Terminate", IN(PHASE_STEPPING) | IN(PHASE_DISCARDED)))
        return fmi2Error;
    m->data.phase = PHASE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    CHECK_INSTANCE(c);
    memset(&m->data, 0, sizeof m->data);
    model_set_start_values(&m->data);
    m->data.phase = PHASE_INSTANTIATED;
    return fmi2OK;
}

static bool valid_references(ModelInstance *m, const char *function,
                             const fmi2ValueReference vr[], size_t nvr) {
    if (nvr > 0 && vr == NULL) {
        fail(m, function, "vr is NULL");
        return false;
    }
    for (size_t i = 0; i < nvr; i++)
        if (vr[i] >= N_REALS) {
            fail(m, function, "no Real variable has value reference %u", (unsigned)vr[i]);
            return false;
        }
    return true;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    CHECK_INSTANCE(c);
    if (!valid_references(m, "fmi2GetReal", vr, nvr)) return fmi2Error;
    for (size_t i = 0; i < nvr; i++)
        value[i] = (vr[i] == VR_TIME) ? m->data.time : m->data.r[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    CHECK_INSTANCE(c);
    if (!valid_references(m, "fmi2SetReal", vr, nvr)) return fmi2Error;
    Phase phase = m->data.phase;
    bool before_stepping = phase == PHASE_INSTANTIATED || phase == PHASE_INITIALIZATION;
    for (size_t i = 0; i < nvr; i++) {
        const char *name = model_variable_name[vr[i]];
        switch (model_variable_kind[vr[i]]) {
        case KIND_INPUT:
            if (!before_stepping && phase != PHASE_STEPPING)
                return fail(m, "fmi2SetReal", "input %s cannot be set in %s", name,
                            phase_name(phase));
            break;
        case KIND_PARAMETER_TUNABLE:
            if (!before_stepping && phase != PHASE_STEPPING)
                return fail(m, "fmi2SetReal", "parameter %s cannot be set in %s", name,
                            phase_name(phase));
            break;
        case KIND_PARAMETER_FIXED:
            if (!before_stepping)
                return fail(m, "fmi2SetReal",
                            "fixed parameter %s can only be set before initialization ends",
                            name);
            break;
        default:
            return fail(m, "fmi2SetReal", "%s is not an input or a parameter", name);
        }
    }
    for (size_t i = 0; i < nvr; i++) m->data.r[vr[i]] = value[i];
    return fmi2OK;
}

static fmi2Status no_variables(fmi2Component c, const char *function, size_t nvr) {
    CHECK_INSTANCE(c);
    if (nvr == 0) return fmi2OK;
    return fail(m, function, "the model has only Real variables");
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

/* FMU state: a heap copy of ModelData, which holds everything that evolves. */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK_INSTANCE(c);
    if (FMUstate == NULL) return fail(m, "fmi2GetFMUstate", "FMUstate is NULL");
    if (*FMUstate == NULL) {
        *FMUstate = malloc(sizeof(ModelData));
        if (*FMUstate == NULL) return fail(m, "fmi2GetFMUstate", "out of memory");
    }
    memcpy(*FMUstate, &m->data, sizeof(ModelData));
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    CHECK_INSTANCE(c);
    if (FMUstate == NULL) return fail(m, "fmi2SetFMUstate", "FMUstate is NULL");
    memcpy(&m->data, FMUstate, sizeof(ModelData));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    if (c == NULL) return fmi2Error;
    if (FMUstate != NULL) {
        free(*FMUstate);
        *FMUstate = NULL;
    }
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
    if (FMUstate == NULL || size < sizeof(ModelData))
        return fail(m, "fmi2SerializeFMUstate", "need a state and %u bytes",
                    (unsigned)sizeof(ModelData));
    memcpy(serializedState, FMUstate, sizeof(ModelData));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate) {
    CHECK_INSTANCE(c);
    if (size != sizeof(ModelData))
        return fail(m, "fmi2DeSerializeFMUstate", "expected %u bytes, got %u",
                    (unsigned)sizeof(ModelData), (unsigned)size);
    if (*FMUstate == NULL) {
        *FMUstate = malloc(sizeof(ModelData));
        if (*FMUstate == NULL) return fail(m, "fmi2DeSerializeFMUstate", "out of memory");
    }
    memcpy(*FMUstate, serializedState, sizeof(ModelData));
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    CHECK_INSTANCE(c);
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown;
    (void)dvUnknown;
    return fail(m, "fmi2GetDirectionalDerivative", "directional derivatives are not provided");
}

/* Co-simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    CHECK_INSTANCE(c);
    (void)vr; (void)nvr; (void)order; (void)value;
    return fail(m, "fmi2SetRealInputDerivatives", "input derivatives are not supported");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    CHECK_INSTANCE(c);
    (void)vr; (void)nvr; (void)order; (void)value;
    return fail(m, "fmi2GetRealOutputDerivatives", "output derivatives are not supported");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    CHECK_INSTANCE(c);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!phase_allows(m, "fmi2DoStep", IN(PHASE_STEPPING))) return fmi2Error;
    if (!(communicationStepSize > 0))
        return fail(m, "fmi2DoStep", "communication step size %g must be positive",
                    communicationStepSize);
    /* relative: the model's time is a running sum that drifts by round-off */
    double drift = currentCommunicationPoint - m->data.time;
    if (fabs(drift) > 1e-9 * fmax(1.0, fabs(currentCommunicationPoint)))
        return fail(m, "fmi2DoStep", "communication point %.17g differs from the model time %.17g",
                    currentCommunicationPoint, m->data.time);
    m->data.time = currentCommunicationPoint;
    fmi2Status status = model_do_step(m, communicationStepSize);
    if (status == fmi2Discard) m->data.phase = PHASE_DISCARDED;
    if (status >= fmi2Error) m->data.phase = PHASE_ERROR;
    return status;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    CHECK_INSTANCE(c);
    return fail(m, "fmi2CancelStep", "steps are synchronous and cannot be cancelled");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    CHECK_INSTANCE(c);
    if (s != fmi2DoStepStatus) return fail(m, "fmi2GetStatus", "status kind %d not provided", s);
    *value = (m->data.phase == PHASE_DISCARDED) ? fmi2Discard : fmi2OK;
    return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    CHECK_INSTANCE(c);
    if (s != fmi2LastSuccessfulTime)
        return fail(m, "fmi2GetRealStatus", "status kind %d not provided", s);
    *value = m->data.last_successful_time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    CHECK_INSTANCE(c);
    (void)s; (void)value;
    return fail(m, "fmi2GetIntegerStatus", "no integer status is provided");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    CHECK_INSTANCE(c);
    if (s != fmi2Terminated) return fail(m, "fmi2GetBooleanStatus", "status kind %d not provided", s);
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    CHECK_INSTANCE(c);
    (void)s; (void)value;
    return fail(m, "fmi2GetStringStatus", "no string status is provided");
}
