"""The target source: publishes the active target state of a scenario's target series.

Outputs ``q_target`` (n, rad), ``v_target`` (n, rad/s) and ``t_target`` (1, s, absolute).  During
``[t, t+h)`` the active target is the first with target time > t: at a target's own time the
state is recorded against it and the controller already heads for the next one.  After the
last target it stays active.
"""

from __future__ import annotations

import itertools

import numpy as np

from . import Component, Port


class TargetSource(Component):
    def __init__(self, name: str, times_ns: list[int], q: np.ndarray, v: np.ndarray) -> None:
        super().__init__(name)
        if not times_ns:
            raise ValueError("a target source needs at least one target")
        self.times_ns = list(times_ns)
        self.q = np.asarray(q, dtype=float)
        self.v = np.asarray(v, dtype=float)
        n = self.q.shape[1]
        self.outputs = (Port("q_target", n, "rad"), Port("v_target", n, "rad/s"), Port("t_target", 1, "s"))
        self._index = -1

    def bind(self, inputs: np.ndarray, outputs: np.ndarray) -> None:
        super().bind(inputs, outputs)
        self._set(0)

    def _set(self, k: int) -> None:
        n = self.q.shape[1]
        out = self.output_buffer
        out[:n] = self.q[k]
        out[n : 2 * n] = self.v[k]
        out[2 * n] = self.times_ns[k] * 1e-9
        self._index = k

    def initialize(self, t0_ns: int) -> None:
        self._advance(t0_ns)

    def _advance(self, t_ns: int) -> None:
        k = self._index
        last = len(self.times_ns) - 1
        while k < last and self.times_ns[k] <= t_ns:
            k += 1
        if k != self._index:
            self._set(k)

    def step(self, t_ns: int, h_ns: int) -> None:
        # Cheap on the hot path: one comparison unless a target time has passed.
        if self.times_ns[self._index] <= t_ns:
            self._advance(t_ns)

    def change_interval_ns(self, port_name: str) -> int | None:
        """Outputs change only at target times: the shortest spacing between them (from t = 0)."""
        times = [0, *self.times_ns]
        gaps = [b - a for a, b in itertools.pairwise(times) if b > a]
        return min(gaps) if gaps else 0
