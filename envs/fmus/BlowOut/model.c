/* Blow-out model: dewatering the pump-turbine runner with compressed air.
 *
 * States: water level w in the draft-tube cone, air valve position y (first-order
 * stroke towards the command u), air mass in the vessel, and the total air mass blown
 * in. The cushion physics are shared with the pump start-up model (air_cushion.c); this
 * file wires them to the FMU variables and integrates them over a communication step.
 * The level cannot rise above w_max: the probe zero is the cone lip and w_max is the
 * top of the cone, above which the runner is full of water. */
#include <math.h>

#include "air_cushion.h"
#include "model.h"
#include "solver.h"

/* the integrator may take at most this many steps (accepted or rejected) per doStep */
#define MAX_SOLVER_STEPS 100000

typedef struct {
    AirCushionParams air;
    double tau_valve;
    double valve_command;
} StepContext;

/* the plant during one step: the parameters, disturbed by the inputs valve_flow_share (the valve's
 * flow is proportional to its conductance) and tailwater_wave (the submergence of the moment) */
static AirCushionParams step_params(const double *r) {
    AirCushionParams air = air_cushion_params(r);
    air.C_valve *= fmax(0.0, r[VR_VALVE_FLOW_SHARE]);
    air.z_tw += r[VR_TAILWATER_WAVE];
    return air;
}

static void derivatives(const void *context, double t, const double *x, double *dx) {
    const StepContext *c = context;
    AirCushionFlows f;
    (void)t;
    air_cushion_flows(&c->air, x[X_W], x[X_Y], x[X_M_VESSEL], 0.0, &f);
    /* a full cone cannot fill further: leakage then only lowers the cushion pressure
     * of the pocket, which the hydrostatic model does not resolve */
    dx[X_W] = (x[X_W] >= c->air.w_max && f.dw_dt > 0) ? 0.0 : f.dw_dt;
    dx[X_Y] = (c->valve_command - x[X_Y]) / c->tau_valve;
    dx[X_M_VESSEL] = -f.m_dot_in;
    dx[X_M_AIR] = f.m_dot_in;
}

static bool keep_physical(const void *context, double *x) {
    const StepContext *c = context;
    bool moved = false;
    if (x[X_W] > c->air.w_max) { x[X_W] = c->air.w_max; moved = true; }
    if (x[X_W] < 0) { x[X_W] = 0; moved = true; }
    return moved;
}

static void update_outputs(ModelData *d, const AirCushionParams *air) {
    double *r = d->r;
    const double *x = d->s.x;
    AirCushionFlows f;
    air_cushion_flows(air, x[X_W], x[X_Y], x[X_M_VESSEL], 0.0, &f);
    double level = x[X_W] / air->w_max;
    r[VR_WATER_LEVEL] = x[X_W];
    r[VR_WATER_LEVEL_NORM] = level;
    r[VR_AIR_MASS_TOTAL] = x[X_M_AIR];
    r[VR_AIR_VALVE_POSITION] = x[X_Y];
    r[VR_AIR_MASS_FLOW_IN] = f.m_dot_in;
    r[VR_AIR_MASS_FLOW_LEAK] = f.m_dot_leak;
    r[VR_AIR_MASS_FLOW_ESCAPE] = f.m_dot_esc;
    r[VR_CUSHION_PRESSURE] = f.p_cushion;
    r[VR_VESSEL_PRESSURE] = f.p_vessel;
    r[VR_LEVEL_SWITCH_MAX] = level <= r[VR_LEVEL_MAX_RATIO] ? 1.0 : 0.0;
    r[VR_LEVEL_SWITCH_MIN] = level < r[VR_LEVEL_MIN_RATIO] ? 1.0 : 0.0;
}

static const char *check_parameters(const double *r, const AirCushionParams *air) {
    const char *problem = air_cushion_check_variables(r, air);
    if (problem) return problem;
    if (!(r[VR_SOLVER_TOLERANCE] > 0 && r[VR_SOLVER_TOLERANCE] < 1))
        return "solver_tolerance must lie in (0, 1)";
    return NULL;
}

fmi2Status model_initialize(ModelInstance *m) {
    ModelData *d = &m->data;
    double *r = d->r;
    AirCushionParams air = step_params(r);
    const char *problem = check_parameters(r, &air);
    if (problem) {
        model_log(m, fmi2Error, "logStatusError", "invalid parameters: %s", problem);
        return fmi2Error;
    }
    d->s.x[X_W] = r[VR_W_START];
    d->s.x[X_Y] = 0.0;
    d->s.x[X_M_VESSEL] = air_cushion_vessel_mass(r);
    d->s.x[X_M_AIR] = 0.0;
    d->s.step_size = 0.0;
    r[VR_PREV_AIR_VALVE_CMD] = 0.0;
    update_outputs(d, &air);
    return fmi2OK;
}

fmi2Status model_do_step(ModelInstance *m, double h) {
    ModelData *d = &m->data;
    double *r = d->r;
    StepContext context = {.air = step_params(r),
                           .tau_valve = r[VR_TAU_VALVE],
                           .valve_command = fmin(1.0, fmax(0.0, r[VR_AIR_VALVE_CMD]))};
    const char *problem = check_parameters(r, &context.air);
    if (problem) {
        model_log(m, fmi2Error, "logStatusError", "invalid parameters: %s", problem);
        return fmi2Error;
    }
    double tol = r[VR_SOLVER_TOLERANCE];
    /* absolute tolerance scaled to the smallest state (grams of air in kilograms) */
    OdeSettings settings = {.rtol = tol, .atol = tol * 1e-3, .h_max = h,
                            .max_steps = MAX_SOLVER_STEPS};
    double t_reached;
    OdeResult result = ode_integrate(derivatives, keep_physical, &context, N_STATES, d->s.x,
                                     d->time, d->time + h, &d->s.step_size, &settings,
                                     &t_reached);
    if (result == ODE_NOT_FINITE) {
        model_log(m, fmi2Error, "logStatusError", "at t = %g s: %s", t_reached,
                  ode_result_message(result));
        return fmi2Error;
    }
    if (result != ODE_OK) {
        model_log(m, fmi2Discard, "logStatusDiscard", "step from t = %g s stopped at %g s: %s",
                  d->time, t_reached, ode_result_message(result));
        d->time = d->last_successful_time = t_reached;
        update_outputs(d, &context.air);
        return fmi2Discard;
    }
    d->time += h;
    d->last_successful_time = d->time;
    r[VR_PREV_AIR_VALVE_CMD] = context.valve_command;
    update_outputs(d, &context.air);
    return fmi2OK;
}
