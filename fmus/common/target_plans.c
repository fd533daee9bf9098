/* When a per-joint planner plans, replans or holds (analytic_pd, analytic_pd_ramp: the logic is
 * the same, the plan is each model's).  Included by the model's model.c after it defines:
 *   PLAN_TYPE (its plan struct, with td, theta_d and omega_d: the target it was planned for),
 *   PLAN_STATE(plan, t, &q, &v) (the planned state at t),
 *   plan_joint(m, j, t, divergence) (plan joint j from its measured state) and hold(m, j);
 * and its ModelState has plan[], has_plan[], holding[] and stale_td[] per joint.  A model's
 * plan_joint ends in planned(), which counts the plan (or says why there is none). */

static ModelStatus plan_joint(ModelInstance *m, int j, double t, int divergence);
static void hold(ModelInstance *m, int j);

/* After the model's planner ran for joint j at t (failed: it found no plan): the plan counted
 * (plans, and replans for a divergence), or the error said. */
static ModelStatus planned(ModelInstance *m, int j, double t, int failed, int divergence) {
    if (failed) {
        model_error(m, "joint %d: cannot plan to the target at t=%.9g s from t=%.9g s (target time must be later; inputs finite)",
                    j + 1, m->r[VR_t_target], t);
        return MODEL_ERROR;
    }
    m->state.has_plan[j] = 1;
    m->state.holding[j] = 0;
    m->r[VR_plans + j] += 1.0;
    if (divergence) m->r[VR_replans + j] += 1.0;
    return MODEL_OK;
}

/* Decide per joint whether to plan; called at the start of each step with inputs at m->time. */
static ModelStatus update_plans(ModelInstance *m, double t, double h) {
    int j;
    const double td = m->r[VR_t_target];
    for (j = 0; j < NJ; j++) {
        PLAN_TYPE *p = &m->state.plan[j];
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
                    if (!m->state.holding[j] && t >= p->td - 0.5 * h) hold(m, j);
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
            if (!m->state.holding[j]) hold(m, j);
            continue;
        }
        if (td - t > m->r[VR_lock_steps] * h + 0.5 * h) {
            double qp, vp;
            PLAN_STATE(p, t, &qp, &vp);
            if (fabs(q - qp) > m->r[VR_replan_q_tol] || fabs(v - vp) > m->r[VR_replan_v_tol])
                if ((s = plan_joint(m, j, t, 1)) != MODEL_OK) return s;
        }
    }
    return MODEL_OK;
}
