"""Scenario events that act on a running master (DESIGN.md: manipulators).

``Impulses``: a joint torque added to the plant for exactly one step at each given time.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Impulse:
    """t_ns: start of the step it acts in; joint: 1-based joint index; torque: N m."""

    t_ns: int
    joint: int
    torque: float


class Impulses:
    def __init__(self, plant_name: str, impulses: list[Impulse]) -> None:
        self.plant_name = plant_name
        self.impulses = sorted(impulses, key=lambda i: i.t_ns)
        self._next = 0
        self._next_t = self.impulses[0].t_ns if self.impulses else None

    def attach(self, master) -> None:
        self.master = master
        self.plant = master.by_name[self.plant_name]
        self._next = 0
        self._next_t = self.impulses[0].t_ns if self.impulses else None

    def before_step(self, t_ns: int, h_ns: int) -> None:
        if self._next_t is None or t_ns < self._next_t:
            return
        while self._next < len(self.impulses) and self.impulses[self._next].t_ns <= t_ns:
            imp = self.impulses[self._next]
            self.plant.add_external_torque(imp.joint - 1, imp.torque)
            self.master.emit("impulse", {"joint": imp.joint, "torque": imp.torque, "duration": h_ns * 1e-9}, t_ns)
            self._next += 1
        self._next_t = self.impulses[self._next].t_ns if self._next < len(self.impulses) else None
