"""The per-step JSON messages of the run log and their formatting: numbers as JSON takes them
(NaN and infinity as null), integer nanoseconds as exact decimal seconds, and ``JsonRows``, the
per-step topics written through the C hot path (its Python twin is ``McapLogger``'s own loop)."""

from __future__ import annotations

import json
import math
from binascii import hexlify

import orjson

from ..speedups import speedups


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
NUMPY_OPTION = orjson.OPT_SERIALIZE_NUMPY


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

        self.writer = writer  # an MCAP writer (writer.McapWriter, or what has its add_messages)
        self.h_ns, self.t0_ns, self.capacity = h_ns, t0_ns, capacity
        self._np = np
        # [message, "end" | "start", (every, phase) | None, at t0, channel, count(n), template]
        self._topics: list = []
        self._block: np.ndarray | None = None  # laid out at the first sample
        self._rows = 0
        # the times a component that steps every `every` master steps holds after its step (the
        # end of its own period, t + every h, not of the master step), a cell each: every -> index
        self._ends: dict[int, int] = {}
        self._end_times = np.zeros(0)
        self._tap = None  # in a run of stretches: the StepTap that writes the rows (c_tap)

    def add(self, message: dict, time: str, rate: tuple[int, int] | None, at_t0: bool, channel: int, count) -> None:
        """A topic: message as the twin dumps it, its "t" the step's "end" or "start"; rate: the
        (every, phase) of a component that does not step each master step; at_t0: also logged at
        t0 (k = -1); its messages go to the writer's channel, and count(n) is told how many."""
        self._topics.append([message, time, rate, at_t0, channel, count, None])
        if time == "end" and rate is not None and rate[0] > 1 and rate[0] not in self._ends:
            self._ends[rate[0]] = len(self._ends)
            self._end_times = self._np.zeros(len(self._ends))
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
        if not (
            isinstance(view, np.ndarray) and view.dtype == np.float64 and view.ndim == 1 and view.flags.c_contiguous
        ):
            raise TypeError(f"a JSON row topic logs contiguous float64 arrays, got {type(view).__name__}")
        root = view
        while isinstance(root.base, np.ndarray):
            root = root.base
        if not (root.ndim == 1 and root.dtype == np.float64 and root.flags.c_contiguous):
            root = view
        # (.ctypes.data, not __array_interface__: that builds a dict whose keys CPython interns and
        # frees again each call, and a campaign worker's churn rebuilt the interned-string table
        # at twice its size, +0.92 MiB near run 110: docs/decisions/0015)
        return root, (view.ctypes.data - root.ctypes.data) // 8

    def _layout(self) -> None:
        """The stretches the rows copy (views of one buffer that touch or overlap merged), each
        topic's template, and the block."""
        np = self._np
        spans: dict[int, list] = {}  # id(root buffer) -> [root, [(first, end) elements]]
        if self._ends:
            spans[id(self._end_times)] = [self._end_times, [(0, len(self._end_times))]]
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

            def literal(text: bytes, pieces: list = pieces) -> None:
                if pieces and isinstance(pieces[-1], bytes):
                    pieces[-1] += text
                else:
                    pieces.append(text)

            def walk(obj: dict, top: bool, pieces: list = pieces, topic: list = topic) -> None:
                literal(b"{")
                for i, (key, value) in enumerate(obj.items()):
                    literal((b"," if i else b"") + orjson.dumps(key) + b":")
                    if top and key == "t" and topic[1] == "end" and (topic[2] or (1, 0))[0] > 1:
                        j = self._ends[topic[2][0]]
                        pieces.append((*cells(self._end_times[j : j + 1]), 0))  # (its own period's end)
                    elif top and key == "t":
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

    def lay_out(self) -> None:
        """The rows' layout and the topics' templates made now, if not yet (before the log's
        child is forked: log/child.py)."""
        if self._block is None:
            self._layout()

    @property
    def width(self) -> int:
        """A row's cells (after lay_out)."""
        return self._width

    def sample(self, t_ns: int) -> None:
        """After the master step that ended at t_ns (or at t0)."""
        if self._block is None:
            self._layout()
        if self._rows == self.capacity:
            self.flush()
        k = (t_ns - self.t0_ns) // self.h_ns - 1
        for every, j in self._ends.items():  # (as the twin writes it: t_ns * 1e-9 of an exact int)
            self._end_times[j] = (t_ns + (every - 1) * self.h_ns if k >= 0 else t_ns) * 1e-9
        speedups.snapshot(self._block, self._rows, t_ns, self.h_ns, k, self._sources_t)
        self._rows += 1

    def c_tap(self, network):
        """A _speedups.StepTap writing sample's row of each step in a stretch (testbench/loops.py;
        sample is its twin); network: whose frames_unchecked hands the step back, or None."""
        if self._block is None:
            self._layout()
        ends = tuple(every for every, _ in sorted(self._ends.items(), key=lambda e: e[1]))
        return speedups.StepTap("rows", self._block, self._sources_t, self._end_times, ends, self.h_ns, network)

    def use_tap(self, tap) -> None:
        """The rows from now on written by the tap (sample is not called)."""
        tap.rows, self._tap = self._rows, tap

    @property
    def rows(self) -> int:
        """The rows sampled since the last flush."""
        return self._tap.rows if self._tap is not None else self._rows

    def flush(self) -> None:
        """The rows so far, each topic's messages written (in the order the topics were added)."""
        block = self.take(copy=False)
        if block is not None:
            self.write(block)

    def take(self, copy: bool = True):
        """The rows so far (a copy: the block is written on; or a view, written at once), the
        block emptied; None where no topic has a row."""
        n, self._rows = self.rows, 0
        if self._tap is not None:
            self._tap.rows = 0
        if not n or not self._topics:
            return None
        assert self._block is not None  # (n rows were sampled into it)
        return self._block[:n].copy() if copy else self._block[:n]

    def write(self, block) -> None:
        """Each topic's messages of these rows (consecutive rows that take gave, or a stretch
        of them: a paced run writes a batch in the slack, a few rows at a time)."""
        n = len(block)
        k0 = int(block[0, 2])  # (the rows' k are consecutive: a row a master step, -1 the sample at t0)
        cells = speedups.RowCells(orjson.dumps(block, option=NUMPY_OPTION), self._width)
        chosen = {}  # (time, rate, at t0) -> (rows, log times): topics share them
        for _, time, rate, at_t0, channel, count, template in self._topics:
            key = (time, rate, at_t0)
            if key not in chosen:
                every, phase = rate if rate is not None else (1, 0)
                first = 0 if k0 >= 0 else 1  # the row of k = 0
                rows = ([0] if k0 < 0 and at_t0 else []) + list(range(first + (phase - (k0 + first)) % every, n, every))
                # log time: the end of the master step, or of the component's own step (every h)
                end = (every if rate is not None else 1) if time == "end" else 0
                t0, h = self.t0_ns, self.h_ns
                chosen[key] = (rows, [t0 + (k0 + i + end) * h if k0 + i >= 0 else t0 for i in rows])
            rows, times = chosen[key]
            if rows:
                self.writer.add_messages(channel, speedups.RowBatch(cells, template, rows, times))
                count(len(rows))


