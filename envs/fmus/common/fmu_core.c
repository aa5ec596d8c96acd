/* The core of both FMI layers (fmu_core.h): everything they do alike. Nothing here knows
 * the model's equations or an FMI version's types. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmu_core.h"

/* The variable tables, from config.h's MODEL_VARIABLES. */
#define NAME_OF(vr, name, kind, start) name,
#define KIND_OF(vr, name, kind, start) kind,
#define START_OF(vr, name, kind, start) start,
static const char *const variable_name[N_REALS] = {MODEL_VARIABLES(NAME_OF)};
static const VariableKind variable_kind[N_REALS] = {MODEL_VARIABLES(KIND_OF)};
static const double start_values[N_REALS] = {MODEL_VARIABLES(START_OF)};

static void set_start_values(ModelData *d) {
    for (int i = 0; i < N_REALS; i++) d->r[i] = start_values[i];
}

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

/* ------------------------------------------------------------------ logging */

void model_log(const ModelInstance *m, fmi2Status status, const char *category,
               const char *format, ...) {
    if (status == fmi2OK && !m->logging_on) return;
    char message[1024];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    fmu_log_message(m, status, category, message);
}

fmi2Status fmu_fail(ModelInstance *m, const char *function, const char *format, ...) {
    /* shorter than model_log's buffer, which adds the function's name */
    char message[768];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    model_log(m, fmi2Error, "logStatusError", "%s: %s", function, message);
    return fmi2Error;
}

bool fmu_phase_allows(const ModelInstance *m, const char *function, unsigned allowed) {
    if (allowed & IN(m->data.phase)) return true;
    model_log(m, fmi2Error, "logStatusError", "%s must not be called in %s", function,
              phase_name(m->data.phase));
    return false;
}

/* ------------------------------------------------------------------ life cycle */

bool fmu_init_instance(ModelInstance *m, const char *instance_name, bool logging_on) {
    const char *name = instance_name ? instance_name : "";
    m->instance_name = malloc(strlen(name) + 1);
    if (m->instance_name == NULL) return false;
    strcpy(m->instance_name, name);
    m->logging_on = logging_on;
    set_start_values(&m->data);
    m->data.phase = PHASE_INSTANTIATED;
    return true;
}

void fmu_reset(ModelInstance *m) {
    memset(&m->data, 0, sizeof m->data);
    set_start_values(&m->data);
    m->data.phase = PHASE_INSTANTIATED;
}

fmi2Status fmu_exit_initialization_mode(ModelInstance *m, const char *function) {
    if (!fmu_phase_allows(m, function, IN(PHASE_INITIALIZATION))) return fmi2Error;
    fmi2Status status = model_initialize(m);
    m->data.phase = (status <= fmi2Warning) ? PHASE_STEPPING : PHASE_ERROR;
    return status;
}

fmi2Status fmu_terminate(ModelInstance *m, const char *function) {
    if (!fmu_phase_allows(m, function, IN(PHASE_STEPPING) | IN(PHASE_DISCARDED)))
        return fmi2Error;
    m->data.phase = PHASE_TERMINATED;
    return fmi2OK;
}

/* ------------------------------------------------------------------ variables */

bool fmu_valid_references(ModelInstance *m, const char *function, const char *argument,
                          const char *type, const fmi2ValueReference vr[], size_t nvr,
                          size_t n_values) {
    if (nvr > 0 && vr == NULL) {
        fmu_fail(m, function, "%s is NULL", argument);
        return false;
    }
    if (n_values != nvr) {
        fmu_fail(m, function, "%u values for %u scalar variables", (unsigned)n_values,
                 (unsigned)nvr);
        return false;
    }
    for (size_t i = 0; i < nvr; i++)
        if (vr[i] >= N_REALS) {
            fmu_fail(m, function, "no %s variable has value reference %u", type, (unsigned)vr[i]);
            return false;
        }
    return true;
}

void fmu_get_reals(const ModelInstance *m, const fmi2ValueReference vr[], size_t nvr,
                   double value[]) {
    for (size_t i = 0; i < nvr; i++)
        value[i] = (vr[i] == VR_TIME) ? m->data.time : m->data.r[vr[i]];
}

