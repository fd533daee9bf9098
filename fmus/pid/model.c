/* pid: tau = G^2 (-kp dq - kv dv - ki I) + tau_ff, dq = q - q_target, dv = v - v_target,
 * I = int_0^t dq (rectangle rule: the step's error is added after the step's torque), clamped to
 * [-i_max, i_max] when i_max > 0. */
#include <math.h>
#include <string.h>
#include "model.h"

#if NJ > PID_MAX_JOINTS
#error "pid: too many joints"
#endif

void model_reset(ModelInstance *m) { memset(&m->state, 0, sizeof m->state); }

ModelStatus model_initialize(ModelInstance *m) {
    static const unsigned int FINITE[] = {VR_kp, VR_kv, VR_ki, VR_gear};
    static const char *const NAMES[] = {"kp", "kv", "ki", "gear"};
    int j;
    if (!model_parameters_finite(m, 1, 4, FINITE, NAMES)) return MODEL_ERROR;
    for (j = 0; j < NJ; j++) {
        if (!(m->r[VR_i_max + j] >= 0.0)) {  /* (inf: no clamp) */
            model_error(m, "parameter i_max[%d] is %g: it must be >= 0", j + 1, m->r[VR_i_max + j]);
            return MODEL_ERROR;
        }
    }
    return model_calculate(m);
}

ModelStatus model_calculate(ModelInstance *m) {
    int j;
    for (j = 0; j < NJ; j++) {
        const double g2 = m->r[VR_gear + j] * m->r[VR_gear + j];
        const double dq = m->r[VR_q + j] - m->r[VR_q_target + j], dv = m->r[VR_v + j] - m->r[VR_v_target + j];
        m->r[VR_tau + j] = g2 * (-m->r[VR_kp + j] * dq - m->r[VR_kv + j] * dv - m->r[VR_ki + j] * m->state.integral[j]) +
                           m->r[VR_tau_ff + j];
        m->r[VR_integral + j] = m->state.integral[j];
    }
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *m, double t, double h) {
    int j;
    ModelStatus s;
    (void)t;
    for (j = 0; j < NJ; j++)
        if (!isfinite(m->r[VR_q + j]) || !isfinite(m->r[VR_v + j])) {
            model_error(m, "joint %d: non-finite measurement at t=%.9g s", j + 1, t);
            return MODEL_ERROR;
        }
    s = model_calculate(m); /* the torque for [t, t+h) from the error at t */
    for (j = 0; j < NJ; j++) {
        const double i_max = m->r[VR_i_max + j];
        double integral = m->state.integral[j] + (m->r[VR_q + j] - m->r[VR_q_target + j]) * h;
        if (i_max > 0.0) integral = integral > i_max ? i_max : (integral < -i_max ? -i_max : integral);
        m->state.integral[j] = integral;
    }
    return s;
}
