"""What a log says, for verify.py to judge: its metadata and the topics the checks need, read
through the MCAP index (or record by record, for ``--partial``, when the writer did not finish),
and the figures measured from them (the largest torques applied and commanded, the mean stiffness)
with the cross-checks of the log against itself (``targets_disagree``, ``tracking_disagrees``).

A file that is no testbench log of a contract version this testbench reads is a BadInput naming
the file and what it is instead.
"""

import json
import math
from pathlib import Path

import numpy as np

from ..errors import BadInput
from ..log import arm_of, joint_state_topic, stiffness_output, stiffness_topic
from ..log.columns import joint_states, layout_of, read_rows
from ..log.contract import READS
from ..log.index import message_json as _loads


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
        # (what the reader raised where the file is cut off is its own wording, an offset that did
        # not fit an integer: said as what it means)
        return _read_partial(path, "cut off or damaged: no footer, summary or index the reader could use")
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
    stiffness = stiffness_output(info)
    targets = [(t, json.loads(data)) for t, data in msgs["/targets"]]
    return _facts(
        meta,
        started,
        _max_abs_torques(states, impulses, rows, tau),
        targets,
        events,
        states,
        first_state,
        None,
        mean_stiffness=_mean_stiffness(msgs.get(stiffness[0], []), stiffness) if stiffness else None,
        frames=msgs.get("/can/frames", []),
        states=states,
        state_rows=rows,
        state_q=None if columns is None else columns[1],
        counts={t: len(m) for t, m in msgs.items()},
    )


def _facts(meta, started, tau_max, targets, events, joint_states, first_state, truncated: str | None, **more) -> dict:
    """What both readers give judge(): the metadata, the torques' maxima, the targets and the
    events, the targets checked against the joint states; more: what the indexed reader has too."""
    return {
        "meta": meta,
        "started": started,
        "max_torque": tau_max[0],
        "max_commanded_torque": tau_max[1],
        "targets": targets,
        "events": events,
        "first_state": first_state,
        "truncated": truncated,
        "disagreement": targets_disagree(targets, joint_states),
        **more,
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
    return _facts(meta, started, _max_abs_torques(states, impulses), targets, events, states, first_state, str(error))
