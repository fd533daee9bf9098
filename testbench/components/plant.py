"""The plant component: a Pinocchio model stepped with semi-implicit Euler.

Inputs ``tau`` (nv, N m).  Outputs ``q`` (nq, rad), ``v`` (nv, rad/s) and ``tau_applied``
(nv, N m): the torque applied over the step that just ended, impulses included.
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
        self._external = np.zeros(model.nv)
        self._has_external = False
        self.inputs = (Port("tau", model.nv, "N m"),)
        self.outputs = (
            Port("q", model.nq, "rad"),
            Port("v", model.nv, "rad/s"),
            Port("tau_applied", model.nv, "N m"),
        )

    def bind(self, inputs: np.ndarray, outputs: np.ndarray) -> None:
        super().bind(inputs, outputs)
        nq, nv = self.model.nq, self.model.nv
        self._out_q = outputs[:nq]
        self._out_v = outputs[nq : nq + nv]
        self._out_tau = outputs[nq + nv :]
        self._out_q[:] = self.q
        self._out_v[:] = self.v
        self._out_tau[:] = 0.0

    def add_external_torque(self, joint_index: int, torque: float) -> None:
        """Add torque (N m) on velocity index joint_index for the next step only."""
        self._external[joint_index] += torque
        self._has_external = True

    def step(self, t_ns: int, h_ns: int) -> None:
        model, data = self.model, self.data
        tau = self._out_tau
        np.copyto(tau, self.input_buffer)
        if self._has_external:
            tau += self._external
            self._external[:] = 0.0
            self._has_external = False
        dt = h_ns * 1e-9
        a = pin.aba(model, data, self.q, self.v, tau)
        self.v += a * dt
        self.q = pin.integrate(model, self.q, self.v * dt)
        self._out_q[:] = self.q
        self._out_v[:] = self.v

    def info(self) -> dict:
        return {**super().info(), "model": self.model.name, "nq": self.model.nq, "nv": self.model.nv}
