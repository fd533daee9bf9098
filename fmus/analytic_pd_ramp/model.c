/* analytic_pd_ramp: the analytic critically damped PD about a moving setpoint, independent per
 * joint (the plan: ramp.c; why: docs/ANALYTIC_PD.md).
 *
 * Each step: if the active target is new, plan to it from the measured state; if the state has
 * left the planned trajectory by more than the tolerances (and the target is more than
 * lock_steps steps away), replan from it.  Every plan reaches its target's position and velocity
 * (the setpoint's rate is the freedom the seed's plan lacks), with the stiffness k = m lambda^2
 * the user chose.
 *
 * The law, written about the plan (theta_p, omega_p) rather than the setpoint, which is the same
 * law without forming the setpoint's large offsets at small lambda:
 *     tau / m = y_p(t) - lambda^2 (theta - theta_p) - 2 lambda (omega - omega_p),
 * y_p the planned acceleration: a critically damped impedance of bandwidth lambda about the
 * planned motion (what a push feels).  Sample and hold (sampled = 1): the torque held over
 * [t, t+h) is the step average of that law along its own motion from the measured state,
 *     tau / m = (omega_p(t+h) - omega_p(t)) / h - k' (theta - theta_p) - gamma' (omega - omega_p),
 * k' = lambda^2 e^{-lambda h}, gamma' = (1 - (1 - lambda h) e^{-lambda h}) / h (the seed PD's
 * sample-and-hold gains), so the velocity change over the step is the continuous law's. */
#include <math.h>
#include <string.h>
#include "model.h"
#include "ramp.c"

#if NJ > AR_MAX_JOINTS
#error "analytic_pd_ramp: too many joints"
#endif

void model_reset(ModelInstance *m) { memset(&m->state, 0, sizeof m->state); }

ModelStatus model_initialize(ModelInstance *m) {
    if (!(m->r[VR_lambda_c] >= 0.0) || !isfinite(m->r[VR_lambda_c]) || !(m->r[VR_lambda_rest] > 0.0) ||
        !isfinite(m->r[VR_lambda_rest]) || !(m->r[VR_replan_q_tol] > 0.0) || !(m->r[VR_replan_v_tol] > 0.0) ||
        !(m->r[VR_lock_steps] >= 0.0)) {
        model_error(m, "parameters: lambda_c >= 0, lambda_rest > 0 (finite), tolerances > 0, lock_steps >= 0 expected");
        return MODEL_ERROR;
    }
    return MODEL_OK;
}

#define PLAN_TYPE RampPlan
#define PLAN_STATE rp_state
#include "target_plans.c" /* update_plans: when to plan, replan or hold */

/* Plan or replan joint j from its measured state at time t. */
static ModelStatus plan_joint(ModelInstance *m, int j, double t, int divergence) {
    RampPlan *p = &m->state.plan[j];
    const double td = m->r[VR_t_target];
    const int failed = rp_plan(p, t, m->r[VR_q + j], m->r[VR_v + j], td, m->r[VR_q_target + j], m->r[VR_v_target + j],
                               m->r[VR_lambda_c]) != 0;
    return planned(m, j, t, failed, divergence);
}

/* Hold joint j at its plan's target position, at rest, with lambda_rest from now on. */
static void hold(ModelInstance *m, int j) { m->state.holding[j] = 1; }

/* Sample-and-hold gains of the critically damped law of bandwidth lam over a step h: k'/lam^2
 * is e^{-lam h}; c = (1 - (1 - lam h) e^{-lam h}) / h, by series where it cancels. */
static void held_gains(double lam, double h, double *kp, double *c) {
    const double x = lam * h, decay = exp(-x);
    *kp = lam * lam * decay;
    *c = fabs(x) < 1e-4 ? lam * (2.0 - 1.5 * x + 2.0 / 3.0 * x * x) : (1.0 - (1.0 - x) * decay) / h;
}

ModelStatus model_calculate(ModelInstance *m) {
    const int sampled = m->r[VR_sampled] != 0.0;
    /* the time of the inputs the torque is for: a get after doStep(t, h) (the FMU's time then t + h)
     * recomputes the torque held over [t, t + h), from the same inputs */
    const double t = m->state.t_in, h = m->state.h;
    int j;
    for (j = 0; j < NJ; j++) {
        const RampPlan *p = &m->state.plan[j];
        const double inertia = m->r[VR_m + j], q = m->r[VR_q + j], v = m->r[VR_v + j];
        double accel, lam, qp, vp;
        if (!m->state.has_plan[j]) {
            m->r[VR_tau + j] = m->r[VR_tau_ff + j];
            continue;
        }
        if (m->state.holding[j]) {
            /* at rest at the target's position: the seed PD's hold */
            lam = m->r[VR_lambda_rest];
            qp = p->theta_d;
            vp = 0.0;
            if (sampled && h > 0.0) {
                double kp, c;
                held_gains(lam, h, &kp, &c);
                accel = -(kp * (q - qp) + c * v);
            } else {
                accel = -(lam * lam * (q - qp) + 2.0 * lam * v);
            }
            m->r[VR_setpoint + j] = qp;
            m->r[VR_setpoint_rate + j] = 0.0;
        } else {
            lam = p->lambda;
            rp_state(p, t, &qp, &vp);
            if (sampled && h > 0.0) {
                double kp, c, qn, vn;
                held_gains(lam, h, &kp, &c);
                rp_state(p, t + h, &qn, &vn);
                accel = (vn - vp) / h - kp * (q - qp) - c * (v - vp);
            } else {
                accel = rp_accel(p, t) - lam * lam * (q - qp) - 2.0 * lam * (v - vp);
            }
            rp_setpoint(p, t, &m->r[VR_setpoint + j], &m->r[VR_setpoint_rate + j]);
        }
        m->r[VR_q_plan + j] = qp;
        m->r[VR_v_plan + j] = vp;
        m->r[VR_k + j] = inertia * lam * lam;
        m->r[VR_gamma + j] = 2.0 * inertia * lam;
        m->r[VR_tau + j] = inertia * accel + m->r[VR_tau_ff + j];
    }
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *m, double t, double h) {
    ModelStatus s;
    m->state.h = h;
    m->state.t_in = t;
    s = update_plans(m, t, h);
    if (s != MODEL_OK) return s;
    return model_calculate(m);
}
