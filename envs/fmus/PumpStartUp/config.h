/* Pump start-up model: variables and state. The value reference of a variable is its
 * position in MODEL_VARIABLES; modelDescription.xml declares the same list with units,
 * ranges and descriptions (tests/test_pump_start_up.py checks that the two agree).
 *
 * Units are SI except the rotational speeds (rotational_speed output, n_s parameter),
 * which are in rpm, the unit of the thesis's Table 6.1; their unit definition "rpm" has
 * a BaseUnit factor 2 pi / 60 to rad/s, so importers that convert to SI (envs.FMUEnv)
 * see rad/s. */
#ifndef CONFIG_H
#define CONFIG_H

#include "air_cushion_variables.h"

#define MODEL_IDENTIFIER PumpStartUp
#define MODEL_GUID "{6f1b3c52-2d0e-4f7a-9a51-b10a0c7e0002}"

/* X(value reference name, variable name, kind, start value) */
#define MODEL_VARIABLES(X)                                                               \
    X(VR_TIME, "time", KIND_INDEPENDENT, 0.0)                                             \
    /* inputs: the four actions */                                                        \
    X(VR_AIR_VALVE_CMD, "air_valve_cmd", KIND_INPUT, 0.0)                                 \
    X(VR_GUIDE_VANE_CMD, "guide_vane_cmd", KIND_INPUT, 0.0)                               \
    X(VR_SPEED_SWITCH_CMD, "speed_switch_cmd", KIND_INPUT, 0.0)                           \
    X(VR_BALL_VALVE_CMD, "ball_valve_cmd", KIND_INPUT, 0.0)                               \
    /* the 19 outputs of the thesis's Table 6.1, in its order */                          \
    X(VR_BALL_VALVE_POSITION, "ball_valve_position", KIND_OUTPUT, 0.0)                    \
    X(VR_ROTATIONAL_SPEED, "rotational_speed", KIND_OUTPUT, 0.0)                          \
    X(VR_TORQUE, "torque", KIND_OUTPUT, 0.0)                                              \
    X(VR_SYNCED, "synced", KIND_OUTPUT, 0.0)                                              \
    X(VR_FLOW_RATE, "flow_rate", KIND_OUTPUT, 0.0)                                        \
    X(VR_FLOW_RATE_TARGET, "flow_rate_target", KIND_OUTPUT, 0.0)                          \
    X(VR_GUIDE_VANE_OPENING, "guide_vane_opening", KIND_OUTPUT, 0.0)                      \
    X(VR_LEVEL_SWITCH_MAX, "level_switch_max", KIND_OUTPUT, 0.0)                          \
    X(VR_AIR_MASS_FLOW, "air_mass_flow", KIND_OUTPUT, 0.0)                                \
    X(VR_AIR_VALVE_POSITION, "air_valve_position", KIND_OUTPUT, 0.0)                      \
    X(VR_SIMULATION_TIME, "simulation_time", KIND_OUTPUT, 0.0)                            \
    X(VR_LEVEL_SWITCH_MIN, "level_switch_min", KIND_OUTPUT, 0.0)                          \
    X(VR_AIR_MASS_TOTAL, "air_mass_total", KIND_OUTPUT, 0.0)                              \
    X(VR_MAX_PRESSURE, "max_pressure", KIND_OUTPUT, 0.0)                                  \
    X(VR_AIR_VALVE_SWITCH, "air_valve_switch", KIND_OUTPUT, 0.0)                          \
    X(VR_HEAD, "head", KIND_OUTPUT, 27.5)                                                 \
    X(VR_EPISODE_DONE, "episode_done", KIND_OUTPUT, 0.0)                                  \
    X(VR_BALL_VALVE_SWITCH, "ball_valve_switch", KIND_OUTPUT, 0.0)                        \
    X(VR_GUIDE_VANE_ACTION, "guide_vane_action", KIND_OUTPUT, 0.0)                        \
    /* further outputs (readme.md) */                                                     \
    X(VR_WATER_LEVEL, "water_level", KIND_OUTPUT, 0.5)                                    \
    X(VR_RUNNER_FILL, "runner_fill", KIND_OUTPUT, 1.0)                                    \
    X(VR_CUSHION_PRESSURE, "cushion_pressure", KIND_OUTPUT, 1.013e5)                      \
    X(VR_VESSEL_PRESSURE, "vessel_pressure", KIND_OUTPUT, 6.0e5)                          \
    X(VR_MOTOR_TORQUE, "motor_torque", KIND_OUTPUT, 0.0)                                  \
    X(VR_REVERSE_FLOW, "reverse_flow", KIND_OUTPUT, 0.0)                                  \
    X(VR_FLOW_TARGET_TIME, "flow_target_time", KIND_OUTPUT, 0.0)                          \
    X(VR_AIR_MASS_FLOW_VENT, "air_mass_flow_vent", KIND_OUTPUT, 0.0)                      \
    /* calculated parameter: read-only, set at initialization */                          \
    X(VR_P_R, "P_r", KIND_OUTPUT, 30038.0)                                                \
    /* B1: air cushion and vessel (the blow-out model's parameters) and the vent */       \
    AIR_CUSHION_VARIABLES(X)                                                              \
    X(VR_W_BO_RATIO, "w_bo_ratio", KIND_PARAMETER_TUNABLE, 0.79)                          \
    X(VR_K_VENT, "k_vent", KIND_PARAMETER_TUNABLE, 4.0e-7)                                \
    /* B2: rotor, static frequency converter, synchronization */                          \
    X(VR_N_S, "n_s", KIND_PARAMETER_FIXED, 1500.0)                                        \
    X(VR_J, "J", KIND_PARAMETER_TUNABLE, 6.0)                                             \
    X(VR_T_SFC_MAX, "T_sfc_max", KIND_PARAMETER_TUNABLE, 60.0)                            \
    X(VR_T_RAMP, "t_ramp", KIND_PARAMETER_TUNABLE, 30.0)                                  \
    X(VR_K_OMEGA, "K_omega", KIND_PARAMETER_TUNABLE, 20.0)                                \
    X(VR_SYNC_TOLERANCE, "sync_tolerance", KIND_PARAMETER_TUNABLE, 0.005)                 \
    X(VR_T_SYNC, "t_sync", KIND_PARAMETER_TUNABLE, 1.0)                                   \
    /* B3: hydraulic torque */                                                            \
    X(VR_H_R, "H_r", KIND_PARAMETER_FIXED, 30.0)                                          \
    X(VR_Q_R, "Q_r", KIND_PARAMETER_FIXED, 0.090)                                         \
    X(VR_ETA_R, "eta_r", KIND_PARAMETER_FIXED, 0.88)                                      \
    X(VR_C_0, "c_0", KIND_PARAMETER_TUNABLE, 0.40)                                        \
    X(VR_C_AIR, "c_air", KIND_PARAMETER_TUNABLE, 0.10)                                    \
    X(VR_T_F0, "T_f0", KIND_PARAMETER_TUNABLE, 1.0)                                       \
    X(VR_C_F, "c_f", KIND_PARAMETER_TUNABLE, 0.01)                                        \
    X(VR_OMEGA_F, "omega_f", KIND_PARAMETER_TUNABLE, 0.1)                                 \
    /* B4: pump head and guide vanes */                                                   \
    X(VR_H_SH, "H_sh", KIND_PARAMETER_TUNABLE, 39.0)                                      \
    X(VR_K_P, "K_p", KIND_PARAMETER_TUNABLE, 556.0)                                       \
    X(VR_K_GV_R, "K_gv_r", KIND_PARAMETER_TUNABLE, 556.0)                                 \
    X(VR_A_MAX, "a_max", KIND_PARAMETER_FIXED, 0.020)                                     \
    X(VR_A_R, "a_r", KIND_PARAMETER_TUNABLE, 0.012)                                       \
    X(VR_V_GV, "v_gv", KIND_PARAMETER_TUNABLE, 0.001)                                     \
    /* B5: ball valve; loss coefficients zeta at positions 0.1, 0.2, ..., 1.0 */          \
    X(VR_T_BV, "T_bv", KIND_PARAMETER_TUNABLE, 10.0)                                      \
    X(VR_S_CLOSED, "s_closed", KIND_PARAMETER_TUNABLE, 0.001)                             \
    X(VR_ZETA_BV_1, "zeta_bv_1", KIND_PARAMETER_TUNABLE, 1500.0)                          \
    X(VR_ZETA_BV_2, "zeta_bv_2", KIND_PARAMETER_TUNABLE, 300.0)                           \
    X(VR_ZETA_BV_3, "zeta_bv_3", KIND_PARAMETER_TUNABLE, 90.0)                            \
    X(VR_ZETA_BV_4, "zeta_bv_4", KIND_PARAMETER_TUNABLE, 35.0)                            \
    X(VR_ZETA_BV_5, "zeta_bv_5", KIND_PARAMETER_TUNABLE, 14.0)                            \
    X(VR_ZETA_BV_6, "zeta_bv_6", KIND_PARAMETER_TUNABLE, 6.0)                             \
    X(VR_ZETA_BV_7, "zeta_bv_7", KIND_PARAMETER_TUNABLE, 2.5)                             \
    X(VR_ZETA_BV_8, "zeta_bv_8", KIND_PARAMETER_TUNABLE, 1.0)                             \
    X(VR_ZETA_BV_9, "zeta_bv_9", KIND_PARAMETER_TUNABLE, 0.4)                             \
    X(VR_ZETA_BV_10, "zeta_bv_10", KIND_PARAMETER_TUNABLE, 0.1)                           \
    /* B6: rigid water column */                                                          \
    X(VR_A_P, "A_p", KIND_PARAMETER_TUNABLE, 0.0314)                                      \
    X(VR_L, "L", KIND_PARAMETER_TUNABLE, 30.0)                                            \
    X(VR_H_ST, "H_st", KIND_PARAMETER_TUNABLE, 27.5)                                      \
    X(VR_K_F, "K_f", KIND_PARAMETER_TUNABLE, 185.0)                                       \
    /* B7: protection and episode logic */                                                \
    X(VR_H_TRIP, "H_trip", KIND_PARAMETER_TUNABLE, 36.0)                                  \
    X(VR_T_TRIP, "t_trip", KIND_PARAMETER_TUNABLE, 2.0)                                   \
    X(VR_Q_TARGET, "Q_target", KIND_PARAMETER_TUNABLE, 0.090)                             \
    X(VR_FLOW_TOLERANCE, "flow_tolerance", KIND_PARAMETER_TUNABLE, 0.02)                  \
    X(VR_T_DONE, "t_done", KIND_PARAMETER_TUNABLE, 15.0)                                  \
    X(VR_REVERSE_FLOW_MIN, "reverse_flow_min", KIND_PARAMETER_TUNABLE, 1.0e-4)            \
    /* numerics */                                                                        \
    X(VR_INTERNAL_STEP, "internal_step", KIND_PARAMETER_TUNABLE, 0.01)                    \
    /* disturbance inputs, held over a step; the start values leave the plant undisturbed */ \
    X(VR_VALVE_FLOW_SHARE, "valve_flow_share", KIND_INPUT, 1.0)                           \
    X(VR_HEADWATER_WAVE, "headwater_wave", KIND_INPUT, 0.0)                               \
    X(VR_CONVERTER_TORQUE_SHARE, "converter_torque_share", KIND_INPUT, 1.0)

