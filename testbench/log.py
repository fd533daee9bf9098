"""The MCAP run log (DESIGN.md, log contract, version 1).

JSON messages with jsonschema schemas, ``log_time`` = simulated time in integer nanoseconds.
Topics: ``/plant/joint_state`` (every step), ``/targets`` (at each target time), ``/events``
(when they happen), ``/controller/io`` (every step: the controller's input vector and its output
vector, in the port order the metadata's ``components`` lists; what ``testbench replay`` feeds
and compares).  Metadata: ``testbench.start`` (written first: scenario, versions,
components) and ``testbench`` (written last, with the same content plus the ``complete`` flag
and how the run ended).  A log without the ``testbench`` record was not finished (the writer was
killed): readers treat it as incomplete.

A system (a scenario's ``components:`` list) generalises the two per-step topics: every
Pinocchio plant logs ``/<name>/joint_state`` and every FMU ``/<name>/io``, each at its own
steps; the shorthand's plant and controller are named ``plant`` and ``controller``, so their
topics keep the names above.

``McapLogger`` is a master observer.
"""
from __future__ import annotations

import json
import math
from binascii import hexlify
from pathlib import Path

import orjson

from .errors import BadInput
from .mcapwrite import McapWriter
from .speedups import speedups

CONTRACT_VERSION = "1"
PROFILE = ""  # plain JSON messages: no ROS profile

SCHEMAS = {
    "/plant/joint_state": (
        "testbench.JointState",
        {
            "type": "object",
            "title": "testbench.JointState",
            "description": "Plant joint state at t; tau is the torque applied over the step that ended at t (impulses included).",
            "properties": {
                "t": {"type": "number", "description": "simulated time, s"},
                "q": {"type": "array", "items": {"type": ["number", "null"]}, "description": "joint positions, rad"},
                "v": {"type": "array", "items": {"type": ["number", "null"]}, "description": "joint velocities, rad/s"},
                "tau": {"type": "array", "items": {"type": ["number", "null"]}, "description": "applied joint torques, N m"},
            },
            "required": ["t", "q", "v", "tau"],
        },
    ),
    "/targets": (
        "testbench.Target",
        {
            "type": "object",
            "title": "testbench.Target",
            "description": "The plant state at a target's time beside the target state.",
            "properties": {
                "t": {"type": "number", "description": "target time, s"},
                "index": {"type": "integer", "description": "0-based index in the scenario's targets"},
                "q_target": {"type": "array", "items": {"type": "number"}, "description": "rad"},
                "v_target": {"type": "array", "items": {"type": "number"}, "description": "rad/s"},
                "q": {"type": "array", "items": {"type": ["number", "null"]}, "description": "rad"},
                "v": {"type": "array", "items": {"type": ["number", "null"]}, "description": "rad/s"},
            },
            "required": ["t", "index", "q_target", "v_target", "q", "v"],
        },
    ),
    "/controller/io": (
        "testbench.ControllerIO",
        {
            "type": "object",
            "title": "testbench.ControllerIO",
            "description": "The controller's inputs u at the step starting at t and its outputs y after it (the "
                           "command over [t, t+h)); port order and sizes: metadata testbench/components.",
            "properties": {
                "t": {"type": "number", "description": "start of the step, s"},
                "u": {"type": "array", "items": {"type": ["number", "null"]}},
                "y": {"type": "array", "items": {"type": ["number", "null"]}},
            },
            "required": ["t", "u", "y"],
        },
    ),
    "/can/frames": (
        "testbench.CanFrame",
        {
            "type": "object",
            "title": "testbench.CanFrame",
            "description": "One frame put on a CAN bus: t is the end of the bus cycle (master step) it was exchanged in.",
            "properties": {
                "t": {"type": "number", "description": "simulated time, s"},
                "bus": {"type": "string", "description": "bus name from the scenario (can.buses)"},
                "id": {"type": "integer", "description": "arbitration ID"},
                "dlc": {"type": "integer", "description": "data length code"},
                "data": {"type": "string", "description": "payload, hex"},
                "sender": {"type": "string", "description": "the sending node (component name)"},
            },
            "required": ["t", "bus", "id", "dlc", "data", "sender"],
        },
    ),
    "/events": (
        "testbench.Event",
        {
            "type": "object",
            "title": "testbench.Event",
            "description": "Something that happened in the run: impulse, nonfinite, failure, fmu_log, ...",
            "properties": {
                "t": {"type": "number", "description": "simulated time, s"},
                "kind": {"type": "string"},
                "detail": {"type": "object"},
            },
            "required": ["t", "kind", "detail"],
        },
    ),
}


