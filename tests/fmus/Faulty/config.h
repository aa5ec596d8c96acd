/* Faulty: a test model that crashes or hangs on a given input, as a broken export can.
 * The value reference of a variable is its position in MODEL_VARIABLES. */
#ifndef CONFIG_H
#define CONFIG_H

#define MODEL_IDENTIFIER Faulty
#define MODEL_GUID "{6f1b3c52-2d0e-4f7a-9a51-b10a0c7e00fa}"

/* X(value reference name, variable name, kind, start value) */
#define MODEL_VARIABLES(X)                                            \
    X(VR_TIME, "time", KIND_INDEPENDENT, 0.0)                          \
    X(VR_PRESS, "press", KIND_INPUT, 0.0)                              \
    X(VR_PRESSES, "presses", KIND_OUTPUT, 0.0)                         \
    X(VR_CRASH_AT, "crash_at", KIND_PARAMETER_FIXED, 0.0)              \
    X(VR_HANG_AT, "hang_at", KIND_PARAMETER_FIXED, 0.0)               \
    X(VR_CRASH_AT_START, "crash_at_start", KIND_PARAMETER_FIXED, 0.0)

#define DECLARE_REFERENCE(vr, name, kind, start) vr,
enum { MODEL_VARIABLES(DECLARE_REFERENCE) N_REALS };
#undef DECLARE_REFERENCE

typedef struct {
    double presses; /* the steps with press >= 0.5 since the start */
} ModelState;

#endif
