/* analytic_pd: the analytic critically damped PD of seed 000, independent per joint.
 *
 * Each step: if the active target is new, plan to it from the measured state; if the state has
 * left the planned trajectory by more than the tolerances (and the target is more than
 * lock_steps steps away), replan.  The torque is the plan's PD law with the joint's current
 * inertia m (seed 000 III-B: the trajectory does not depend on m, the torque scales with it).
 *
 * Sample and hold: the torque is held over [t, t+h).  With sampled = 1 it is the average over the
 * step of what the continuous PD law would apply along its own motion from the measured state,
 * so the velocity change over the step is the continuous law's exactly.  For the critically
 * damped law that average is again a PD law, with gains
 *   k'/m = lambda^2 e^{-lambda h},   gamma'/m = (1 - (1 - lambda h) e^{-lambda h}) / h,
 * which tend to lambda^2 and 2 lambda as h -> 0. */
#include <math.h>
#include <string.h>
#include "model.h"
#include "planner.c"

#if NJ > AP_MAX_JOINTS
#error "analytic_pd: too many joints"
#endif

void model_reset(ModelInstance *m) { memset(&m->state, 0, sizeof m->state); }

static PlanLimits limits(ModelInstance *m) {
    PlanLimits l;
    l.growth_bound = m->r[VR_growth_bound];
    l.lambda_max = m->r[VR_lambda_max];
    l.lambda_rest = m->r[VR_lambda_rest];
    return l;
}

ModelStatus model_initialize(ModelInstance *m) {
    if (!(m->r[VR_growth_bound] >= 1.0) || !(m->r[VR_lambda_max] > 0.0) || !(m->r[VR_lambda_rest] > 0.0) ||
        !(m->r[VR_replan_q_tol] > 0.0) || !(m->r[VR_replan_v_tol] > 0.0) || !(m->r[VR_lock_steps] >= 0.0)) {
        model_error(m, "parameters: growth_bound >= 1, lambda_max > 0, lambda_rest > 0, tolerances > 0, lock_steps >= 0 expected");
        return MODEL_ERROR;
    }
    return MODEL_OK;
}

static void publish(ModelInstance *m, int j, double inertia) {
    const Plan *p = &m->state.plan[j];
    m->r[VR_k + j] = inertia * p->lambda * p->lambda;
    m->r[VR_gamma + j] = 2.0 * inertia * p->lambda;
    m->r[VR_gamma_eq3 + j] = isfinite(p->gamma_eq3_per_m) ? inertia * p->gamma_eq3_per_m : 0.0;
    m->r[VR_f + j] = p->f;
    m->r[VR_setpoint + j] = p->theta_d - p->f;
    m->r[VR_u + j] = p->u;
    m->r[VR_branch + j] = p->branch;
}

/* Plan or replan joint j from its measured state at time t. */
static ModelStatus plan_joint(ModelInstance *m, int j, double t, int divergence) {
    PlanLimits lim = limits(m);
    Plan *p = &m->state.plan[j];
    double td = m->r[VR_t_target];
    if (tb_plan(p, t, m->r[VR_q + j], m->r[VR_v + j], td, m->r[VR_q_target + j], m->r[VR_v_target + j], &lim) != 0) {
        model_error(m, "joint %d: cannot plan to the target at t=%.9g s from t=%.9g s (target time must be later; inputs finite)",
                    j + 1, td, t);
        return MODEL_ERROR;
    }
    m->state.has_plan[j] = 1;
    m->state.holding[j] = 0;
    m->r[VR_plans + j] += 1.0;
    if (divergence) m->r[VR_replans + j] += 1.0;
    if (!p->reachable) {
        m->r[VR_unreachable + j] += 1.0;
        /* debug level: the unreachable counter already becomes an event in the importer's log */
        model_log(m, MODEL_OK, "logEvents",
                  "joint %d: target velocity %.6g rad/s at t=%.9g s is not reachable; planned %.6g rad/s (the closest)",
                  j + 1, p->omega_d, p->td, p->omega_end);
    }
    publish(m, j, m->r[VR_m + j]);
    return MODEL_OK;
}