#define DECLARE_REFERENCE(vr, name, kind, start) vr,
enum { MODEL_VARIABLES(DECLARE_REFERENCE) N_REALS };
#undef DECLARE_REFERENCE

/* The number of ball-valve loss coefficients (at s = 0.1, 0.2, ..., 1.0). */
#define N_ZETA 10

/* Everything that evolves. Continuous states are advanced over internal substeps;
 * the timers and latches are the discrete logic, updated at the end of each substep. */
typedef struct {
    /* continuous, integrated */
    double w;             /* m, water level in the draft-tube cone above the cone lip */
    double m_vessel;      /* kg, air in the vessel */
    double m_air;         /* kg, air blown in since the start */
    double omega;         /* rad/s, runner speed */
    /* continuous, advanced in closed form */
    double y;             /* air valve stroke, 0..1 */
    double a;             /* m, guide vane opening */
    double s;             /* ball valve position, 0..1 */
    double omega_ref;     /* rad/s, SFC speed reference (ramp) */
    double Q;             /* m3/s, flow rate in the pipe (positive: pumping) */
    /* discrete */
    double sync_timer;    /* s within the synchronization band, speed switch on */
    double trip_timer;    /* s in a row with the head above H_trip */
    double target_timer;  /* s in a row at the target flow, synced, ball valve open */
    int synced;           /* latched: unit on the grid at n_s */
    int tripped;          /* latched: max-pressure trip */
    int done;             /* latched: start-up complete */
    int sfc_on;           /* the speed switch during the last substep */
    double prev_cmd[4];   /* the inputs of the last communication step */
} ModelState;

#endif
