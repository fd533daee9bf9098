"""Replay: ``testbench replay LOG.mcap [--fmu OTHER.fmu] [--tol X] [--param NAME=VALUE]``.

Feeds the controller inputs recorded in a log (``/controller/io``) to a controller FMU open loop,
step by step at the recorded times, and compares its commands (the outputs the run wired to other
components, e.g. ``tau``) to the recorded ones, exactly (``--tol 0``) or within a tolerance.
The FMU is the recorded one unless ``--fmu`` names another build with the same ports; parameters
are the run's, unless ``--param`` overrides one.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from .components.fmu import FMUComponent
from .errors import BadInput


@dataclass
class Divergence:
    t: float  # s
    signal: str
    recorded: float
    replayed: float


@dataclass
class ReplayResult:
    steps: int
    fmu: str
    compared: list[str]
    max_abs_difference: float
    divergence: Divergence | None = None
    messages: list[str] = field(default_factory=list)


def _read(path: Path):
    """The final metadata and the /controller/io rows, read through RecordedRun."""
    from .recorded import RecordedRun

    run = RecordedRun(path)  # BadInput if the file is missing
    try:
        meta = run.meta
        rows = list(run._messages("/controller/io"))
    except BadInput:
        raise
    except Exception as e:  # mcap, zstd and json each raise their own kinds for a damaged file
        raise BadInput(f"{path}: unreadable MCAP ({type(e).__name__}: {e})") from None
    if not run.complete:
        raise BadInput(f"{path}: not a complete testbench log (no final testbench metadata)")
    if not rows:
        raise BadInput(f"{path}: the log has no /controller/io messages to replay")
    return meta, rows


def replay(log: Path, fmu: Path | None = None, tol: float = 0.0, params: dict | None = None) -> ReplayResult:
    meta, rows = _read(log)
    components = json.loads(meta["components"])
    recorded = next((c for c in components if c["name"] == "controller"), None)
    if recorded is None or "inputs" not in recorded:
        raise BadInput(f"{log}: no controller port layout in the metadata")
    resolved = json.loads(meta["scenario_resolved"])
    run_params = dict(resolved.get("controller", {}).get("params", {}))
    run_params.update(params or {})
    path = Path(fmu) if fmu is not None else Path(recorded["path"])
    controller = FMUComponent("replay", path, run_params)
    layout_in = [[p.name, p.size] for p in controller.inputs]
    layout_out = [[p.name, p.size] for p in controller.outputs]
    if layout_in != recorded["inputs"]:
        raise BadInput(f"{path}: inputs {layout_in} differ from the recorded controller's {recorded['inputs']}")
    connections = resolved.get("resolved", {}).get("connections", {})
    commands = sorted({src.split(".", 1)[1] for src in connections.values() if src and src.startswith("controller.")})
    recorded_out = {name: (sum(s for _, s in recorded["outputs"][:i]), size)
                    for i, (name, size) in enumerate(recorded["outputs"])}
    replay_out = {name: (sum(s for _, s in layout_out[:i]), size) for i, (name, size) in enumerate(layout_out)}
    missing = [c for c in commands if c not in replay_out or replay_out[c][1] != recorded_out[c][1]]
    if missing:
        raise BadInput(f"{path}: has no output {', '.join(missing)} of the recorded size to compare")
    dt_ns = resolved["resolved"]["dt_ns"]
    u = np.zeros(sum(s for _, s in layout_in))
    y = np.zeros(sum(s for _, s in layout_out))
    controller.bind(u, y)
    messages: list[str] = []
    controller.on_message = lambda status, category, message: messages.append(message)
    result = ReplayResult(steps=0, fmu=str(path), compared=commands, max_abs_difference=0.0, messages=messages)
    try:
        u[:] = [np.nan if x is None else x for x in rows[0][1]["u"]]
        controller.initialize(rows[0][0])
        for t_ns, row in rows:
            u[:] = [np.nan if x is None else x for x in row["u"]]
            controller.step(t_ns, dt_ns)
            result.steps += 1
            rec = row["y"]
            for name in commands:
                a, n = recorded_out[name]
                b, _ = replay_out[name]
                for i in range(n):
                    got, want = float(y[b + i]), rec[a + i]
                    want = np.nan if want is None else want
                    diff = abs(got - want)
                    if diff > result.max_abs_difference or np.isnan(diff):
                        result.max_abs_difference = diff
                    if not diff <= tol:
                        result.divergence = Divergence(t_ns * 1e-9, f"{name}[{i + 1}]", want, got)
                        return result
    finally:
        controller.terminate()
    return result


def parse_params(assignments: list[str]) -> dict:
    out = {}
    for a in assignments or []:
        key, eq, raw = a.partition("=")
        if not eq or not key:
            raise BadInput(f"--param {a}: expected NAME=VALUE, e.g. --param kp=400")
        from .scenario import _Loader

        out[key] = yaml.load(raw, Loader=_Loader)
    return out
