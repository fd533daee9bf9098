"""The log's topics for Foxglove, beside the log contract's (which stay as they are).

Well-known types (Foxglove SDK ``foxglove.messages``, protobuf, schema from ``get_schema()``):

- ``/log`` (``foxglove.Log``): every event, its level by meaning (``LEVELS``: a replan is debug,
  an unreachable target a warning, a watchdog an error, a dead node fatal), ``name`` the component
  it concerns, ``message`` the kind and its detail, ``file`` the scenario file.
- ``/tf`` (``foxglove.FrameTransforms``): Pinocchio's forward kinematics of the plant, one
  transform per joint frame from its parent (``world`` -> ``joint1`` -> ...), at ``rate_hz``.
- ``/robot`` (``foxglove.SceneUpdate``): the links drawn as cylinders (from each joint to its
  child joint, or to twice the link's centre of mass for the last link) and spheres (joints),
  locked to the joint frames, so that only ``/tf`` moves them; sent at t0 and every second.
- ``/joint_states`` (``foxglove.JointStates``): joint names from the model, q, v, tau, at ``rate_hz``.

JSON topics with named fields (plottable by name, every step or frame):

- ``/<component>/signals``: each FMU component's ports by name, ``{t, inputs: {q: [...]},
  outputs: {tau: [...]}}`` (a Plot path ``/controller/signals.outputs.tau[0]``).
- ``/can/signals``: every frame put on a bus decoded to its DBC signals in physical units,
  ``{t, bus, id, frame, sender, signals: {name: value}}`` (frames failing their CRC are left out:
  their values mean nothing; ``/can/frames`` keeps them raw).
- ``/can/load``: per bus, the share of its bit rate used over the last batch of steps (0.1 s at
  2 ms), ``{t, bus, load, frames}``.

Times are integer nanoseconds of simulated time (``log_time``), as every other topic.
"""

from __future__ import annotations

import json
import math
from collections import deque
from typing import Any, ClassVar

import numpy as np
import orjson

from . import wire
from .scene import robot_entities, robot_scene

LEVELS = {  # foxglove.LogLevel: 1 debug, 2 info, 3 warning, 4 error, 5 fatal
    "replan": 1,
    "can_summary": 2,
    "impulse": 2,
    "watchdog_cleared": 2,
    "fault": 3,
    "unreachable": 3,
    "can_error": 3,
    "deadline_miss": 3,
    "interrupted": 3,
    "terminate_failed": 3,
    "watchdog": 4,
    "bus_overload": 4,
    "instability": 4,
    "tracking_limit": 4,
    "failure": 4,
    "nonfinite": 5,
    "node_died": 5,
}
FMU_LOG_LEVELS = {0: 2, 1: 3, 2: 3, 3: 4, 4: 5}  # FMI status -> level (ok info, warning/discard, error, fatal)
DEFAULT_RATE_HZ = 60.0  # what a viewer needs of /tf and /joint_states
LATER_MAX = 64  # deferred topics waiting for a paced loop's slack, at most (FoxgloveTopics.idle)
FIRST_JOB_NS = 250_000  # what a deferred topic is taken to need before it was timed once
ROBOT_EVERY_NS = 1_000_000_000
# the well-known topics: each carries the Foxglove SDK's message of this name, its schema the SDK's
WELL_KNOWN = {"/log": "Log", "/tf": "FrameTransforms", "/robot": "SceneUpdate", "/joint_states": "JointStates"}


def message_types():
    import foxglove.messages as fm

    return fm


def _summary(kind: str, detail: dict) -> str:
    """One readable line for an event: its kind, then its detail as key=value."""
    parts = []
    for k, v in detail.items():
        if isinstance(v, float):
            v = f"{v:.6g}"
        elif isinstance(v, (dict, list)):
            v = json.dumps(v, separators=(",", ":"), default=str)
        parts.append(f"{k}={v}")
    text = f"{kind}: {' '.join(parts)}" if parts else kind
    return text if len(text) <= 2000 else text[:1997] + "..."


