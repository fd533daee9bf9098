"""Run monitors: observers that stop a run when it goes wrong, with an event saying why.

``OscillationMonitor``: per joint, the tracking error e = q - q_target; its successive extrema
(where e' = v - v_target changes sign, looked at every ``interval_ns``: a millisecond resolves
oscillations far faster than a controlled arm's and keeps the monitor off the per-step cost).
When ``peaks`` successive extrema alternate in sign and
each is at least ``growth`` times the one before, above ``floor``, the oscillation is growing:
event ``instability`` and the run stops (exit 1).  Optionally a hard bound on |e|
(event ``tracking_limit``).
"""

from __future__ import annotations

import itertools

import numpy as np

from .speedups import speedups


class PyRateWatch:
    """The Python twin of _speedups.RateWatch: called, the bitmask of the joints whose sign of
    v - v_ref differs from the last non-zero sign seen (both non-zero); the new signs kept."""

    def __init__(self, v: np.ndarray, v_ref: np.ndarray) -> None:
        self.v, self.v_ref = v, v_ref
        self.last = np.zeros(v.size)

    def __call__(self) -> int:
        sign = np.sign(self.v - self.v_ref)
        turned = (sign != self.last) & (sign != 0) & (self.last != 0)
        np.copyto(self.last, sign, where=sign != 0)
        return sum(1 << int(j) for j in np.flatnonzero(turned))


def rate_watch(v: np.ndarray, v_ref: np.ndarray):
    """The C RateWatch over the two views (the Python twin without the extension)."""
    if speedups is not None and v.flags.c_contiguous and v_ref.flags.c_contiguous and v.size <= 63:
        return speedups.RateWatch(v.ctypes.data, v_ref.ctypes.data, v.size, (v, v_ref))
    return PyRateWatch(v, v_ref)


class OscillationMonitor:
    def __init__(
        self,
        plant: str = "plant",
        reference: str = "trajectory",
        peaks: int = 6,
        growth: float = 1.05,
        floor: float = 1e-3,
        max_tracking_error: float | None = None,
        interval_ns: int = 1_000_000,
    ) -> None:
        self.plant, self.reference = plant, reference
        self.interval_ns = interval_ns
        self.peaks, self.growth, self.floor = peaks, growth, floor
        self.max_tracking_error = max_tracking_error

    def start(self, master) -> None:
        self.master = master
        self.q = master.signal(f"{self.plant}.q")
        self.v = master.signal(f"{self.plant}.v")
        self.q_ref = master.signal(f"{self.reference}.q_target")
        self.v_ref = master.signal(f"{self.reference}.v_target")
        n = self.q.size
        self._turns = rate_watch(self.v, self.v_ref)  # (C: well under a microsecond a sample)
        self._extrema: list[list[float]] = [[] for _ in range(n)]
        self.tripped = False
        self._next_ns = 0
        self._tap = None  # (use_tap: a run of stretches)

    def c_tap(self):
        """In a run of stretches (testbench/loops.py): the interval and the rate watch in C, the
        step handed to sample where a rate turned; None with a hard bound (checked each sample
        in Python) or without the extension."""
        if speedups is None or self.max_tracking_error is not None or isinstance(self._turns, PyRateWatch):
            return None
        return speedups.StepTap("turns", self._turns, self.interval_ns, self._next_ns)

    def use_tap(self, tap) -> None:
        self._tap = tap

    def next_step(self, k: int) -> int:
        return 1 << 62  # (sampled where the tap fires only)

    def sample(self, t_ns: int) -> None:
        if self._tap is not None:  # (the tap checked the interval and watched the rates)
            if not self.tripped:
                self._next_ns = self._tap.next_ns
                self._turned(t_ns, self._tap.mask)
            return
        if t_ns < self._next_ns or self.tripped:
            return
        self._next_ns = t_ns + self.interval_ns
        self._turned(t_ns, self._turns())

    def _turned(self, t_ns: int, turned: int) -> None:
        """The extrema of the joints whose rate turned (a bitmask), the trips they make."""
        if turned:
            q, q_ref = self.q, self.q_ref
            for j in range(q.size):
                if not turned >> j & 1:
                    continue
                peaks = self._extrema[j]
                peaks.append(float(q[j] - q_ref[j]))
                del peaks[: -self.peaks]
                if len(peaks) == self.peaks and self._growing(peaks):
                    self._trip(
                        t_ns,
                        "instability",
                        {
                            "joint": j + 1,
                            "extrema": peaks,
                            "growth": abs(peaks[-1] / peaks[-2]),
                            "reason": f"oscillation of joint {j + 1} grows: tracking-error extrema "
                            f"{', '.join(f'{p:.3g}' for p in peaks)} rad",
                        },
                    )
                    return
        if self.max_tracking_error is not None:
            e = self.q - self.q_ref
            worst = int(np.argmax(np.abs(e)))
            if abs(e[worst]) > self.max_tracking_error:
                self._trip(
                    t_ns,
                    "tracking_limit",
                    {
                        "joint": worst + 1,
                        "error": float(e[worst]),
                        "reason": f"tracking error of joint {worst + 1} is {e[worst]:.3g} rad, beyond "
                        f"{self.max_tracking_error} rad",
                    },
                )

    def _growing(self, peaks: list[float]) -> bool:
        alternating = all(a * b < 0 for a, b in itertools.pairwise(peaks))
        growing = all(abs(b) >= self.growth * abs(a) for a, b in itertools.pairwise(peaks))
        return alternating and growing and abs(peaks[-1]) > self.floor

    def _trip(self, t_ns: int, kind: str, detail: dict) -> None:
        self.tripped = True
        self.master.emit(kind, detail, t_ns)
        self.master.request_stop(detail["reason"])

    def event(self, t_ns: int, kind: str, detail: dict) -> None:
        pass

    def finish(self, status) -> None:
        pass
