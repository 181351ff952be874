/* FMI 2.0 co-simulation boilerplate around one model header (MODEL_HEADER), written for calib's
   tests against FMPy's copy of the standard headers; not made by calib's toolchain. */
#include <stdio.h>
#include <string.h>
#include "fmi2Functions.h"
#include MODEL_HEADER
#include "integrate.h"

#define NVARS ((int)(sizeof(VARS) / sizeof(VARS[0])))

typedef struct {
    double v[NV];
    double time, t_internal;
    int initialized;
    fmi2CallbackFunctions cb;
    char name[64];
} Instance;

static fmi2Status fail(Instance *m, const char *msg) {
    if (m->cb.logger) m->cb.logger(m->cb.componentEnvironment, m->name, fmi2Error, "error", "%s", msg);
    return fmi2Error;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) { return fmi2OK; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    if (type != fmi2CoSimulation || strcmp(guid, TOKEN) != 0) return NULL;
    Instance *m = calloc(1, sizeof(Instance));
    model_start(m->v);
    model_outputs(m->v);
    m->cb = *cb;
    snprintf(m->name, sizeof(m->name), "%s", name);
    return m;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd, fmi2Real t1) {
    Instance *m = c;
    m->time = m->t_internal = t0;
    return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *m = c;
    model_init(m->v);
    model_outputs(m->v);
    m->initialized = 1;
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) {
    Instance *m = c;
    model_start(m->v);
    model_outputs(m->v);
    m->initialized = 0;
    m->time = m->t_internal = 0;
    return fmi2OK;
}
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Instance *m = c;
    if (!m->initialized) { model_init(m->v); model_outputs(m->v); }
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= (fmi2ValueReference)NVARS) return fail(m, "unknown value reference");
        value[i] = m->v[VARS[vr[i]].offset];
    }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Instance *m = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= (fmi2ValueReference)NVARS) return fail(m, "unknown value reference");
        int kind = VARS[vr[i]].kind;
        if (kind == CALCULATED) return fail(m, "a calculated variable cannot be set");
        if (m->initialized && kind == FIXED) return fail(m, "fixed parameter set after initialisation");
        m->v[VARS[vr[i]].offset] = value[i];
    }
    return fmi2OK;
}
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Instance *m = c;
    if (!m->initialized) return fail(m, "doStep before initialisation");
    integrate(m->v, &m->t_internal, t + h);
    m->time = t + h;
    return fmi2OK;
}
