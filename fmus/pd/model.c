/* pd: tau = kp*(q_target - q) + kd*(v_target - v), independent per joint (NJ joints).
 * Direct feedthrough: tau is recomputed from the current inputs whenever it is read. */
#include <math.h>
#include "model.h"

void model_reset(ModelInstance *m) { m->state.unused = 0; }

ModelStatus model_initialize(ModelInstance *m) {
    int i;
    for (i = 0; i < NJ; i++) {
        if (!isfinite(m->r[VR_kp + i]) || !isfinite(m->r[VR_kd + i])) {
            model_error(m, "kp[%d] and kd[%d] must be finite", i + 1, i + 1);
            return MODEL_ERROR;
        }
    }
    return model_calculate(m);
}

ModelStatus model_calculate(ModelInstance *m) {
    const double *q = &m->r[VR_q], *v = &m->r[VR_v];
    const double *q_target = &m->r[VR_q_target], *v_target = &m->r[VR_v_target];
    const double *kp = &m->r[VR_kp], *kd = &m->r[VR_kd];
    double *tau = &m->r[VR_tau];
    int i;
    for (i = 0; i < NJ; i++) tau[i] = kp[i] * (q_target[i] - q[i]) + kd[i] * (v_target[i] - v[i]);
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *m, double t, double h) {
    (void)t; (void)h;
    return model_calculate(m);
}
