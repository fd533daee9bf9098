/* The real branches W0 and W-1 of the Lambert W function (x = W e^W), own implementation.
 *
 * Double in, double out, computed in long double (80-bit on x86): about 1 ulp over the whole
 * domain.  Near the branch point x = -1/e the offset x + 1/e is formed exactly (1/e as a sum of
 * two doubles, and x + hi is exact), then W = sum mu_k p^k with p = +-sqrt(2 e (x + 1/e))
 * (Corless et al. 1996, eq. 4.22); elsewhere Halley's iteration from the usual asymptotic starts.
 * Inputs below -1/e by at most 4e-17 (rounding of -1/e itself: the double nearest -1/e lies
 * just below it) count as the branch point and give -1; further below, or NaN: NaN. */
#ifndef TB_LAMBERTW_C
#define TB_LAMBERTW_C
#include <float.h>
#include <math.h>

static const long double TB_E = 2.718281828459045235360287471352662497757L;
static const double TB_INV_E_HI = 0.36787944117144233;     /* double nearest 1/e */
static const double TB_INV_E_LO = -1.2428753672788363e-17; /* 1/e - TB_INV_E_HI */

/* Series coefficients of W about the branch point in p = sqrt(2 (e x + 1)). */
static const long double TB_MU[14] = {
    -1.0L, 1.0L, -0.3333333333333333333333333L, 0.1527777777777777777777778L,
    -0.07962962962962962962962963L, 0.04450231481481481481481481L, -0.02598471487360376249265138L,
    0.01563563253233392122281011L, -0.009616892024299431706839114L, 0.006014543252956117860953252L,
    -0.003811298034891999226704302L, 0.002440877991143982665896859L, -0.00157693034468678425392341L,
    0.001026263320507607154437548L};

static long double tb_branch_series(long double p, int terms) {
    long double s = 0.0L;
    int k;
    for (k = terms - 1; k >= 0; k--) s = s * p + TB_MU[k];
    return s;
}

static long double tb_halley(long double w, long double x) {
    int i;
    for (i = 0; i < 40; i++) {
        long double ew = expl(w), f = w * ew - x, wp1 = w + 1.0L;
        long double d;
        if (f == 0.0L || wp1 == 0.0L) break;
        d = f / (ew * wp1 - (w + 2.0L) * f / (2.0L * wp1));
        w -= d;
        if (fabsl(d) <= 8.0L * LDBL_EPSILON * fabsl(w)) break;
    }
    return w;
}

/* branch 0 or -1; returns NaN outside the real domain of that branch */
static double tb_lambert_w(int branch, double x) {
    long double off, p, w;
    if (isnan(x)) return x;
    off = ((long double)x + TB_INV_E_HI) + TB_INV_E_LO; /* x + 1/e */
    if (off < 0.0L) return off > -4e-17L ? -1.0 : NAN;
    if (branch == 0) {
        if (x == 0.0) return 0.0;
        if (isinf(x)) return x;
        p = sqrtl(2.0L * TB_E * off);
        if (p < 3e-3L) return (double)tb_branch_series(p, 14);
        if (off < 0.1L) w = tb_branch_series(p, 8);
        else if (x < 3.0) {
            long double l = log1pl((long double)x);
            w = l * (1.0L - log1pl(l) / (2.0L + l));
        } else {
            long double l1 = logl((long double)x), l2 = logl(l1);
            w = l1 - l2 + l2 / l1;
        }
        return (double)tb_halley(w, x);
    }
    if (branch != -1 || x >= 0.0) return x == 0.0 && branch == -1 ? -INFINITY : NAN;
    p = -sqrtl(2.0L * TB_E * off);
    if (p > -3e-3L) return (double)tb_branch_series(p, 14);
    if (x < -0.25) w = tb_branch_series(p, 8);
    else {
        long double l1 = logl(-(long double)x), l2 = logl(-l1);
        w = l1 - l2 + l2 / l1;
    }
    return (double)tb_halley(w, x);
}
#endif
