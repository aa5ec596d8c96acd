/* Pump start-up model: a pump-turbine from standstill to synchronized pumping at the
 * target flow (readme.md beside this file, sub-models B1-B7; lab scale).
 *
 * B1 air cushion in the draft-tube cone, fed from the air vessel (shared with the blow-out
 *    model: air_cushion.c), plus the priming vent k_vent (p_c - p_atm), open once the unit
 *    is synchronized and the air valve is closed, and, while water flows backwards through
 *    a blown-out runner, the air that this water pushes out of the cushion.
 *    Runner fill phi = clip((w - w_bo) / (w_max - w_bo), 0, 1), w_bo = w_bo_ratio w_max.
 * B2 rotor J domega/dt = T_m - T_h, driven before synchronization by the static frequency
 *    converter (SFC): a speed reference ramping at omega_s / t_ramp from the speed at which
 *    the speed switch was turned on, load feed-forward plus a proportional speed loop,
 *    limited to [0, T_sfc_max]. Switch off: T_m = 0, the unit coasts down. The unit
 *    synchronizes (latched) once the speed has stayed within sync_tolerance of n_s for
 *    t_sync with the switch on; from then on the grid holds omega = omega_s and T_m = T_h.
 * B3 T_h = T_air nu^2 + phi (T_w - T_air nu^2) + T_f0 tanh(omega / omega_f) + c_f omega,
 *    T_w = (P_r / omega_s) [c_0 nu^2 + (1 - c_0) (|Q| / Q_r) nu],
 *    T_air = c_air c_0 P_r / omega_s, P_r = rho g Q_r H_r / eta_r, nu = omega / omega_s.
 *    |Q|: flow in either direction loads a runner that turns in the pump direction (reverse
 *    flow is the energy-dissipation quadrant, not turbine operation). The tanh regularizes
 *    the Coulomb friction at standstill.
 * B4 pump head H_p = phi H_sh nu|nu| - (K_p + K_gv(a)) Q|Q|, K_gv(a) = K_gv_r (a_r / a)^2;
 *    guide vanes da/dt = v_gv u_gv, a in [0, a_max].
 * B5 ball valve ds/dt = +-1/T_bv by its command, s in [0, 1]; K_bv(s) = zeta(s) / (2 g A_p^2)
 *    with zeta interpolated in log space between the table values at s = 0.1 ... 1.0 and,
 *    below 0.1, zeta(0.1) (0.1 / s)^2 (the open area of a nearly closed plug grows like s).
 * B6 rigid water column (L / (g A_p)) dQ/dt = H_p - H_st - (K_f + K_bv(s)) Q|Q| while
 *    a > 0 and s > s_closed, else Q = 0. The spiral-case head ("height" of Table 6.1) is
 *    H_p while the guide vanes are open (flowing or pumping against the closed ball valve),
 *    and H_st while they are closed.
 * B7 protection and episode logic: max-pressure trip (latched) after t_trip in a row with
 *    the head above H_trip; level switches; flow-target flag |Q - Q_target| <= flow_tolerance
 *    Q_target; episode done (latched) after t_done in a row at the target flow while synced
 *    with the ball valve fully open; reverse flow reported.
 *
 * Where this refines the design in readme.md (the acceptance behaviours are kept, tests
 * check them):
 * - c_0 = 0.40, not 0.45: with 0.45 and P_r = 30.0 kW the watered zero-flow torque
 *   86 nu^2 N m meets the 60 N m converter limit at 1229 rpm, not "near 1310 rpm"; with
 *   0.40 the stall is at 1302 rpm. The end torque (194 N m at Q_r) does not depend on c_0.
 * - |Q| in T_w, and T_f0 tanh(omega / omega_f) for the Coulomb friction (see B3).
 * - the SFC ramp starts from the current speed when the switch comes on (a flying
 *   restart after a coast-down), and the synchronization timer runs only with the switch
 *   on: a unit coasting through the band does not synchronize.
 * - reverse flow through a blown-out runner pushes the cushion air out (B1), which is how
 *   "the cushion is destroyed".
 * - zeta below s = 0.1 (B5), which the table leaves open ("closed" at s = 0).
 * - "done" needs the flow at the target, synchronization and the ball valve fully open all
 *   together for t_done in a row; done, synchronization and the trip latch.
 *
 * Numerics. A communication step is cut into equal substeps of at most internal_step.
 * In each substep the actuators (air valve lag, guide vanes, ball valve, SFC ramp) move in
 * closed form; the water column, which becomes arbitrarily stiff as the ball valve closes
 * or the guide vanes crack open (its time constant falls to milliseconds), is advanced by
 * its exact solution for frozen head and loss coefficient (tanh / coth / tan), half a
 * substep before and half after the other states (Strang splitting); level, vessel air,
 * blown-in air and speed take an explicit midpoint (RK2) step. The discrete logic (timers,
 * latches) runs at the end of every substep, so thresholds are resolved to internal_step.
 * The water column cannot become unstable at any substep; the explicit part is stable for
 * substeps well below twice its shortest time constants (0.3 s: air valve, speed loop), so
 * internal_step is limited to 0.25 s. Should a state become non-finite anyway, the step is
 * discarded and the model left at the last communication point. */
