/* Times one replan, as compiled into the FMU, on random boundary-value problems: the seed's
 * analytic PD (fmus/analytic_pd/planner.c: the u search, f, gamma and the eq. (3) check through
 * Lambert W), or with -DRAMP the analytic PD about a moving setpoint (fmus/analytic_pd_ramp/ramp.c:
 * a 2 x 2 solve of moments) on the same problems.  Prints medians and percentiles in microseconds
 * as JSON.  Built and run by bench_replan.py. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#ifdef RAMP
#include "ramp.c"
static RampPlan plan;
static int plan_one(double T, double q0, double w0, double qd, double wd) {
    (void)rp_accel; (void)rp_setpoint; (void)rp_state; /* (the FMU's; a replan is what is timed here) */
    return rp_plan(&plan, 0.0, q0, w0, T, qd, wd, 10.0) == 0; /* (every plan reaches its target) */
}
#else
#include "planner.c"
static Plan plan;
static int plan_one(double T, double q0, double w0, double qd, double wd) {
    PlanLimits lim = {2.0, 150.0, 10.0};
    (void)tb_plan_state; /* (the FMU's; a replan is what is timed here) */
    tb_plan(&plan, 0.0, q0, w0, T, qd, wd, &lim);
    return plan.reachable;
}
#endif

static unsigned long long state = 88172645463325252ULL;
static double uniform(double a, double b) { /* xorshift64 */
    state ^= state << 13; state ^= state >> 7; state ^= state << 17;
    return a + (b - a) * (double)(state >> 11) / 9007199254740992.0;
}
static int cmp(const void *a, const void *b) { double x = *(const double *)a, y = *(const double *)b; return (x > y) - (x < y); }
static double now(void) { struct timespec ts; clock_gettime(CLOCK_MONOTONIC, &ts); return ts.tv_sec + 1e-9 * ts.tv_nsec; }

int main(int argc, char **argv) {
    int n = argc > 1 ? atoi(argv[1]) : 20000, i, reach = 0;
    double *us = malloc(sizeof(double) * n), total = 0.0;
    for (i = 0; i < n; i++) {
        double T = pow(10.0, uniform(-1.5, 0.3)), q0 = uniform(-2, 2), qd = uniform(-2, 2);
        double w0 = uniform(-3, 3), wd = uniform(-3, 3), t0 = now(), t1;
        reach += plan_one(T, q0, w0, qd, wd);
        t1 = now();
        us[i] = 1e6 * (t1 - t0);
        total += us[i];
    }
    qsort(us, n, sizeof *us, cmp);
    printf("{\"problems\": %d, \"reachable\": %d, \"median_us\": %.3f, \"p90_us\": %.3f, \"p99_us\": %.3f, \"max_us\": %.3f, \"mean_us\": %.3f}\n",
           n, reach, us[n / 2], us[(int)(0.9 * n)], us[(int)(0.99 * n)], us[n - 1], total / n);
    free(us);
    return 0;
}
