/* The boundary-value planner of seed 000 (Allen, Neff & Faloutsos): a critically damped PD
 * trajectory from (theta0, omega0) now to (theta_d, omega_d) at the target time, per joint.
 *
 * Notation: T = td - t0 > 0 the time left, D0 = theta0 - theta_d, lambda = gamma / (2 m) and the
 * damping-time product u = lambda T.  With the setpoint s = theta_d - f (eq. 6: theta^_0 =
 * theta0 - theta_d + f = x0, theta^_d = f) the PD law tau = k (s - theta) - gamma omega,
 * k = gamma^2 / (4 m), gives x = theta - s = (x0 + t (omega0 + lambda x0)) e^{-lambda t} (eq. 2).
 *
 * Every critically damped trajectory that meets theta(td) = theta_d is one value of u:
 *   P(u) = 1 - (1 + u) e^{-u} = u^2 Q(u),   Q(u) = sum_{n>=2} (-1)^n (n-1) u^{n-2} / n!  (> 0)
 *   x0(u) = (D0 + T omega0 e^{-u}) / P(u),   f(u) = x0 - D0
 *   omega(td; u) = e^{-u} (omega0 (1 - u) - R(u) S(u) / T),  R = 1/Q,  S = D0 + T omega0 e^{-u}
 * and u -> 0 is the constant-acceleration limit, omega -> omega* = 2 (theta_d - theta0)/T - omega0
 * (eq. 10).  So the end-velocity condition (7) is solved in u, with Newton-Raphson on the analytic
 * derivative d omega(td)/du, safeguarded by a bracket found by a scan (see docs/decisions/ for why
 * the chart u and not f).  f, the setpoint, k and gamma follow; gamma is also recomputed from f
 * through eq. (3) and the Lambert W map as a check, on the branch
 *   W_{-1}  iff  u + T omega0 / x0 > 0   (xi = W(arg) = -(u + 1 + T omega0 / x0)),
 * reported as 0 within 1e-9 of the branch point, where both branches give W = -1.
 *
 * The torque is evaluated in the well-conditioned form
 *   tau = -m (lambda^2 (theta - theta_d) + kappa + 2 lambda omega),  kappa = lambda^2 f = R E (C + D0 u) / T^2
 * (C = T omega0 + D0), equal to k (s - theta) - gamma omega, but without the huge s and tiny k
 * of large f (the seed needed 80-bit floats there; this form does not).
 *
 * Allowed plans: u in [u_min, u_max], u_min = -ln(growth_bound) <= 0 bounds the growth factor
 * e^{-u} of negative damping over the time left (growth_bound = 1: none), u_max = lambda_max T
 * bounds the stiffness.  Where no allowed u gives omega_d, the allowed u whose end velocity is
 * closest is taken and the plan is marked unreachable. */
#ifndef TB_PLANNER_C
#define TB_PLANNER_C
#include <math.h>
#include "lambertw.c"
#include "planner.h"

/* Q(u) = P(u)/u^2 and Q'(u), by series where P would cancel. */
static void tb_q(long double u, long double *q, long double *dq) {
    if (fabsl(u) < 1.0L) {
        /* Q = sum_{n>=2} (-1)^n (n-1) u^{n-2} / n!,  Q' = sum_{n>=3} (-1)^n (n-1)(n-2) u^{n-3} / n! */
        /* term = (-1)^n u^{n-2} / n! from n = 2, dterm = (-1)^n u^{n-3} / n! from n = 3 */
        long double s = 0.0L, ds = 0.0L, term = 0.5L, dterm = -1.0L / 6.0L;
        int n;
        for (n = 2; n < 28; n++) { /* |u| < 1: the terms fall at least like 1/n! */
            s += (n - 1) * term;
            ds += n * (n - 1) * dterm; /* dterm pairs with n + 1 here: (n)(n-1) u^{n-2} / (n+1)! */
            term *= -u / (n + 1);
            dterm *= -u / (n + 2);
            if (fabsl(term) * n < 1e-21L * fabsl(s)) break;
        }
        *q = s;
        *dq = ds;
    } else {
        long double e = expl(-u), p = 1.0L - (1.0L + u) * e;
        *q = p / (u * u);
        *dq = (u * u * e - 2.0L * p) / (u * u * u);
    }
}

/* omega(td; u) and its derivative in u. */
static long double tb_end_velocity(long double u, long double D0, long double w0, long double T, long double *dw) {
    long double q, dq, e = expl(-u), r, dr, s, ds, w;
    tb_q(u, &q, &dq);
    r = 1.0L / q;
    dr = -dq / (q * q);
    s = D0 + T * w0 * e;
    ds = -T * w0 * e;
    w = e * (w0 * (1.0L - u) - r * s / T);
    if (dw) *dw = -w + e * (-w0 - (dr * s + r * ds) / T);
    return w;
}

