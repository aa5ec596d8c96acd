/* The FMI-version-independent core below the two co-simulation layers (fmi2_cosimulation.c,
 * fmi3_cosimulation.c), as the Modelica Reference FMUs share theirs: the variable tables
 * built from config.h, the phase rules, argument checks, variable access and FMU state
 * snapshots. A layer keeps only what its FMI version decides: the function signatures, the
 * status type, the instance it hands out and where log messages go.
 *
 * Core functions report FMI 2.0 statuses, like the model; `function` is the FMI function
 * that a failure message names. */
#ifndef FMU_CORE_H
#define FMU_CORE_H

#include "model.h"

/* a set of phases for fmu_phase_allows */
#define IN(phase) (1u << (phase))

/* Provided by the FMI layer: hands a formatted message to the importer's logger, if any. */
void fmu_log_message(const ModelInstance *m, fmi2Status status, const char *category,
                     const char *message);

/* Logs "function: message" as an error and returns fmi2Error. */
fmi2Status fmu_fail(ModelInstance *m, const char *function, const char *format, ...);
/* Whether the instance's phase is in `allowed`; logs why not. */
bool fmu_phase_allows(const ModelInstance *m, const char *function, unsigned allowed);

/* Fills a zeroed instance: its own copy of the name, the start values, phase instantiated.
 * False when out of memory; then nothing is left to free. */
bool fmu_init_instance(ModelInstance *m, const char *instance_name, bool logging_on);
void fmu_reset(ModelInstance *m);
fmi2Status fmu_exit_initialization_mode(ModelInstance *m, const char *function);
fmi2Status fmu_terminate(ModelInstance *m, const char *function);

/* Whether vr holds nvr value references of Real variables (FMI 3.0: Float64) and the
 * values array n_values, one per scalar variable (FMI 2.0 passes nvr). `argument` and
 * `type` name the array and the type in messages. FMI 3.0's uint32_t value references are
 * FMI 2.0's unsigned int wherever this builds; the compiler warns where not. */
bool fmu_valid_references(ModelInstance *m, const char *function, const char *argument,
                          const char *type, const fmi2ValueReference vr[], size_t nvr,
                          size_t n_values);
void fmu_get_reals(const ModelInstance *m, const fmi2ValueReference vr[], size_t nvr,
                   double value[]);
/* Sets the values if every variable may be set in the current phase, else none. */
fmi2Status fmu_set_reals(ModelInstance *m, const char *function, const fmi2ValueReference vr[],
                         size_t nvr, const double value[]);

/* FMU state: a heap copy of ModelData, which holds everything that evolves. `argument` is
 * the state argument's name in messages (FMUstate, FMUState). */
fmi2Status fmu_get_state(ModelInstance *m, const char *function, const char *argument,
                         void **state);
fmi2Status fmu_set_state(ModelInstance *m, const char *function, const char *argument,
                         const void *state);
void fmu_free_state(void **state);
fmi2Status fmu_serialize_state(ModelInstance *m, const char *function, const void *state,
                               void *serialized, size_t size);
fmi2Status fmu_deserialize_state(ModelInstance *m, const char *function, const void *serialized,
                                 size_t size, void **state);

/* How far a communication point may lie from the model time. */
double fmu_time_tolerance(double communication_point);
/* Checks a step from communication_point by h and moves the model time onto that point. */
fmi2Status fmu_begin_step(ModelInstance *m, const char *function, double communication_point,
                          double h);
/* Runs the model over the step; a discarded or failed step changes the phase. */
fmi2Status fmu_step(ModelInstance *m, double h);

#endif