def quoted_json(name: str) -> bytes:
    return json.dumps(name).encode()


def seconds_json(t_ns: int) -> str:
    """Integer ns as exact decimal seconds (cheaper than formatting a float)."""
    sign = "-" if t_ns < 0 else ""
    s, ns = divmod(abs(t_ns), 1_000_000_000)
    return f"{sign}{s}.{ns:09d}"


# a /can/frames message's flags, in the order it records them (log contract version 2)
FRAME_FLAGS = ("is_extended_id", "is_fd", "bitrate_switch", "error_state_indicator")


def frame_flags(msg) -> tuple[bool, ...]:
    """A can.Message's kind, as FRAME_FLAGS names it."""
    return tuple(bool(getattr(msg, name)) for name in FRAME_FLAGS)


def frame_kind_json(flags: tuple[bool, ...]) -> str:
    """The JSON members that end a /can/frames message: ',"is_extended_id":false,...'."""
    return "".join(f',"{n}":{"true" if on else "false"}' for n, on in zip(FRAME_FLAGS, flags, strict=True))


def py_format_frames(frames: list, cache: dict, quote) -> list[tuple[int, bytes]]:
    """The /can/frames messages of a batch of frames (msg, bus, sender): (log time ns, JSON).
    cache keeps a template per (bus, id, dlc, sender, the frame's four flags) across batches
    (everything but the time and the payload is fixed per those); quote is the C twin's (unused
    here).  Its C twin is _speedups' format_frames (testbench/_speedups/frames.c)."""
    batch = []
    last_stamp, t_ns, t_text = None, 0, b""
    for msg, bus, sender in frames:
        flags = frame_flags(msg)
        key = (bus, msg.arbitration_id, msg.dlc, sender, flags)
        template = cache.get(key)
        if template is None:
            kind = frame_kind_json(flags)
            template = cache[key] = (
                '{"t":%%s,"bus":%s,"id":%d,"dlc":%d,"data":"%%s","sender":%s%s}'  # noqa: UP031 (two stages)
                % (json.dumps(bus), msg.arbitration_id, msg.dlc, json.dumps(sender), kind)
            ).encode()
        if msg.timestamp != last_stamp:  # the frames of one step share their time
            last_stamp = msg.timestamp
            t_ns = round(last_stamp * 1e9)
            t_text = seconds_json(t_ns).encode()
        batch.append((t_ns, template % (t_text, hexlify(msg.data))))
    return batch


# The C path or its twin, chosen once (as json.decoder chooses c_scanstring or py_scanstring).
format_frames = speedups.format_frames if speedups is not None else py_format_frames
