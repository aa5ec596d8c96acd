/* The interface between the generic FMI co-simulation layers (fmi2_cosimulation.c,
 * fmi3_cosimulation.c; a build links one of them, over their shared core fmu_core.c) and
 * one model (the model's config.h and model.c). Statuses are FMI 2.0's; the FMI 3.0 layer
 * passes them on as the equal fmi3 codes.
 *
 * Every model variable is a Real addressed by its value reference, so one array
 * `r` holds inputs, outputs and parameters; `ModelState` (defined by the model's
 * config.h) holds the continuous and discrete state. Everything that evolves lives in
 * ModelData, so an FMU state snapshot is a plain copy and several instances never
 * share anything. */
#ifndef MODEL_H
#define MODEL_H

#include <stdbool.h>
#include <stddef.h>

#include "fmi2Functions.h"
#include "config.h"

typedef enum {
    KIND_INDEPENDENT,
    KIND_PARAMETER_FIXED,    /* settable before the end of initialization only */
    KIND_PARAMETER_TUNABLE,  /* settable between steps as well */
    KIND_INPUT,
    KIND_OUTPUT
} VariableKind;

typedef enum {
    PHASE_INSTANTIATED,
    PHASE_INITIALIZATION,
    PHASE_STEPPING,
    PHASE_DISCARDED,         /* a step could not be completed: only getters, reset, terminate */
    PHASE_TERMINATED,
    PHASE_ERROR
} Phase;

typedef struct {
    Phase phase;
    double time;
    double last_successful_time;
    double r[N_REALS];
    ModelState s;
} ModelData;

typedef struct {
    char *instance_name;
    fmi2CallbackFunctions callbacks;
    bool logging_on;
    ModelData data;
} ModelInstance;

/* Provided by the model (model.c); fmu_core.c sets the start values of config.h's
 * MODEL_VARIABLES. */
/* Checks the parameters, sets the initial state and the outputs at the start time. */
fmi2Status model_initialize(ModelInstance *m);
/* Advances the state from d->time to d->time + h and updates the outputs. */
fmi2Status model_do_step(ModelInstance *m, double h);

/* Provided by fmu_core.c: reports through the importer's logger.
 * Messages with status fmi2OK are sent only when debug logging is on. */
void model_log(const ModelInstance *m, fmi2Status status, const char *category,
               const char *format, ...);

#endif
