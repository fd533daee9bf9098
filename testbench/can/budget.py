"""A bus's bit budget per master step and its statistics (the budget in the C base with the hot path)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import can

from ..speedups import speedups

# The C base or plain object, chosen once: with the C base, C reads and spends the budget directly.
if TYPE_CHECKING:
    from .._speedups import BusBudget as _Base
else:
    _Base = speedups.BusBudget if speedups is not None else object


class BitBudget(_Base):
    """One named CAN bus of the network: its bit budget and statistics (the budget and counts in
    the C base BusBudget with the hot path, which spends it directly)."""

    def __init__(self, name: str, channel: str, bits_per_step: float) -> None:
        self.name, self.channel = name, channel
        self.bits_per_step = bits_per_step
        self.bits_left = bits_per_step
        self.bits_total = 0
        self.bits_max = 0
        self.steps = 0
        self.deferred: list = []  # (msg, sender) waiting for the next step's budget
        self.frames = 0
        self.deferred_total = 0
        self.overflow = 0
        self.babbler: can.BusABC | None = None  # the handle a babbling fault sends through

    def load(self, bitrate: int) -> dict:
        steps = max(self.steps, 1)
        return {
            "frames": self.frames,
            "mean_load": self.bits_total / steps / self.bits_per_step,
            "max_load": self.bits_max / self.bits_per_step,
            "deferred": self.deferred_total,
            "overflow": self.overflow,
            "bitrate": bitrate,
        }


def budget_fits(bus, bits: float) -> bool:
    """A frame of ``bits`` fits this step's budget, or is longer than a step and the bus is idle
    at the step's start (nothing carried in, nothing sent yet): it then goes on into the next
    steps, as a real bus sends it (the C twin: can.c's budget_fits)."""
    return bus.bits_left >= bits or (bits > bus.bits_per_step and bus.bits_left >= bus.bits_per_step)


def py_close_budgets(buses: tuple) -> None:
    """Close the step's bit budgets: each bus's bits used are counted and its budget refilled,
    less what a frame longer than a step still has on the wire (the C twin: _speedups'
    close_budgets, testbench/_speedups/can.c)."""
    for b in buses:
        used = b.bits_per_step - b.bits_left
        carried = used - b.bits_per_step if used > b.bits_per_step else 0.0
        if carried > 0:
            used = b.bits_per_step
        b.bits_total += used
        b.steps += 1
        if used > b.bits_max:
            b.bits_max = used
        b.bits_left = b.bits_per_step - carried


close_budgets = speedups.close_budgets if speedups is not None else py_close_budgets