/* Safeguarded Newton-Raphson (Numerical Recipes' rtsafe) for g(u) = omega(td; u) - omega_d on
 * [a, b] with g(a), g(b) of opposite signs. */
static long double tb_rtsafe(long double a, long double b, long double D0, long double w0, long double T,
                             long double wd, int *iterations) {
    long double ga = tb_end_velocity(a, D0, w0, T, 0) - wd, lo, hi, u, dx_old, dx, g, dg;
    int i;
    if (ga < 0.0L) { lo = a; hi = b; } else { lo = b; hi = a; }
    u = 0.5L * (a + b);
    dx_old = fabsl(b - a);
    dx = dx_old;
    g = tb_end_velocity(u, D0, w0, T, &dg) - wd;
    for (i = 1; i <= 100; i++) {
        *iterations = i;
        if ((((u - hi) * dg - g) * ((u - lo) * dg - g) > 0.0L) || (fabsl(2.0L * g) > fabsl(dx_old * dg))) {
            dx_old = dx;
            dx = 0.5L * (hi - lo);
            u = lo + dx;
        } else {
            dx_old = dx;
            dx = g / dg;
            u -= dx;
        }
        if (fabsl(dx) <= 4.0L * LDBL_EPSILON * (1.0L + fabsl(u))) break;
        g = tb_end_velocity(u, D0, w0, T, &dg) - wd;
        if (g == 0.0L) break;
        if (g < 0.0L) lo = u; else hi = u;
    }
    return u;
}

/* The u in [a, b] whose end velocity is closest to omega_d: a root of d omega(td)/du inside
 * (regula falsi, Illinois variant, on the analytic derivative) if there is one, else the better end. */
static long double tb_closest(long double a, long double b, long double D0, long double w0, long double T, long double wd) {
    long double da, db, ga = tb_end_velocity(a, D0, w0, T, &da) - wd, gb = tb_end_velocity(b, D0, w0, T, &db) - wd;
    long double best = fabsl(ga) < fabsl(gb) ? a : b;
    int i, side = 0;
    /* d omega/du carries a factor e^{-u}: without it the derivative is tame for regula falsi */
    da *= expl(a);
    db *= expl(b);
    if ((da < 0.0L) == (db < 0.0L)) return best;
    for (i = 0; i < 100; i++) {
        long double c = (a * db - b * da) / (db - da), dc;
        tb_end_velocity(c, D0, w0, T, &dc);
        dc *= expl(c);
        if (dc == 0.0L || fabsl(b - a) <= 1e-15L * (1.0L + fabsl(c))) { a = b = c; break; }
        if ((dc < 0.0L) == (db < 0.0L)) { b = c; db = dc; if (side == -1) da *= 0.5L; side = -1; }
        else { a = c; da = dc; if (side == 1) db *= 0.5L; side = 1; }
    }
    {
        long double c = 0.5L * (a + b), gc = tb_end_velocity(c, D0, w0, T, 0) - wd;
        return fabsl(gc) < fabsl(tb_end_velocity(best, D0, w0, T, 0) - wd) ? c : best;
    }
}

#define TB_SCAN 24
#define TB_BRANCH_TIE 1e-9L /* relative: far above the planner's rounding (~1e-15), far below any plan's distance from the branch point */

/* Plan from (theta0, omega0) at t0 to (theta_d, omega_d) at td.  Returns 0, or -1 if td <= t0
 * or an input is not finite (the caller reports it). */
