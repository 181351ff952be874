/* FMI 3 arrays: two first-order lags x_i' = (g_i u_i - x_i) / tau driven by an input array u[2],
   with a gain array g[2], a start array x0[2], a state array x[2] and an output array
   y[3] = (x_1, x_2, x_1 + x_2). Value references: 0 tau, 1 g, 2 x0, 3 u, 4 x, 5 y. */
#include "model.h"

#define TOKEN "{5b1c2e4a-0d7e-4c7f-9a51-0c0ffee00003}"
#define NV 12
#define NX 2
enum { TAU = 0, G = 1, X0 = 3, U = 5, X = 7, Y = 9 };
static const Var VARS[] = {
    {TAU, 1, TUNABLE}, {G, 2, TUNABLE}, {X0, 2, FIXED}, {U, 2, INPUT}, {X, 2, CALCULATED}, {Y, 3, CALCULATED},
};
static const int STATES[NX] = {X, X + 1};

static void model_start(double *v) {
    static const double start[NV] = {0.5, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    for (int i = 0; i < NV; i++) v[i] = start[i];
}
static void model_init(double *v) { v[X] = v[X0]; v[X + 1] = v[X0 + 1]; }
static void model_derivatives(const double *v, double *dx) {
    for (int i = 0; i < 2; i++) dx[i] = (v[G + i] * v[U + i] - v[X + i]) / v[TAU];
}
static void model_outputs(double *v) { v[Y] = v[X]; v[Y + 1] = v[X + 1]; v[Y + 2] = v[X] + v[X + 1]; }
