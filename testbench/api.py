"""The documented Python API, for scripts and notebooks (docs/API.md): ``testbench.run``,
``testbench.sweep`` and ``testbench.open_log``, re-exported at the package's top level.

Each is what the command of the same name does, without the printing: bad input raises
``testbench.BadInput`` (the message the command prints, naming the file, key or line), a run that
went wrong is a ``Result`` whose ``verdict`` is "fail".  Nothing here holds state between calls.
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import BadInput

if TYPE_CHECKING:
    from .execution import RunResult
    from .log.recorded import RecordedRun


def run(
    scenario: str | Path,
    set: Sequence[str] = (),  # noqa: A002 (named for the command line's --set)
    log: str | Path | None = None,
) -> RunResult:
    """Run a scenario file and judge it, as ``testbench run SCENARIO [--set K=V]... [-o LOG]``.

    set: ``"key=value"`` overrides (values parsed as YAML).  log: the MCAP log to write; None
    writes none (the checks that need a log, can_frame_period and max_torque, then fail as not
    measured).  Returns a ``testbench.Result``: ``verdict`` ("pass" or "fail"), ``checks`` (each
    with ``name``, ``ok``, ``value``, ``expected``), ``metrics`` (mean_q_error in rad,
    mean_v_error in rad/s, the tracking figures), ``tracking``, ``events`` (the first 20 of each
    kind), ``event_counts``, ``log_path``, ``status`` and ``as_dict()`` (what ``--json`` prints).
    """
    from . import scenario as scenario_mod
    from .execution import run as run_loaded

    _no_string(set)
    loaded = scenario_mod.load(scenario, list(set))
    return run_loaded(loaded, log)


def sweep(
    *scenarios: str | Path,
    set: Sequence[str] = (),  # noqa: A002 (named for the command line's --set, as run's)
    out: str | Path | None = None,
    workers: int = 1,
    resume: bool = True,
) -> list[dict[str, Any]]:
    """Run every run of the scenarios' ``sweep:`` blocks, as ``testbench sweep SCENARIO... -o OUT``.

    out: the campaign's folder (runs/<id>.mcap, summary.csv, summary.json); None: a new temporary
    folder.  Returns one row per run, in order: a dict with ``id``, ``scenario``, ``verdict``
    ("pass" or "fail"; a run that crashed, timed out or did not load fails with that ``status``),
    ``resume`` (``resumed``, ``new`` or why it ran again), the varied values and the metrics, as
    summary.json holds them.  Every run is checked before the first one runs (BadInput).
    """
    from .campaign import expand, run_sweep

    _no_string(set)
    if not scenarios:
        raise BadInput("sweep: name at least one scenario file")
    runs = [r for s in scenarios for r in expand(s, list(set))]
    folder = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="testbench-sweep-"))
    return run_sweep(runs, folder, workers=workers, resume=resume).rows


def open_log(path: str | Path) -> RecordedRun:
    """A recorded run's log (``testbench.RecordedRun``): ``joint_states()`` (a JointStates of t in
    s, q in rad, v in rad/s and tau in N m; ``t, q, v, tau = log.joint_states()``), ``targets``,
    ``target_errors``, ``events(kind)``, ``max_torque`` (N m), ``scenario`` (the resolved
    scenario), ``status``, ``complete`` and ``check(expect)``; BadInput when it is not a log."""
    from .log.recorded import RecordedRun

    return RecordedRun(path)


def _no_string(overrides: object) -> None:
    # a plain string would be taken character by character
    if isinstance(overrides, str):
        raise BadInput(f"set: a list of 'key=value' strings, got the string {overrides[:80]!r}")