def meta_json(meta: dict, key: str, path, default="{}"):
    """A JSON value of a log's metadata; BadInput naming the log and the key when it is not JSON."""
    try:
        return json.loads(meta.get(key, default))
    except (ValueError, TypeError) as e:
        raise BadInput(f"{path}: malformed metadata: {key} is not JSON ({e})") from None


def arm_of(info: dict | None) -> str | None:
    """The arm's name in a log's metadata record (testbench or testbench.start): the component
    whose ``/<arm>/joint_state`` is the run's joint state; "plant" in the shorthand and in logs
    from before systems; None for a system without an arm (no joint state to read)."""
    try:
        resolved = json.loads(info["scenario_resolved"])
    except (KeyError, TypeError, ValueError):
        return "plant"
    inner = resolved.get("resolved") if isinstance(resolved, dict) else None
    if not isinstance(inner, dict) or "arm" not in inner:
        return "plant"
    return inner["arm"]


def joint_state_topic(metadata: dict) -> list[str]:
    """For mcapindex.read_topics(more=): the arm's joint-state topic of a log (none without an arm)."""
    arm = arm_of(metadata.get("testbench") or metadata.get("testbench.start"))
    return [] if arm is None else [f"/{arm}/joint_state"]


def json_value(x):
    """JSON has no NaN or infinity: they are written as null."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: json_value(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_value(v) for v in x]
    return x


def dumps(obj) -> bytes:
    return json.dumps(json_value(obj), separators=(",", ":"), allow_nan=False).encode()


# The per-step messages are formatted by orjson straight from the numpy buffers: shortest
# round-trip floats (exact), NaN and infinity as null, about 1.7 us a message where Python's own
# float formatting took 0.9 us a number on this machine.
_NUMPY = orjson.OPT_SERIALIZE_NUMPY


# Per-step messages reach the chunk BATCH_STEPS steps at a time, in one add_messages call a topic
# (a record packed in C costs less than the Python call that would add it alone); events, targets
# and metadata are written when they happen.  Readers see the same messages: each topic keeps its
# order, and readers order by log time.
BATCH_STEPS = 50

# A chunk holds at most this much log time (and 1 MiB): what a writer killed outright can lose.
# Measured by benchmarks/bench_robustness.py against 1 MiB chunks alone.
CHUNK_DURATION_NS = 1_000_000_000


class JsonRows:
    """The per-step JSON topics with the C hot path: each step one C call copies the signals they
    log into a row of a block; each batch, orjson writes the block in one call, C finds its cells
    and writes each topic's messages straight into the chunk (_speedups.snapshot, RowCells,
    RowBatch, pack_messages).  The bytes are those of orjson.dumps(message) a message, the Python
    twin (orjson writes a number alike in an array and alone; tests/test_speedups.py compares
    whole logs).

    A topic is the message dict the twin dumps: "t" (the step's end or start, s) and numpy
    views of the buffers (any nesting of dicts), with the master steps it is logged after.
    Rows are [t, t - h, k, then the stretches of the buffers the topics' views cover]: k is the
    master step that just ended (-1 at t0)."""

    def __init__(self, writer, h_ns: int, t0_ns: int, capacity: int) -> None:
        import numpy as np

        self.writer = writer  # an MCAP writer (mcapwrite.McapWriter, or what has its add_messages)
        self.h_ns, self.t0_ns, self.capacity = h_ns, t0_ns, capacity
        self._np = np
        # [message, "end" | "start", (every, phase) | None, at t0, channel, count(n), template]
        self._topics: list = []
        self._block = None
        self._rows = 0

    def add(self, message: dict, time: str, rate: tuple[int, int] | None, at_t0: bool, channel: int, count) -> None:
        """A topic: message as the twin dumps it, its "t" the step's "end" or "start"; rate: the
        (every, phase) of a component that does not step each master step; at_t0: also logged at
        t0 (k = -1); its messages go to the writer's channel, and count(n) is told how many."""
        self._topics.append([message, time, rate, at_t0, channel, count, None])
        self._block = None

    @staticmethod
    def _views(obj: dict, top: bool = True):
        for key, value in obj.items():
            if isinstance(value, dict):
                yield from JsonRows._views(value, False)
            elif not (top and key == "t"):
                yield value

    def _root(self, view) -> tuple:
        """(the buffer a view is a stretch of, the view's first element in it)."""
        np = self._np
        if not (isinstance(view, np.ndarray) and view.dtype == np.float64 and view.ndim == 1 and view.flags.c_contiguous):
            raise TypeError(f"a JSON row topic logs contiguous float64 arrays, got {type(view).__name__}")
        root = view
        while isinstance(root.base, np.ndarray):
            root = root.base
        if not (root.ndim == 1 and root.dtype == np.float64 and root.flags.c_contiguous):
            root = view
        return root, (view.__array_interface__["data"][0] - root.__array_interface__["data"][0]) // 8

    def _layout(self) -> None:
        """The stretches the rows copy (views of one buffer that touch or overlap merged), each
        topic's template, and the block."""
        np = self._np
        spans: dict[int, list] = {}  # id(root buffer) -> [root, [(first, end) elements]]
        for topic in self._topics:
            for view in self._views(topic[0]):
                root, first = self._root(view)
                spans.setdefault(id(root), [root, []])[1].append((first, first + view.size))
        self._sources, self._where = [], {}  # where: (id(root), first element) -> its column
        width = 3
        for key, (root, ranges) in spans.items():
            merged: list[list[int]] = []
            for first, end in sorted(ranges):
                if merged and first <= merged[-1][1]:
                    merged[-1][1] = max(merged[-1][1], end)
                else:
                    merged.append([first, end])
            for first, end in merged:
                self._sources.append(root[first:end])
                self._where[(key, first)] = (width, first, end)
                width += end - first
        self._width = width

        def cells(view) -> tuple[int, int]:
            root, first = self._root(view)
            for (key, _), (col, a, b) in self._where.items():
                if key == id(root) and a <= first and first + view.size <= b:
                    return col + first - a, col + first - a + view.size
            raise AssertionError("a view outside the rows")  # (_layout placed every view)

        for topic in self._topics:
            pieces: list = []

            def literal(text: bytes) -> None:
                if pieces and isinstance(pieces[-1], bytes):
                    pieces[-1] += text
                else:
                    pieces.append(text)

            def walk(obj: dict, top: bool) -> None:
                literal(b"{")
                for i, (key, value) in enumerate(obj.items()):
                    literal((b"," if i else b"") + orjson.dumps(key) + b":")
                    if top and key == "t":
                        col = 0 if topic[1] == "end" else 1
                        pieces.append((col, col + 1, 0))
                    elif isinstance(value, dict):
                        walk(value, False)
                    else:
                        pieces.append((*cells(value), 1))
                literal(b"}")

            walk(topic[0], True)
            topic[6] = speedups.RowTemplate(tuple(pieces))
        self._block = np.zeros((self.capacity, self._width))
        self._sources_t = tuple(self._sources)

    def sample(self, t_ns: int) -> None:
        """After the master step that ended at t_ns (or at t0)."""
        if self._block is None:
            self._layout()
        if self._rows == self.capacity:
            self.flush()
        k = (t_ns - self.t0_ns) // self.h_ns - 1
        speedups.snapshot(self._block, self._rows, t_ns, self.h_ns, k, self._sources_t)
        self._rows += 1

    def flush(self) -> None:
        """The rows so far, each topic's messages written (in the order the topics were added)."""
        n, self._rows = self._rows, 0
        if not n or not self._topics:
            return
        block = self._block[:n]
        k0 = int(block[0, 2])  # (the rows' k are consecutive: a row a master step, -1 the sample at t0)
        cells = speedups.RowCells(orjson.dumps(block, option=_NUMPY), self._width)
        chosen = {}  # (time, rate, at t0) -> (rows, log times): topics share them
        for _, time, rate, at_t0, channel, count, template in self._topics:
            key = (time, rate, at_t0)
            if key not in chosen:
                every, phase = rate if rate is not None else (1, 0)
                first = 0 if k0 >= 0 else 1  # the row of k = 0
                rows = ([0] if k0 < 0 and at_t0 else []) + \
                    list(range(first + (phase - (k0 + first)) % every, n, every))
                end = 1 if time == "end" else 0
                chosen[key] = (rows, [self.t0_ns + (k0 + i + end) * self.h_ns for i in rows])
            rows, times = chosen[key]
            if rows:
                self.writer.add_messages(channel, speedups.RowBatch(cells, template, rows, times))
                count(len(rows))


def _quote(name: str) -> bytes:
    return json.dumps(name).encode()


def seconds_json(t_ns: int) -> str:
    """Integer ns as exact decimal seconds (cheaper than formatting a float)."""
    sign = "-" if t_ns < 0 else ""
    s, ns = divmod(abs(t_ns), 1_000_000_000)
    return f"{sign}{s}.{ns:09d}"


class McapLogger:
    """Observer writing one MCAP file per run.

    run_info: JSON-able facts for the metadata (scenario file and text, resolved scenario,
    versions, components); monitor: the TargetMonitor whose rows become /targets messages.
    """

    def __init__(self, path: str | Path, run_info: dict, monitor=None, plant_name: str = "plant",
                 controller=None, background: bool | str = False, metrics=None, viz_rate_hz: float | None = None,
                 foxglove: bool = True, live=None, plants: list[str] | None = None, io: list | None = None) -> None:
        self.path = Path(path)
        self.metrics = metrics  # () -> dict: the run's measured metrics, written in the final metadata
        self.run_info = run_info
        self.monitor = monitor
        self.controller = controller  # the component whose I/O goes to /controller/io
        self.plant_name = plant_name  # the arm: what Foxglove shows
        # a system: the plants logging /<name>/joint_state, the components logging /<name>/io
        self.plants = [plant_name] if plants is None else list(plants)
        self.io = ([controller] if controller is not None else []) if io is None else list(io)
        # chunks compressed and written on a worker thread (True), or by a child process
        # ("process": real-time runs, whose process no other thread of ours may hold the GIL in)
        self.background = background
        self.topics = {f"/{p}/joint_state": "/plant/joint_state" for p in self.plants}
        self.topics |= {f"/{c.name}/io": "/controller/io" for c in self.io}
        self.topics |= {t: t for t in SCHEMAS if t not in ("/plant/joint_state", "/controller/io")}
        self.counts = {topic: 0 for topic in self.topics}  # topic -> its schema's topic in SCHEMAS
        self.viz_rate_hz = viz_rate_hz  # /tf and /joint_states for Foxglove (testbench/viz/topics.py)
        self.foxglove = foxglove  # False: the contract's topics only
        if foxglove:  # (loaded now, not in the run's first step: the SDK takes a few ms to import)
            from .viz.topics import message_types

            message_types()
        self.live = live  # a testbench.viz.live.LiveServer: every record goes there too
        self._viz = None
        self._file = None
        self.write_error: str | None = None  # why the log could not be written (a full disk), if so
        self._master = None

    # -- lifecycle -------------------------------------------------------------------------
    def _failed(self, e: OSError) -> None:
        """The file cannot take more (ENOSPC, EIO, a quota): stop writing, keep what is on disk
        (readable with verify --partial) and end the run as failed, saying why, in one line."""
        self.write_error = f"log {self.path}: write failed: {e.strerror or e}"
        f, self._file = self._file, None
        if f is not None:
            try:
                f.close()
            except OSError:
                pass  # the buffered rest cannot be written either
        if self._master is not None:
            self._master.request_stop(self.write_error)

    def start(self, master) -> None:
        from .errors import RunFailed

        self._master = master
        try:
            self._start(master)
        except OSError as e:
            self._failed(e)
            raise RunFailed(self.write_error) from None
        except BaseException:
            f, self._file = self._file, None  # half started: the events that follow are not written
            if f is not None:
                f.close()
            raise

    def _start(self, master) -> None:
        from .version import __version__

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        # our own writer (testbench/mcapwrite.py): zstd chunks, chunk, data-section and summary CRCs
        if self.background == "process":
            from .mcapworker import McapWriterProcess

            self._writer = w = McapWriterProcess(self._file, chunk_duration_ns=CHUNK_DURATION_NS)
        else:
            self._writer = w = McapWriter(self._file, background=bool(self.background),
                                          chunk_duration_ns=CHUNK_DURATION_NS)
        if self.live is not None:
            w = self._writer = self.live.tee(w)
        w.start(profile=PROFILE, library=f"testbench {__version__}")
        self._channels = {}
        schema_ids = {}
        for topic, template in self.topics.items():
            if template not in schema_ids:
                name, schema = SCHEMAS[template]
                schema_ids[template] = w.register_schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())
            self._channels[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=schema_ids[template])
        w.add_metadata("testbench.start", self._metadata())
        self._targets_written = 0
        self._h_ns = master.h_ns
        self._t0_ns = master.t0_ns
        self._network = master.transport if hasattr(master.transport, "take_frames") else None
        self._frames_channel = self._channels["/can/frames"]
        self._frame_templates: dict = {}
        self._quoted: dict = {}  # name -> its JSON text, for the C formatter
        # the per-step messages, and what they hold since the last batch: [(t ns, JSON)]; per
        # topic (component | None, channel, topic, message dict, batch); component None: every step
        self._per_step = []
        for p in self.plants:
            comp = master.by_name[p]
            # (an FMU arm: its q and v outputs, and its tau_applied output, else its tau input)
            tau = comp.view("tau_applied" if any(o.name == "tau_applied" for o in comp.outputs) else "tau")
            msg = {"t": 0.0, "q": comp.view("q"), "v": comp.view("v"), "tau": tau}
            topic = f"/{p}/joint_state"
            # (every, phase) of a component that does not step every master step, else None
            rate = (comp.every, comp.phase) if (comp.every, comp.phase) != (1, 0) else None
            self._per_step.append((rate, self._channels[topic], topic, msg, []))
        self._io_steps = []
        for c in self.io:
            topic = f"/{c.name}/io"
            rate = (c.every, c.phase) if (c.every, c.phase) != (1, 0) else None
            self._io_steps.append((rate, self._channels[topic], topic,
                                   {"t": 0.0, "u": c.input_buffer, "y": c.output_buffer}, []))
        # with the C hot path, the same messages batched as rows (JsonRows); else one dump a message
        self._rows = JsonRows(w, master.h_ns, master.t0_ns, BATCH_STEPS) if speedups is not None else None
        if self._rows is not None:
            for rate, channel, topic, msg, _ in self._per_step:
                self._rows.add(msg, "end", rate, True, channel, self._counter(topic))
            for rate, channel, topic, msg, _ in self._io_steps:
                self._rows.add(msg, "start", rate, False, channel, self._counter(topic))
        self._last_t = master.t0_ns
        self._since_batch = 0
        from .viz.topics import FoxgloveTopics, NoTopics

        self._viz = NoTopics() if not self.foxglove else FoxgloveTopics(
            w, master.by_name[self.plant_name], self.io, self._network, self.viz_rate_hz,
            str(self.run_info.get("scenario_file", "")), h_ns=master.h_ns, t0_ns=master.t0_ns, rows=self._rows)

    def _counter(self, topic: str):
        def count(n: int) -> None:
            self.counts[topic] += n

        return count

    def _metadata(self, **extra) -> dict[str, str]:
        meta = {"contract_version": CONTRACT_VERSION}
        for k, v in self.run_info.items():
            meta[k] = v if isinstance(v, str) else dumps(v).decode()
        for k, v in extra.items():
            meta[k] = v if isinstance(v, str) else dumps(v).decode()
        return meta

    def _write_frames(self) -> None:
        """The frames the network put on its buses since the last sample, in bus order."""
        frames = self._network.take_frames()
        if not frames:
            return
        self._viz.frames(frames)
        if speedups is not None:  # the same JSON, formatted in C
            self._writer.add_messages(self._frames_channel, speedups.format_frames(frames, self._quoted, _quote))
            self.counts["/can/frames"] += len(frames)
            return
        templates = self._frame_templates
        batch = []
        last_stamp, t_ns, t_text = None, 0, b""
        for msg, bus, sender in frames:
            key = (bus, msg.arbitration_id, msg.dlc, sender)
            template = templates.get(key)
            if template is None:
                # everything but the time and the payload is fixed per (bus, id, dlc, sender)
                template = templates[key] = ('{"t":%%s,"bus":%s,"id":%d,"dlc":%d,"data":"%%s","sender":%s}'
                                             % (json.dumps(bus), msg.arbitration_id, msg.dlc, json.dumps(sender))).encode()
            if msg.timestamp != last_stamp:  # the frames of one step share their time
                last_stamp = msg.timestamp
                t_ns = round(last_stamp * 1e9)
                t_text = seconds_json(t_ns).encode()
            batch.append((t_ns, template % (t_text, hexlify(msg.data))))
        self._writer.add_messages(self._frames_channel, batch)
        self.counts["/can/frames"] += len(frames)

    def sample(self, t_ns: int) -> None:
        if self._file is None:
            return
        try:
            self._sample(t_ns)
        except OSError as e:
            self._failed(e)

    def _sample(self, t_ns: int) -> None:
        net = self._network
        if net is not None and net.frames_unchecked:
            self._write_frames()  # frames from outside the nodes: their IDs are checked in their step
        self._last_t = t_ns
        if self._rows is not None:
            self._rows.sample(t_ns)  # (the joint states, the I/O and Foxglove's named signals)
        else:
            self._dump_per_step(t_ns)
        self._viz.sample(t_ns, t_ns - self._h_ns if t_ns > self._t0_ns else None)
        self._since_batch += 1
        if self._since_batch >= BATCH_STEPS:
            self._write_batches()
        if self.monitor is not None and len(self.monitor.rows) > self._targets_written:
            self._write_targets()

    def _dump_per_step(self, t_ns: int) -> None:
        """The per-step messages, one orjson dump each (JsonRows's twin)."""
        # (one dict a topic, its "t" updated: orjson reads the buffers as they are now); a
        # component with a rate logs after the master steps it took (Master.stepped, inline)
        k = (t_ns - self._t0_ns) // self._h_ns - 1  # the master step that just ended
        for rate, _, _, js, batch in self._per_step:
            if rate is None or k < 0 or (k - rate[1]) % rate[0] == 0:
                js["t"] = t_ns * 1e-9
                batch.append((t_ns, orjson.dumps(js, option=_NUMPY)))
        if k >= 0:
            # the step that just ended started at t - h: its inputs are still in the input buffer
            t_step = t_ns - self._h_ns
            for rate, _, _, io, batch in self._io_steps:
                if rate is None or (k - rate[1]) % rate[0] == 0:
                    io["t"] = t_step * 1e-9
                    batch.append((t_step, orjson.dumps(io, option=_NUMPY)))

    def _write_targets(self) -> None:
        for row in self.monitor.rows[self._targets_written :]:
            msg = {"t": row.t_ns * 1e-9, "index": row.index, "q_target": row.q_target,
                   "v_target": row.v_target, "q": row.q, "v": row.v}
            self._writer.add_message(self._channels["/targets"], row.t_ns, dumps(msg), row.t_ns)
            self.counts["/targets"] += 1
        self._targets_written = len(self.monitor.rows)

    def _write_batches(self) -> None:
        """The per-step messages held since the last batch (frames, joint states, controller I/O)."""
        if self._network is not None:
            self._write_frames()
        if self._rows is not None:
            self._rows.flush()  # (the joint states, the I/O and Foxglove's named signals)
        w = self._writer
        self._since_batch = 0
        for _, channel, topic, _, batch in self._per_step + self._io_steps:
            if batch:
                w.add_messages(channel, batch)
                self.counts[topic] += len(batch)
                batch.clear()
        self._viz.flush(self._last_t)

    def event(self, t_ns: int, kind: str, detail: dict) -> None:
        if self._file is None:
            return
        msg = {"t": t_ns * 1e-9, "kind": kind, "detail": detail}
        try:  # orjson writes NaN and infinity as null, as dumps() does, at a tenth of its cost
            data = orjson.dumps(msg)
        except TypeError:  # what orjson does not take (e.g. a non-string key): as the metadata
            data = dumps(msg)
        try:
            self._writer.add_message(self._channels["/events"], t_ns, data, t_ns)
            if self._viz is not None:
                self._viz.event(t_ns, kind, detail)
        except OSError as e:
            self._failed(e)
            return
        self.counts["/events"] += 1

    def finish(self, status) -> None:
        if self._file is None:
            return
        try:
            self._finish(status)
        except OSError as e:
            self._failed(e)

    def _finish(self, status) -> None:
        self._write_batches()
        w = self._writer
        w.flush()  # every message is in the file before the record that says the log is complete
        w.add_metadata(
            "testbench",
            self._metadata(
                status=status.status,
                reason=status.reason,
                steps=str(status.steps),
                t_end=repr(status.t_end_ns * 1e-9),
                wall_time_s=f"{status.wall_s:015.6f}",  # fixed width: a rerun differs in these bytes only
                message_counts={**self.counts, **self._viz.counts},
                **({"metrics": self.metrics()} if self.metrics is not None else {}),
                complete="true",  # last: everything above was written
            ),
        )
        w.finish()
        self._file.close()
        self._file = None
