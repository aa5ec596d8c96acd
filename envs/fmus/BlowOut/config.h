/* Blow-out model: variables and state. The value reference of a variable is its position
 * in MODEL_VARIABLES; modelDescription.xml declares the same list with units, ranges and
 * descriptions. */
#ifndef CONFIG_H
#define CONFIG_H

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
    X(VR_RHO_WATER, "rho_water", KIND_PARAMETER_FIXED, 998.0)                        \
    X(VR_G, "g", KIND_PARAMETER_FIXED, 9.81)                                         \
    X(VR_R_AIR, "R_air", KIND_PARAMETER_FIXED, 287.05)                               \
    X(VR_T_AIR, "T_air", KIND_PARAMETER_FIXED, 293.15)                               \
    X(VR_T_REF, "T_ref", KIND_PARAMETER_FIXED, 293.15)                               \
    X(VR_RHO_REF, "rho_ref", KIND_PARAMETER_FIXED, 1.185)                            \
    X(VR_P_ATM, "p_atm", KIND_PARAMETER_FIXED, 1.013e5)                              \
    X(VR_W_MAX, "w_max", KIND_PARAMETER_FIXED, 0.50)                                 \
    X(VR_A_DT, "A_dt", KIND_PARAMETER_FIXED, 0.070)                                  \
    X(VR_V_0, "V_0", KIND_PARAMETER_FIXED, 0.010)                                    \
    X(VR_Z_TW, "z_tw", KIND_PARAMETER_TUNABLE, 1.50)                                 \
    X(VR_V_VESSEL, "V_vessel", KIND_PARAMETER_FIXED, 0.020)                          \
    X(VR_P_VESSEL_0, "p_vessel_0", KIND_PARAMETER_FIXED, 6.0e5)                      \
    X(VR_C_VALVE, "C_valve", KIND_PARAMETER_TUNABLE, 1.95e-9)                        \
    X(VR_B_VALVE, "b_valve", KIND_PARAMETER_TUNABLE, 0.35)                           \
    X(VR_TAU_VALVE, "tau_valve", KIND_PARAMETER_TUNABLE, 0.3)                        \
    X(VR_K_LEAK, "k_leak", KIND_PARAMETER_TUNABLE, 2.5e-8)                           \
    X(VR_W_ESC, "w_esc", KIND_PARAMETER_TUNABLE, 0.14)                               \
    X(VR_TAU_ESC, "tau_esc", KIND_PARAMETER_TUNABLE, 1.0)                            \
    X(VR_W_START, "w_start", KIND_PARAMETER_FIXED, 0.50)                             \
    X(VR_LEVEL_MAX_RATIO, "level_max_ratio", KIND_PARAMETER_TUNABLE, 0.79)           \
    X(VR_LEVEL_MIN_RATIO, "level_min_ratio", KIND_PARAMETER_TUNABLE, 0.28)           \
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