fmi2Status fmu_set_reals(ModelInstance *m, const char *function, const fmi2ValueReference vr[],
                         size_t nvr, const double value[]) {
    Phase phase = m->data.phase;
    bool before_stepping = phase == PHASE_INSTANTIATED || phase == PHASE_INITIALIZATION;
    /* all checked before any is set: a refused call changes nothing */
    for (size_t i = 0; i < nvr; i++) {
        const char *name = variable_name[vr[i]];
        switch (variable_kind[vr[i]]) {
        case KIND_INPUT:
            if (!before_stepping && phase != PHASE_STEPPING)
                return fmu_fail(m, function, "input %s cannot be set in %s", name,
                                phase_name(phase));
            break;
        case KIND_PARAMETER_TUNABLE:
            if (!before_stepping && phase != PHASE_STEPPING)
                return fmu_fail(m, function, "parameter %s cannot be set in %s", name,
                                phase_name(phase));
            break;
        case KIND_PARAMETER_FIXED:
            if (!before_stepping)
                return fmu_fail(m, function,
                                "fixed parameter %s can only be set before initialization ends",
                                name);
            break;
        default:
            return fmu_fail(m, function, "%s is not an input or a parameter", name);
        }
    }
    for (size_t i = 0; i < nvr; i++) m->data.r[vr[i]] = value[i];
    return fmi2OK;
}

/* ------------------------------------------------------------------ FMU state */

fmi2Status fmu_get_state(ModelInstance *m, const char *function, const char *argument,
                         void **state) {
    if (state == NULL) return fmu_fail(m, function, "%s is NULL", argument);
    if (*state == NULL) {
        *state = malloc(sizeof(ModelData));
        if (*state == NULL) return fmu_fail(m, function, "out of memory");
    }
    memcpy(*state, &m->data, sizeof(ModelData));
    return fmi2OK;
}

fmi2Status fmu_set_state(ModelInstance *m, const char *function, const char *argument,
                         const void *state) {
    if (state == NULL) return fmu_fail(m, function, "%s is NULL", argument);
    memcpy(&m->data, state, sizeof(ModelData));
    return fmi2OK;
}

void fmu_free_state(void **state) {
    if (state == NULL) return;
    free(*state);
    *state = NULL;
}

fmi2Status fmu_serialize_state(ModelInstance *m, const char *function, const void *state,
                               void *serialized, size_t size) {
    if (state == NULL || size < sizeof(ModelData))
        return fmu_fail(m, function, "need a state and %u bytes", (unsigned)sizeof(ModelData));
    memcpy(serialized, state, sizeof(ModelData));
    return fmi2OK;
}

fmi2Status fmu_deserialize_state(ModelInstance *m, const char *function, const void *serialized,
                                 size_t size, void **state) {
    if (size != sizeof(ModelData))
        return fmu_fail(m, function, "expected %u bytes, got %u", (unsigned)sizeof(ModelData),
                        (unsigned)size);
    if (*state == NULL) {
        *state = malloc(sizeof(ModelData));
        if (*state == NULL) return fmu_fail(m, function, "out of memory");
    }
    memcpy(*state, serialized, sizeof(ModelData));
    return fmi2OK;
}

/* ------------------------------------------------------------------ stepping */

double fmu_time_tolerance(double communication_point) {
    /* relative: the model's time is a running sum that drifts by round-off */
    return 1e-9 * fmax(1.0, fabs(communication_point));
}

fmi2Status fmu_begin_step(ModelInstance *m, const char *function, double communication_point,
                          double h) {
    if (!fmu_phase_allows(m, function, IN(PHASE_STEPPING))) return fmi2Error;
    if (!(h > 0)) return fmu_fail(m, function, "communication step size %g must be positive", h);
    double drift = communication_point - m->data.time;
    if (fabs(drift) > fmu_time_tolerance(communication_point))
        return fmu_fail(m, function, "communication point %.17g differs from the model time %.17g",
                        communication_point, m->data.time);
    m->data.time = communication_point;
    return fmi2OK;
}

fmi2Status fmu_step(ModelInstance *m, double h) {
    fmi2Status status = model_do_step(m, h);
    if (status == fmi2Discard) m->data.phase = PHASE_DISCARDED;
    if (status >= fmi2Error) m->data.phase = PHASE_ERROR;
    return status;
}
