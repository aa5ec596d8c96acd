/* Faulty: counts the steps whose input `press` is on, and on the step that brings the count
 * to `crash_at` dies of a segmentation fault, or on the one that brings it to `hang_at`
 * computes forever (0: never); its initialization dies of one where `crash_at_start` is at
 * least 0.5. Tests use it to check that a training run outlives an export that crashes or
 * hangs. */
#include "model.h"

static void segmentation_fault(void) {
    /* a volatile write through a pointer the compiler cannot see is null: a real SIGSEGV, kept by the optimizer */
    volatile int *volatile nowhere = 0;
    *nowhere = 1;
}

fmi2Status model_initialize(ModelInstance *m) {
    ModelData *d = &m->data;
    if (d->r[VR_CRASH_AT_START] >= 0.5) segmentation_fault();
    d->s.presses = 0.0;
    d->r[VR_PRESSES] = 0.0;
    return fmi2OK;
}

fmi2Status model_do_step(ModelInstance *m, double h) {
    ModelData *d = &m->data;
    double *r = d->r;
    if (r[VR_PRESS] >= 0.5) d->s.presses += 1.0;
    if (r[VR_CRASH_AT] > 0 && d->s.presses == r[VR_CRASH_AT]) segmentation_fault();
    if (r[VR_HANG_AT] > 0 && d->s.presses == r[VR_HANG_AT]) {
        volatile double spin = 0.0;
        for (;;) spin += 1.0;
    }
    d->time += h;
    d->last_successful_time = d->time;
    r[VR_PRESSES] = d->s.presses;
    return fmi2OK;
}
