/* A third-party style FMI 2.0 co-simulation FMU, deliberately not in the project's layout (no
 * shared glue, no model.toml): a viscous damper y = -c * u with scalar variables named u, y, c.
 * The tests build it and run it through the testbench as a controller. */
#include <signal.h>
#include <stdio.h>
#include <unistd.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

#define GUID "{7d1c3a52-3e0b-4b7e-9a53-damper000001}"

typedef struct {
    double u, y, c, time;
    fmi2CallbackFunctions cb;
    char name[64];
} Damper;

static void update(Damper *d) { d->y = -d->c * d->u; }

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) { (void)c; (void)on; (void)n; (void)cat; return fmi2OK; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean vis, fmi2Boolean log) {
    Damper *d;
    (void)res; (void)vis; (void)log;
    if (type != fmi2CoSimulation || strcmp(guid, GUID) != 0) return NULL;
    d = (Damper *)calloc(1, sizeof *d);
    d->c = 1.0;
    d->cb = *cb;
    snprintf(d->name, sizeof d->name, "%s", name);
    return d;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean a, fmi2Real b, fmi2Real t0, fmi2Boolean e, fmi2Real f) {
    (void)a; (void)b; (void)e; (void)f; ((Damper *)c)->time = t0; return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { update((Damper *)c); return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { (void)c; return fmi2OK; }

/* value references: 10 = u (input), 20 = y (output), 30 = c (parameter) */
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Damper *d = (Damper *)c;
    size_t i;
    update(d);
    for (i = 0; i < n; i++) {
        if (vr[i] == 10) v[i] = d->u;
        else if (vr[i] == 20) v[i] = d->y;
        else if (vr[i] == 30) v[i] = d->c;
        else return fmi2Error;
    }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Damper *d = (Damper *)c;
    size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] == 10) d->u = v[i];
        else if (vr[i] == 30) d->c = v[i];
        else return fmi2Error;
    }
    return fmi2OK;
}
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean x) {
    Damper *d = (Damper *)c;
    (void)x;
#ifdef DAMPER_CRASH_AT /* a misbehaving build for the tests of failures: dies of SIGSEGV */
    if (t >= DAMPER_CRASH_AT) raise(SIGSEGV);
#endif
#ifdef DAMPER_HANG_AT /* ... or never returns */
    while (t >= DAMPER_HANG_AT) pause();
#endif
    update(d);
    d->time = t + h;
    return fmi2OK;
}

/* every stub refuses whatever it is given: its parameters are unused by design */
#pragma GCC diagnostic ignored "-Wunused-parameter"
#define STUB(sig) sig { return fmi2Error; }
STUB(fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]))
STUB(fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]))
STUB(fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]))
STUB(fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]))
STUB(fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]))
STUB(fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]))
STUB(fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s))
STUB(fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s))
STUB(fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s))
STUB(fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n))
STUB(fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n))
STUB(fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s))
STUB(fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference a[], size_t na, const fmi2ValueReference b[], size_t nb, const fmi2Real x[], fmi2Real y[]))
STUB(fmi2Status fmi2EnterEventMode(fmi2Component c))
STUB(fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *e))
STUB(fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c))
STUB(fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean a, fmi2Boolean *b, fmi2Boolean *d))
STUB(fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t))
STUB(fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t n))
STUB(fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real x[], size_t n))
STUB(fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real x[], size_t n))
STUB(fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t n))
STUB(fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t n))
STUB(fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], const fmi2Real v[]))
STUB(fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], fmi2Real v[]))
STUB(fmi2Status fmi2CancelStep(fmi2Component c))
STUB(fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v))
STUB(fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v))
STUB(fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v))
STUB(fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v))
STUB(fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v))
