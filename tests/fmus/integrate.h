/* Shared by both shells: RK4 with the inputs held over a communication step.

   Without FIXED_STEP the step is cut into sub-steps of at most 1 ms. With FIXED_STEP (seconds)
   the FMU integrates only in whole internal steps, as FMUs with a fixed internal step do: a
   communication step shorter than FIXED_STEP may leave the state where it was. BEHAVIOUR_ABORT
   and BEHAVIOUR_HANG make doStep call abort() or never return. */
#include <math.h>
#include <stdlib.h>

static void rk4(double *v, double h) {
    double x0[NX], k1[NX], k2[NX], k3[NX], k4[NX];
    for (int i = 0; i < NX; i++) x0[i] = v[STATES[i]];
    model_derivatives(v, k1);
    for (int i = 0; i < NX; i++) v[STATES[i]] = x0[i] + 0.5 * h * k1[i];
    model_derivatives(v, k2);
    for (int i = 0; i < NX; i++) v[STATES[i]] = x0[i] + 0.5 * h * k2[i];
    model_derivatives(v, k3);
    for (int i = 0; i < NX; i++) v[STATES[i]] = x0[i] + h * k3[i];
    model_derivatives(v, k4);
    for (int i = 0; i < NX; i++) v[STATES[i]] = x0[i] + h / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
}

/* Advance from *t_internal towards t_end; returns nothing, updates v and *t_internal. */
static void integrate(double *v, double *t_internal, double t_end) {
#if defined(BEHAVIOUR_ABORT)
    abort();
#elif defined(BEHAVIOUR_HANG)
    volatile unsigned long spin = 0;
    for (;;) spin++;
#endif
#ifdef FIXED_STEP
    while (*t_internal + FIXED_STEP <= t_end + 1e-9) {
        rk4(v, FIXED_STEP);
        *t_internal += FIXED_STEP;
    }
#else
    double h = t_end - *t_internal;
    if (h > 0) {
        int n = (int)ceil(h / 1e-3 - 1e-9);
        for (int i = 0; i < n; i++) rk4(v, h / n);
    }
    *t_internal = t_end;
#endif
    model_outputs(v);
}