#include <math.h>
#include <stdbool.h>
#include <string.h>

#include "air_cushion.h"
#include "model.h"

#define PI 3.14159265358979323846
#define RPM_PER_RAD_S (60.0 / (2.0 * PI))
/* slack of the timer comparisons: timers add up substeps in floating point */
#define TIMER_EPS 1e-9
/* a communication step may be cut into at most this many substeps */
#define MAX_SUBSTEPS 100000000.0

/* Everything a substep needs that does not evolve: parameters, derived constants and the
 * inputs of the communication step. */
typedef struct {
    const double *r;
    AirCushionParams air;
    double w_bo, fill_span;            /* m: phi = (w - w_bo) / fill_span */
    double omega_s;                    /* rad/s */
    double T_w_scale, T_air_scale;     /* Nm: P_r / omega_s and c_air c_0 P_r / omega_s */
    double ramp_rate;                  /* rad/s2: omega_s / t_ramp */
    double pipe_c;                     /* m2/s2: g A_p / L, dQ/dt = pipe_c (head balance) */
    double K_bv_scale;                 /* s2/m5 per unit zeta: 1 / (2 g A_p^2) */
    double H_st;                       /* m: the static head of the step, H_st + headwater_wave */
    double T_sfc_limit;                /* Nm: T_sfc_max times converter_torque_share */
    /* inputs of this communication step */
    double u_air;                      /* air valve command, clipped to [0, 1] */
    double gv_rate;                    /* m/s, v_gv times the clipped guide vane command */
    double bv_rate;                    /* 1/s, +-1/T_bv */
    bool speed_on;
    double k_extra;                    /* kg/(s Pa), the priming vent when it is open */
    /* per substep */
    double decay_half, decay_full;     /* exp(-h/2 / tau_valve), exp(-h / tau_valve) */
    bool reverse_flow_seen;
} Context;

static double clamp(double x, double lo, double hi) {
    /* comparisons, not fmin/fmax: a NaN must pass through to be detected */
    return x < lo ? lo : (x > hi ? hi : x);
}

/* ------------------------------------------------------------------ the sub-models */

static double runner_fill(const Context *c, double w) {
    return clamp((w - c->w_bo) / c->fill_span, 0.0, 1.0);
}

/* B3: hydraulic (load) torque on the runner, Nm */
static double hydraulic_torque(const Context *c, double omega, double phi, double Q) {
    const double *r = c->r;
    double nu = omega / c->omega_s;
    double T_air = c->T_air_scale * nu * nu;
    double T_w = c->T_w_scale * (r[VR_C_0] * nu * nu + (1.0 - r[VR_C_0]) * (fabs(Q) / r[VR_Q_R]) * nu);
    return T_air + phi * (T_w - T_air) + r[VR_T_F0] * tanh(omega / r[VR_OMEGA_F]) + r[VR_C_F] * omega;
}

/* B2: drive torque, Nm: the SFC before synchronization, the grid after */
static double motor_torque(const Context *c, bool synced, double omega, double T_h,
                           double omega_ref) {
    const double *r = c->r;
    if (synced) return T_h;
    if (!c->speed_on) return 0.0;
    double feed_forward = omega_ref < c->omega_s ? r[VR_J] * c->ramp_rate : 0.0;
    return clamp(T_h + feed_forward + r[VR_K_OMEGA] * (omega_ref - omega), 0.0, c->T_sfc_limit);
}

