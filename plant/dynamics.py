"""Time stepping of a Pinocchio model: free functions ``(model, data, ...)``."""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def step_semi_implicit_euler(
    model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray, tau: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """One semi-implicit (symplectic) Euler step: a = aba(q, v, tau); v += a dt; q = q (+) v dt.

    q: configuration (nq), rad; v: velocity (nv), rad/s; tau: joint torque (nv), N m; dt: s.
    Returns the new (q, v); the inputs are not modified.
    """
    a = pin.aba(model, data, q, v, tau)
    v_next = v + a * dt
    return pin.integrate(model, q, v_next * dt), v_next
