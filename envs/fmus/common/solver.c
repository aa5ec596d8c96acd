/* Dormand-Prince 5(4) with the usual mixed absolute/relative error norm and a
 * step-size controller with safety factor 0.9 (Hairer, Norsett & Wanner, Solving ODEs I,
 * Section II.4). The fifth-order solution is propagated (local extrapolation). */
#include <math.h>
#include <stdbool.h>
#include <string.h>

#include "solver.h"

static const double c2 = 1.0 / 5, c3 = 3.0 / 10, c4 = 4.0 / 5, c5 = 8.0 / 9;
static const double a21 = 1.0 / 5;
static const double a31 = 3.0 / 40, a32 = 9.0 / 40;
static const double a41 = 44.0 / 45, a42 = -56.0 / 15, a43 = 32.0 / 9;
static const double a51 = 19372.0 / 6561, a52 = -25360.0 / 2187, a53 = 64448.0 / 6561,
                    a54 = -212.0 / 729;
static const double a61 = 9017.0 / 3168, a62 = -355.0 / 33, a63 = 46732.0 / 5247,
                    a64 = 49.0 / 176, a65 = -5103.0 / 18656;
static const double b1 = 35.0 / 384, b3 = 500.0 / 1113, b4 = 125.0 / 192, b5 = -2187.0 / 6784,
                    b6 = 11.0 / 84;
/* difference between the fifth- and the embedded fourth-order weights */
static const double e1 = 71.0 / 57600, e3 = -71.0 / 16695, e4 = 71.0 / 1920,
                    e5 = -17253.0 / 339200, e6 = 22.0 / 525, e7 = -1.0 / 40;

static double initial_step(int n, const double *x, const double *dx, double span,
                           const OdeSettings *s) {
    /* the step whose explicit Euler increment is about 1 % of the state, in the error norm */
    double d0 = 0, d1 = 0;
    for (int i = 0; i < n; i++) {
        double sc = s->atol + s->rtol * fabs(x[i]);
        d0 += (x[i] / sc) * (x[i] / sc);
        d1 += (dx[i] / sc) * (dx[i] / sc);
    }
    double h = (d0 < 1e-10 || d1 < 1e-10) ? 1e-6 : 0.01 * sqrt(d0 / d1);
    return fmin(h, fmin(span, s->h_max));
}

OdeResult ode_integrate(OdeDerivatives f, OdeProject project, const void *ctx, int n, double *x,
                        double t0, double t1, double *h_io, const OdeSettings *s,
                        double *t_reached) {
    double k1[ODE_MAX_STATES], k2[ODE_MAX_STATES], k3[ODE_MAX_STATES], k4[ODE_MAX_STATES],
        k5[ODE_MAX_STATES], k6[ODE_MAX_STATES], k7[ODE_MAX_STATES];
    double xs[ODE_MAX_STATES], xn[ODE_MAX_STATES];
    double t = t0;
    *t_reached = t0;

    f(ctx, t, x, k1);
    for (int i = 0; i < n; i++)
        if (!isfinite(k1[i])) return ODE_NOT_FINITE;

    double h = (*h_io > 0) ? *h_io : initial_step(n, x, k1, t1 - t0, s);
    for (int steps = 0; t < t1; steps++) {
        if (steps >= s->max_steps) return ODE_TOO_MANY_STEPS;
        /* land exactly on t1, stretching the last step a little rather than leave a sliver */
        double remaining = t1 - t;
        bool last = h * 1.01 >= remaining;
        double hs = last ? remaining : h;
        if (hs < 1e-14 * fmax(1.0, fabs(t))) return ODE_STEP_SIZE_UNDERFLOW;

        for (int i = 0; i < n; i++) xs[i] = x[i] + hs * a21 * k1[i];
        f(ctx, t + c2 * hs, xs, k2);
        for (int i = 0; i < n; i++) xs[i] = x[i] + hs * (a31 * k1[i] + a32 * k2[i]);
        f(ctx, t + c3 * hs, xs, k3);
        for (int i = 0; i < n; i++) xs[i] = x[i] + hs * (a41 * k1[i] + a42 * k2[i] + a43 * k3[i]);
        f(ctx, t + c4 * hs, xs, k4);
        for (int i = 0; i < n; i++)
            xs[i] = x[i] + hs * (a51 * k1[i] + a52 * k2[i] + a53 * k3[i] + a54 * k4[i]);
        f(ctx, t + c5 * hs, xs, k5);
        for (int i = 0; i < n; i++)
            xs[i] = x[i] + hs * (a61 * k1[i] + a62 * k2[i] + a63 * k3[i] + a64 * k4[i] + a65 * k5[i]);
        f(ctx, t + hs, xs, k6);
        for (int i = 0; i < n; i++)
            xn[i] = x[i] + hs * (b1 * k1[i] + b3 * k3[i] + b4 * k4[i] + b5 * k5[i] + b6 * k6[i]);
        f(ctx, t + hs, xn, k7);

        double err = 0;
        for (int i = 0; i < n; i++) {
            double ei = hs * (e1 * k1[i] + e3 * k3[i] + e4 * k4[i] + e5 * k5[i] + e6 * k6[i] + e7 * k7[i]);
            double sc = s->atol + s->rtol * fmax(fabs(x[i]), fabs(xn[i]));
            err += (ei / sc) * (ei / sc);
        }
        /* a trial step that left the domain (NaN, overflow) is rejected like a large error */
        err = isfinite(err) ? sqrt(err / n) : INFINITY;

        /* grow or shrink by at most 5x per step */
        double factor = (err == 0) ? 5.0 : fmin(5.0, fmax(0.2, 0.9 * pow(err, -0.2)));
        if (err <= 1.0) {
            t = last ? t1 : t + hs;
            memcpy(x, xn, sizeof(double) * n);
            if (project && project(ctx, x))
                f(ctx, t, x, k1);
            else
                memcpy(k1, k7, sizeof(double) * n); /* first same as last */
            *t_reached = t;
            /* a step shortened to land on t1 says little about the next one */
            h = fmin(s->h_max, last ? fmax(h, hs * factor) : hs * factor);
        } else {
            h = hs * factor;
        }
    }
    *h_io = h;
    return ODE_OK;
}

const char *ode_result_message(OdeResult result) {
    switch (result) {
    case ODE_OK: return "ok";
    case ODE_TOO_MANY_STEPS: return "the integrator needed more steps than allowed";
    case ODE_STEP_SIZE_UNDERFLOW: return "the integrator step size fell below round-off";
    case ODE_NOT_FINITE: return "a state derivative is not finite (NaN or infinite)";
    }
    return "unknown integrator result";
}
