/* The compressed-air cushion under the head cover: an isothermal ideal-gas volume above the
 * water surface in the draft-tube cone, fed from a finite air vessel through an ISO 6358
 * valve, losing air through seal leakage and, below the cone lip, into the tailwater.
 * Level w is measured from the cone lip upwards; the tailwater surface lies z_tw above it.
 * Shared by the blow-out and the pump start-up models. */
#ifndef AIR_CUSHION_H
#define AIR_CUSHION_H

typedef struct {
    double rho_water;   /* kg/m3 */
    double g;           /* m/s2 */
    double R_air;       /* J/(kg K) */
    double T_air;       /* K, cushion and vessel temperature (isothermal) */
    double T_ref;       /* K, ISO 6358 reference temperature */
    double rho_ref;     /* kg/m3, ISO 6358 reference density */
    double p_atm;       /* Pa */
    double w_max;       /* m, cone height seen by the level probe */
    double A_dt;        /* m2, cone cross-section */
    double V_0;         /* m3, head-cover / runner pocket volume */
    double z_tw;        /* m, tailwater surface above the probe zero */
    double V_vessel;    /* m3 */
    double C_valve;     /* m3/(s Pa), sonic conductance */
    double b_valve;     /* critical pressure ratio */
    double k_leak;      /* kg/(s Pa) */
    double w_esc;       /* m, cone lip: below it air blows through into the tailwater */
    double tau_esc;     /* s */
} AirCushionParams;

typedef struct {
    double p_cushion;   /* Pa */
    double V_cushion;   /* m3 */
    double p_vessel;    /* Pa */
    double m_dot_in;    /* kg/s through the valve */
    double m_dot_leak;  /* kg/s through seals and guide vanes */
    double m_dot_esc;   /* kg/s under the cone lip */
    double m_dot_extra; /* kg/s through an additional vent (k_extra (p_c - p_atm)) */
    double dw_dt;       /* m/s, before the w <= w_max clamp */
} AirCushionFlows;

/* valve_position y in [0, 1]; vessel_air_mass in kg; k_extra an additional vent
 * coefficient in kg/(s Pa), 0 when there is none. */
void air_cushion_flows(const AirCushionParams *p, double w, double valve_position,
                       double vessel_air_mass, double k_extra, AirCushionFlows *out);

/* ISO 6358 flow function of the downstream/upstream pressure ratio. */
double iso6358_flow_function(double pressure_ratio, double b);

/* Returns an error message for implausible parameters, or NULL when they are fine. */
const char *air_cushion_check(const AirCushionParams *p);

/* The air cushion's FMU variables, in the array r of a model whose config.h declares them
 * (rho_water ... tau_esc, the air valve's tau_valve, p_vessel_0 and w_start) under the same
 * value reference names. */
AirCushionParams air_cushion_params(const double *r);
/* air_cushion_check of air (the parameters of r, as the model disturbs them), then the
 * valve, vessel and start level variables of r. */
const char *air_cushion_check_variables(const double *r, const AirCushionParams *air);
/* kg, the air in the vessel at its initial pressure p_vessel_0 */
double air_cushion_vessel_mass(const double *r);

#endif
