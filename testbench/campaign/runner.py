"""One run of a sweep, where a worker runs it: scenario and overrides in, a summary row out.

``run_one(task)`` is the pure function the executors call (a local process or a Dask worker): it
loads the scenario with the run's overrides, runs it with its log, and returns a JSON-able row
with the verdict, how the run ended and every metric of the run (docs/decisions/0009-verdicts.md).
A run that cannot load or fails is a row too: failures are data.  ``row_from_log`` makes the same
row from a finished log, for a resumed sweep.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

from ..errors import BadInput, RunFailed

# the scalar columns of summary.csv, after id, scenario and the varied values
METRICS = (
    "mean_q_error",
    "mean_v_error",
    "target_q_error",
    "target_v_error",
    "max_tracking_error",
    "rms_tracking_error",
    "final_tracking_error",
    "settling_time",
    "max_torque",
    "max_commanded_torque",
    "mean_stiffness",
)


def _finite(x):
    return x if isinstance(x, (int, float)) and math.isfinite(x) else None


def _target_metrics(errors) -> dict:
    scored_q = [e for e, s in zip(errors.q_err, errors.scored, strict=True) if s]
    scored_v = [e for e, s in zip(errors.v_err, errors.scored, strict=True) if s]
    return {
        "mean_q_error": _finite(errors.mean_q),
        "mean_v_error": _finite(errors.mean_v),
        "target_q_error": _finite(max(scored_q)) if scored_q else None,
        "target_v_error": _finite(max(scored_v)) if scored_v else None,
        # per target, in the run's order (the largest over the joints), scored or not
        "targets": {
            "index": [r.index for r in errors.rows],
            "q_error": [_finite(e) for e in errors.q_err],
            "v_error": [_finite(e) for e in errors.v_err],
            "scored": list(errors.scored),
        },
    }


def _tracking_metrics(tracking: dict | None) -> dict:
    """Worst joint of each tracking metric (|final e|; a settling time that never came: None)."""
    out = dict.fromkeys(METRICS[4:8])
    if not tracking:
        return out
    for k in ("max_tracking_error", "rms_tracking_error"):
        out[k] = max(tracking[k])
    out["final_tracking_error"] = max(abs(x) for x in tracking["final_tracking_error"])
    settle = tracking["settling_time"]
    out["settling_time"] = None if any(x is None for x in settle) else max(settle)
    return out


def _row(task: dict, checks, status: str, reason: str, errors, tracking, counts: dict) -> dict:
    failed = [c for c in checks if not c.ok]
    return {
        "id": task["id"],
        "scenario": task["scenario"],
        "values": task["values"],
        "log": task["log"],
        "verdict": "pass" if checks and not failed else "fail",
        "status": status,
        "reason": reason,
        "failures": [f"{c.name}: {c.value} (expected {c.expected})" for c in failed],
        **_target_metrics(errors),
        **_tracking_metrics(tracking),
        "tracking": tracking,
        "event_counts": counts,
    }


def run_one(task: dict, loaded=None) -> dict:
    """Run one task (SweepRun.task()) and summarise it; never raises for the run's own faults.
    loaded: the task's scenario already loaded (a cluster's worker gets it so, campaign/dask.py)."""
    from .. import scenario
    from ..execution import run

    t0 = time.perf_counter()
    try:
        if loaded is None:
            loaded = scenario.load(task["scenario"], task["overrides"])
        Path(task["log"]).parent.mkdir(parents=True, exist_ok=True)
        result = run(loaded, task["log"])
        row = _row(
            task,
            result.checks,
            result.status.status,
            result.status.reason,
            result.errors,
            result.tracking,
            result.event_counts,
        )
        row["sim_s"] = result.sim_s
        row["step_s"] = result.status.wall_s  # the stepping alone, of wall_s
        row["max_torque"], row["max_commanded_torque"] = result.max_torque, result.max_commanded_torque
        row["mean_stiffness"] = result.mean_stiffness
    except BadInput as e:
        row = error_row(task, "bad input", str(e))
    except (RunFailed, Exception) as e:  # an FMU that cannot be built or loaded, ...: this run's failure  # noqa: BLE001
        row = error_row(task, "error", f"{type(e).__name__}: {e}")
    row["wall_s"] = time.perf_counter() - t0
    return row


def error_row(task: dict, status: str, reason: str) -> dict:
    """A run that produced no verdict of its own: it failed to load, crashed or timed out."""
    return {
        "id": task["id"],
        "scenario": task["scenario"],
        "values": task["values"],
        "log": task["log"],
        "verdict": "fail",
        "status": status,
        "reason": reason,
        "failures": [f"{status}: {reason}"],
        **dict.fromkeys(METRICS),
        "targets": None,
        "tracking": None,
        "event_counts": {},
    }


def row_from_log(task: dict, rec) -> dict:
    """The row of a run from its complete log (a RecordedRun): verdict, metrics and the wall time
    the log recorded (a resumed campaign; campaign.resume decides that the log stands for it)."""
    from ..check.verify import judge
    from ..log.recorded import meta_json

    meta = rec.meta
    checks, facts = judge(Path(task["log"]))
    metrics = meta_json(meta, "metrics", task["log"])
    row = _row(
        task,
        checks,
        meta.get("status", "?"),
        meta.get("reason", ""),
        rec.target_errors,
        metrics.get("tracking"),
        metrics.get("event_counts", {}),
    )
    row["max_torque"], row["max_commanded_torque"] = (
        _finite(facts["max_torque"]),
        _finite(facts["max_commanded_torque"]),
    )
    row["mean_stiffness"] = _finite(facts.get("mean_stiffness"))
    try:
        row["wall_s"] = float(meta.get("wall_time_s", "nan"))
    except ValueError:
        row["wall_s"] = None
    return row
