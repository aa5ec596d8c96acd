/* An adaptive explicit Runge-Kutta integrator (Dormand-Prince 5(4), FSAL) for the small,
 * non-stiff state vectors of the models. */
#ifndef SOLVER_H
#define SOLVER_H

#include <stdbool.h>

#define ODE_MAX_STATES 16

typedef void (*OdeDerivatives)(const void *context, double t, const double *x, double *dx);
/* Called after every accepted step to keep the state in its physical domain (clamps); */
typedef bool (*OdeProject)(const void *context, double *x); /* true when it moved x */

typedef enum {
    ODE_OK,
    ODE_TOO_MANY_STEPS,
    ODE_STEP_SIZE_UNDERFLOW,
    ODE_NOT_FINITE
} OdeResult;

typedef struct {
    double rtol;
    double atol;
    double h_max;
    int max_steps;           /* per call of ode_integrate */
} OdeSettings;

/* Integrates x from t0 to t1. *h carries the step size from call to call; pass 0 to let
 * the integrator choose the first step. On failure *t_reached tells how far it got. */
OdeResult ode_integrate(OdeDerivatives f, OdeProject project, const void *context, int n,
                        double *x, double t0, double t1, double *h, const OdeSettings *settings,
                        double *t_reached);

const char *ode_result_message(OdeResult result);

#endif
