"""The FMU component: any FMI 2.0 or 3.0 FMU, loaded and stepped through FMPy, by the interface it
offers (co-simulation first, then Model Exchange, then scheduled execution: ``open_fmu``).

- ``archive``: the archive checked before anything reads it, extracted, its description and hash;
- ``ports``: the variables grouped into the bench's ports and parameters;
- ``params``: the scenario's parameter values checked against their types;
- ``stepper``: the hot path (``FmiHotPath``, the Python twin of the C ``FmiStepper``);
- ``component``: ``FMUComponent`` (co-simulation), the lifecycle, and FMI status turned into ``FMUError``;
- ``exchange``, ``cvode``: ``ModelExchangeFMU``, integrated by CVode between its steps, with its events;
- ``scheduled``: ``ScheduledFMU``, its model partitions activated at their clocks' ticks.
"""

from __future__ import annotations

from pathlib import Path

from ...errors import BadInput
from .archive import interface_of, read_model_description, sha256_of
from .component import FMUComponent, FMUError
from .exchange import ModelExchangeFMU, SolverSettings
from .scheduled import ScheduledFMU

__all__ = [
    "FMUComponent",
    "FMUError",
    "ModelExchangeFMU",
    "ScheduledFMU",
    "SolverSettings",
    "open_fmu",
    "read_model_description",
    "sha256_of",
]


def open_fmu(
    name: str,
    path: str | Path,
    logging_on: bool = False,
    solver: SolverSettings | None = None,
    clocks: dict[str, list[float]] | None = None,
    md=None,
) -> FMUComponent:
    """The component of an FMU by the interface it offers (``archive.interface_of``); BadInput
    for a solver given to one that is not Model Exchange, or clocks to one that is not scheduled.
    md: its model description (``read_model_description(path, None)``), when the caller has read
    it, else read here: read once, the component is handed it."""
    path = Path(path)
    md = md if md is not None else read_model_description(path, None)
    interface = interface_of(md)
    if solver is not None and interface != "model-exchange":
        raise BadInput(f"solver: {path} runs as {interface}; a solver integrates a Model Exchange FMU")
    if clocks is not None and interface != "scheduled-execution":
        raise BadInput(f"clocks: {path} runs as {interface}; clocks: ticks a scheduled-execution FMU's input clocks")
    if interface == "model-exchange":
        return ModelExchangeFMU(name, path, None, logging_on, solver, md)
    if interface == "scheduled-execution":
        return ScheduledFMU(name, path, None, logging_on, clocks, md)
    return FMUComponent(name, path, None, logging_on, md)