/* B4: guide vane loss coefficient, s2/m5 (a > 0) */
static double guide_vane_loss(const Context *c, double a) {
    double ratio = c->r[VR_A_R] / a;
    return c->r[VR_K_GV_R] * ratio * ratio;
}

/* B5: ball valve loss coefficient zeta(s) (s > 0) */
static double ball_valve_zeta(const Context *c, double s) {
    const double *zeta = &c->r[VR_ZETA_BV_1];
    if (s >= 1.0) return zeta[N_ZETA - 1];
    if (s < 0.1) {
        double ratio = 0.1 / s;
        return zeta[0] * ratio * ratio;
    }
    double position = s * 10.0 - 1.0;   /* 0 at s = 0.1, 9 at s = 1 */
    int i = (int)position;
    if (i > N_ZETA - 2) i = N_ZETA - 2;
    double f = position - i;
    return zeta[i] * pow(zeta[i + 1] / zeta[i], f);
}

static double pump_head_at(const Context *c, double phi, double omega, double a, double Q) {
    double nu = omega / c->omega_s;
    return phi * c->r[VR_H_SH] * nu * fabs(nu) - (c->r[VR_K_P] + guide_vane_loss(c, a)) * Q * fabs(Q);
}

/* B6: spiral-case head, m */
static double spiral_case_head(const Context *c, const ModelState *x) {
    if (!(x->a > 0.0)) return c->H_st;
    return pump_head_at(c, runner_fill(c, x->w), x->omega, x->a, x->Q);
}

/* The exact solution after time h of dQ/dt = k (D - K Q|Q|) with constant D, K > 0, k > 0.
 * For D >= 0 the flow tends to q = sqrt(D / K): from below along q tanh(theta0 + k K q t),
 * from above along q coth(...), and from negative flow along q tan(...) until it passes
 * zero; D < 0 is the mirror image. With r = Q0 / q >= 0 and T = tanh(k K q h) the addition
 * theorem gives both the tanh and the coth branch as q (r + T) / (1 + r T): a convex
 * combination of r and 1, monotone, exact at any stiffness. */
static double water_column_solution(double Q0, double D, double K, double k, double h) {
    if (D < 0.0) return -water_column_solution(-Q0, -D, K, k, h);
    double lambda = k * K;
    double q = sqrt(D / K);
    if (Q0 < 0.0) {
        if (q == 0.0) return Q0 / (1.0 + lambda * (-Q0) * h);
        double theta0 = atan(Q0 / q);          /* in (-pi/2, 0) */
        double t_zero = -theta0 / (lambda * q);
        if (h < t_zero) return q * tan(theta0 + lambda * q * h);
        h -= t_zero;
        Q0 = 0.0;
    }
    if (q == 0.0) return Q0 / (1.0 + lambda * Q0 * h);
    double ratio = Q0 / q;
    double T = tanh(lambda * q * h);
    return q * (ratio + T) / (1.0 + ratio * T);
}

static void water_column_step(Context *c, ModelState *x, double h) {
    const double *r = c->r;
    if (!(x->a > 0.0 && x->s > r[VR_S_CLOSED])) {
        x->Q = 0.0;
        return;
    }
    double nu = x->omega / c->omega_s;
    double D = runner_fill(c, x->w) * r[VR_H_SH] * nu * fabs(nu) - c->H_st;
    double K = r[VR_K_P] + guide_vane_loss(c, x->a) + r[VR_K_F] +
               ball_valve_zeta(c, x->s) * c->K_bv_scale;
    x->Q = water_column_solution(x->Q, D, K, c->pipe_c, h);
    if (x->Q < -r[VR_REVERSE_FLOW_MIN]) c->reverse_flow_seen = true;
}

/* B1 + B2: rates of level, vessel air (the negative of the inflow) and speed */
static void slow_rates(const Context *c, bool synced, double w, double m_vessel, double omega,
                       double y, double omega_ref, double Q, double *dw, double *m_in,
                       double *domega) {
    AirCushionFlows f;
    air_cushion_flows(&c->air, w, y, m_vessel, c->k_extra, &f);
    *dw = f.dw_dt;
    if (Q < 0.0) {
        /* water entering the runner from the spiral case pushes cushion air out through the
         * draft tube at its own volume rate: an outflow of p_c |Q| / (R T) */
        const AirCushionParams *p = &c->air;
        *dw += f.p_cushion * (-Q) / (p->rho_water * p->g * f.V_cushion + f.p_cushion * p->A_dt);
    }
    *m_in = f.m_dot_in;
    if (synced) {
        *domega = 0.0;
        return;
    }
    double T_h = hydraulic_torque(c, omega, runner_fill(c, w), Q);
    *domega = (motor_torque(c, synced, omega, T_h, omega_ref) - T_h) / c->r[VR_J];
}

