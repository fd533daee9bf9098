"""The plant component: a Pinocchio model stepped with semi-implicit Euler.

Inputs ``tau`` (nv, N m).  Outputs ``q`` (nq, rad), ``v`` (nv, rad/s), ``tau_applied``
(nv, N m): the torque applied over the step that just ended, impulses included, and ``m`` (nv,
kg m^2): the diagonal of the joint-space inertia matrix M(q), armature included, the moment a
per-joint controller sees (seed 000 III-B); computed only while ``track_inertia`` is set (the
runner sets it when something is wired to it), since crba costs a microsecond a step, and
never again after bind for a one-joint model, whose M does not depend on q (the subtree turns
with the joint: its inertia about the axis stays what it is).
External torques (impulses) added with ``add_external_torque`` act for exactly one step.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from . import Component, Port


class PlantComponent(Component):
    def __init__(self, name: str, model: pin.Model, q0, v0) -> None:
        super().__init__(name)
        self.model = model
        self.data = model.createData()
        self.q = np.array(q0, dtype=float).reshape(model.nq)
        self.v = np.array(v0, dtype=float).reshape(model.nv)
        self.initial_q, self.initial_v = self.q.copy(), self.v.copy()
        self._external = np.zeros(model.nv)
        self._has_external = False
        self.inputs = (Port("tau", model.nv, "N m"),)
        self.outputs = (
            Port("q", model.nq, "rad"),
            Port("v", model.nv, "rad/s"),
            Port("tau_applied", model.nv, "N m"),
            Port("m", model.nv, "kg m^2"),
        )
        self.track_inertia = False
        self._inertia_varies = model.nv > 1

    def change_interval_ns(self, port_name: str) -> int | None:
        """M(q) of a single joint does not depend on q: ``m`` never changes then."""
        return 0 if port_name == "m" and not self._inertia_varies else None

    def bind(self, inputs: np.ndarray, outputs: np.ndarray) -> None:
        super().bind(inputs, outputs)
        nq, nv = self.model.nq, self.model.nv
        # The state lives in the output buffer itself: no copy after each step.
        self._out_q = outputs[:nq]
        self._out_v = outputs[nq : nq + nv]
        self._out_tau = outputs[nq + nv : nq + 2 * nv]
        self._out_m = outputs[nq + 2 * nv :]
        self._out_q[:] = self.q
        self._out_v[:] = self.v
        self._out_tau[:] = 0.0
        self._update_inertia()
        self.q, self.v = self._out_q, self._out_v
        # Semi-implicit Euler as one matrix product: [v'; v' h] = E(h) [v; a] with
        # E = [[I, h I], [h I, h^2 I]].  On short vectors one BLAS call is cheaper than the
        # three numpy ufuncs it replaces (measured: 6.0 against 8.4 us a step for one joint).
        self._va = np.zeros(2 * nv)
        self._va_v, self._va_a = self._va[:nv], self._va[nv:]
        self._next = np.zeros(2 * nv)
        self._next_v, self._next_dq = self._next[:nv], self._next[nv:]
        self._euler_h_ns: int | None = None

    def _update_inertia(self) -> None:
        self._out_m[:] = pin.crba(self.model, self.data, self._out_q).diagonal()

    def add_external_torque(self, joint_index: int, torque: float) -> None:
        """Add torque (N m) on velocity index joint_index for the next step only."""
        self._external[joint_index] += torque
        self._has_external = True

    def _euler_matrix(self, h_ns: int) -> np.ndarray:
        nv, h = self.model.nv, h_ns * 1e-9
        eye = np.eye(nv)
        self._euler = np.block([[eye, h * eye], [h * eye, h * h * eye]])
        self._euler_h_ns = h_ns
        return self._euler

    def step(self, t_ns: int, h_ns: int) -> None:
        tau, v = self._out_tau, self._out_v
        tau[:] = self.input_buffer  # slice assignment: cheaper than copyto on short vectors
        if self._has_external:
            tau += self._external
            self._external[:] = 0.0
            self._has_external = False
        euler = self._euler if h_ns == self._euler_h_ns else self._euler_matrix(h_ns)
        self._va_v[:] = v
        self._va_a[:] = pin.aba(self.model, self.data, self._out_q, v, tau)  # rad/s^2
        np.dot(euler, self._va, out=self._next)
        v[:] = self._next_v
        self._out_q[:] = pin.integrate(self.model, self._out_q, self._next_dq)
        if self.track_inertia and self._inertia_varies:
            self._update_inertia()

    def info(self) -> dict:
        return {**super().info(), "model": self.model.name, "nq": self.model.nq, "nv": self.model.nv}
