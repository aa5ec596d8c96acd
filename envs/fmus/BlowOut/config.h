/* Blow-out model: variables and state. The value reference of a variable is its position
 * in MODEL_VARIABLES; modelDescription.xml declares the same list with units, ranges and
 * descriptions. */
#ifndef CONFIG_H
#define CONFIG_H

#include "air_cushion_variables.h"

#define MODEL_IDENTIFIER BlowOut
#define MODEL_GUID "{6f1b3c52-2d0e-4f7a-9a51-b10a0c7e0001}"

/* X(value reference name, variable name, kind, start value) */
#define MODEL_VARIABLES(X)                                                          \
    X(VR_TIME, "time", KIND_INDEPENDENT, 0.0)                                        \
    X(VR_AIR_VALVE_CMD, "air_valve_cmd", KIND_INPUT, 0.0)                            \
    X(VR_WATER_LEVEL, "water_level", KIND_OUTPUT, 0.5)                               \
    X(VR_WATER_LEVEL_NORM, "water_level_norm", KIND_OUTPUT, 1.0)                     \
    X(VR_AIR_MASS_TOTAL, "air_mass_total", KIND_OUTPUT, 0.0)                         \
    X(VR_PREV_AIR_VALVE_CMD, "prev_air_valve_cmd", KIND_OUTPUT, 0.0)                 \
    X(VR_AIR_VALVE_POSITION, "air_valve_position", KIND_OUTPUT, 0.0)                 \
    X(VR_AIR_MASS_FLOW_IN, "air_mass_flow_in", KIND_OUTPUT, 0.0)                     \
    X(VR_AIR_MASS_FLOW_LEAK, "air_mass_flow_leak", KIND_OUTPUT, 0.0)                 \
    X(VR_AIR_MASS_FLOW_ESCAPE, "air_mass_flow_escape", KIND_OUTPUT, 0.0)             \
    X(VR_CUSHION_PRESSURE, "cushion_pressure", KIND_OUTPUT, 1.013e5)                 \
    X(VR_VESSEL_PRESSURE, "vessel_pressure", KIND_OUTPUT, 6.0e5)                     \
    X(VR_LEVEL_SWITCH_MAX, "level_switch_max", KIND_OUTPUT, 0.0)                     \
    X(VR_LEVEL_SWITCH_MIN, "level_switch_min", KIND_OUTPUT, 0.0)                     \
    AIR_CUSHION_VARIABLES(X)                                                         \
    X(VR_SOLVER_TOLERANCE, "solver_tolerance", KIND_PARAMETER_TUNABLE, 1e-8)         \
    X(VR_VALVE_FLOW_SHARE, "valve_flow_share", KIND_INPUT, 1.0)                      \
    X(VR_TAILWATER_WAVE, "tailwater_wave", KIND_INPUT, 0.0)

#define DECLARE_REFERENCE(vr, name, kind, start) vr,
enum { MODEL_VARIABLES(DECLARE_REFERENCE) N_REALS };
#undef DECLARE_REFERENCE

/* continuous state: water level, valve position, vessel air mass, air blown in */
enum { X_W, X_Y, X_M_VESSEL, X_M_AIR, N_STATES };

typedef struct {
    double x[N_STATES];
    double step_size;   /* carried from step to step by the integrator */
} ModelState;

#endif
