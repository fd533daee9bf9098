/* The analytic PD about a moving setpoint: the plan (analytic_pd_ramp).
 *
 * Seed 000's controller is tau = k (s - theta) - gamma omega with gamma^2 = 4 k m and a fixed
 * setpoint s: two unknowns (lambda = gamma / (2m) and s) for the two end conditions theta(td) =
 * theta_d, omega(td) = omega_d, so the stiffness is whatever those conditions leave, and after a
 * late push there may be none within the bound.  Here the setpoint moves at a constant rate b,
 * r(t) = a + b (t - t0), and the PD also damps the velocity relative to it:
 *     tau / m = lambda^2 (r - theta) + 2 lambda (b - omega),
 * still critically damped (gamma^2 = 4 k m, k = m lambda^2), its stiffness chosen (lambda is a
 * parameter), and (a, b) solve the end conditions, a linear system: every target is reachable
 * from every state.  The seed's plan is the member b = 0 with lambda solved for.
 *
 * Since r'' = 0, the acceleration y = theta'' obeys y'' + 2 lambda y' + lambda^2 y = 0:
 *     y(s) = (alpha0 + (j0 + lambda alpha0) s) e^{-lambda s},   s = t - t0,
 * and a plan is written by its initial acceleration alpha0 and jerk j0 (not a and b, which grow
 * like 1/lambda^3 as lambda -> 0, where the plan tends to the cubic Hermite segment between the
 * two states: the integrals below are then s, s^2/2, s^2/2, s^3/6).  With
 *     G1(s) = int_0^s (1 + lambda x) e^{-lambda x} dx,  G2(s) = int_0^s x e^{-lambda x} dx,
 *     H_i(s) = int_0^s (s - x) g_i(x) dx,
 * omega(s) = omega0 + alpha0 G1 + j0 G2 and theta(s) = theta0 + omega0 s + alpha0 H1 + j0 H2;
 * the end conditions are the 2 x 2 system [G1 G2; H1 H2](T) [alpha0; j0] = [omega_d - omega0;
 * theta_d - theta0 - omega0 T], whose determinant is -T^4/12 at lambda = 0 and never 0 for T > 0.
 * They are moments m_n(u) = int_0^1 x^n e^{-u x} dx of u = lambda s, by series for u < 1 (where
 * the closed forms cancel), computed in long double. */
#include <math.h>
#include "ramp.h"

/* m_0, m_1, m_2 of u >= 0 */
static void rp_moments(long double u, long double m[3]) {
    int n, k;
    if (u < 1.0L) {
        for (n = 0; n < 3; n++) {
            long double s = 0.0L, term = 1.0L; /* (-u)^k / k! */
            for (k = 0; k < 30; k++) {
                s += term / (long double)(n + k + 1);
                term *= -u / (long double)(k + 1);
            }
            m[n] = s;
        }
        return;
    }
    {
        const long double e = expl(-u);
        m[0] = (1.0L - e) / u;
        m[1] = (1.0L - (1.0L + u) * e) / (u * u);
        m[2] = (2.0L - (2.0L + 2.0L * u + u * u) * e) / (u * u * u);
    }
}

/* G1, G2, H1, H2 at s >= 0 for lambda >= 0 */
static void rp_integrals(long double lambda, long double s, long double out[4]) {
    long double m[3];
    const long double u = lambda * s;
    rp_moments(u, m);
    out[0] = s * (m[0] + u * m[1]);
    out[1] = s * s * m[1];
    out[2] = s * s * (m[0] + (u - 1.0L) * m[1] - u * m[2]);
    out[3] = s * s * s * (m[1] - m[2]);
}

/* The plan from (theta0, omega0) at t0 to (theta_d, omega_d) at td > t0 with lambda >= 0:
 * 0, or -1 for inputs it cannot take (td <= t0, lambda < 0, non-finite). */
static int rp_plan(RampPlan *p, double t0, double theta0, double omega0, double td, double theta_d, double omega_d,
                   double lambda) {
    long double g[4], det, dw, dth, T;
    if (!(td > t0) || !(lambda >= 0.0) || !isfinite(t0) || !isfinite(td) || !isfinite(theta0) || !isfinite(omega0) ||
        !isfinite(theta_d) || !isfinite(omega_d) || !isfinite(lambda))
        return -1;
    T = (long double)td - (long double)t0;
    rp_integrals(lambda, T, g);
    det = g[0] * g[3] - g[1] * g[2];
    if (!(det != 0.0L) || !isfinite((double)det)) return -1;
    dw = (long double)omega_d - omega0;
    dth = (long double)theta_d - theta0 - (long double)omega0 * T;
    p->t0 = t0;
    p->td = td;
    p->theta0 = theta0;
    p->omega0 = omega0;
    p->theta_d = theta_d;
    p->omega_d = omega_d;
    p->lambda = lambda;
    p->alpha0 = (double)((dw * g[3] - g[1] * dth) / det);
    p->jerk0 = (double)((g[0] * dth - g[2] * dw) / det);
    return isfinite(p->alpha0) && isfinite(p->jerk0) ? 0 : -1;
}

/* The planned position and velocity at t (rad, rad/s). */
static void rp_state(const RampPlan *p, double t, double *theta, double *omega) {
    long double g[4];
    const long double s = (long double)t - p->t0;
    rp_integrals(p->lambda, s > 0.0L ? s : 0.0L, g);
    *theta = (double)(p->theta0 + p->omega0 * s + p->alpha0 * g[2] + p->jerk0 * g[3]);
    *omega = (double)(p->omega0 + p->alpha0 * g[0] + p->jerk0 * g[1]);
}

/* The planned acceleration at t (rad/s^2): the continuous law's along the plan. */
static double rp_accel(const RampPlan *p, double t) {
    const double s = t - p->t0;
    return (p->alpha0 + (p->jerk0 + p->lambda * p->alpha0) * s) * exp(-p->lambda * s);
}

/* The PD's setpoint r(t) (rad) and its rate b (rad/s); 0 and 0 for lambda = 0 (a plan of no
 * stiffness has no setpoint: its torque is all feed-forward). */
static void rp_setpoint(const RampPlan *p, double t, double *r, double *b) {
    const long double l = p->lambda, s = (long double)t - p->t0;
    long double e0, de0;
    if (!(l > 0.0L)) {
        *r = *b = 0.0;
        return;
    }
    /* the planned error e = theta - r at t0: y(0) = -l^2 e0 - 2 l e0', y'(0) = -l^2 e0' - 2 l y(0) */
    de0 = -((long double)p->jerk0 + 2.0L * l * p->alpha0) / (l * l);
    e0 = (3.0L * l * p->alpha0 + 2.0L * p->jerk0) / (l * l * l);
    *b = (double)((long double)p->omega0 - de0);
    *r = (double)((long double)p->theta0 - e0 + ((long double)p->omega0 - de0) * s);
}
