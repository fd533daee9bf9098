"""Scenario files: YAML validated against a schema, with errors that name the file and line.

``load(path, overrides)`` reads the YAML (keeping the line of every node), applies ``--set
key=value`` overrides, validates against the pydantic schema, and checks the time grid.  The room:

- ``schema``: the pydantic models of every key, and ``seconds_to_ns`` (times are integer ns);
- ``yamlio``: YAML 1.2 numbers, line numbers, limits against hostile documents;
- ``overrides``: ``--set KEY=VALUE``;
- ``loading``: bases, SSP systems, cross-checks, and the shorthand turned into a system.
"""

from .loading import MAX_PROBLEMS, RESERVED_NAMES, LoadedScenario, arm_name, load, loads, shorthand_components
from .overrides import apply_override
from .schema import (
    MAX_STEPS,
    MAX_TIME_S,
    CanFaultSpec,
    CanSpec,
    ComponentSpec,
    ControllerSpec,
    DistSpec,
    FoxgloveSpec,
    ImpulseSpec,
    MonitorSpec,
    PlantSpec,
    RandomSpec,
    Scenario,
    SweepSpec,
    TargetSpec,
    TrajectorySpec,
    WatchdogSpec,
    seconds_to_ns,
)
from .yamlio import MAX_FILE_BYTES, Yaml12Loader, json_quote, parse_yaml, read_text

__all__ = [
    "MAX_FILE_BYTES",
    "MAX_PROBLEMS",
    "MAX_STEPS",
    "MAX_TIME_S",
    "RESERVED_NAMES",
    "CanFaultSpec",
    "CanSpec",
    "ComponentSpec",
    "ControllerSpec",
    "DistSpec",
    "FoxgloveSpec",
    "ImpulseSpec",
    "LoadedScenario",
    "MonitorSpec",
    "PlantSpec",
    "RandomSpec",
    "Scenario",
    "SweepSpec",
    "TargetSpec",
    "TrajectorySpec",
    "WatchdogSpec",
    "Yaml12Loader",
    "apply_override",
    "arm_name",
    "json_quote",
    "load",
    "loads",
    "parse_yaml",
    "read_text",
    "seconds_to_ns",
    "shorthand_components",
]
