/* Exports the analytic PD planner and Lambert W (fmus/analytic_pd) for the tests, by ctypes. */
#include "planner.c"

double api_lambert_w(int branch, double x) { return tb_lambert_w(branch, x); }

int api_plan(Plan *p, double t0, double q0, double w0, double td, double qd, double wd, double growth_bound,
             double lambda_max, double lambda_rest) {
    PlanLimits l;
    l.growth_bound = growth_bound;
    l.lambda_max = lambda_max;
    l.lambda_rest = lambda_rest;
    return tb_plan(p, t0, q0, w0, td, qd, wd, &l);
}

void api_plan_state(const Plan *p, double t, double *q, double *w) { tb_plan_state(p, t, q, w); }
