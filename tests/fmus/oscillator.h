/* A damped oscillator driven by a force u: x' = v, v' = -k x - d v + u.
   Outputs y = x and s = x + v, so the two outputs share a state. */
#include "model.h"

#define TOKEN "{5b1c2e4a-0d7e-4c7f-9a51-0c0ffee00001}"
#define NV 10
#define NX 2
enum { K, D, X0, V0, U, X, V, Y, S, A };
static const Var VARS[] = {
    {K, 1, TUNABLE}, {D, 1, TUNABLE}, {X0, 1, FIXED}, {V0, 1, FIXED}, {U, 1, INPUT},
    {X, 1, CALCULATED}, {V, 1, CALCULATED}, {Y, 1, CALCULATED}, {S, 1, CALCULATED}, {A, 1, CALCULATED},
};
static const int STATES[NX] = {X, V};

static void model_start(double *v) {
    static const double start[NV] = {4.0, 0.8, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    for (int i = 0; i < NV; i++) v[i] = start[i];
}
static void model_init(double *v) { v[X] = v[X0]; v[V] = v[V0]; }
static void model_derivatives(const double *v, double *dx) {
    dx[0] = v[V];
    dx[1] = -v[K] * v[X] - v[D] * v[V] + v[U];
}
static void model_outputs(double *v) {
    v[Y] = v[X];
    v[S] = v[X] + v[V];
    v[A] = -v[K] * v[X] - v[D] * v[V] + v[U];
}
