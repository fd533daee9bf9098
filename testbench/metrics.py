"""Target errors: the state at each target time against the target state.

``TargetMonitor`` is an observer that records one row per target as the run passes its time;
``target_errors`` computes the per-target and mean absolute errors from such rows (from a
monitor, or read back from a log's ``/targets`` topic).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class TargetRow:
    """One target reached: times in ns, states per joint (rad, rad/s)."""

    index: int
    t_ns: int
    q_target: list[float]
    v_target: list[float]
    q: list[float]
    v: list[float]


class TargetMonitor:
    """Observer: records the plant state at each target time."""

    def __init__(self, times_ns: list[int], q_target: np.ndarray, v_target: np.ndarray, plant_name: str = "plant"):
        self.times_ns = list(times_ns)
        self.q_target = np.asarray(q_target, dtype=float)
        self.v_target = np.asarray(v_target, dtype=float)
        self.plant_name = plant_name
        self.rows: list[TargetRow] = []

    def start(self, master) -> None:
        self.rows = []
        self._next = 0
        self._q = master.signal(f"{self.plant_name}.q")
        self._v = master.signal(f"{self.plant_name}.v")

    def sample(self, t_ns: int) -> None:
        while self._next < len(self.times_ns) and self.times_ns[self._next] <= t_ns:
            k = self._next
            if self.times_ns[k] == t_ns:
                self.rows.append(
                    TargetRow(k, t_ns, self.q_target[k].tolist(), self.v_target[k].tolist(), self._q.tolist(), self._v.tolist())
                )
            self._next += 1

    def event(self, t_ns: int, kind: str, detail: dict) -> None:
        pass

    def finish(self, status) -> None:
        pass


@dataclass
class TargetErrors:
    """Absolute errors per target (norm over joints: max abs) and their means over the scored rows."""

    rows: list[TargetRow]
    q_err: list[float]
    v_err: list[float]
    scored: list[bool]

    @property
    def mean_q(self) -> float:
        vals = [e for e, s in zip(self.q_err, self.scored) if s]
        return float(np.mean(vals)) if vals else float("nan")

    @property
    def mean_v(self) -> float:
        vals = [e for e, s in zip(self.v_err, self.scored) if s]
        return float(np.mean(vals)) if vals else float("nan")

    def as_dict(self) -> dict:
        return {
            "targets": [
                {
                    "index": r.index,
                    "t": r.t_ns * 1e-9,
                    "q_target": r.q_target,
                    "v_target": r.v_target,
                    "q": r.q,
                    "v": r.v,
                    "q_error": qe,
                    "v_error": ve,
                    "scored": s,
                }
                for r, qe, ve, s in zip(self.rows, self.q_err, self.v_err, self.scored)
            ],
            "mean_q_error": _json_float(self.mean_q),
            "mean_v_error": _json_float(self.mean_v),
        }


def _json_float(x: float):
    return x if np.isfinite(x) else None


def target_errors(rows: list[TargetRow], initial_state: tuple | None = None) -> TargetErrors:
    """Per-target errors.  A first target equal to the initial state (q0, v0) is listed but not part
    of the means (seed 000 Table I starts so); every other target is scored."""
    q_err, v_err, scored = [], [], []
    for i, r in enumerate(rows):
        q_err.append(float(np.max(np.abs(np.subtract(r.q, r.q_target)))))
        v_err.append(float(np.max(np.abs(np.subtract(r.v, r.v_target)))))
        is_initial = (i == 0 and r.index == 0 and initial_state is not None
                      and np.array_equal(r.q_target, initial_state[0]) and np.array_equal(r.v_target, initial_state[1]))
        scored.append(not is_initial)
    return TargetErrors(rows, q_err, v_err, scored)
