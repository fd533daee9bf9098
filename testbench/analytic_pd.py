"""Python reference of the analytic critically damped PD planner of seed 000.

The same mathematics as ``fmus/analytic_pd/planner.c`` in numpy floats, with
``scipy.special.lambertw`` for eq. (3), written independently of the C code so that each checks
the other (tests/test_analytic_pd.py).  Also the seed's own formulas (eqs. 3, 8, 9, 10) as
written, for the tests that check them.

Notation (see planner.c): T = td - t0, D0 = theta0 - theta_d, u = lambda T, lambda = gamma/(2m);
the setpoint is theta_d - f (eq. 6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import lambertw

SCAN = 24  # scan points, as planner.c
BRANCH_TIE = 1e-9  # as planner.c: within it of the branch point the branch is reported as 0


def q_series(u: float) -> tuple[float, float]:
    """Q(u) = (1 - (1 + u) e^{-u}) / u^2 and Q'(u), accurate near u = 0."""
    if abs(u) < 1.0:
        # term = (-1)^n u^(n-2) / n!, dterm = (-1)^n u^(n-3) / n!
        s, ds, term, dterm = 0.0, 0.0, 0.5, -1.0 / 6.0
        for n in range(2, 26):
            s += (n - 1) * term
            term *= -u / (n + 1)
        for n in range(3, 27):
            ds += (n - 1) * (n - 2) * dterm
            dterm *= -u / (n + 1)
        return s, ds
    e = math.exp(-u)
    p = 1.0 - (1.0 + u) * e
    return p / u**2, (u * u * e - 2.0 * p) / u**3


def end_velocity(u: float, D0: float, w0: float, T: float) -> tuple[float, float]:
    """omega(td; u) and d omega(td)/du."""
    q, dq = q_series(u)
    e = math.exp(-u)
    r, dr = 1.0 / q, -dq / q**2
    s, ds = D0 + T * w0 * e, -T * w0 * e
    w = e * (w0 * (1.0 - u) - r * s / T)
    return w, -w + e * (-w0 - (dr * s + r * ds) / T)


def critical_velocity(theta0: float, omega0: float, theta_d: float, T: float) -> float:
    """eq. (10): the end velocity of the u -> 0 (f -> infinity) limit."""
    return 2.0 * (theta_d - theta0) / T - omega0


@dataclass
class Plan:
    t0: float
    td: float
    theta0: float
    omega0: float
    theta_d: float
    omega_d: float
    u: float
    lam: float  # 1/s
    kappa: float  # rad/s^2
    f: float  # rad
    rs: float
    omega_end: float
    gamma_eq3_per_m: float
    branch: int
    reachable: bool

    def gamma(self, m: float) -> float:
        return 2.0 * m * self.lam

    def k(self, m: float) -> float:
        return m * self.lam**2

    def state(self, t: float) -> tuple[float, float]:
        """Planned (theta, omega) at absolute time t."""
        tau, T = t - self.t0, self.td - self.t0
        v = self.lam * tau
        q, dq = q_series(v)
        e, a = math.exp(-v), tau / T
        theta = self.theta0 + tau * self.omega0 * e - self.rs * a * a * q
        omega = self.omega0 * e * (1.0 - v) - self.rs * (2.0 * tau / T**2 * q + a * a * self.lam * dq)
        return theta, omega

    def accel(self, theta: float, omega: float) -> float:
        """PD torque per unit inertia at (theta, omega), rad/s^2."""
        return -(self.lam**2 * (theta - self.theta_d) + self.kappa + 2.0 * self.lam * omega)


def _newton_bracketed(a: float, b: float, D0: float, w0: float, T: float, wd: float) -> float:
    """Safeguarded Newton on g(u) = omega(td; u) - omega_d, g(a) and g(b) of opposite signs."""
    ga = end_velocity(a, D0, w0, T)[0] - wd
    lo, hi = (a, b) if ga < 0 else (b, a)
    u = 0.5 * (a + b)
    for _ in range(100):
        g, dg = end_velocity(u, D0, w0, T)
        g -= wd
        if g == 0.0:
            break
        if g < 0:
            lo = u
        else:
            hi = u
        step = g / dg if dg != 0 else math.inf
        nxt = u - step
        if not (min(lo, hi) < nxt < max(lo, hi)):
            nxt = 0.5 * (lo + hi)
        if abs(nxt - u) <= 4e-16 * (1.0 + abs(u)):
            u = nxt
            break
        u = nxt
    return u


