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
measured, ``verify`` on what a log holds.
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
from ..log import arm_of, joint_state_topic, meta_json, stiffness_output, stiffness_topic
from ..log.columns import joint_states, layout_of, read_rows
from ..log.contract import CLASSIC_FRAMES, CONTRACT_VERSION, READS
from ..log.index import message_json as _loads
from ..metrics import TRACKING_METRICS, TargetRow, target_errors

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


def read_log(path: Path, partial: bool, need_frames: bool = False):
    """Metadata and the messages of the topics verify needs; BadInput if it is no testbench log.
    The joint states' torques are read always (max_torque, max_commanded_torque); the frames only
    when need_frames."""
    from ..log.index import CorruptChunk, Unindexed, read_topics, require_mcap

    require_mcap(path)
    try:
        records, msgs = read_topics(
            path,
            ["/targets", "/events"] + (["/can/frames"] if need_frames else []),
            more=lambda md: joint_state_topic(md) + stiffness_topic(md),
        )
    except Unindexed as e:
        if not partial:
            raise BadInput(
                f"{path}: truncated MCAP ({e}: the writer did not finish); use --partial to verify what it holds"
            ) from None
        return _read_partial(path, e)
    except Exception as e:  # mcap, zstd/lz4, CRC: each their own kind of damage  # noqa: BLE001
        if not partial or isinstance(e, CorruptChunk):
            what = "corrupt" if isinstance(e, CorruptChunk) else "unreadable or truncated"
            raise BadInput(
                f"{path}: {what} MCAP ({type(e).__name__}: {e})"
                + ("" if isinstance(e, CorruptChunk) else "; use --partial to verify what it holds")
            ) from None
        return _read_partial(path, e)
    meta, started = records.get("testbench"), records.get("testbench.start")
    info = meta or started
    if info is None:
        raise BadInput(f"{path}: not a testbench log (no testbench metadata)")
    if info.get("contract_version") not in READS:
        raise BadInput(
            f"{path}: a log of contract version {info.get('contract_version')!r}; "
            f"this testbench reads versions {', '.join(READS)}"
        )
    states = [m for topic in joint_state_topic(records) for m in msgs[topic]]
    first_state = json.loads(states[0][1]) if states else None
    events: dict[str, int] = {}
    impulses = []
    for t, data in msgs["/events"]:
        event = _loads(data)
        kind = event["kind"]
        events[kind] = events.get(kind, 0) + 1
        if kind == "impulse":
            try:
                impulses.append((t, int(event["detail"]["joint"]) - 1, float(event["detail"]["torque"])))
            except (KeyError, TypeError, ValueError):
                raise BadInput(f"{path}: an impulse event at {t} ns without its joint and torque") from None
    # the torques and the tracking figures' q: the writer's rows straight into arrays, else each
    # row decoded (once) as JSON
    columns = joint_states(states)
    rows = None if columns is not None else [_loads(data) for _, data in states]
    tau = None if columns is None else np.where(np.isnan(columns[3]), math.inf, columns[3])  # (a null: inf)
    tau_max = _max_abs_torques(states, impulses, rows, tau)
    stiffness = stiffness_output(info)
    targets = [(t, json.loads(data)) for t, data in msgs["/targets"]]
    disagreement = targets_disagree(targets, states)
    return {
        "meta": meta,
        "started": started,
        "max_torque": tau_max[0],
        "max_commanded_torque": tau_max[1],
        "mean_stiffness": _mean_stiffness(msgs.get(stiffness[0], []), stiffness) if stiffness else None,
        "targets": targets,
        "events": events,
        "first_state": first_state,
        "truncated": None,
        "frames": msgs.get("/can/frames", []),
        "disagreement": disagreement,
        "states": states,
        "state_rows": rows,
        "state_q": None if columns is None else columns[1],
        "counts": {t: len(m) for t, m in msgs.items()},
    }


def targets_disagree(targets: list[tuple[int, dict]], states: list[tuple[int, bytes]]) -> str | None:
    """Where the judged figures' source, /targets, disagrees with the raw stream they were taken
    from: each target's q and v are the arm's joint state logged at that time, exactly (one
    buffer wrote both).  A log with one topic rewritten is caught here; None: they agree."""
    if not targets:
        return None
    times = np.array([t for t, _ in states], dtype=np.int64)
    for t, m in targets:
        k = int(np.searchsorted(times, t))
        if k >= len(times) or times[k] != t:
            return f"target {m.get('index')} at {t * 1e-9:.6g} s: no joint state at that time"
        state = json.loads(states[k][1])
        for key in ("q", "v"):
            if state.get(key) != m.get(key):
                return (
                    f"target {m.get('index')} at {t * 1e-9:.6g} s: {key} {m.get(key)} in /targets, "
                    f"{state.get(key)} in the joint state"
                )
    return None


