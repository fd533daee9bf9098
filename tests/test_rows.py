"""The log's C paths against their Python twins (testbench/_speedups/rows.c and frames.c; the
twins testbench/log/rows.py, writer.py, columns.py): the /can/frames JSON, the MCAP Message records
across chunk boundaries, the per-step JSON rows orjson writes, the row reader."""

from __future__ import annotations

import io
import json
import random
from binascii import hexlify

import can
import numpy as np
import orjson
import pytest
from mcap.reader import make_reader

from testbench import speedups as sp
from testbench.log.rows import py_format_frames, seconds_json
from testbench.log.writer import McapWriter

C = sp.speedups
pytestmark = pytest.mark.skipif(C is None, reason="the extension is not built (or TESTBENCH_PURE_PYTHON is set)")


def test_the_c_frame_formatter_writes_the_python_formatters_json():
    rng = random.Random(3)
    frames = []
    for _k in range(500):
        stamp = rng.choice([0.0, 0.002, 7.26, 1e-9, 123.456789012, rng.uniform(0, 1e4)])
        extended, fd = rng.random() < 0.3, rng.random() < 0.4  # every kind of frame (log contract 2)
        msg = can.Message(
            timestamp=stamp,
            arbitration_id=rng.randrange(0x20000000 if extended else 0x800),
            is_extended_id=extended,
            is_fd=fd,
            bitrate_switch=fd and rng.random() < 0.7,
            error_state_indicator=fd and rng.random() < 0.2,
            data=bytes(rng.getrandbits(8) for _ in range(rng.choice([12, 32, 64]) if fd else rng.randrange(9))),
        )
        frames.append((msg, rng.choice(["can0", "drive", 'bus "ü"']), rng.choice(["plant", "controller", "bäbbler"])))
    quote = lambda s: json.dumps(s).encode()  # noqa: E731
    got = C.format_frames(frames, {}, quote)
    assert got == py_format_frames(frames, {}, quote)  # the twin, byte for byte
    for (msg, bus, sender), (t_ns, text) in zip(frames, got, strict=True):
        want_t = round(msg.timestamp * 1e9)
        kind = {
            "is_extended_id": msg.is_extended_id,
            "is_fd": msg.is_fd,
            "bitrate_switch": msg.bitrate_switch,
            "error_state_indicator": msg.error_state_indicator,
        }
        want = (
            '{"t":%s,"bus":%s,"id":%d,"dlc":%d,"data":"%s","sender":%s,%s}'  # noqa: UP031 (the twin's form)
            % (
                seconds_json(want_t),
                json.dumps(bus),
                msg.arbitration_id,
                msg.dlc,
                hexlify(msg.data).decode(),
                json.dumps(sender),
                json.dumps(kind, separators=(",", ":"))[1:-1],
            )
        ).encode()
        assert (t_ns, text) == (want_t, want)
        assert json.loads(text)["data"] == msg.data.hex()


def _records(pure: bool, messages, chunk_size, monkeypatch) -> bytes:
    import testbench.log.writer as mcapwrite

    monkeypatch.setattr(mcapwrite, "speedups", None if pure else C)
    out = io.BytesIO()
    w = McapWriter(out, chunk_size=chunk_size)
    w.start()
    cid = w.register_channel("/x", "json", w.register_schema("x", "jsonschema", b"{}"))
    for k in range(0, len(messages), 37):
        w.add_messages(cid, messages[k : k + 37])
    w.finish()
    return out.getvalue()


def test_the_c_packer_writes_the_python_writers_file_across_chunk_boundaries(monkeypatch):
    rng = random.Random(5)
    messages = [
        (k * 2_000_000 + rng.randrange(3), bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 90))))
        for k in range(2000)
    ]
    for chunk_size in (1 << 20, 4096, 100):
        c, py = _records(False, messages, chunk_size, monkeypatch), _records(True, messages, chunk_size, monkeypatch)
        assert c == py, chunk_size
        with io.BytesIO(c) as f:
            got = [(m.log_time, m.data) for _, _, m in make_reader(f).iter_messages(log_time_order=False)]
        assert got == messages


def _json_rows_case(rng, n_steps: int):
    """Buffers, messages (nested, one multi-rate) and the values each step puts in them."""
    a, b = np.zeros(7), np.zeros(4)
    messages = [
        ({"t": 0.0, "q": a[0:3], "v": a[3:6]}, "end", None, True),
        ({"t": 0.0, "u": b, "y": a[5:7]}, "start", None, False),
        ({"t": 0.0, "inputs": {"x": b[1:2], "w": b[0:4]}, "outputs": {"z": a[6:7]}}, "start", (3, 1), False),
    ]
    specials = [np.nan, np.inf, -np.inf, -0.0, 0.0, 1e-5, 1.5e-7, 1e16, 1e15, 5e-324, 1e308, 123456789012345678.0, 0.1]
    steps = []
    for _ in range(n_steps):
        va = rng.normal(size=7) * 10.0 ** rng.integers(-8, 18, size=7)
        vb = rng.normal(size=4)
        for arr in (va, vb):
            k = int(rng.integers(0, 3))
            arr[rng.integers(0, arr.size, size=k)] = rng.choice(specials, size=k)
        steps.append((va, vb))
    return a, b, messages, steps


