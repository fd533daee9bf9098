"""Everything the master steps, behind one protocol (DESIGN.md, Components).

A component declares named real input and output ports (each a vector of ``size`` floats), is
bound to buffers the master owns, and is stepped on the integer-nanosecond clock:

- ``bind(inputs, outputs)``: the master hands the component two float64 arrays laid out in port
  order (inputs concatenated, outputs concatenated).  Before each ``step`` the master fills
  ``inputs`` from the outputs wired to them; the component leaves its results in ``outputs``.
  A component whose outputs are known before initialization (a plant's state) writes them here.
- ``initialize(t0_ns)``: ready to step from ``t0_ns``.
- ``step(t_ns, h_ns)``: advance over ``[t, t+h)``; outputs then hold what the next reader sees.
  A component of a multi-rate system is stepped at its own instants only, with h its period.
- ``terminate()``: release resources; called once, also after a failed run.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Port:
    """A named vector signal, carried as float64 in the master's buffers; unit is informational
    (SI); type: the FMI type of an FMU's port (Float64, Float32, Int8 .. UInt64, Boolean,
    Enumeration), which the FMU component converts to and from at its FMI calls."""

    name: str
    size: int
    unit: str = ""
    type: str = "Float64"


class Component:
    """Base of all components: port bookkeeping; subclasses implement the lifecycle hooks."""

    name: str
    inputs: tuple[Port, ...] = ()
    outputs: tuple[Port, ...] = ()
    # set by the master from its rates: steps every ``every`` master steps from step ``phase`` on
    every: int = 1
    phase: int = 0
    # inputs and outputs that are not signal ports (an FMU's String and Binary ones): name -> what
    # they are, so that wiring one is said as such, not as a port that does not exist
    other_ports: dict[str, str] = {}  # noqa: RUF012 (read-only here; a component sets its own)

    def __init__(self, name: str) -> None:
        self.name = name
        self.input_buffer = np.zeros(0)
        self.output_buffer = np.zeros(0)

    def bind(self, inputs: np.ndarray, outputs: np.ndarray) -> None:
        self.input_buffer = inputs
        self.output_buffer = outputs

    def port(self, name: str, kind: str = "any") -> Port:
        ports = {"input": self.inputs, "output": self.outputs}.get(kind, self.inputs + self.outputs)
        for p in ports:
            if p.name == name:
                return p
        raise KeyError(name)

    def view(self, port_name: str) -> np.ndarray:
        """The slice of this component's bound buffer that holds one port."""
        for ports, buf in ((self.inputs, self.input_buffer), (self.outputs, self.output_buffer)):
            offset = 0
            for p in ports:
                if p.name == port_name:
                    return buf[offset : offset + p.size]
                offset += p.size
        raise KeyError(f"{self.name} has no port {port_name!r}")

    def initialize(self, t0_ns: int) -> None:  # pragma: no cover - trivial default
        pass

    def step(self, t_ns: int, h_ns: int) -> None:
        raise NotImplementedError

    def terminate(self) -> None:
        pass

    def change_interval_ns(self, port_name: str) -> int | None:
        """The shortest time between changes of an output port, in ns; None: it may change every
        step, 0: never after initialization.  The CAN schedulability analysis sends on-change
        frames no more often than this (testbench/can/schedule.py)."""
        return None

    def info(self) -> dict[str, Any]:
        """What the log's metadata records about this component: its kind and port layout."""
        return {
            "name": self.name,
            "kind": type(self).__name__,
            "inputs": [[p.name, p.size] for p in self.inputs],
            "outputs": [[p.name, p.size] for p in self.outputs],
        }


def total_size(ports: tuple[Port, ...]) -> int:
    return sum(p.size for p in ports)


__all__ = ["Component", "Port", "total_size"]
