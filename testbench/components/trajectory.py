"""Trajectory generators: desired joint states as functions of time.

``ExpSquareTrajectory``: seed 001 eq. (4.1), theta_d(t) = theta_f - (theta_f - theta_i) e^{-alpha t^2},
theta_d'(t) = 2 alpha t (theta_f - theta_i) e^{-alpha t^2}, t from the trajectory's start.
Outputs ``q_target`` (n, rad) and ``v_target`` (n, rad/s): during [t, t+h) the desired state at t.
"""

from __future__ import annotations

import math

import numpy as np

from ..speedups import speedups
from . import Component, Port

c_exp_square = speedups.exp_square if speedups is not None else None  # (the C path, chosen once)


def exp_square(t: float, q_initial: np.ndarray, q_final: np.ndarray, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """eq. (4.1) at time t (s): (theta_d, theta_d')."""
    decay = math.exp(-alpha * t * t)
    span = q_final - q_initial
    return q_final - span * decay, 2.0 * alpha * t * span * decay


class ExpSquareTrajectory(Component):
    def __init__(self, name: str, q_initial, q_final, alpha: float, t_start_ns: int = 0) -> None:
        super().__init__(name)
        self.q_initial = np.asarray(q_initial, dtype=float)
        self.q_final = np.asarray(q_final, dtype=float)
        self.alpha = float(alpha)  # 1/s^2
        self.t_start_ns = t_start_ns
        n = self.q_final.size
        self.outputs = (Port("q_target", n, "rad"), Port("v_target", n, "rad/s"))

    def bind(self, inputs: np.ndarray, outputs: np.ndarray) -> None:
        super().bind(inputs, outputs)
        self._final_a = np.ascontiguousarray(self.q_final, dtype=float)
        self._span_a = self._final_a - np.asarray(self.q_initial, dtype=float)
        self._final, self._span = self._final_a.tolist(), self._span_a.tolist()
        self._set(0)

    def _set(self, t_ns: int) -> None:
        t = max(0, t_ns - self.t_start_ns) * 1e-9
        if c_exp_square is not None:  # the same arithmetic in C
            c_exp_square(self.output_buffer, self._final_a, self._span_a, self.alpha, t)
            return
        self._set_python(t)

    def _set_python(self, t: float) -> None:
        """The C exp_square's twin (testbench/_speedups/monitors.c)."""
        # Python floats: for a handful of joints cheaper than numpy's per-call overhead.
        decay = math.exp(-self.alpha * t * t)
        rate = 2.0 * self.alpha * t * decay
        self.output_buffer[:] = [f - s * decay for f, s in zip(self._final, self._span, strict=True)] + [
            s * rate for s in self._span
        ]

    def initialize(self, t0_ns: int) -> None:
        self._set(t0_ns)

    def step(self, t_ns: int, h_ns: int) -> None:
        self._set(t_ns)

    def info(self) -> dict:
        return {
            **super().info(),
            "law": "exp_square (seed 001 eq. 4.1)",
            "alpha": self.alpha,
            "q_initial": self.q_initial.tolist(),
            "q_final": self.q_final.tolist(),
        }