def test_json_rows_write_the_bytes_orjson_writes_a_message_at_a_time():
    import orjson

    from testbench.log.rows import JsonRows

    rng = np.random.default_rng(11)
    h, t0 = 500_000, 1_000_000_000
    a, b, messages, steps = _json_rows_case(rng, 173)
    batches = [[] for _ in messages]
    counts = [0 for _ in messages]

    class Writer:  # what JsonRows asks of an MCAP writer: add_messages (here: the messages kept)
        def add_messages(self, channel, batch):
            assert type(batch) is C.RowBatch
            batches[channel] += list(batch)  # (the sequence protocol: made on demand)

    rows = JsonRows(Writer(), h, t0, capacity=20)
    for i, (msg, time, rate, at_t0) in enumerate(messages):
        rows.add(msg, time, rate, at_t0, i, lambda n, i=i: counts.__setitem__(i, counts[i] + n))
    want = [[] for _ in messages]
    for i, (va, vb) in enumerate(steps):
        a[:], b[:] = va, vb
        t_ns = t0 + i * h  # i = 0: the sample at t0
        k = i - 1
        rows.sample(t_ns)
        for (msg, time, rate, at_t0), w in zip(messages, want, strict=True):  # the twin's rule (log.McapLogger._sample)
            if (k < 0 and not at_t0) or (rate is not None and k >= 0 and (k - rate[1]) % rate[0]):
                continue
            stamp = t_ns if time == "end" else t_ns - h
            msg["t"] = stamp * 1e-9
            w.append((stamp, orjson.dumps(msg, option=orjson.OPT_SERIALIZE_NUMPY)))
        if i % 7 == 6:
            rows.flush()
    rows.flush()  # (and at 20 rows, full, it flushes itself)
    assert [len(w) for w in want] == [173, 172, 57] == counts
    assert batches == want


PLAIN_ROWS = [
    b'{"t":0.0,"q":[0.0,-0.0,1]}',
    b' {\n "t" : 1E5 ,\t"q":[ 5e-324 , 2.2250738585072014e-308 ,1.7976931348623157e308 ] }\r\n',
    b'{"t":-12345678901234567,"q":[null,1e-400,-1.5e+3]}',
    b'{"t":0.1,"q":[0.30000000000000004,123456789012345678,9007199254740993]}',
]
NOT_PLAIN_ROWS = [
    b'{"\\u0074":1.0,"q":[1,2,3]}',  # an escaped key (JSON reads it; the C path leaves it)
    b'{"t":1.0,"q":[1,2,3],"x":0}',  # an extra key
    b'{"q":[1,2,3],"t":1.0}',  # another order
    b'{"t":1.0,"q":[1,2]}',  # another width
    b'{"t":1.0,"q":[1,2,3,4]}',
    b'{"t":"1.0","q":[1,2,3]}',
    b'{"t":true,"q":[1,2,3]}',
    b'{"t":1.0,"q":[1,2,[3]]}',
    b'{"t":1.0,"q":[1,2,3]} x',
    b'{"t":1.0,"q":[1,2,3]',
    b'{"t":01,"q":[1,2,3]}',
    b'{"t":1.,"q":[1,2,3]}',
    b'{"t":.5,"q":[1,2,3]}',
    b'{"t":-,"q":[1,2,3]}',
    b'{"t":1e,"q":[1,2,3]}',
    b'{"t":NaN,"q":[1,2,3]}',
    b'{"t":Infinity,"q":[1,2,3]}',
    b'{"t":1e999,"q":[1,2,3]}',
    b'{"t":123456789012345678901234567890,"q":[1,2,3]}',
    b'{"t":1.0,"q":[1,2,3],}',
    b"[1.0]",
    b"",
]


def _same(a, b):
    return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b, equal_nan=True))


def test_the_c_row_reader_reads_what_orjson_reads():
    """_speedups.parse_rows against its twin, log.columns.py_read_rows (orjson a message): random
    doubles in orjson's text and the grammar's corners; where the C path declines, read_rows gives
    the twin's answer."""
    from testbench.log import columns

    layout = ((b"t", 0), (b"q", 3))
    for text in PLAIN_ROWS:
        out = np.empty((1, 4))
        assert C.parse_rows([(0, text)], layout, out), text
        assert _same(out, columns.py_read_rows([(0, text)], layout)), text
    for text in NOT_PLAIN_ROWS:
        assert not C.parse_rows([(0, text)], layout, np.empty((1, 4))), text
        assert _same(columns.read_rows([(0, text)], layout), columns.py_read_rows([(0, text)], layout)), text
    assert columns.read_rows([(0, NOT_PLAIN_ROWS[0])], layout) is not None  # (the twin reads it)
    rng = np.random.default_rng(11)
    values = rng.normal(size=(4000, 4)) * 10.0 ** rng.integers(-320, 308, size=(4000, 4))
    rows = [(i, orjson.dumps({"t": float(v[0]), "q": [float(x) for x in v[1:]]})) for i, v in enumerate(values)]
    out = np.empty((len(rows), 4))
    assert C.parse_rows(rows, layout, out) and np.array_equal(out, values)
    with pytest.raises(ValueError, match="float64 array"):
        C.parse_rows(rows, layout, np.empty((3, 4)))