def _closest(a: float, b: float, D0: float, w0: float, T: float, wd: float) -> float:
    """The u in [a, b] whose end velocity is closest to omega_d: an interior extremum of omega(td; u)
    (a root of its derivative) if there is one, else the better end."""
    from scipy.optimize import brentq

    def g(u):
        return abs(end_velocity(u, D0, w0, T)[0] - wd)

    best = a if g(a) < g(b) else b
    da, db = end_velocity(a, D0, w0, T)[1], end_velocity(b, D0, w0, T)[1]
    if (da < 0) == (db < 0):
        return best
    c = brentq(lambda u: end_velocity(u, D0, w0, T)[1], a, b, xtol=1e-15, rtol=1e-15)
    return c if g(c) < g(best) else best


def plan(
    t0: float,
    theta0: float,
    omega0: float,
    td: float,
    theta_d: float,
    omega_d: float,
    growth_bound: float = 2.0,
    lambda_max: float = 150.0,
    lambda_rest: float = 10.0,
) -> Plan:
    """The planner's choice: the softest positive-damping trajectory meeting omega_d, else the one
    with least bounded growth, else (unreachable) the allowed one whose end velocity is closest."""
    T = td - t0
    if not T > 0:
        raise ValueError(f"target time {td} s is not after the current time {t0} s")
    D0, w0, wd = theta0 - theta_d, omega0, omega_d
    u_min = -math.log(growth_bound) if growth_bound > 1 else 0.0
    u_max = max(lambda_max * T, 1e-6)
    reachable = True
    scale = 1e-14 * (1 + abs(theta_d))
    if abs(D0) <= scale and abs(T * w0) <= scale and abs(T * wd) <= scale:
        u = min(lambda_rest * T, u_max)
    else:
        pos = [1e-6 * (u_max / 1e-6) ** (i / (SCAN // 2)) for i in range(SCAN // 2 + 1)]
        neg = [-1e-6 * (-u_min / 1e-6) ** (i / (SCAN // 2 - 1)) for i in range(SCAN // 2)] if u_min < 0 else []
        gp = [end_velocity(x, D0, w0, T)[0] - wd for x in pos]
        gn = [end_velocity(x, D0, w0, T)[0] - wd for x in neg]
        u = None
        for i in range(len(pos) - 1):
            if gp[i] == 0:
                u = pos[i]
                break
            if (gp[i] < 0) != (gp[i + 1] < 0):
                u = _newton_bracketed(pos[i], pos[i + 1], D0, w0, T, wd)
                break
        if u is None and neg and (gp[0] < 0) != (gn[0] < 0):
            u = _newton_bracketed(neg[0], pos[0], D0, w0, T, wd)
        if u is None:
            for i in range(len(neg) - 1):
                if (gn[i] < 0) != (gn[i + 1] < 0):
                    u = _newton_bracketed(neg[i + 1], neg[i], D0, w0, T, wd)
                    break
        if u is None:
            grid = sorted(zip(pos + neg, gp + gn, strict=True))
            best = min(range(len(grid)), key=lambda i: abs(grid[i][1]))
            a = grid[max(best - 1, 0)][0]
            b = grid[min(best + 1, len(grid) - 1)][0]
            u = _closest(a, b, D0, w0, T, wd)
            reachable = False
    assert u is not None  # (every branch above found one)
    if u == 0.0:
        u = 1e-300
    e = math.exp(-u)
    q, _ = q_series(u)
    C = T * w0 + D0
    f = e * (C + D0 * u) / (q * u * u)
    x0 = D0 + f
    branch = -1 if u + T * w0 / x0 > BRANCH_TIE * (1.0 + abs(u)) else 0  # 0 at the branch point (W0 = W-1 = -1)
    return Plan(
        t0=t0,
        td=td,
        theta0=theta0,
        omega0=omega0,
        theta_d=theta_d,
        omega_d=omega_d,
        u=u,
        lam=u / T,
        kappa=e * (C + D0 * u) / (q * T * T),
        f=f,
        rs=(D0 + T * w0 * e) / q,
        omega_end=end_velocity(u, D0, w0, T)[0],
        gamma_eq3_per_m=gamma_eq3(theta0 - theta_d + f, f, omega0, T, branch) / 1.0,
        branch=branch,
        reachable=reachable,
    )


# -- the seed's formulas as written ---------------------------------------------------------
def gamma_eq3(theta0_hat: float, theta_d_hat: float, omega0: float, td: float, branch: int, m: float = 1.0) -> float:
    """eq. (3) with the f-adjusted values of eq. (6): gamma = -(2m/(td th0)) (td w0 + th0 (1 + W(...)))."""
    try:
        arg = -(theta_d_hat / theta0_hat) * math.exp(-1.0 - td * omega0 / theta0_hat)
    except (OverflowError, ZeroDivisionError):
        return math.nan
    if abs(arg + math.exp(-1.0)) < 1e-13:
        # within the rounding of arg (a few ulps of exp and the divisions) of the branch point: W = -1
        return -(2.0 * m / (td * theta0_hat)) * td * omega0
    w = lambertw(arg, branch)
    if abs(w.imag) > 1e-12 * max(1.0, abs(w.real)):
        return math.nan
    return -(2.0 * m / (td * theta0_hat)) * (td * omega0 + theta0_hat * (1.0 + w.real))


def velocity_eq8(theta0: float, omega0: float, theta_d: float, td: float, f: float, branch: int, t: float) -> float:
    """eq. (8): d theta(f, t)/dt (time relative to the plan start)."""
    th0 = theta0 - theta_d + f
    xi = lambertw(-(f / th0) * math.exp(-1.0 - td * omega0 / th0), branch).real
    A = 1.0 + xi
    B = td * omega0 + th0 * A
    C = t * (td * omega0 + th0) - td**2 * omega0
    return -(1.0 / td**2) * (C + (th0 + B) * t * xi) * math.exp(B * t / (td * th0))


def velocity_derivative_eq9(
    theta0: float, omega0: float, theta_d: float, td: float, f: float, branch: int, t: float
) -> float:
    """eq. (9): d^2 theta / (dt df)."""
    th0 = theta0 - theta_d + f
    xi = lambertw(-(f / th0) * math.exp(-1.0 - td * omega0 / th0), branch).real
    A = 1.0 + xi
    B = td * omega0 + th0 * A
    D = B * td**2 * omega0 + A * (A * th0 * (B * t + td * th0) - B**2 * t - td**2 * omega0 * th0)
    E = f * td * omega0 - f * th0 + th0**2
    F = td * (B - td * omega0) + A * (B * t + td * th0)
    return -((A * D * f + E * F * xi) / (A * f * th0**2 * td**3)) * t * math.exp(B * t / (td * th0))


def position_only_gamma(theta0: float, omega0: float, theta_d: float, td: float, m: float, branch: int = 0) -> float:
    """eq. (3) as written, without the f-adjustment: the setpoint is 0 and theta0, theta_d are
    measured from it (the trajectories of Fig. 1, theta(td) = theta_d whatever omega0)."""
    return gamma_eq3(theta0, theta_d, omega0, td, branch, m)


def simulate_pd(theta0: float, omega0: float, gamma_per_m: float, setpoint: float, times: np.ndarray) -> np.ndarray:
    """Closed-form critically damped PD motion (eq. 2) about setpoint, at times (relative)."""
    lam = gamma_per_m / 2.0
    x0 = theta0 - setpoint
    return setpoint + (x0 + times * (omega0 + lam * x0)) * np.exp(-lam * times)
