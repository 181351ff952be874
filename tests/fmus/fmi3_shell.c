/* FMI 3.0 co-simulation boilerplate around one model header (MODEL_HEADER), written for calib's
   tests against FMPy's copy of the standard headers; not made by calib's toolchain. Array
   variables are runs of doubles; get/set check nValues against the elements asked for, as the
   standard requires. */
#include <stdio.h>
#include <string.h>
#include "fmi3Functions.h"
#include MODEL_HEADER
#include "integrate.h"

#define NVARS ((int)(sizeof(VARS) / sizeof(VARS[0])))

typedef struct {
    double v[NV];
    double time, t_internal;
    int initialized;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
} Instance;

static fmi3Status fail(Instance *m, const char *msg) {
    if (m->log) m->log(m->env, fmi3Error, "error", msg);
    return fmi3Error;
}

const char *fmi3GetVersion(void) { return fmi3Version; }
fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cat[]) { return fmi3OK; }

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String res, fmi3Boolean visible,
                                         fmi3Boolean logging, fmi3Boolean eventMode, fmi3Boolean earlyReturn,
                                         const fmi3ValueReference req[], size_t nreq, fmi3InstanceEnvironment env,
                                         fmi3LogMessageCallback log, fmi3IntermediateUpdateCallback update) {
    if (strcmp(token, TOKEN) != 0) return NULL;
    Instance *m = calloc(1, sizeof(Instance));
    model_start(m->v);
    model_outputs(m->v);
    m->env = env;
    m->log = log;
    return m;
}
void fmi3FreeInstance(fmi3Instance c) { free(c); }
fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean td, fmi3Float64 tol, fmi3Float64 t0,
                                       fmi3Boolean sd, fmi3Float64 t1) {
    Instance *m = c;
    m->time = m->t_internal = t0;
    return fmi3OK;
}
fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    Instance *m = c;
    model_init(m->v);
    model_outputs(m->v);
    m->initialized = 1;
    return fmi3OK;
}
fmi3Status fmi3Terminate(fmi3Instance c) { return fmi3OK; }
fmi3Status fmi3Reset(fmi3Instance c) {
    Instance *m = c;
    model_start(m->v);
    model_outputs(m->v);
    m->initialized = 0;
    m->time = m->t_internal = 0;
    return fmi3OK;
}

static fmi3Status elements(Instance *m, const fmi3ValueReference vr[], size_t n, size_t nValues) {
    size_t total = 0;
    char msg[96];
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= (fmi3ValueReference)NVARS) return fail(m, "unknown value reference");
        total += VARS[vr[i]].length;
    }
    if (total != nValues) {
        snprintf(msg, sizeof msg, "Expected nValues = %zu but was %zu", total, nValues);
        return fail(m, msg);
    }
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 values[], size_t nValues) {
    Instance *m = c;
    if (elements(m, vr, n, nValues) != fmi3OK) return fmi3Error;
    if (!m->initialized) { model_init(m->v); model_outputs(m->v); }
    size_t k = 0;
    for (size_t i = 0; i < n; i++)
        for (int j = 0; j < VARS[vr[i]].length; j++) values[k++] = m->v[VARS[vr[i]].offset + j];
    return fmi3OK;
}
fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 values[], size_t nValues) {
    Instance *m = c;
    if (elements(m, vr, n, nValues) != fmi3OK) return fmi3Error;
    size_t k = 0;
    for (size_t i = 0; i < n; i++) {
        int kind = VARS[vr[i]].kind;
        if (kind == CALCULATED) return fail(m, "a calculated variable cannot be set");
        if (m->initialized && kind == FIXED) return fail(m, "fixed parameter set after initialisation");
        for (int j = 0; j < VARS[vr[i]].length; j++) m->v[VARS[vr[i]].offset + j] = values[k++];
    }
    return fmi3OK;
}
fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSetPrior, fmi3Boolean *eventNeeded,
                      fmi3Boolean *terminate, fmi3Boolean *earlyReturn, fmi3Float64 *lastTime) {
    Instance *m = c;
    if (!m->initialized) return fail(m, "doStep before initialisation");
    integrate(m->v, &m->t_internal, t + h);
    m->time = t + h;
    *eventNeeded = fmi3False;
    *terminate = fmi3False;
    *earlyReturn = fmi3False;
    *lastTime = m->time;
    return fmi3OK;
}