class FoxgloveTopics:
    """Writes the topics above through an MCAP writer (testbench/log/writer.py, or the live tee).

    plant: the PlantComponent (model, its q/v/tau views); fmus: the FMU components whose ports
    go to ``/<name>/signals``; network: the CAN network, or None; rate_hz: of /tf and
    /joint_states (None: DEFAULT_RATE_HZ); source: the scenario file, for /log's ``file``."""

    def __init__(
        self,
        writer,
        plant,
        fmus=(),
        network=None,
        rate_hz: float | None = None,
        source: str = "",
        h_ns: int = 1,
        t0_ns: int = 0,
        rows=None,
    ) -> None:
        import pinocchio as pin

        self.fm = fm = message_types()
        L = fm.LogLevel
        self.levels = {1: L.Debug, 2: L.Info, 3: L.Warning, 4: L.Error, 5: L.Fatal}
        self.pin = pin
        self.writer = writer
        self.plant = plant
        self.model = plant.model
        self.data = self.model.createData()
        self.source = source
        self.h_ns, self.t0_ns = h_ns, t0_ns  # the master's step: which steps a multi-rate FMU took
        self.counts: dict[str, int] = {}
        rate = DEFAULT_RATE_HZ if rate_hz is None else float(rate_hz)
        self.every_ns = max(1, round(1e9 / rate))
        self.next_viz = 0
        self.next_robot = 0
        self.later: deque | None = None  # a paced run's topics drawn in its slack (defer)
        self._cost: dict = {}  # (idle) each deferred job's longest time, ns
        self._entities: list[bytes] | None = None  # /robot's, encoded once (viz/scene.py)
        self.channels = {}
        for topic, message in WELL_KNOWN.items():
            schema = getattr(fm, message).get_schema()
            sid = writer.register_schema(name=schema.name, encoding=schema.encoding, data=bytes(schema.data))
            self.channels[topic] = writer.register_channel(topic=topic, message_encoding="protobuf", schema_id=sid)
        self.fmus: list[tuple[Any, ...]] = []
        for c in fmus:
            if c is None:
                continue
            topic = f"/{c.name}/signals"
            schema = {
                "type": "object",
                "title": f"testbench.{c.name}.signals",
                "description": f"{c.name}'s ports by name: inputs for the step starting at t, outputs after it",
                "properties": {
                    "t": {"type": "number", "description": "start of the step, s"},
                    "inputs": {
                        "type": "object",
                        "properties": {
                            p.name: {"type": "array", "items": {"type": ["number", "null"]}, "description": p.unit}
                            for p in c.inputs
                        },
                    },
                    "outputs": {
                        "type": "object",
                        "properties": {
                            p.name: {"type": "array", "items": {"type": ["number", "null"]}, "description": p.unit}
                            for p in c.outputs
                        },
                    },
                },
                "required": ["t", "inputs", "outputs"],
            }
            sid = writer.register_schema(name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode())
            cid = writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            msg = {
                "t": 0.0,
                "inputs": {p.name: c.view(p.name) for p in c.inputs},
                "outputs": {p.name: c.view(p.name) for p in c.outputs},
            }
            self.fmus.append((topic, cid, msg, [], c))
            if rows is not None:  # the C hot path batches them as rows (log.JsonRows)
                every = (c.every, c.phase) if (c.every, c.phase) != (1, 0) else None
                rows.add(msg, "start", every, False, cid, lambda n, topic=topic: self._count(topic, n))
        self._rows = rows
        self._signal_block: np.ndarray | None = None  # the C path's rows of decoded frames (_decoder)
        self._c_decoders: dict = {}  # frame id -> its C decoder (an RxFrame), for decode_frames
        self._c_templates: dict = {}  # (frame id, bus, sender) -> its RowTemplate, for decode_frames
        self._templates: dict = {}  # (frame, bus, sender) -> the pieces of its C-formatted JSON
        self.network = network
        self.decoders: dict = {}
        if network is not None:
            for topic, title, description, properties in (
                (
                    "/can/signals",
                    "testbench.CanSignals",
                    "A frame put on a CAN bus, decoded to its DBC signals (physical units)",
                    {
                        "id": {"type": "integer"},
                        "frame": {"type": "string", "description": "DBC message name"},
                        "sender": {"type": "string"},
                        "signals": {"type": "object", "description": "signal name -> physical value"},
                    },
                ),
                (
                    "/can/load",
                    "testbench.CanLoad",
                    "Share of a bus's bit rate used since the previous message",
                    {
                        "load": {"type": "number", "description": "0..1"},
                        "frames": {"type": "integer", "description": "frames carried since the previous message"},
                    },
                ),
            ):
                fields = {"t": {"type": "number", "description": "simulated time, s"}, "bus": {"type": "string"}}
                fields.update(properties)
                schema = {
                    "type": "object",
                    "title": title,
                    "description": description,
                    "properties": fields,
                    "required": list(fields),
                }
                sid = writer.register_schema(name=title, encoding="jsonschema", data=json.dumps(schema).encode())
                self.channels[topic] = writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        self.buses = [(name, b, [b.bits_total, b.steps, b.frames]) for name, b in getattr(network, "buses", {}).items()]
        self.names = [self.model.names[j] for j in range(1, self.model.njoints)]
        self.parents = [
            "world" if self.model.parents[j] == 0 else self.model.names[self.model.parents[j]]
            for j in range(1, self.model.njoints)
        ]
        # /tf's and /joint_states' fixed parts, encoded once (viz/wire.py)
        self._tf_frames = [
            (j, wire.string(2, self.parents[j - 1]) + wire.string(3, self.names[j - 1]))
            for j in range(1, self.model.njoints)
        ]
        self._joint_names = [wire.string(1, name) for name in self.names]

    def _count(self, topic: str, n: int = 1) -> None:
        self.counts[topic] = self.counts.get(topic, 0) + n

    def _timestamp(self, t_ns: int):
        s, ns = divmod(t_ns, 1_000_000_000)
        return self.fm.Timestamp(sec=s, nsec=ns)

    # -- /log --------------------------------------------------------------------------------
    def event(self, t_ns: int, kind: str, detail: dict) -> None:
        if self.later is not None and self._later_events:  # (a late step's deadline_miss: in the slack)
            self.later.append((self._log, t_ns, kind, dict(detail)))
        else:
            self._log(t_ns, kind, detail)

    def _log(self, t_ns: int, kind: str, detail: dict) -> None:
        level = LEVELS.get(kind, 2)
        if kind == "fmu_log":
            level = FMU_LOG_LEVELS.get(int(detail.get("status", 0)), 3)
        name = str(detail.get("component") or detail.get("node") or "testbench")
        msg = self.fm.Log(
            timestamp=self._timestamp(t_ns),
            level=self.levels[level],
            message=_summary(kind, detail),
            name=name,
            file=self.source,
            line=0,
        )
        self.writer.add_message(self.channels["/log"], t_ns, msg.encode(), t_ns)
        self._count("/log")

    # -- per step ----------------------------------------------------------------------------
    def sample(self, t_ns: int, step_start_ns: int | None) -> None:
        """After a step (or at t0): the FMUs' named signals of the step that started at
        step_start_ns (None at t0), and the viewer's topics when they are due."""
        if step_start_ns is not None and self._rows is None:
            for _topic, _cid, msg, batch, c in self.fmus:
                if c.every != 1 and ((step_start_ns - self.t0_ns) // self.h_ns - c.phase) % c.every:
                    continue  # a component of a multi-rate system: its own steps only
                msg["t"] = step_start_ns * 1e-9
                batch.append((step_start_ns, orjson.dumps(msg, option=orjson.OPT_SERIALIZE_NUMPY)))
        if t_ns >= self.next_viz:  # on an absolute schedule: 60 Hz on average, whatever the step
            self.next_viz += self.every_ns * (1 + (t_ns - self.next_viz) // self.every_ns)
            q, v, tau = self.plant.view("q"), self.plant.view("v"), self.plant.view("tau_applied")
            if self.later is None:
                self._kinematics(t_ns, q, v, tau)
            else:  # (the state of now, drawn later)
                self.later.append((self._kinematics, t_ns, q.copy(), v.copy(), tau.copy()))
        if t_ns >= self.next_robot:
            self.next_robot += ROBOT_EVERY_NS * (1 + (t_ns - self.next_robot) // ROBOT_EVERY_NS)
            if self.later is None:
                self._robot(t_ns)
            else:
                self.later.append((self._robot, t_ns))

    def defer(self, events: bool = True) -> None:
        """From now on the viewer's topics, and /log's message of each event (events), are drawn
        in the loop's slack (``idle``), not in the step they are of: a paced run.  Their numbers
        are the step's, copied then; their messages and log times are what they would be; they
        reach the file later.  (events False: where the slack is too short for the log's
        batches, a /log job waiting would hand every late step's successor to Python for it.)"""
        self.later = deque()
        self._later_events = events

    _later_events = False

    def idle(self, until_ns: int, clock) -> int:
        """A paced loop's time before its next deadline: the deferred topics, oldest first, each
        only if it fits before ``until_ns`` by the longest it took so far (once LATER_MAX wait,
        the oldest goes whatever the time: the queue stays bounded); the topics drawn."""
        later, cost = self.later, self._cost
        drawn = 0
        while later:
            job = later[0]
            start = clock()
            if start + cost.get(job[0], FIRST_JOB_NS) > until_ns and len(later) < LATER_MAX:
                return drawn
            later.popleft()
            job[0](*job[1:])
            drawn += 1
            took = clock() - start
            # (the longest, forgotten by a quarter a call: a first call's cold start is not every call's)
            cost[job[0]] = max(took, cost.get(job[0], 0) * 3 // 4)
        return drawn

    @property
    def pending(self) -> bool:
        """Whether deferred topics wait for the slack (idle)."""
        return bool(self.later)

    def drain(self) -> None:
        """What the slack did not draw yet (the log's end)."""
        while self.later:
            job = self.later.popleft()
            job[0](*job[1:])

    def next_step(self, k: int) -> int:
        """The first master step from k on after which sample writes topics (the viewer's, on
        their schedules): the logger's stretches end there (testbench/loops.py)."""
        due = min(self.next_viz, self.next_robot)
        return max(k, -(-(due - self.t0_ns) // self.h_ns) - 1)

    def flush(self, t_ns: int | None = None) -> None:
        for topic, cid, _msg, batch, _ in self.fmus:
            if batch:
                self.writer.add_messages(cid, batch)
                self._count(topic, len(batch))
                batch.clear()
        if t_ns is not None and self.buses:
            for name, b, last in self.buses:
                steps = b.steps - last[1]
                if steps <= 0:
                    continue
                load = (b.bits_total - last[0]) / steps / b.bits_per_step if b.bits_per_step else 0.0
                data = orjson.dumps({"t": t_ns * 1e-9, "bus": name, "load": load, "frames": b.frames - last[2]})
                self.writer.add_message(self.channels["/can/load"], t_ns, data, t_ns)
                self._count("/can/load")
                last[:] = [b.bits_total, b.steps, b.frames]

    def _kinematics(self, t_ns: int, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> None:
        qs = q.tolist()
        if not all(map(math.isfinite, qs)):  # (np.isfinite took 50 us here, on this 60 Hz path)
            return  # a diverged run: no transform to draw
        self.pin.forwardKinematics(self.model, self.data, q)
        stamp = wire.field(1, wire.timestamp(t_ns))
        liMi, xyzquat, transform = self.data.liMi, self.pin.SE3ToXYZQUAT, wire.frame_transform
        # (translation, then the quaternion as Pinocchio's coeffs, (x, y, z, w)), in one call a joint
        tf = b"".join(transform(stamp, frames, *xyzquat(liMi[j]).tolist()) for j, frames in self._tf_frames)
        self.writer.add_message(self.channels["/tf"], t_ns, tf, t_ns)
        self._count("/tf")
        state = wire.joint_state
        joints = b"".join(
            state(name, a, b, c) for name, a, b, c in zip(self._joint_names, qs, v.tolist(), tau.tolist(), strict=True)
        )
        self.writer.add_message(self.channels["/joint_states"], t_ns, stamp + joints, t_ns)
        self._count("/joint_states")

    def _robot(self, t_ns: int) -> None:
        if self._entities is None:  # (the scene is the same at every time but its stamps)
            self._entities = robot_entities(self.fm, self.model, self.names)
        data = robot_scene(self._entities, t_ns)
        self.writer.add_message(self.channels["/robot"], t_ns, data, t_ns)
        self._count("/robot")

    # -- /can/signals --------------------------------------------------------------------------
    def _decoder(self, frame_id: int):
        """(name, signal names, decode, JSON heads, C decoder | None, integer signals) of a DBC
        frame, decoded by the compiled decoder the receivers use (testbench/can/codec.py), or
        None if the DBC lacks it.  The C decoder (with the C hot path, where it takes the frame)
        writes a row [t, counter, signals...] of self._signal_block."""
        from ..can.codec import FrameCodec

        try:
            m = self.network.db.get_message_by_frame_id(frame_id)
        except KeyError:
            return None
        # (as the network sends it: a secured frame's payload is its wire bytes' first dlc)
        codec = self.network.codec_of(m) if hasattr(self.network, "codec_of") else FrameCodec(m)
        names = [x.name for x in codec.signals]
        # the signals the Python decoder gives as int (raw, no scale or offset): JSON integers
        ints = [x.scale == 1 and not x.offset for x in codec.signals]
        rx = None
        if self._rows is not None:
            from ..speedups import speedups

            dlc, counter, checksum, seed = codec.c_layout()
            width = 2 + len(names)
            self._block_for(0, width)
            try:
                rx = speedups.RxFrame(
                    dlc,
                    codec.c_rx_signals(names, list(range(2, width))),
                    counter,
                    checksum,
                    seed,
                    np.zeros(width),
                    codec.c_secoc(),
                )
            except (ValueError, TypeError):
                rx = None  # (a signal wider than 53 bits: decoded in Python)
        decode = codec.compile_decoder(names)
        if codec.secured is not None:
            decode = _payload_first(decode, codec.dlc)
        return m.name, names, decode, {}, rx, ints, codec.counter is not None

    def _head(self, dec, bus: str, sender: str) -> bytes:
        """The fixed part of a frame's JSON, formatted once per (frame, bus, sender)."""
        name, prefix = dec[0], dec[3]
        head = prefix.get((bus, sender))
        if head is None:
            head = prefix[(bus, sender)] = (
                f'"bus":{json.dumps(bus)},"id":{self._frame_id(dec)},'
                f'"frame":{json.dumps(name)},"sender":{json.dumps(sender)},'
                f'"signals":'
            ).encode()
        return head

    def _frame_id(self, dec) -> int:
        return self.network.db.get_message_by_name(dec[0]).frame_id

    def _template(self, dec, bus: str, sender: str) -> Any:
        """The message of a C-decoded row, as the Python decoder's message is made (JsonRows
        pieces: "t", then each signal, then the counter)."""
        templates = self._templates
        key = (dec[0], bus, sender)
        t = templates.get(key)
        if t is None:
            _, names, _, _, _, ints, has_counter = dec
            pieces: list[Any] = [b'{"t":', (0, 1, 0), b"," + self._head(dec, bus, sender) + b"{"]
            for i, (n, is_int) in enumerate(zip(names, ints, strict=True)):
                pieces += [(b"," if i else b"") + orjson.dumps(n) + b":", (2 + i, 3 + i, 2 if is_int else 0)]
            if has_counter:
                pieces += [(b"," if names else b"") + b'"counter":', (1, 2, 2)]
            pieces.append(b"}}")
            from ..speedups import speedups

            t = templates[key] = speedups.RowTemplate(tuple(pieces))
        return t

    def _frame_py(self, msg, bus: str, sender: str):
        """(log time, JSON) of one frame, or None: not in the DBC (a babbler's frames) or not
        decodable; /can/frames has those raw."""
        key = msg.arbitration_id
        dec = self.decoders.get(key)
        if dec is None:
            dec = self.decoders[key] = self._decoder(key)
        return None if dec is None else self._decode_py(dec, msg, bus, sender)

    def _block_for(self, rows: int, width: int) -> np.ndarray:
        """The decoded frames' block, grown to at least rows (64) x width (the widest frame's
        signals and two)."""
        block = self._signal_block
        if block is None or len(block) < rows or block.shape[1] < width:
            grown = (
                max(64, rows, len(block) if block is not None else 0),
                max(width, block.shape[1] if block is not None else 0),
            )
            block = self._signal_block = np.zeros(grown)
        return block

    def _frames_c(self, frames):
        """The /can/signals messages of the frames: a RowBatch, or a list where the twin made some."""
        from ..speedups import speedups

        block = self._block_for(len(frames), 2)
        templates, times, left = speedups.decode_frames(frames, self._c_decoders, self._c_templates, block)
        made: Any = []
        if templates:
            cells = speedups.RowCells(
                orjson.dumps(block[: len(templates)], option=orjson.OPT_SERIALIZE_NUMPY), block.shape[1]
            )
            made = speedups.RowBatch(cells, templates, None, times)  # (written straight into the chunk)
        if not left:
            return made
        made = list(made)
        # frames C left: the twin's message for each, in frame order (and their decoders and
        # templates made, so that the next batch decodes them in C)
        out, done = [], 0
        for j, rows_before in left:
            out += made[done:rows_before]
            done = rows_before
            msg, bus, sender = frames[j]
            m = self._frame_py(msg, bus, sender)
            dec = self.decoders.get(msg.arbitration_id)
            if dec is not None and dec[4] is not None:
                self._c_decoders[msg.arbitration_id] = dec[4]
                self._c_templates[(msg.arbitration_id, bus, sender)] = self._template(dec, bus, sender)
            if m is not None:
                out.append(m)
        return out + made[done:]

    def _decode_py(self, dec, msg, bus: str, sender: str):
        """(log time, JSON) of one frame by the Python decoder, or None (the twin of the C rows)."""
        names, decode = dec[1], dec[2]
        try:
            values, counter, crc_ok, _ = decode(msg.data)
        except Exception:  # noqa: BLE001 (C or Python decoder: a short or damaged frame raises whatever its codec raises)
            return None  # a short frame (fault injection): /can/frames has it raw
        if not crc_ok:
            return None  # a corrupted frame: its values mean nothing; /can/frames has it raw
        t_ns = round(msg.timestamp * 1e9)
        sig = dict(zip(names, values, strict=True))
        if counter >= 0:
            sig["counter"] = counter
        return t_ns, b'{"t":' + orjson.dumps(t_ns * 1e-9) + b"," + self._head(dec, bus, sender) + orjson.dumps(
            sig
        ) + b"}"

    def frames(self, frames) -> None:
        """The frames the network put on its buses (python-can Message, bus, sender), decoded:
        with the C hot path into rows of a block (_speedups.decode_frames) that a RowBatch
        makes the messages of, as JsonRows does; the frames C cannot finish, and all of them
        without it, by the compiled Python decoder (_decode_py, the twin)."""
        if not frames or self.network is None:
            return
        if self._rows is None:
            batch = [m for m in (self._frame_py(*f) for f in frames) if m is not None]
        else:
            batch = self._frames_c(frames)
        if batch:
            self.writer.add_messages(self.channels["/can/signals"], batch)
            self._count("/can/signals", len(batch))


class NoTopics:
    """What the logger calls when the Foxglove topics are off (scenario ``foxglove: {topics: false}``)."""

    counts: ClassVar[dict] = {}  # always empty: nothing is counted

    def defer(self, events: bool = True) -> None:
        pass

    def idle(self, until_ns: int, clock) -> int:
        return 0

    pending = False

    def drain(self) -> None:
        pass

    def event(self, t_ns, kind, detail) -> None:
        pass

    def sample(self, t_ns, step_start_ns) -> None:
        pass

    def next_step(self, k: int) -> int:
        return 1 << 62  # (never)

    def flush(self, t_ns=None) -> None:
        pass

    def frames(self, frames) -> None:
        pass


def _payload_first(decode, n: int):
    """A decoder of a secured frame's payload: its wire bytes' first n (the SecOC trailer after)."""
    return lambda d: decode(d[:n])
