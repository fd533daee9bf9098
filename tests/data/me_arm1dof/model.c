/* me_arm1dof: a uniform rod on a revolute joint, I q'' = tau - m g (L/2) cos q, I = m L^2 / 3,
 * as continuous states (q, v) for a Model Exchange importer to integrate. */
#include <math.h>
#include "config.h"
#include "model.h"

Status setStartValues(ModelInstance *comp) {
    M(q) = 0.0;
    M(v) = 0.0;
    M(tau) = 0.0;
    M(mass) = 10.0;
    M(length) = 1.0;
    M(gravity) = 0.0;
    comp->isDirtyValues = true;
    return OK;
}

Status calculateValues(ModelInstance *comp) {
    M(m) = M(mass) * M(length) * M(length) / 3.0;
    M(der_q) = M(v);
    M(der_v) = (M(tau) - M(mass) * M(gravity) * 0.5 * M(length) * cos(M(q))) / M(m);
    M(tau_applied) = M(tau);
    comp->isDirtyValues = false;
    return OK;
}

Status getFloat64(ModelInstance *comp, ValueReference vr, double values[], size_t nValues, size_t *index) {
    ASSERT_NVALUES(1);
    calculateValues(comp);
    switch (vr) {
        case vr_time: values[(*index)++] = comp->time; return OK;
        case vr_q: values[(*index)++] = M(q); return OK;
        case vr_der_q: values[(*index)++] = M(der_q); return OK;
        case vr_v: values[(*index)++] = M(v); return OK;
        case vr_der_v: values[(*index)++] = M(der_v); return OK;
        case vr_tau: values[(*index)++] = M(tau); return OK;
        case vr_m: values[(*index)++] = M(m); return OK;
        case vr_mass: values[(*index)++] = M(mass); return OK;
        case vr_length: values[(*index)++] = M(length); return OK;
        case vr_gravity: values[(*index)++] = M(gravity); return OK;
        case vr_tau_applied: values[(*index)++] = M(tau_applied); return OK;
        default: logError(comp, "Get Float64 is not allowed for value reference %u.", vr); return Error;
    }
}

Status setFloat64(ModelInstance *comp, ValueReference vr, const double values[], size_t nValues, size_t *index) {
    ASSERT_NVALUES(1);
    double x = values[(*index)++];
    switch (vr) {
        case vr_tau: M(tau) = x; break;
        case vr_mass:
        case vr_length:
            if (!(x > 0) || !isfinite(x)) { logError(comp, "mass and length must be finite and > 0, got %g", x); return Error; }
            if (vr == vr_mass) M(mass) = x; else M(length) = x;
            break;
        case vr_gravity: M(gravity) = x; break;
        default: logError(comp, "Set Float64 is not allowed for value reference %u.", vr); return Error;
    }
    comp->isDirtyValues = true;
    return OK;
}

size_t getNumberOfContinuousStates(ModelInstance *comp) {
    UNUSED(comp);
    return 2;
}

Status getContinuousStates(ModelInstance *comp, double x[], size_t nx) {
    UNUSED(nx);
    x[0] = M(q);
    x[1] = M(v);
    return OK;
}

Status setContinuousStates(ModelInstance *comp, const double x[], size_t nx) {
    UNUSED(nx);
    M(q) = x[0];
    M(v) = x[1];
    comp->isDirtyValues = true;
    return OK;
}

Status getNominalsOfContinuousStates(ModelInstance *comp, double nominals[], size_t nx) {
    UNUSED(comp);
    UNUSED(nx);
    nominals[0] = 1.0;
    nominals[1] = 1.0;
    return OK;
}

Status getDerivatives(ModelInstance *comp, double dx[], size_t nx) {
    UNUSED(nx);
    calculateValues(comp);
    dx[0] = M(der_q);
    dx[1] = M(der_v);
    return OK;
}

Status eventUpdate(ModelInstance *comp) {
    comp->valuesOfContinuousStatesChanged = false;
    comp->nominalsOfContinuousStatesChanged = false;
    comp->terminateSimulation = false;
    comp->nextEventTimeDefined = false;
    return OK;
}
