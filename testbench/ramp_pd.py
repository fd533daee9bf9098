"""Python reference of the analytic PD about a moving setpoint (``fmus/analytic_pd_ramp``).

The law is seed 000's critically damped PD with a setpoint that moves at a constant rate b,
r(t) = a + b (t - t0), its damping acting on the velocity relative to it:

    tau / m = lambda^2 (r - theta) + 2 lambda (b - omega)        (k = m lambda^2, gamma = 2 m lambda)

The error e = theta - r then moves as the seed's critically damped transient,
e(s) = (e0 + s (e0' + lambda e0)) e^{-lambda s}, and the two end conditions theta(td) = theta_d,
omega(td) = omega_d are linear in (e0, e0'), i.e. in the setpoint (a, b) = (theta0 - e0,
omega0 - e0'): every target is reachable with any lambda > 0.

Written independently of the C planner, in another parametrization, so that each checks the
other (tests/test_analytic_pd_ramp.py): the C code plans the initial acceleration and jerk through
moments in long double (well conditioned as lambda -> 0); this one solves for the setpoint in
numpy floats (its 2 x 2 determinant falls like u^4 / 12 with u = lambda T, so it is for
moderate u).  Times in s, angles in rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RampPlan:
    t0: float
    td: float
    theta0: float
    omega0: float
    theta_d: float
    omega_d: float
    lam: float  # 1/s
    e0: float  # rad: theta0 - r(t0)
    de0: float  # rad/s: omega0 - b

    @property
    def setpoint_rate(self) -> float:
        """b, rad/s."""
        return self.omega0 - self.de0

    def setpoint(self, t: float) -> float:
        """r(t), rad."""
        return self.theta0 - self.e0 + self.setpoint_rate * (t - self.t0)

    def state(self, t: float) -> tuple[float, float]:
        """The planned (theta, omega) at t."""
        s = t - self.t0
        c = self.de0 + self.lam * self.e0
        decay = math.exp(-self.lam * s)
        e = (self.e0 + s * c) * decay
        de = (self.de0 - self.lam * s * c) * decay
        return self.setpoint(t) + e, self.setpoint_rate + de

    def torque_per_m(self, t: float, theta: float, omega: float, h: float = 0.0) -> float:
        """tau / m at the measured (theta, omega): the law itself (h = 0), or its average over a
        held step [t, t + h) along its own motion (the FMU's sampled = 1)."""
        e, de = theta - self.setpoint(t), omega - self.setpoint_rate
        lam = self.lam
        if h <= 0.0:
            return -(lam * lam * e + 2.0 * lam * de)
        # the free critically damped motion of e from (e, de) over h: its velocity change / h
        c = de + lam * e
        de_h = (de - lam * h * c) * math.exp(-lam * h)
        return (de_h - de) / h


def plan(t0: float, theta0: float, omega0: float, td: float, theta_d: float, omega_d: float, lam: float) -> RampPlan:
    """The plan that meets (theta_d, omega_d) at td from (theta0, omega0) at t0, lam > 0."""
    if not (td > t0 and lam > 0.0):
        raise ValueError(f"need td > t0 and lambda > 0, got t0={t0}, td={td}, lambda={lam}")
    T = td - t0
    u = lam * T
    E = math.exp(-u)
    # theta(td) - r(td) = (e0 + T (e0' + lam e0)) E and omega(td) - b = (e0' - u (e0' + lam e0)) E,
    # with r(td) = theta0 - e0 + (omega0 - e0') T and b = omega0 - e0'
    A = np.array(
        [
            [-1.0 + E + u * E, -T + T * E],
            [-lam * u * E, -1.0 + E - u * E],
        ]
    )
    rhs = np.array([theta_d - theta0 - omega0 * T, omega_d - omega0])
    e0, de0 = np.linalg.solve(A, rhs)
    return RampPlan(t0, td, theta0, omega0, theta_d, omega_d, lam, float(e0), float(de0))


def hermite(t0: float, theta0: float, omega0: float, td: float, theta_d: float, omega_d: float, t: float):
    """The cubic Hermite segment between the two states at t: (theta, omega), the lambda -> 0 limit."""
    T = td - t0
    x = (t - t0) / T
    h00, h10, h01, h11 = 2 * x**3 - 3 * x**2 + 1, x**3 - 2 * x**2 + x, -2 * x**3 + 3 * x**2, x**3 - x**2
    d00, d10, d01, d11 = 6 * x**2 - 6 * x, 3 * x**2 - 4 * x + 1, -6 * x**2 + 6 * x, 3 * x**2 - 2 * x
    theta = h00 * theta0 + h10 * T * omega0 + h01 * theta_d + h11 * T * omega_d
    omega = (d00 * theta0 + d10 * T * omega0 + d01 * theta_d + d11 * T * omega_d) / T
    return theta, omega
