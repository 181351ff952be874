/* The interface between a test model (oscillator.h, arrays.h, decay.h) and the FMI shells
   (fmi2_shell.c, fmi3_shell.c), in the manner of the Reference-FMUs: the shells hold all the
   FMI boilerplate, a model only says what its variables are and how its states move.

   Every variable is a run of doubles in v[] (length 1 for a scalar, n for an FMI 3 array),
   addressed by its value reference. */
#ifndef CALIB_TEST_MODEL_H
#define CALIB_TEST_MODEL_H

enum { FIXED = 0, TUNABLE = 1, INPUT = 2, CALCULATED = 3 };

typedef struct {
    int offset;   /* first double in v[] */
    int length;   /* number of doubles (array elements) */
    int kind;     /* FIXED/TUNABLE parameter, INPUT, or CALCULATED (states, outputs) */
} Var;

/* Every model defines (before including a shell):
   MODEL_IDENTIFIER, TOKEN, NV (doubles), NX (states), VARS[] (indexed by value reference),
   STATES[NX] (offsets of the states in v), and the functions
   model_start(v)            start values of everything
   model_init(v)             states from their start parameters (exit of initialisation)
   model_derivatives(v, dx)  dx[i] = d/dt of v[STATES[i]]
   model_outputs(v)          outputs from states, parameters and inputs */
#endif
