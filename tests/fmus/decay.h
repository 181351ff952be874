/* A plant without inputs: two decaying states x1' = -a x1, x2' = -b x2 + x1; y = x2. */
#include "model.h"

#define TOKEN "{5b1c2e4a-0d7e-4c7f-9a51-0c0ffee00002}"
#define NV 7
#define NX 2
enum { A, B, X10, X20, X1, X2, Y };
static const Var VARS[] = {
    {A, 1, TUNABLE}, {B, 1, TUNABLE}, {X10, 1, FIXED}, {X20, 1, FIXED},
    {X1, 1, CALCULATED}, {X2, 1, CALCULATED}, {Y, 1, CALCULATED},
};
static const int STATES[NX] = {X1, X2};

static void model_start(double *v) {
    static const double start[NV] = {1.0, 2.0, 1.0, 0.0, 0.0, 0.0, 0.0};
    for (int i = 0; i < NV; i++) v[i] = start[i];
}
static void model_init(double *v) { v[X1] = v[X10]; v[X2] = v[X20]; }
static void model_derivatives(const double *v, double *dx) {
    dx[0] = -v[A] * v[X1];
    dx[1] = -v[B] * v[X2] + v[X1];
}
static void model_outputs(double *v) { v[Y] = v[X2]; }