def tracking_disagrees(
    recorded: dict | None,
    states: list[tuple[int, bytes]],
    resolved: dict,
    rows: list[dict] | None = None,
    q: np.ndarray | None = None,
) -> str | None:
    """Where the tracking figures of the final record disagree with the ones recomputed from the
    joint states and the scenario's trajectory (the monitor's arithmetic: e = q - q_d(t - dt),
    every logged state, the band of its settling time as the scenario sets it); None: they
    agree (to 1e-6 of each figure: the sums run in another order) or there is nothing to check.
    rows: the states decoded, or q: their positions (null as NaN), where the caller has them."""
    tr = resolved.get("trajectory")
    if not tr or not states or not isinstance(recorded, dict):
        return None
    dt = (resolved.get("resolved") or {}).get("dt_ns", 0) * 1e-9
    t = np.array([time * 1e-9 for time, _ in states])
    if q is None:
        rows = rows if rows is not None else [_loads(data) for _, data in states]
        q = np.array([r["q"] for r in rows], dtype=float)  # (a null: numpy makes it NaN)
    q_i = np.atleast_1d(np.asarray(tr["q_initial"] if tr.get("q_initial") is not None else q[0], dtype=float))
    q_f = np.atleast_1d(np.asarray(tr["q_final"], dtype=float))
    ts = np.maximum(0.0, t - dt - tr.get("t_start", 0.0))
    ref = q_f - (q_f - q_i) * np.exp(-tr["alpha"] * ts * ts)[:, None]  # trajectory.exp_square, every sample at once
    e = q - ref
    band = (resolved.get("monitor") or {}).get("settle_band")
    band = (
        np.broadcast_to(np.asarray(band, dtype=float), q_f.shape)
        if band is not None
        else np.maximum(0.02 * np.abs(q_f - q_i), 1e-3)
    )
    settle = []
    for j in range(e.shape[1]):
        out = np.nonzero(np.abs(e[:, j]) > band[j])[0]
        settle.append(0.0 if not out.size else None if out[-1] == len(t) - 1 else round(t[out[-1]] - t[0] + dt, 9))
    mine = {
        "max_tracking_error": np.max(np.abs(e), axis=0),
        "rms_tracking_error": np.sqrt(np.mean(e * e, axis=0)),
        "final_tracking_error": e[-1],
    }
    for name, values in mine.items():
        theirs = recorded.get(name)
        if (
            not isinstance(theirs, list)
            or len(theirs) != len(values)
            or not np.allclose(
                np.asarray([math.nan if x is None else x for x in theirs], dtype=float),
                values,
                rtol=1e-6,
                atol=1e-12,
                equal_nan=True,
            )
        ):
            return f"{name}: {theirs} in the final record, {[float(f'{x:.6g}') for x in values]} from the joint states"
    theirs = recorded.get("settling_time")
    if isinstance(theirs, list) and len(theirs) == len(settle):
        for j, (a, b) in enumerate(zip(theirs, settle, strict=True)):
            if (a is None) != (b is None) or (a is not None and abs(a - b) > 1.5 * dt + 1e-9):
                return f"settling_time of joint {j + 1}: {a} in the final record, {b} from the joint states"
    return None


def _max_abs_torques(
    states: list[tuple[int, bytes]],
    impulses: list[tuple[int, int, float]],
    rows: list[dict] | None = None,
    tau: np.ndarray | None = None,
) -> tuple[float | None, float | None]:
    """(largest |tau| applied, largest |tau| commanded) over the joint states, N m, any joint.  The
    commanded torque is the applied one less the impulses (t ns, 0-based joint, N m) acting over
    the step each state ends: what the controller asked for.  Our writer puts tau last
    ('...,"tau":[a,b]}'), so the arrays are cut out of the bytes and parsed at once; any other
    layout, or a null, is parsed as JSON.  tau: the caller's array of them (inf for a null), if it has one.
    (None, None) without a joint state's torque: nothing measured (a log cut off before its first
    step), which a bound on them fails, never passes as 0 N m."""
    if not states:
        return None, None
    tau = tau if tau is not None else _tau_matrix(states, rows)
    if not tau.size:
        return None, None
    applied = float(np.max(np.abs(tau)))
    if not impulses:
        return applied, applied
    times = np.array([t for t, _ in states], dtype=np.int64)
    commanded = tau.copy()
    for t, j, torque in impulses:
        k = int(np.searchsorted(times, t, side="right"))  # the state at the end of the step it acts in
        if k < len(times) and 0 <= j < commanded.shape[1]:
            commanded[k, j] -= torque
    return applied, float(np.max(np.abs(commanded)))


def _mean_stiffness(messages: list[tuple[int, bytes]], where: tuple[str, int, int]) -> float | None:
    """The mean of the controller's k output (N m/rad) over its logged steps and joints (None
    without messages, or where one is null or too short)."""
    _, offset, size = where
    if not messages:
        return None
    y = _last_array(messages, "y")
    if y.shape[1] < offset + size:
        return None
    k = y[:, offset : offset + size]
    return float(k.mean()) if np.isfinite(k).all() else None


