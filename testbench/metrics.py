"""Target errors: the state at each target time against the target state.

``TargetMonitor`` is an observer that records one row per target as the run passes its time;
``target_errors`` computes the per-target and mean absolute errors from such rows (from a
monitor, or read back from a log's ``/targets`` topic).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .speedups import speedups


@dataclass
class TargetRow:
    """One target reached: times in ns, states per joint (rad, rad/s)."""

    index: int
    t_ns: int
    q_target: list[float]
    v_target: list[float]
    q: list[float]
    v: list[float]

    @classmethod
    def logged(cls, t_ns: int, m: dict) -> TargetRow:
        """The row of a log's ``/targets`` message ``m`` at ``t_ns``: a state logged as null is NaN."""
        q, v = ([math.nan if x is None else x for x in m[key]] for key in ("q", "v"))
        return cls(m["index"], t_ns, m["q_target"], m["v_target"], q, v)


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
        self.initial: tuple[list[float], list[float]] | None = None  # (q, v) at the first sample: the run's start
        self._t0_ns, self._h_ns = master.t0_ns, master.h_ns

    def next_step(self, k: int) -> int:
        """The master step after which the next target time is reached (the loops sample it then
        only: testbench/loops.py)."""
        if self._next >= len(self.times_ns):
            return 1 << 62
        return max(k, -(-(self.times_ns[self._next] - self._t0_ns) // self._h_ns) - 1)

    def sample(self, t_ns: int) -> None:
        if self.initial is None:
            self.initial = (self._q.tolist(), self._v.tolist())
        while self._next < len(self.times_ns) and self.times_ns[self._next] <= t_ns:
            k = self._next
            if self.times_ns[k] == t_ns:
                self.rows.append(
                    TargetRow(
                        k,
                        t_ns,
                        self.q_target[k].tolist(),
                        self.v_target[k].tolist(),
                        self._q.tolist(),
                        self._v.tolist(),
                    )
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
        vals = [e for e, s in zip(self.q_err, self.scored, strict=True) if s]
        return float(np.mean(vals)) if vals else float("nan")

    @property
    def mean_v(self) -> float:
        vals = [e for e, s in zip(self.v_err, self.scored, strict=True) if s]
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
                for r, qe, ve, s in zip(self.rows, self.q_err, self.v_err, self.scored, strict=True)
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
        is_initial = (
            i == 0
            and r.index == 0
            and initial_state is not None
            and np.array_equal(r.q_target, initial_state[0])
            and np.array_equal(r.v_target, initial_state[1])
        )
        scored.append(not is_initial)
    return TargetErrors(rows, q_err, v_err, scored)


TRACKING_METRICS = ("max_tracking_error", "rms_tracking_error", "final_tracking_error", "settling_time")


class TrackingMonitor:
    """Observer: per joint, the tracking error e = q - q_target against a trajectory, in constant
    memory: max |e| (rad), RMS e over the run (rad), the final e (rad, signed) and the settling
    time (s: after it |e| stays within ``band``; 0 if it never left it, NaN if it never settled).

    band: rad per joint, default 2 % of the trajectory's move (the usual settling criterion), at
    least ``min_band``."""

    def __init__(
        self,
        plant: str = "plant",
        reference: str = "trajectory",
        band=None,
        fraction: float = 0.02,
        min_band: float = 1e-3,
    ) -> None:
        self.plant, self.reference = plant, reference
        self.band, self.fraction, self.min_band = band, fraction, min_band

    def start(self, master) -> None:
        self.q = master.signal(f"{self.plant}.q")
        self.q_ref = master.signal(f"{self.reference}.q_target")
        ref = master.by_name[self.reference]
        n = self.q.size
        if self.band is None:
            move = np.abs(np.asarray(ref.q_final, dtype=float) - np.asarray(ref.q_initial, dtype=float))
            self.band_rad = np.maximum(self.fraction * move, self.min_band)
        else:
            self.band_rad = np.broadcast_to(np.asarray(self.band, dtype=float), (n,)).copy()
        self.t0_ns, self.h_ns = master.t0_ns, master.h_ns
        self._max = np.zeros(n)
        self._sq = np.zeros(n)
        self._e = np.zeros(n)
        self._abs = np.zeros(n)
        self._last_out_ns = np.full(n, -1, dtype=np.int64)  # the last sample outside the band
        self.samples = 0
        self.t_ns = master.t0_ns
        self._tap = None  # (use_tap: a run of stretches)
        self._c = None  # the same arithmetic in C, over the same arrays
        if speedups is not None:
            self.band_rad = np.ascontiguousarray(self.band_rad, dtype=float)
            self._c = speedups.TrackingErrors(
                self.q, self.q_ref, self._e, self._max, self._sq, self.band_rad, self._last_out_ns
            )

    def c_tap(self):
        """In a run of stretches (testbench/loops.py): the C arithmetic called each step by the
        loop (sample is its twin); None without the extension."""
        return speedups.StepTap("call", self._c) if self._c is not None else None

    def use_tap(self, tap) -> None:
        self._tap = tap  # (never sampled: finish counts the tap's samples)

    def next_step(self, k: int) -> int:
        return 1 << 62  # (a tapped monitor's Python has nothing to do a step)

    def sample(self, t_ns: int) -> None:
        if self._c is not None:
            self._c(t_ns)
            self.samples += 1
            self.t_ns = t_ns
            return
        e, a = self._e, self._abs
        np.subtract(self.q, self.q_ref, out=e)
        np.abs(e, out=a)
        np.maximum(self._max, a, out=self._max)
        self._sq += e * e
        self.samples += 1
        self.t_ns = t_ns
        out = a > self.band_rad
        if out.any():
            self._last_out_ns[out] = t_ns

    def event(self, t_ns: int, kind: str, detail: dict) -> None:
        pass

    def finish(self, status) -> None:
        if self._tap is not None and self._tap.count:  # (the samples the tap took)
            self.samples += self._tap.count
            self.t_ns = self._tap.last_t
        self._tap = None

    def as_dict(self) -> dict:
        """Per-joint lists (joint 1 first); JSON-able, NaN as None."""
        n = self._e.size
        settle: list[float | None] = []
        for j in range(n):
            last = int(self._last_out_ns[j])
            if last < 0:
                settle.append(0.0)
            elif last >= self.t_ns:
                settle.append(None)  # outside the band at the end: never settled
            else:
                settle.append((last + self.h_ns - self.t0_ns) * 1e-9)
        rms = np.sqrt(self._sq / max(self.samples, 1))
        return {
            "max_tracking_error": self._max.tolist(),
            "rms_tracking_error": rms.tolist(),
            "final_tracking_error": self._e.tolist(),
            "settling_time": settle,
            "band": self.band_rad.tolist(),
            "samples": self.samples,
        }
