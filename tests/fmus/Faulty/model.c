/* Faulty: counts the steps whose input `press` is on, and on the step that brings the count
 * to `crash_at` dies of a segmentation fault, or on the one that brings it to `hang_at`
 * computes forever (0: never). Tests use it to check that a training run outlives an export
 * that crashes or hangs. */
#include "model.h"

fmi2Status model_initialize(ModelInstance *m) {
    ModelData *d = &m->data;
    d->s.presses = 0.0;
    d->r[VR_PRESSES] = 0.0;
    return fmi2OK;
}

fmi2Status model_do_step(ModelInstance *m, double h) {
    ModelData *d = &m->data;
    double *r = d->r;
    if (r[VR_PRESS] >= 0.5) d->s.presses += 1.0;
    if (r[VR_CRASH_AT] > 0 && d->s.presses == r[VR_CRASH_AT]) {
        /* a write through a pointer the compiler cannot see is null: a real SIGSEGV */
        int *volatile nowhere = 0;
        *nowhere = 1;
    }
    if (r[VR_HANG_AT] > 0 && d->s.presses == r[VR_HANG_AT]) {
        volatile double spin = 0.0;
        for (;;) spin += 1.0;
    }
    d->time += h;
    d->last_successful_time = d->time;
    r[VR_PRESSES] = d->s.presses;
    return fmi2OK;
}
