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

#define PLAN_TYPE Plan
#define PLAN_STATE tb_plan_state
#include "target_plans.c" /* update_plans: when to plan, replan or hold */

/* Plan or replan joint j from its measured state at time t. */
static ModelStatus plan_joint(ModelInstance *m, int j, double t, int divergence) {
    PlanLimits lim = limits(m);
    Plan *p = &m->state.plan[j];
    const double td = m->r[VR_t_target];
    const int failed = tb_plan(p, t, m->r[VR_q + j], m->r[VR_v + j], td, m->r[VR_q_target + j], m->r[VR_v_target + j], &lim) != 0;
    if (planned(m, j, t, failed, divergence) != MODEL_OK) return MODEL_ERROR;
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

/* Hold joint j at its plan's target position, with lambda_rest from now on. */
static void hold(ModelInstance *m, int j) {
    Plan *p = &m->state.plan[j];
    m->state.holding[j] = 1;
    p->lambda = m->r[VR_lambda_rest];
    p->kappa = 0.0;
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
