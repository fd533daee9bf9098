"""Verification of a recorded run: ``testbench verify LOG.mcap [--expect FILE] [--partial]``.

Checks the log itself (a testbench log of this contract version, CRCs, the ``complete`` flag, how
the run ended) and the expectations written in the scenario's ``expect:`` block (carried in the
log's metadata) or given in a separate YAML file.  Reads only the topics a check needs, through the
MCAP index.

Expectations, each metric with bounds ``{max: x}`` and/or ``{min: x}`` (SI units):

    expect:
      mean_q_error: {max: 0.0015}      # rad, over the scored targets
      mean_v_error: {max: 0.010}       # rad/s
      target_q_error: {max: 0.01}      # rad, the worst target
      target_v_error: {max: 0.1}       # rad/s
      max_torque: {max: 6000}          # N m, |tau| applied over the whole run, any joint (impulses too)
      max_commanded_torque: {max: 900} # N m, |tau| the controller commanded (an actuator limit)
      mean_stiffness: {max: 10000}     # N m/rad, the controller's k output over the run (compliance)
      events: {unreachable: {max: 60}, instability: {max: 0}}   # counts by kind
      can_frame_period: {"0x101": {period: 0.002, tol: 0.0002}}  # s, every interval of that frame ID
      status: failed                   # how the run must end (default ok), e.g. an instability stop
      max_tracking_error: {max: 0.05}  # rad, per joint against a trajectory: a number bounds every
      rms_tracking_error: {max: 0.01}  #   joint, a list bounds each (null: that joint unbounded)
      final_tracking_error: {min: [-1e-3, -2e-3, -1e-3], max: [0, 0, 0]}   # rad, signed
      settling_time: {max: 3.0}        # s, into 2 % of the move

The verdict: every check passes.  Besides the expectations, a run must end as ``status`` says (ok
by default), and an unplanned safety reaction (a ``SAFETY_EVENTS`` kind that ``events:`` does not
name) fails it: a scenario that plans one says so, e.g. ``events: {watchdog: {min: 1, max: 1}}``.
``evaluate`` is the one place the checks are made: ``testbench run`` calls it on what the run
measured, ``verify`` on what a log holds (read by facts.py).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ..errors import BadInput
from ..expectations import METRICS, SAFETY_EVENTS, STATUSES, bounds, frame_id, joint_bounds, validate_expectations
from ..log import meta_json
from ..log.contract import CLASSIC_FRAMES, CONTRACT_VERSION
from ..metrics import TRACKING_METRICS, TargetRow, target_errors
from .facts import read_log, tracking_disagrees

__all__ = [
    "METRICS",
    "SAFETY_EVENTS",
    "STATUSES",
    "Check",
    "evaluate",
    "print_checks",
    "validate_expectations",
    "verify",
]


@dataclass
class Check:
    name: str
    ok: bool
    value: str
    expected: str


def _frame_periods(frames: list[tuple[int, bytes]], frame_id: int) -> np.ndarray:
    """Intervals (s) between consecutive frames of one ID on each bus."""
    last: dict[str, int] = {}
    intervals = []
    for t, data in frames:
        msg = json.loads(data)
        if int(msg["id"]) != frame_id:
            continue
        bus = str(msg.get("bus", ""))
        if bus in last:
            intervals.append((t - last[bus]) * 1e-9)
        last[bus] = t
    return np.array(intervals)


NOTHING = "n/a (nothing in the log to measure it)"  # a check's value when nothing was measured


def _fmt(x) -> str:
    return f"{x:.6g}" if isinstance(x, float) else str(x)


def _compare(name: str, value: float, bounds: tuple, unit: str) -> Check:
    lo, hi = bounds
    ok = math.isfinite(value) and (lo is None or value >= lo) and (hi is None or value <= hi)
    expected = " and ".join(
        s for s in ((f">= {lo}" if lo is not None else ""), (f"<= {hi}" if hi is not None else "")) if s
    )
    shown = f"{_fmt(value)} {unit}".strip() if math.isfinite(value) else NOTHING
    return Check(name, ok, shown, expected)


def _first(items: list[str], n: int) -> str:
    return ", ".join(items[:n]) + (f" and {len(items) - n} more" if len(items) > n else "")


def verify(
    path: Path, expect_file: Path | None = None, partial: bool = False, expect: dict | None = None, key=None
) -> list[Check]:
    """The checks of a log against the scenario's expect: block, an expectation file, or ``expect``
    (a mapping given by the caller: {} judges how the run ended and its safety reactions only);
    key: an Ed25519 public key (log.signing.load_public) whose valid signature the log must carry."""
    return judge(path, expect_file, partial, expect, key)[0]


def judge(
    path: Path, expect_file: Path | None = None, partial: bool = False, expect: dict | None = None, key=None
) -> tuple[list[Check], dict]:
    """verify's checks and the facts they judged (``evaluate``'s facts: status, errors,
    max_torque, max_commanded_torque, events, tracking, ...)."""
    from ..log.target import check_input, partials_of

    if partial and not Path(path).exists() and partials_of(path):
        path = partials_of(path)[0]  # what a run killed while writing it left beside it
    check_input(path)
    # the joint states are decoded for the torques always (a tenth of the read); the frames only
    # when a check needs them (an expectation file says so directly; a scenario's expect: in its text)
    if expect is not None:
        need_frames = "can_frame_period" in expect
    elif expect_file is not None:
        text = expect_file.read_text() if expect_file.is_file() else ""
        need_frames = "can_frame_period" in text
    else:
        need_frames = _scenario_mentions(path, "can_frame_period")
    log = read_log(path, partial, need_frames)
    info = log["meta"] or log["started"]
    if info and "node" in info:  # (no plant states, no targets: nothing of a run's checks to measure)
        raise BadInput(
            f"{path}: a testbench node log (what a node saw and sent, no plant states); verify judges the log "
            f"of a run (testbench run, hil or rehearse)"
        )
    version = (info or {}).get("contract_version")
    readable = "yes" if version == CONTRACT_VERSION else f"yes (contract version {version}: {CLASSIC_FRAMES})"
    checks = [
        Check(
            "readable, CRCs valid",
            log["truncated"] is None,
            readable if log["truncated"] is None else f"truncated: {log['truncated']}",
            "yes",
        )
    ]
    if log["truncated"] is None:
        from ..log.index import zeroed_crcs

        # the specification reads a CRC of 0 as "not recorded"; the bench's writer records every one,
        # so a zeroed CRC is an edit that hid itself (a forgery's first step)
        zeroed = zeroed_crcs(path)
        checks.append(
            Check(
                "CRCs recorded",
                not zeroed,
                "every one" if not zeroed else f"zeroed: {_first(zeroed, 4)}",
                "every CRC recorded (the bench's writer records each)",
            )
        )
    if key is not None:
        from ..log.signing import check_signature, fingerprint

        ok, found = check_signature(Path(path), key)
        checks.append(Check("signature", ok, found, f"a valid signature by key {fingerprint(key)}"))
    meta = log["meta"]
    # a log cut off before its first joint state measured nothing: no check passes on it
    measured = meta is not None or log["first_state"] is not None
    checks.append(
        Check(
            "targets agree with the joint states",
            log["disagreement"] is None and measured,
            log["disagreement"] or (f"{len(log['targets'])} targets" if measured else NOTHING),
            "each /targets state the joint state logged at its time",
        )
    )
    if meta is None:
        checks.append(Check("complete", False, "no final record (the writer was stopped)", "true"))
    else:
        checks.append(Check("complete", meta.get("complete") == "true", meta.get("complete", "missing"), "true"))
    if expect is not None:
        source = "expectations given"
    elif expect_file is not None:
        from ..scenario import Yaml12Loader  # YAML 1.2 numbers (1e-3), as in scenario files

        try:
            expect = yaml.load(expect_file.read_text(), Loader=Yaml12Loader)
        except FileNotFoundError:
            raise BadInput(f"{expect_file}: expectation file not found") from None
        except yaml.YAMLError as e:
            raise BadInput(f"{expect_file}: malformed YAML: {e}") from None
        source = str(expect_file)
        expect = (expect or {}).get("expect", expect or {}) if isinstance(expect, dict) else expect
    else:
        resolved = meta_json(info, "scenario_resolved", path)
        expect, source = resolved.get("expect") or {}, f"{path} (scenario expect:)"
    validate_expectations(expect, source)
    rows = [TargetRow.logged(t, m) for t, m in log["targets"]]
    first = log["first_state"]
    metrics = meta_json(meta, "metrics", path) if meta is not None else {}
    if meta is not None and log.get("counts") is not None:
        # the final record says how many messages the run wrote: a log without them is not that run
        recorded = meta_json(meta, "message_counts", path, "null")
        read = log["counts"]
        if not isinstance(recorded, dict):
            checks.append(
                Check(
                    "messages as recorded", False, "the final record has no message counts", "the counts of a run's log"
                )
            )
        else:
            # (a topic the log never had, a node's /targets, is read 0 and recorded by no count: agreed)
            wrong = {t: (n, recorded.get(t, 0)) for t, n in read.items() if recorded.get(t, 0) != n}
            checks.append(
                Check(
                    "messages as recorded",
                    not wrong,
                    ", ".join(f"{t}: {n} read, {m} recorded" for t, (n, m) in wrong.items())
                    or ", ".join(f"{t} {n}" for t, n in read.items()),
                    "the final record's counts",
                )
            )
    resolved_now = meta_json(info, "scenario_resolved", path)
    if resolved_now.get("trajectory") and metrics.get("tracking") is not None:
        states = log.get("states") or []
        disagrees = tracking_disagrees(
            metrics.get("tracking"), states, resolved_now, log.get("state_rows"), log.get("state_q")
        )
        checks.insert(
            2,
            Check(
                "tracking figures agree with the joint states",
                disagrees is None,
                disagrees or "max, RMS, final error and settling time",
                "the final record's figures, recomputed from the joint states",
            ),
        )
    facts = {
        "status": None if meta is None else meta.get("status", "?"),
        "reason": None if meta is None else meta.get("reason", ""),
        "errors": target_errors(rows, initial_state=(first["q"], first["v"]) if first else None),
        "max_torque": log["max_torque"],
        "max_commanded_torque": log["max_commanded_torque"],
        "mean_stiffness": log.get("mean_stiffness"),
        "events": log["events"],
        "tracking": metrics.get("tracking"),
        "frames": log.get("frames", []) if need_frames else None,
        "measured": measured,
    }
    return checks + evaluate(expect, facts), facts


def evaluate(expect: dict, facts: dict) -> list[Check]:
    """The verdict's checks of a run against its expectations (validated): how it ended, its
    unplanned safety reactions, then every expectation.  facts: ``status``, ``reason`` (None: not
    known, e.g. a log cut off), ``errors`` (TargetErrors), ``max_torque`` (N m, or None: not
    measured), ``events`` (counts by kind), ``tracking`` (TrackingMonitor.as_dict() or None) and
    ``frames`` (/can/frames as (t ns, JSON) pairs, or None: not at hand), ``measured`` (False: a
    log cut off before its first step, whose counts are no measurement: their checks fail)."""
    checks = []
    measured = facts.get("measured", True)
    status = facts.get("status")
    if status is not None:
        want = expect.get("status", "ok")
        reason = facts.get("reason") or ""
        checks.append(Check("run status", status == want, status + (f" ({reason})" if reason else ""), want))
    counts = facts.get("events", {})
    planned = set(expect.get("events", {}))
    unplanned = {k: counts[k] for k in SAFETY_EVENTS if counts.get(k) and k not in planned}
    checks.append(
        Check(
            "no unplanned safety reaction",
            not unplanned and measured,
            ", ".join(f"{k} x{n}" for k, n in unplanned.items()) or ("none" if measured else NOTHING),
            "none (a planned one is named under expect: events)",
        )
    )
    errors = facts["errors"]
    values = {
        "mean_q_error": errors.mean_q,
        "mean_v_error": errors.mean_v,
        "target_q_error": max((e for e, s in zip(errors.q_err, errors.scored, strict=True) if s), default=math.nan),
        "target_v_error": max((e for e, s in zip(errors.v_err, errors.scored, strict=True) if s), default=math.nan),
        "max_torque": math.nan if facts.get("max_torque") is None else facts["max_torque"],
        "max_commanded_torque": math.nan
        if facts.get("max_commanded_torque") is None
        else facts["max_commanded_torque"],
        "mean_stiffness": math.nan if facts.get("mean_stiffness") is None else facts["mean_stiffness"],
    }
    for name, spec in expect.items():
        if name == "status":
            continue
        if name == "events":
            for kind, b in spec.items():
                count = float(counts.get(kind, 0)) if measured else math.nan
                checks.append(_compare(f"events: {kind}", count, bounds(kind, b), ""))
        elif name in TRACKING_METRICS:
            checks.append(
                _compare_joints(name, (facts.get("tracking") or {}).get(name), joint_bounds(name, spec), METRICS[name])
            )
        elif name == "can_frame_period":
            for frame, b in spec.items():
                fid = frame_id("can_frame_period", frame)
                label = f"can_frame_period {frame}"
                if facts.get("frames") is None:
                    checks.append(Check(label, False, "n/a (needs the run's log)", f"{b['period']} s"))
                    continue
                intervals = _frame_periods(facts["frames"], fid)
                if intervals.size == 0:
                    checks.append(Check(label, False, "no two frames of that ID in /can/frames", f"{b['period']} s"))
                    continue
                worst = float(intervals[np.argmax(np.abs(intervals - b["period"]))])
                checks.append(
                    Check(
                        label,
                        bool(np.all(np.abs(intervals - b["period"]) <= b["tol"])),
                        f"{intervals.size} intervals, worst {worst:.6g} s",
                        f"{b['period']} ± {b['tol']} s",
                    )
                )
        else:
            checks.append(_compare(name, float(values[name]), bounds(name, spec), METRICS[name]))
    return checks


def _compare_joints(name: str, values: list | None, bounds: tuple, unit: str) -> Check:
    """Per-joint values against bounds that are numbers (every joint) or lists (one per joint)."""
    lo, hi = bounds
    expected = " and ".join(
        x for x in ((f">= {lo}" if lo is not None else ""), (f"<= {hi}" if hi is not None else "")) if x
    )
    if not values:
        return Check(name, False, "n/a (no trajectory to track in this run)", expected)
    n = len(values)

    def per_joint(b):
        if b is None:
            return [None] * n
        return list(b) + [None] * (n - len(b)) if isinstance(b, list) else [b] * n

    ok = True
    for v, a, b in zip(values, per_joint(lo), per_joint(hi), strict=True):
        if v is None:  # a settling time that never came: later than any bound
            v = math.inf
        if math.isnan(v):
            ok = False
            continue
        ok = ok and (a is None or v >= a) and (b is None or v <= b)
    if (isinstance(lo, list) and len(lo) != n) or (isinstance(hi, list) and len(hi) != n):
        ok = False
        expected += f" (bounds for {len(lo if isinstance(lo, list) else hi)} joints, the run has {n})"
    shown = "[" + ", ".join("never settled" if v is None else _fmt(float(v)) for v in values) + f"] {unit}"
    return Check(name, ok, shown.strip(), expected)


def _scenario_mentions(path: Path, word: str) -> bool:
    """Whether the log's resolved scenario names `word` (read from the metadata index only)."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            for m in make_reader(f).iter_metadata():
                if m.name in ("testbench", "testbench.start") and word in m.metadata.get("scenario_resolved", ""):
                    return True
    except Exception:  # noqa: BLE001 (a damaged file: let the full read say what is wrong)
        return True  # let the full read say what is wrong
    return False


def print_checks(checks: list[Check], out) -> None:
    width = max(len(c.name) for c in checks)
    for c in checks:
        print(
            f"{'PASS' if c.ok else 'FAIL'}  {c.name:<{width}}  {c.value}"
            + (f"  (expected {c.expected})" if not c.ok else ""),
            file=out,
        )
    failed = sum(not c.ok for c in checks)
    print(f"{len(checks) - failed} passed, {failed} failed", file=out)
