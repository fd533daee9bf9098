"""Gravity compensation: the plant model's gravity load g(q) as a feed-forward torque.

Input ``q`` (nq, rad); output ``tau_ff`` (nv, N m) = g(q), the torque that holds the arm at rest
(Pinocchio's generalized gravity on its own Data).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from . import Component, Port


class GravityCompensation(Component):
    def __init__(self, name: str, model: pin.Model, scale: float = 1.0) -> None:
        super().__init__(name)
        self.model = model
        self.data = model.createData()
        self.scale = float(scale)  # 1: the model's full load; below 1: a deliberately wrong model
        self.inputs = (Port("q", model.nq, "rad"),)
        self.outputs = (Port("tau_ff", model.nv, "N m"),)

    def _update(self) -> None:
        g = pin.computeGeneralizedGravity(self.model, self.data, self.input_buffer)
        if self.scale == 1.0:
            self.output_buffer[:] = g
        else:
            np.multiply(g, self.scale, out=self.output_buffer)

    def initialize(self, t0_ns: int) -> None:
        self._update()

    def step(self, t_ns: int, h_ns: int) -> None:
        self._update()

    def info(self) -> dict:
        return {**super().info(), "model": self.model.name, "scale": self.scale}