static int tb_plan(Plan *pl, double t0, double theta0, double omega0, double td, double theta_d, double omega_d,
                   const PlanLimits *lim) {
    long double T = (long double)td - (long double)t0, D0 = (long double)theta0 - theta_d, w0 = omega0, wd = omega_d;
    long double u_min, u_max, grid[TB_SCAN + 1], g[TB_SCAN + 1], u = 0.0L, e, q, dq, C, x0, f;
    int n = 0, i, found = -1;
    if (!(T > 0.0L) || !isfinite(theta0) || !isfinite(omega0) || !isfinite(theta_d) || !isfinite(omega_d)) return -1;
    pl->t0 = t0; pl->td = td; pl->theta0 = theta0; pl->omega0 = omega0; pl->theta_d = theta_d; pl->omega_d = omega_d;
    pl->iterations = 0;
    pl->reachable = 1;
    u_min = lim->growth_bound > 1.0 ? -logl(lim->growth_bound) : 0.0L;
    u_max = lim->lambda_max * T;
    if (u_max < 1e-6L) u_max = 1e-6L;
    {
        /* Already at the target and at rest, to go to rest: every u fits; take the resting stiffness. */
        long double scale = 1e-14L * (1.0L + fabsl(theta_d));
        if (fabsl(D0) <= scale && fabsl(T * w0) <= scale && fabsl(T * wd) <= scale) {
            u = lim->lambda_rest * T;
            if (u > u_max) u = u_max;
            found = 1;
        }
    }
    if (found < 0) {
        /* Scan: geometric in u > 0 from 1e-6 to u_max (softest first), then the negative side
         * toward u_min.  A sign change brackets a root. */
        for (i = 0; i < TB_SCAN / 2 + 1; i++) grid[n++] = 1e-6L * powl(u_max / 1e-6L, (long double)i / (TB_SCAN / 2));
        for (i = 0; i < TB_SCAN / 2 && u_min < 0.0L; i++) grid[n++] = -1e-6L * powl(-u_min / 1e-6L, (long double)i / (TB_SCAN / 2 - 1));
        for (i = 0; i < n; i++) g[i] = tb_end_velocity(grid[i], D0, w0, T, 0) - wd;
        for (i = 0; i + 1 < TB_SCAN / 2 + 1 && found < 0; i++) /* positive damping first */
            if (g[i] == 0.0L) { u = grid[i]; found = 1; }
            else if ((g[i] < 0.0L) != (g[i + 1] < 0.0L)) { u = tb_rtsafe(grid[i], grid[i + 1], D0, w0, T, wd, &pl->iterations); found = 1; }
        /* across u = 0: omega* itself */
        if (found < 0 && n > TB_SCAN / 2 + 1 && (g[0] < 0.0L) != (g[TB_SCAN / 2 + 1] < 0.0L)) {
            u = tb_rtsafe(grid[TB_SCAN / 2 + 1], grid[0], D0, w0, T, wd, &pl->iterations);
            found = 1;
        }
        for (i = TB_SCAN / 2 + 1; i + 1 < n && found < 0; i++) /* then bounded negative damping, least growth first */
            if ((g[i] < 0.0L) != (g[i + 1] < 0.0L)) { u = tb_rtsafe(grid[i + 1], grid[i], D0, w0, T, wd, &pl->iterations); found = 1; }
        if (found < 0) {
            /* Unreachable: the allowed trajectory whose end velocity is closest. */
            int best = 0;
            for (i = 1; i < n; i++) if (fabsl(g[i]) < fabsl(g[best])) best = i;
            {
                long double a = grid[best], b = grid[best];
                for (i = 0; i < n; i++) { /* neighbours in u */
                    if (grid[i] < grid[best] && (a == grid[best] || grid[i] > a)) a = grid[i];
                    if (grid[i] > grid[best] && (b == grid[best] || grid[i] < b)) b = grid[i];
                }
                u = tb_closest(a, b, D0, w0, T, wd);
            }
            pl->reachable = 0;
        }
    }
    if (u == 0.0L) u = 1e-300L; /* the constant-acceleration limit itself: keep lambda finite and nonzero */
    e = expl(-u);
    tb_q(u, &q, &dq);
    C = T * w0 + D0;
    pl->u = (double)u;
    pl->lambda = (double)(u / T);
    pl->kappa = (double)(e * (C + D0 * u) / (q * T * T));
    pl->rs = (double)((D0 + T * w0 * e) / q);
    pl->omega_end = (double)tb_end_velocity(u, D0, w0, T, 0);
    f = e * (C + D0 * u) / (q * u * u);
    pl->f = isfinite((double)f) ? (double)f : copysign(DBL_MAX, (double)f);
    x0 = D0 + f;
    /* At the branch point (u + T omega0 / x0 = 0, xi = -1) W0 and W-1 coincide, and the closest plan
     * to an unreachable velocity lies exactly there (d omega(td)/du = 0).  A plain sign test would
     * report its last bits, which differ between CPUs and libms; within TB_BRANCH_TIE of the
     * branch point the branch is 0 by convention. */
    pl->branch = (u + T * w0 / x0 > TB_BRANCH_TIE * (1.0L + fabsl(u))) ? -1 : 0;
    {
        /* eq. (3): gamma = -(2 m / (td x0)) (td omega0 + x0 (1 + W(-(f / x0) e^{-1 - td omega0 / x0}))) */
        long double arg = -(f / x0) * expl(-1.0L - T * w0 / x0);
        double w = tb_lambert_w(pl->branch, (double)arg);
        pl->gamma_eq3_per_m = (double)(-(2.0L / (T * x0)) * (T * w0 + x0 * (1.0L + w)));
    }
    return 0;
}

/* The planned state at absolute time t (t0 <= t <= td):
 * theta = theta0 + tau omega0 e^{-lambda tau} - R S (tau/T)^2 Q(lambda tau), omega its derivative. */
static void tb_plan_state(const Plan *pl, double t, double *theta, double *omega) {
    long double tau = (long double)t - pl->t0, T = (long double)pl->td - pl->t0, lam = pl->lambda;
    long double v = lam * tau, e = expl(-v), q, dq, a = tau / T;
    tb_q(v, &q, &dq);
    *theta = (double)(pl->theta0 + tau * pl->omega0 * e - pl->rs * a * a * q);
    *omega = (double)(pl->omega0 * e * (1.0L - v) - pl->rs * (2.0L * tau / (T * T) * q + a * a * lam * dq));
}

#endif