def _tau_matrix(states: list[tuple[int, bytes]], rows: list[dict] | None = None) -> np.ndarray:
    """The joint states' tau as a (states, joints) array (inf for a null); from their decoded
    rows where given (every row of one length, no null), else cut out of the bytes."""
    if rows is not None:
        try:
            if not any(None in r["tau"] for r in rows):
                tau = np.array([r["tau"] for r in rows], dtype=float)
                if tau.ndim == 2 and len(tau) == len(states):
                    return tau
        except (KeyError, TypeError, ValueError):
            pass  # (said by the path below as before)
    return _last_array(states, "tau")


def _last_array(messages: list[tuple[int, bytes]], key: str) -> np.ndarray:
    """The array ``key`` of every message as a (messages, elements) array (inf for a null; a
    shorter row padded with 0).  The writer's rows are parsed straight into an array
    (log/columns.py); other rows that end with it ('...,"tau":[a,b]}') have it cut out of the
    bytes and parsed at once; any other layout is parsed as JSON."""
    layout = layout_of(messages[0][1]) if messages else None
    if layout is not None:  # the writer's rows: parsed straight into an array (log/columns.py)
        start = 0
        for name, width in layout:
            if name == key.encode() and width:
                parsed = read_rows(messages, layout)
                if parsed is not None:
                    array = np.ascontiguousarray(parsed[:, start : start + width])
                    array[np.isnan(array)] = math.inf  # (a NaN there is a null in the log)
                    return array
                break
            start += width or 1
    mark = b'"' + key.encode() + b'":['
    slices = []
    for _, data in messages:
        at = data.rfind(mark)
        if at < 0 or not data.endswith(b"]}") or data.find(b"]", at) != len(data) - 2:
            break
        slices.append(data[at + len(mark) : -2])
    else:
        joined = b",".join(slices)
        if b"null" not in joined:
            flat = np.array(joined.split(b","), dtype=float) if joined else np.zeros(0)
            if flat.size % len(messages) == 0:
                return flat.reshape(len(messages), -1)
    rows = [[math.inf if x is None else x for x in json.loads(data)[key]] for _, data in messages]
    width = max(len(r) for r in rows)
    return np.array([r + [0.0] * (width - len(r)) for r in rows], dtype=float)


def _read_partial(path: Path, error) -> dict:
    """What a truncated log holds, read record by record until it ends."""
    from mcap.records import Channel, Message, Metadata
    from mcap.stream_reader import StreamReader

    channels, meta, started = {}, None, None
    states, impulses, targets, first_state = [], [], [], None
    events: dict[str, int] = {}
    try:
        for record in StreamReader(open(path, "rb"), skip_magic=False, emit_chunks=False).records:
            if isinstance(record, Channel):
                channels[record.id] = record.topic
            elif isinstance(record, Metadata):
                if record.name == "testbench":
                    meta = dict(record.metadata)
                elif record.name == "testbench.start":
                    started = dict(record.metadata)
            elif isinstance(record, Message):
                topic = channels.get(record.channel_id)
                arm = arm_of(started)
                states_topic = f"/{arm}/joint_state" if arm is not None else None
                if topic not in (states_topic, "/targets", "/events"):
                    continue  # (the Foxglove topics are protobuf, and not what verify reads)
                msg = json.loads(record.data)
                if topic == states_topic:
                    first_state = first_state or msg
                    states.append((record.log_time, record.data))
                elif topic == "/targets":
                    targets.append((record.log_time, msg))
                elif topic == "/events":
                    events[msg["kind"]] = events.get(msg["kind"], 0) + 1
                    if msg["kind"] == "impulse":
                        impulses.append(
                            (record.log_time, int(msg["detail"]["joint"]) - 1, float(msg["detail"]["torque"]))
                        )
    except Exception:  # the truncation point: keep what came before it  # noqa: BLE001
        pass
    if meta is None and started is None:
        raise BadInput(f"{path}: not a readable testbench log ({error})")
    tau_max = _max_abs_torques(states, impulses)
    return {
        "meta": meta,
        "started": started,
        "max_torque": tau_max[0],
        "max_commanded_torque": tau_max[1],
        "targets": targets,
        "events": events,
        "disagreement": targets_disagree(targets, states),
        "first_state": first_state,
        "truncated": str(error),
    }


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
    rows = [
        TargetRow(
            m["index"],
            t,
            m["q_target"],
            m["v_target"],
            [math.nan if x is None else x for x in m["q"]],
            [math.nan if x is None else x for x in m["v"]],
        )
        for t, m in log["targets"]
    ]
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
            wrong = {t: (n, recorded.get(t)) for t, n in read.items() if recorded.get(t) != n}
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