static double ramp_reference(const Context *c, const ModelState *x, double omega_ref0, double dt) {
    if (!c->speed_on || x->synced) return omega_ref0;
    double next = omega_ref0 + c->ramp_rate * dt;
    return next < c->omega_s ? next : c->omega_s;
}

static void substep(Context *c, ModelState *x, double h) {
    const double *r = c->r;
    /* the SFC starts its ramp from the speed at which it is switched on */
    if (c->speed_on && !x->sfc_on && !x->synced) x->omega_ref = x->omega;
    x->sfc_on = c->speed_on;

    water_column_step(c, x, 0.5 * h);
    double Q = x->Q;

    double y0 = x->y, ref0 = x->omega_ref;
    double dw1, min1, dom1, dw2, min2, dom2;
    slow_rates(c, x->synced, x->w, x->m_vessel, x->omega, y0, ref0, Q, &dw1, &min1, &dom1);
    double y_mid = c->u_air + (y0 - c->u_air) * c->decay_half;
    double omega_mid = x->omega + 0.5 * h * dom1;
    slow_rates(c, x->synced, x->w + 0.5 * h * dw1, x->m_vessel - 0.5 * h * min1,
               omega_mid > 0.0 ? omega_mid : 0.0, y_mid, ramp_reference(c, x, ref0, 0.5 * h), Q,
               &dw2, &min2, &dom2);
    x->w = clamp(x->w + h * dw2, 0.0, r[VR_W_MAX]);
    x->m_vessel -= h * min2;
    x->m_air += h * min2;
    x->omega = x->synced ? c->omega_s : clamp(x->omega + h * dom2, 0.0, INFINITY);
    x->y = c->u_air + (y0 - c->u_air) * c->decay_full;
    x->omega_ref = ramp_reference(c, x, ref0, h);
    x->a = clamp(x->a + c->gv_rate * h, 0.0, r[VR_A_MAX]);
    x->s = clamp(x->s + c->bv_rate * h, 0.0, 1.0);

    water_column_step(c, x, 0.5 * h);

    /* B7 and the synchronization latch */
    if (!x->synced) {
        if (c->speed_on && fabs(x->omega - c->omega_s) <= r[VR_SYNC_TOLERANCE] * c->omega_s) {
            x->sync_timer += h;
            if (x->sync_timer >= r[VR_T_SYNC] - TIMER_EPS) {
                x->synced = 1;
                x->omega = c->omega_s;
            }
        } else {
            x->sync_timer = 0.0;
        }
    }
    if (!x->tripped) {
        if (spiral_case_head(c, x) > r[VR_H_TRIP]) {
            x->trip_timer += h;
            if (x->trip_timer >= r[VR_T_TRIP] - TIMER_EPS) x->tripped = 1;
        } else {
            x->trip_timer = 0.0;
        }
    }
    bool at_target = x->synced && x->s >= 1.0 - 1e-9 &&
                     fabs(x->Q - r[VR_Q_TARGET]) <= r[VR_FLOW_TOLERANCE] * r[VR_Q_TARGET];
    if (at_target) {
        x->target_timer += h;
        if (x->target_timer >= r[VR_T_DONE] - TIMER_EPS) x->done = 1;
    } else {
        x->target_timer = 0.0;
    }
}

/* ------------------------------------------------------------------ FMU wiring */

static double rated_power(const double *r) {
    return r[VR_RHO_WATER] * r[VR_G] * r[VR_Q_R] * r[VR_H_R] / r[VR_ETA_R];
}

