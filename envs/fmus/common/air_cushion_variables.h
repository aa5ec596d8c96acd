/* The variables of the air cushion and its vessel (air_cushion.c), the same rows in both
 * models' MODEL_VARIABLES (their config.h), in the same X(value reference name, variable
 * name, kind, start value) form. A model lists them where its value references put them. */
#ifndef AIR_CUSHION_VARIABLES_H
#define AIR_CUSHION_VARIABLES_H

#define AIR_CUSHION_VARIABLES(X)                                           \
    X(VR_RHO_WATER, "rho_water", KIND_PARAMETER_FIXED, 998.0)              \
    X(VR_G, "g", KIND_PARAMETER_FIXED, 9.81)                               \
    X(VR_R_AIR, "R_air", KIND_PARAMETER_FIXED, 287.05)                     \
    X(VR_T_AIR, "T_air", KIND_PARAMETER_FIXED, 293.15)                     \
    X(VR_T_REF, "T_ref", KIND_PARAMETER_FIXED, 293.15)                     \
    X(VR_RHO_REF, "rho_ref", KIND_PARAMETER_FIXED, 1.185)                  \
    X(VR_P_ATM, "p_atm", KIND_PARAMETER_FIXED, 1.013e5)                    \
    X(VR_W_MAX, "w_max", KIND_PARAMETER_FIXED, 0.50)                       \
    X(VR_A_DT, "A_dt", KIND_PARAMETER_FIXED, 0.070)                        \
    X(VR_V_0, "V_0", KIND_PARAMETER_FIXED, 0.010)                          \
    X(VR_Z_TW, "z_tw", KIND_PARAMETER_TUNABLE, 1.50)                       \
    X(VR_V_VESSEL, "V_vessel", KIND_PARAMETER_FIXED, 0.020)                \
    X(VR_P_VESSEL_0, "p_vessel_0", KIND_PARAMETER_FIXED, 6.0e5)            \
    X(VR_C_VALVE, "C_valve", KIND_PARAMETER_TUNABLE, 1.95e-9)              \
    X(VR_B_VALVE, "b_valve", KIND_PARAMETER_TUNABLE, 0.35)                 \
    X(VR_TAU_VALVE, "tau_valve", KIND_PARAMETER_TUNABLE, 0.3)              \
    X(VR_K_LEAK, "k_leak", KIND_PARAMETER_TUNABLE, 2.5e-8)                 \
    X(VR_W_ESC, "w_esc", KIND_PARAMETER_TUNABLE, 0.14)                     \
    X(VR_TAU_ESC, "tau_esc", KIND_PARAMETER_TUNABLE, 1.0)                  \
    X(VR_W_START, "w_start", KIND_PARAMETER_FIXED, 0.50)                   \
    X(VR_LEVEL_MAX_RATIO, "level_max_ratio", KIND_PARAMETER_TUNABLE, 0.79) \
    X(VR_LEVEL_MIN_RATIO, "level_min_ratio", KIND_PARAMETER_TUNABLE, 0.28)

#endif
