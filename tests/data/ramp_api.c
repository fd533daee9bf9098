/* Exports the ramp-setpoint planner (fmus/analytic_pd_ramp) for the tests, by ctypes. */
#include "ramp.c"

int api_ramp_plan(RampPlan *p, double t0, double q0, double w0, double td, double qd, double wd, double lambda) {
    return rp_plan(p, t0, q0, w0, td, qd, wd, lambda);
}

void api_ramp_state(const RampPlan *p, double t, double *q, double *w) { rp_state(p, t, q, w); }

double api_ramp_accel(const RampPlan *p, double t) { return rp_accel(p, t); }

void api_ramp_setpoint(const RampPlan *p, double t, double *r, double *b) { rp_setpoint(p, t, r, b); }
