/* drive: one joint's current loop, current limit and encoder (model.toml says the equations). */
#include <math.h>
#include "model.h"

#define TWO_PI 6.283185307179586

void model_reset(ModelInstance *m) { m->state.unused = 0; }

ModelStatus model_initialize(ModelInstance *m) {
    static const unsigned int FINITE[] = {VR_km, VR_gear, VR_i_max, VR_t_current};
    static const char *const NAMES[] = {"km", "gear", "i_max", "t_current"};
    if (!model_parameters_finite(m, 0, 4, FINITE, NAMES)) return MODEL_ERROR;
    if (!(m->r[VR_km] > 0) || !(m->r[VR_gear] != 0) || !(m->r[VR_i_max] >= 0) || !(m->r[VR_t_current] >= 0)
        || !(m->r[VR_cpr] > 0)) {
        model_error(m, "km > 0, gear != 0, i_max >= 0, t_current >= 0 and cpr > 0 are required");
        return MODEL_ERROR;
    }
    m->r[VR_current] = 0.0;
    m->r[VR_tau] = 0.0;
    m->r[VR_saturated] = 0.0;
    return model_calculate(m);
}

/* The encoder: the joint position seen through the gear, quantized to whole counts. */
ModelStatus model_calculate(ModelInstance *m) {
    double per_count = TWO_PI / (m->r[VR_gear] * m->r[VR_cpr]); /* rad of the joint per count */
    double counts = nearbyint(m->r[VR_q] / per_count);
    if (!(fabs(counts) <= 2147483647.0)) {
        model_error(m, "encoder counts %g do not fit an Int32 (joint at %g rad)", counts, m->r[VR_q]);
        return MODEL_ERROR;
    }
    m->r[VR_counts] = counts;
    m->r[VR_q_enc] = counts * per_count;
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *m, double t, double h) {
    double k = m->r[VR_km] * m->r[VR_gear]; /* N m of the joint per A */
    double i_ref = m->r[VR_enable] != 0.0 ? m->r[VR_tau_cmd] / k : 0.0;
    double i_max = m->r[VR_i_max];
    (void)t;
    m->r[VR_saturated] = fabs(i_ref) > i_max ? 1.0 : 0.0;
    if (i_ref > i_max) i_ref = i_max;
    if (i_ref < -i_max) i_ref = -i_max;
    if (m->r[VR_t_current] > 0.0)
        m->r[VR_current] = i_ref + (m->r[VR_current] - i_ref) * exp(-h / m->r[VR_t_current]);
    else
        m->r[VR_current] = i_ref;
    m->r[VR_tau] = k * m->r[VR_current];
    return model_calculate(m);
}
