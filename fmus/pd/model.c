/* pd: tau = kp*(q_target - q) + kd*(v_target - v), independent per joint (NJ joints).
 * Direct feedthrough: tau is recomputed from the current inputs whenever it is read. */
#include <math.h>
#include "model.h"

void model_reset(ModelInstance *m) { m->state.unused = 0; }

ModelStatus model_initialize(ModelInstance *m) {
    static const unsigned int GAINS[] = {VR_kp, VR_kd};
    static const char *const NAMES[] = {"kp", "kd"};
    if (!model_parameters_finite(m, 1, 2, GAINS, NAMES)) return MODEL_ERROR;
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