static const char *check_parameters(const double *r, const AirCushionParams *air) {
    const char *problem = air_cushion_check_variables(r, air);
    if (problem) return problem;
    if (!(r[VR_LEVEL_MAX_RATIO] >= 0 && r[VR_LEVEL_MAX_RATIO] <= 1 && r[VR_LEVEL_MIN_RATIO] >= 0 &&
          r[VR_LEVEL_MIN_RATIO] <= 1))
        return "level_max_ratio and level_min_ratio must lie in [0, 1]";
    if (!(r[VR_W_BO_RATIO] >= 0 && r[VR_W_BO_RATIO] < 1)) return "w_bo_ratio must lie in [0, 1)";
    if (!(r[VR_K_VENT] >= 0)) return "k_vent must not be negative";
    if (!(r[VR_N_S] > 0 && r[VR_J] > 0 && r[VR_T_RAMP] > 0))
        return "n_s, J and t_ramp must be positive";
    if (!(r[VR_T_SFC_MAX] >= 0 && r[VR_K_OMEGA] >= 0))
        return "T_sfc_max and K_omega must not be negative";
    if (!(r[VR_SYNC_TOLERANCE] > 0 && r[VR_T_SYNC] >= 0))
        return "sync_tolerance must be positive and t_sync not negative";
    if (!(r[VR_H_R] > 0 && r[VR_Q_R] > 0 && r[VR_ETA_R] > 0 && r[VR_ETA_R] <= 1))
        return "H_r and Q_r must be positive and eta_r must lie in (0, 1]";
    if (!(r[VR_C_0] >= 0 && r[VR_C_0] <= 1 && r[VR_C_AIR] >= 0))
        return "c_0 must lie in [0, 1] and c_air must not be negative";
    if (!(r[VR_T_F0] >= 0 && r[VR_C_F] >= 0 && r[VR_OMEGA_F] > 0))
        return "T_f0 and c_f must not be negative and omega_f must be positive";
    if (!(r[VR_H_SH] >= 0 && r[VR_K_P] >= 0 && r[VR_K_GV_R] > 0))
        return "H_sh and K_p must not be negative and K_gv_r must be positive";
    if (!(r[VR_A_MAX] > 0 && r[VR_A_R] > 0 && r[VR_V_GV] >= 0))
        return "a_max and a_r must be positive and v_gv not negative";
    if (!(r[VR_T_BV] > 0)) return "T_bv must be positive";
    if (!(r[VR_S_CLOSED] >= 0 && r[VR_S_CLOSED] < 0.1)) return "s_closed must lie in [0, 0.1)";
    for (int i = 0; i < N_ZETA; i++)
        if (!(r[VR_ZETA_BV_1 + i] > 0 && isfinite(r[VR_ZETA_BV_1 + i])))
            return "the ball valve loss coefficients zeta_bv_1 ... zeta_bv_10 must be positive";
    if (!(r[VR_A_P] > 0 && r[VR_L] > 0)) return "A_p and L must be positive";
    if (!(isfinite(r[VR_H_ST]) && r[VR_K_F] >= 0)) return "H_st must be finite and K_f not negative";
    if (!(r[VR_H_TRIP] > 0 && r[VR_T_TRIP] >= 0)) return "H_trip must be positive and t_trip not negative";
    if (!(r[VR_Q_TARGET] > 0 && r[VR_FLOW_TOLERANCE] >= 0 && r[VR_T_DONE] >= 0))
        return "Q_target must be positive, flow_tolerance and t_done not negative";
    if (!(r[VR_REVERSE_FLOW_MIN] >= 0)) return "reverse_flow_min must not be negative";
    if (!(r[VR_INTERNAL_STEP] > 0 && r[VR_INTERNAL_STEP] <= 0.25))
        return "internal_step must lie in (0, 0.25] s (the explicit substep must stay well "
               "below the 0.3 s time constants of the air valve and the speed loop)";
    return NULL;
}

/* The context for one communication step with the inputs in r: the disturbance inputs scale the
 * air valve's flow (its conductance), move the headwater (the static head) and limit the
 * converter's torque for the step. */
