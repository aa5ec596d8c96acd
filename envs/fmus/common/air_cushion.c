#include <math.h>
#include <stddef.h>

#include "air_cushion.h"
#include "config.h"

double iso6358_flow_function(double r, double b) {
    if (r <= b) return 1.0;      /* choked */
    if (r >= 1.0) return 0.0;    /* no forward pressure difference */
    double q = (r - b) / (1.0 - b);
    return sqrt(1.0 - q * q);
}

void air_cushion_flows(const AirCushionParams *p, double w, double y, double m_vessel,
                       double k_extra, AirCushionFlows *out) {
    double RT = p->R_air * p->T_air;
    /* the cushion pressure is the hydrostatic pressure at the water surface */
    double p_c = p->p_atm + p->rho_water * p->g * (p->z_tw - w);
    double V_c = p->V_0 + p->A_dt * (p->w_max - w);
    double p_v = m_vessel * RT / p->V_vessel;

    double m_in = 0.0;
    if (y > 0.0 && p_v > 0.0)
        m_in = y * p->C_valve * p->rho_ref * p_v * sqrt(p->T_ref / p->T_air) *
               iso6358_flow_function(p_c / p_v, p->b_valve);
    double m_leak = p->k_leak * (p_c - p->p_atm);
    double m_esc = (p_c / RT) * p->A_dt * fmax(0.0, p->w_esc - w) / p->tau_esc;
    double m_extra = k_extra * (p_c - p->p_atm);

    /* m_c = p_c V_c / (R T) with p_c and V_c both functions of w */
    double net = m_in - m_leak - m_esc - m_extra;
    out->p_cushion = p_c;
    out->V_cushion = V_c;
    out->p_vessel = p_v;
    out->m_dot_in = m_in;
    out->m_dot_leak = m_leak;
    out->m_dot_esc = m_esc;
    out->m_dot_extra = m_extra;
    out->dw_dt = -RT * net / (p->rho_water * p->g * V_c + p_c * p->A_dt);
}

const char *air_cushion_check(const AirCushionParams *p) {
    if (!(p->rho_water > 0 && p->g > 0 && p->R_air > 0 && p->T_air > 0 && p->T_ref > 0 &&
          p->rho_ref > 0))
        return "rho_water, g, R_air, T_air, T_ref and rho_ref must be positive";
    if (!(p->p_atm > 0)) return "p_atm must be positive";
    if (!(p->w_max > 0 && p->A_dt > 0 && p->V_0 > 0 && p->V_vessel > 0))
        return "w_max, A_dt, V_0 and V_vessel must be positive";
    if (!(p->z_tw > p->w_max))
        return "z_tw must lie above w_max: the cone must be submerged";
    if (!(p->C_valve >= 0 && p->k_leak >= 0)) return "C_valve and k_leak must not be negative";
    if (!(p->b_valve >= 0 && p->b_valve < 1)) return "b_valve must lie in [0, 1)";
    if (!(p->w_esc >= 0 && p->w_esc < p->w_max)) return "w_esc must lie in [0, w_max)";
    if (!(p->tau_esc > 0)) return "tau_esc must be positive";
    return NULL;
}

/* ------------------------------------------------------------------ FMU variables */

AirCushionParams air_cushion_params(const double *r) {
    return (AirCushionParams){
        .rho_water = r[VR_RHO_WATER], .g = r[VR_G], .R_air = r[VR_R_AIR],
        .T_air = r[VR_T_AIR], .T_ref = r[VR_T_REF], .rho_ref = r[VR_RHO_REF],
        .p_atm = r[VR_P_ATM], .w_max = r[VR_W_MAX], .A_dt = r[VR_A_DT], .V_0 = r[VR_V_0],
        .z_tw = r[VR_Z_TW], .V_vessel = r[VR_V_VESSEL], .C_valve = r[VR_C_VALVE],
        .b_valve = r[VR_B_VALVE], .k_leak = r[VR_K_LEAK], .w_esc = r[VR_W_ESC],
        .tau_esc = r[VR_TAU_ESC]};
}

const char *air_cushion_check_variables(const double *r, const AirCushionParams *air) {
    const char *problem = air_cushion_check(air);
    if (problem) return problem;
    if (!(r[VR_TAU_VALVE] > 0)) return "tau_valve must be positive";
    if (!(r[VR_P_VESSEL_0] > 0)) return "p_vessel_0 must be positive";
    if (!(r[VR_W_START] >= 0 && r[VR_W_START] <= r[VR_W_MAX]))
        return "w_start must lie in [0, w_max]";
    return NULL;
}

double air_cushion_vessel_mass(const double *r) {
    return r[VR_P_VESSEL_0] * r[VR_V_VESSEL] / (r[VR_R_AIR] * r[VR_T_AIR]);
}
