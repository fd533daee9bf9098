/* hermite_pd: tau = kp (p(t) - q) + kd (p'(t) - v), p the cubic Hermite segment from the previous
 * knot (t0, q0, v0) to the active target (t1, q1, v1).  The first knot is the measured state at
 * the first step; when the active target changes, the old target becomes the first knot.  After
 * the last target's time the spline holds its final position at rest. */
#include <math.h>
#include <string.h>
#include "model.h"

#if NJ > HP_MAX_JOINTS
#error "hermite_pd: too many joints"
#endif

void model_reset(ModelInstance *m) { memset(&m->state, 0, sizeof m->state); }

ModelStatus model_initialize(ModelInstance *m) {
    static const unsigned int GAINS[] = {VR_kp, VR_kd};
    static const char *const NAMES[] = {"kp", "kd"};
    return model_parameters_finite(m, 1, 2, GAINS, NAMES) ? MODEL_OK : MODEL_ERROR;
}

static void spline(const ModelState *s, int j, double t, double *p, double *dp) {
    const double span = s->t1 - s->t0;
    double u, u2, u3;
    /* Times within a nanosecond (the bench's clock resolution) are the same time: t + h summed
     * in floating point lands an ulp either side of a knot's time, and the knot must not be
     * mistaken for the end of the last segment. */
    const double eps = 1e-9;
    if (!(span > 0.0) || t >= s->t1 - eps) {
        /* at the knot: its state; past it (the last target's time gone): hold it at rest */
        *p = s->q1[j];
        *dp = (span > 0.0 && t > s->t1 + eps) ? 0.0 : s->v1[j];
        return;
    }
    u = (t - s->t0) / span;
    if (u < 0.0) u = 0.0;
    u2 = u * u;
    u3 = u2 * u;
    *p = (2 * u3 - 3 * u2 + 1) * s->q0[j] + (u3 - 2 * u2 + u) * span * s->v0[j] + (-2 * u3 + 3 * u2) * s->q1[j] +
         (u3 - u2) * span * s->v1[j];
    *dp = ((6 * u2 - 6 * u) * s->q0[j] + (3 * u2 - 4 * u + 1) * span * s->v0[j] + (-6 * u2 + 6 * u) * s->q1[j] +
           (3 * u2 - 2 * u) * span * s->v1[j]) / span;
}

ModelStatus model_calculate(ModelInstance *m) {
    int j;
    for (j = 0; j < NJ; j++) {
        double p, dp;
        if (!m->state.started) {
            m->r[VR_tau + j] = 0.0;
            continue;
        }
        spline(&m->state, j, m->time, &p, &dp);
        m->r[VR_k + j] = m->r[VR_kp + j];
        m->r[VR_q_spline + j] = p;
        m->r[VR_v_spline + j] = dp;
        m->r[VR_tau + j] = m->r[VR_kp + j] * (p - m->r[VR_q + j]) + m->r[VR_kd + j] * (dp - m->r[VR_v + j]);
    }
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *m, double t, double h) {
    ModelState *s = &m->state;
    const double td = m->r[VR_t_target];
    int j, changed = 0;
    for (j = 0; j < NJ; j++)
        if (!isfinite(m->r[VR_q + j]) || !isfinite(m->r[VR_v + j]) || !isfinite(m->r[VR_q_target + j]) ||
            !isfinite(m->r[VR_v_target + j]) || !isfinite(td)) {
            model_error(m, "joint %d: non-finite input at t=%.9g s", j + 1, t);
            return MODEL_ERROR;
        }
    if (!s->started) {
        if (!(td > t + 0.5 * h)) {
            model_error(m, "the first target at t=%.9g s is not after the current time %.9g s", td, t);
            return MODEL_ERROR;
        }
        s->started = 1;
        s->t0 = t;
        for (j = 0; j < NJ; j++) { s->q0[j] = m->r[VR_q + j]; s->v0[j] = m->r[VR_v + j]; }
        changed = 1;
    } else {
        changed = td != s->t1;
        for (j = 0; j < NJ; j++)
            changed |= m->r[VR_q_target + j] != s->q1[j] || m->r[VR_v_target + j] != s->v1[j];
        if (changed && !(td > t + 0.5 * h)) {
            /* Over a bus a target's parts arrive in separate frames, and a frame can be late or
             * lost: a target whose time is not ahead is not complete yet.  Keep the current
             * segment (its end holds once passed) until it is; warn once per stale time. */
            if (s->stale_td != td) {
                s->stale_td = td;
                model_log(m, MODEL_WARNING, "logStatusWarning",
                          "target at t=%.9g s is not after the current time %.9g s: kept the current "
                          "segment until a complete new target arrives", td, t);
            }
            changed = 0;
            return model_calculate(m);
        }
        if (changed) {
            s->t0 = s->t1;
            memcpy(s->q0, s->q1, sizeof s->q0);
            memcpy(s->v0, s->v1, sizeof s->v0);
        }
    }
    if (changed) {
        s->t1 = td;
        for (j = 0; j < NJ; j++) { s->q1[j] = m->r[VR_q_target + j]; s->v1[j] = m->r[VR_v_target + j]; }
    }
    return model_calculate(m);
}