static void make_context(Context *c, const double *r, bool synced) {
    c->r = r;
    c->air = air_cushion_params(r);
    c->air.C_valve *= fmax(0.0, r[VR_VALVE_FLOW_SHARE]);
    c->H_st = r[VR_H_ST] + r[VR_HEADWATER_WAVE];
    c->T_sfc_limit = r[VR_T_SFC_MAX] * fmax(0.0, r[VR_CONVERTER_TORQUE_SHARE]);
    c->w_bo = r[VR_W_BO_RATIO] * r[VR_W_MAX];
    c->fill_span = r[VR_W_MAX] - c->w_bo;
    c->omega_s = r[VR_N_S] / RPM_PER_RAD_S;
    double P_r = r[VR_P_R];
    c->T_w_scale = P_r / c->omega_s;
    c->T_air_scale = r[VR_C_AIR] * r[VR_C_0] * P_r / c->omega_s;
    c->ramp_rate = c->omega_s / r[VR_T_RAMP];
    c->pipe_c = r[VR_G] * r[VR_A_P] / r[VR_L];
    c->K_bv_scale = 1.0 / (2.0 * r[VR_G] * r[VR_A_P] * r[VR_A_P]);
    c->u_air = clamp(r[VR_AIR_VALVE_CMD], 0.0, 1.0);
    c->gv_rate = r[VR_V_GV] * clamp(r[VR_GUIDE_VANE_CMD], -1.0, 1.0);
    c->bv_rate = (r[VR_BALL_VALVE_CMD] >= 0.5 ? 1.0 : -1.0) / r[VR_T_BV];
    c->speed_on = r[VR_SPEED_SWITCH_CMD] >= 0.5;
    c->k_extra = (synced && c->u_air < 0.5) ? r[VR_K_VENT] : 0.0;
    c->decay_half = c->decay_full = 1.0;
    c->reverse_flow_seen = false;
}

static void update_outputs(ModelData *d, const Context *c) {
    double *r = d->r;
    const ModelState *x = &d->s;
    AirCushionFlows f;
    air_cushion_flows(&c->air, x->w, x->y, x->m_vessel, c->k_extra, &f);
    double phi = runner_fill(c, x->w);
    double T_h = hydraulic_torque(c, x->omega, phi, x->Q);
    double level = x->w / r[VR_W_MAX];
    double Q_t = r[VR_Q_TARGET];

    r[VR_BALL_VALVE_POSITION] = x->s;
    r[VR_ROTATIONAL_SPEED] = x->omega * RPM_PER_RAD_S;
    r[VR_TORQUE] = T_h;
    r[VR_SYNCED] = x->synced ? 1.0 : 0.0;
    r[VR_FLOW_RATE] = x->Q;
    r[VR_FLOW_RATE_TARGET] = fabs(x->Q - Q_t) <= r[VR_FLOW_TOLERANCE] * Q_t ? 1.0 : 0.0;
    r[VR_GUIDE_VANE_OPENING] = x->a;
    r[VR_LEVEL_SWITCH_MAX] = level <= r[VR_LEVEL_MAX_RATIO] ? 1.0 : 0.0;
    r[VR_AIR_MASS_FLOW] = f.m_dot_in;
    r[VR_AIR_VALVE_POSITION] = x->y;
    r[VR_SIMULATION_TIME] = d->time;
    r[VR_LEVEL_SWITCH_MIN] = level < r[VR_LEVEL_MIN_RATIO] ? 1.0 : 0.0;
    r[VR_AIR_MASS_TOTAL] = x->m_air;
    r[VR_MAX_PRESSURE] = x->tripped ? 1.0 : 0.0;
    r[VR_HEAD] = spiral_case_head(c, x);
    r[VR_EPISODE_DONE] = x->done ? 1.0 : 0.0;
    r[VR_WATER_LEVEL] = x->w;
    r[VR_RUNNER_FILL] = phi;
    r[VR_CUSHION_PRESSURE] = f.p_cushion;
    r[VR_VESSEL_PRESSURE] = f.p_vessel;
    r[VR_MOTOR_TORQUE] = motor_torque(c, x->synced, x->omega, T_h, x->omega_ref);
    r[VR_FLOW_TARGET_TIME] = x->target_timer;
    r[VR_AIR_MASS_FLOW_VENT] = f.m_dot_extra;
}

