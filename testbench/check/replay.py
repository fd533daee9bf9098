"""Replay: ``testbench replay LOG.mcap [--component NAME] [--fmu OTHER.fmu] [--rtol R] [--tol X] [--exact]
[--param NAME=VALUE]``.

Feeds the inputs of one FMU component recorded in a log (``/<name>/io``; default the one named
controller, ``/controller/io``) to that FMU open loop,
step by step at the recorded times, and compares its commands (the outputs the run wired to other
components, e.g. ``tau``) to the recorded ones.  A command matches when it is within
``tol + rtol * scale`` of the recording, ``scale`` being the largest recorded magnitude of that
signal: by default ``rtol = 1e-9``, ``tol = 0``, which admits another CPU's, compiler's or libm's
last bits (docs/decisions/0008-reproducible-across-machines.md); ``--exact`` asks for the same bits.
The FMU is the recorded one unless ``--fmu`` names another build with the same ports; parameters
are the run's, unless ``--param`` overrides one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..components.fmu import FMUComponent
from ..errors import BadInput
from ..log.recorded import meta_json

DEFAULT_RTOL = 1e-9  # of each command signal's largest recorded magnitude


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
    rtol: float = DEFAULT_RTOL
    tol: float = 0.0
    divergence: Divergence | None = None
    messages: list[str] = field(default_factory=list)


def _read(path: Path, name: str = "controller"):
    """The final metadata and the /<name>/io rows, read through RecordedRun."""
    from ..log.recorded import RecordedRun

    run = RecordedRun(path)  # BadInput if the file is missing
    try:
        meta = run.meta
        rows = list(run._messages(f"/{name}/io"))
    except BadInput:
        raise
    except Exception as e:  # mcap, zstd and json each raise their own kinds for a damaged file  # noqa: BLE001
        raise BadInput(f"{path}: unreadable MCAP ({type(e).__name__}: {e})") from None
    if "scenario_resolved" not in meta:
        raise BadInput(
            f"{path}: a testbench node log (what a node saw and sent); replay takes the log of a run "
            f"(testbench run, hil or rehearse)"
        )
    if not run.complete:
        raise BadInput(f"{path}: not a complete testbench log (no final testbench metadata)")
    return meta, rows


def replay(
    log: Path,
    fmu: Path | None = None,
    tol: float = 0.0,
    params: dict | None = None,
    rtol: float = DEFAULT_RTOL,
    component: str = "controller",
) -> ReplayResult:
    """Replay one FMU component of a run (default: the one named controller, the shorthand's);
    a command diverges where |replayed - recorded| > tol + rtol * scale."""
    if not (tol >= 0 and rtol >= 0):
        raise BadInput(f"tolerances must be >= 0, got --tol {tol} --rtol {rtol}")
    meta, rows = _read(log, component)
    components = meta_json(meta, "components", log, "[]")
    fmus = [c["name"] for c in components if c.get("path") and "inputs" in c]
    recorded = next((c for c in components if c["name"] == component), None)
    resolved = meta_json(meta, "scenario_resolved", log)
    if recorded is None or component not in fmus:
        what = "has no component" if recorded is None else "has a component, not an FMU, named"
        raise BadInput(
            f"{log}: the run {what} {component!r}: replay steps an FMU component again "
            f"(this run's FMUs: {', '.join(fmus) or 'none'}; --component NAME)"
        )
    if not rows:
        raise BadInput(f"{log}: the log has no /{component}/io messages to replay")
    entry = next((c for c in resolved.get("components") or [] if c.get("name") == component), None)
    run_params = dict((entry if entry is not None else resolved.get("controller") or {}).get("params") or {})
    run_params.update(params or {})
    if fmu is not None:
        path = Path(fmu)
    else:
        # a log is untrusted input: run the FMU it names only if it is the one it recorded
        path = Path(recorded.get("path", ""))
        from ..components.fmu import sha256_of

        if not path.is_file():
            raise BadInput(f"{log}: the recorded FMU {path} is not there; give the FMU with --fmu")
        if not recorded.get("sha256") or sha256_of(path) != recorded["sha256"]:
            raise BadInput(
                f"{log}: the FMU at {path} is not the one the log recorded (sha256 differs); "
                f"give --fmu FILE to replay another build"
            )
    controller = FMUComponent("replay", path, run_params)
    # (lists, as the log's JSON records them)
    layout_in: list[list[Any]] = [[p.name, p.size] for p in controller.inputs]
    layout_out: list[list[Any]] = [[p.name, p.size] for p in controller.outputs]
    if layout_in != recorded["inputs"]:
        raise BadInput(f"{path}: inputs {layout_in} differ from the recorded controller's {recorded['inputs']}")
    connections = resolved.get("resolved", {}).get("connections", {})
    sources = [ref for src in connections.values() for ref in (src if isinstance(src, list) else [src]) if ref]
    commands = sorted({ref.split(".", 1)[1].split("[", 1)[0] for ref in sources if ref.startswith(f"{component}.")})
    recorded_out = {
        name: (sum(s for _, s in recorded["outputs"][:i]), size) for i, (name, size) in enumerate(recorded["outputs"])
    }
    replay_out = {name: (sum(s for _, s in layout_out[:i]), size) for i, (name, size) in enumerate(layout_out)}
    if not commands:
        raise BadInput(f"{log}: the run wired no {component} output to another component: nothing to compare")
    missing = [c for c in commands if c not in replay_out or replay_out[c][1] != recorded_out[c][1]]
    if missing:
        raise BadInput(f"{path}: has no output {', '.join(missing)} of the recorded size to compare")
    dt_ns = resolved["resolved"]["dt_ns"]
    rate = (resolved["resolved"].get("rates") or {}).get(component)
    if rate is not None:  # a component of a multi-rate system stepped over its own period
        dt_ns = rate["period_ns"]
    u = np.zeros(sum(s for _, s in layout_in))
    y = np.zeros(sum(s for _, s in layout_out))
    controller.bind(u, y)
    messages: list[str] = []
    controller.on_message = lambda status, category, message: messages.append(message)
    result = ReplayResult(
        steps=0, fmu=str(path), compared=commands, max_abs_difference=0.0, rtol=rtol, tol=tol, messages=messages
    )
    # the allowed difference per compared element: tol + rtol * its largest recorded magnitude
    allowed = {}
    for name in commands:
        a, n = recorded_out[name]
        for i in range(n):
            recorded_values = [abs(r["y"][a + i]) for _, r in rows if r["y"][a + i] is not None]
            allowed[name, i] = tol + rtol * max(recorded_values, default=0.0)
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
                    if not diff <= allowed[name, i]:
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
        from ..scenario import parse_yaml

        out[key] = parse_yaml(raw, f"--param {a}")[0]
    return out