/* Decide per joint whether to plan; called at the start of each step with inputs at m->time. */
static ModelStatus update_plans(ModelInstance *m, double t, double h) {
    int j;
    const double td = m->r[VR_t_target];
    for (j = 0; j < NJ; j++) {
        Plan *p = &m->state.plan[j];
        const double q = m->r[VR_q + j], v = m->r[VR_v + j], inertia = m->r[VR_m + j];
        const double qd = m->r[VR_q_target + j], vd = m->r[VR_v_target + j];
        int is_new;
        ModelStatus s;
        if (!isfinite(q) || !isfinite(v) || !isfinite(qd) || !isfinite(vd) || !isfinite(td)) {
            model_error(m, "joint %d: non-finite input at t=%.9g s", j + 1, t);
            return MODEL_ERROR;
        }
        if (!(inertia > 0.0) || !isfinite(inertia)) {
            model_error(m, "joint %d: moment of inertia m must be > 0, got %g", j + 1, inertia);
            return MODEL_ERROR;
        }
        is_new = !m->state.has_plan[j] || p->td != td || p->theta_d != qd || p->omega_d != vd;
        if (is_new) {
            if (!(td > t + 0.5 * h)) {
                if (m->state.has_plan[j]) {
                    /* Over a bus a target's parts arrive in separate frames, and a frame can be
                     * late or lost: a target state whose time is not ahead is not yet a complete
                     * new target.  Keep the current plan (or hold) until it is; warn once. */
                    if (m->state.stale_td[j] != td) {
                        m->state.stale_td[j] = td;
                        model_log(m, MODEL_WARNING, "logStatusWarning",
                                  "joint %d: target at t=%.9g s is not after the current time %.9g s: "
                                  "kept the current plan until a complete new target arrives", j + 1, td, t);
                    }
                    if (!m->state.holding[j] && t >= p->td - 0.5 * h) {
                        m->state.holding[j] = 1;
                        p->lambda = m->r[VR_lambda_rest];
                        p->kappa = 0.0;
                    }
                    continue;
                }
                if (td < t - 0.5 * h) {
                    model_error(m, "joint %d: the first target at t=%.9g s is before the current time %.9g s", j + 1, td, t);
                    return MODEL_ERROR;
                }
            }
            if ((s = plan_joint(m, j, t, 0)) != MODEL_OK) return s;
            continue;
        }
        if (t >= td - 0.5 * h) {
            /* The target's time has come: hold its position until a new target arrives. */
            if (!m->state.holding[j]) {
                m->state.holding[j] = 1;
                p->lambda = m->r[VR_lambda_rest];
                p->kappa = 0.0;
            }
            continue;
        }
        if (td - t > m->r[VR_lock_steps] * h + 0.5 * h) {
            double qp, vp;
            tb_plan_state(p, t, &qp, &vp);
            if (fabs(q - qp) > m->r[VR_replan_q_tol] || fabs(v - vp) > m->r[VR_replan_v_tol])
                if ((s = plan_joint(m, j, t, 1)) != MODEL_OK) return s;
        }
    }
    return MODEL_OK;
}

/* The PD law's acceleration at (q, v) about position error e = q - theta_d plus offset kappa/lambda^2. */
static double pd_accel(double lam, double kappa, double e, double v, double h, int sampled) {
    if (sampled && h > 0.0) {
        const double x = lam * h, decay = exp(-x);
        /* (1 - (1 - x) e^{-x}) / h, by series for small x where it cancels */
        const double c = fabs(x) < 1e-4 ? lam * (2.0 - 1.5 * x + 2.0 / 3.0 * x * x) : (1.0 - (1.0 - x) * decay) / h;
        return -(decay * (lam * lam * e + kappa) + c * v);
    }
    return -(lam * lam * e + kappa + 2.0 * lam * v);
}

ModelStatus model_calculate(ModelInstance *m) {
    const int sampled = m->r[VR_sampled] != 0.0;
    int j;
    for (j = 0; j < NJ; j++) {
        const Plan *p = &m->state.plan[j];
        const double inertia = m->r[VR_m + j], e = m->r[VR_q + j] - p->theta_d, v = m->r[VR_v + j];
        if (!m->state.has_plan[j]) {
            m->r[VR_tau + j] = m->r[VR_tau_ff + j];
            continue;
        }
        m->r[VR_tau + j] = inertia * pd_accel(p->lambda, m->state.holding[j] ? 0.0 : p->kappa, e, v, m->state.h, sampled) +
                           m->r[VR_tau_ff + j];
    }
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *m, double t, double h) {
    ModelStatus s;
    m->state.h = h;
    s = update_plans(m, t, h);
    if (s != MODEL_OK) return s;
    return model_calculate(m);
}