fmi2Status model_initialize(ModelInstance *m) {
    ModelData *d = &m->data;
    double *r = d->r;
    AirCushionParams air = air_cushion_params(r);
    const char *problem = check_parameters(r, &air);
    if (problem) {
        model_log(m, fmi2Error, "logStatusError", "invalid parameters: %s", problem);
        return fmi2Error;
    }
    r[VR_P_R] = rated_power(r);
    ModelState *x = &d->s;
    memset(x, 0, sizeof *x);
    x->w = r[VR_W_START];
    x->m_vessel = air_cushion_vessel_mass(r);
    /* the plant at rest: air valve closed, guide vanes held, SFC off, ball valve closed */
    for (int i = 0; i < 4; i++) x->prev_cmd[i] = 0.0;
    Context c;
    double saved[4] = {r[VR_AIR_VALVE_CMD], r[VR_GUIDE_VANE_CMD], r[VR_SPEED_SWITCH_CMD],
                       r[VR_BALL_VALVE_CMD]};
    /* outputs at the start describe the plant at rest, whatever inputs were set already */
    r[VR_AIR_VALVE_CMD] = r[VR_GUIDE_VANE_CMD] = r[VR_SPEED_SWITCH_CMD] = r[VR_BALL_VALVE_CMD] = 0.0;
    make_context(&c, r, false);
    update_outputs(d, &c);
    r[VR_AIR_VALVE_CMD] = saved[0];
    r[VR_GUIDE_VANE_CMD] = saved[1];
    r[VR_SPEED_SWITCH_CMD] = saved[2];
    r[VR_BALL_VALVE_CMD] = saved[3];
    r[VR_AIR_VALVE_SWITCH] = r[VR_BALL_VALVE_SWITCH] = r[VR_GUIDE_VANE_ACTION] = 0.0;
    r[VR_REVERSE_FLOW] = 0.0;
    return fmi2OK;
}

static bool state_finite(const ModelState *x) {
    return isfinite(x->w) && isfinite(x->m_vessel) && isfinite(x->m_air) && isfinite(x->omega) &&
           isfinite(x->y) && isfinite(x->a) && isfinite(x->s) && isfinite(x->omega_ref) &&
           isfinite(x->Q);
}

fmi2Status model_do_step(ModelInstance *m, double h) {
    ModelData *d = &m->data;
    double *r = d->r;
    ModelState *x = &d->s;
    Context c;
    make_context(&c, r, x->synced);
    const char *problem = check_parameters(r, &c.air);
    if (problem) {
        model_log(m, fmi2Error, "logStatusError", "invalid parameters: %s", problem);
        return fmi2Error;
    }
    double pieces = ceil(h / r[VR_INTERNAL_STEP] - 1e-9);
    if (!(pieces <= MAX_SUBSTEPS)) {
        model_log(m, fmi2Discard, "logStatusDiscard",
                  "a communication step of %g s needs more than %g substeps of internal_step "
                  "%g s", h, MAX_SUBSTEPS, r[VR_INTERNAL_STEP]);
        return fmi2Discard;
    }
    long n = pieces < 1 ? 1 : (long)pieces;
    double hs = h / (double)n;
    c.decay_half = exp(-0.5 * hs / r[VR_TAU_VALVE]);
    c.decay_full = c.decay_half * c.decay_half;

    ModelState start = *x;
    for (long i = 0; i < n; i++) {
        if (i > 0 && x->synced != start.synced)
            c.k_extra = (x->synced && c.u_air < 0.5) ? r[VR_K_VENT] : 0.0;
        substep(&c, x, hs);
    }
    if (!state_finite(x)) {
        *x = start;
        model_log(m, fmi2Discard, "logStatusDiscard",
                  "step from t = %g s: a state became non-finite (NaN or infinite); the model "
                  "stays at t = %g s", d->time, d->time);
        return fmi2Discard;
    }

    /* the action flags of Table 6.1: this step's commands against the previous step's */
    double cmd[4] = {r[VR_AIR_VALVE_CMD], r[VR_GUIDE_VANE_CMD], r[VR_SPEED_SWITCH_CMD],
                     r[VR_BALL_VALVE_CMD]};
    r[VR_AIR_VALVE_SWITCH] = ((cmd[0] >= 0.5) != (x->prev_cmd[0] >= 0.5)) ? 1.0 : 0.0;
    r[VR_BALL_VALVE_SWITCH] = ((cmd[3] >= 0.5) != (x->prev_cmd[3] >= 0.5)) ? 1.0 : 0.0;
    r[VR_GUIDE_VANE_ACTION] = cmd[1] != 0.0 ? 1.0 : 0.0;
    r[VR_REVERSE_FLOW] = c.reverse_flow_seen ? 1.0 : 0.0;
    memcpy(x->prev_cmd, cmd, sizeof cmd);

    d->time += h;
    d->last_successful_time = d->time;
    c.k_extra = (x->synced && c.u_air < 0.5) ? r[VR_K_VENT] : 0.0;
    update_outputs(d, &c);
    return fmi2OK;
}
