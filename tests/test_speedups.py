"""The C hot paths (testbench/_speedups/) against their Python twins: codecs and receivers bit
for bit, MCAP records byte for byte, python-can messages attribute for attribute, and whole runs
(the default bus, the link model, faults) message for message with TESTBENCH_PURE_PYTHON=1."""

from __future__ import annotations

import json
import math
import os
import random
import subprocess

import can
import cantools
import numpy as np
import pytest
from conftest import ROOT, TABLE1, run_twin
from mcap.reader import make_reader
from test_can import MOTOROLA_DBC

from testbench import speedups as sp
from testbench.can import dbcgen
from testbench.can.codec import FrameCodec, ReceiverState
from testbench.can.iolink import io_messages
from testbench.can.node import c_tx_frame

C = sp.speedups
pytestmark = pytest.mark.skipif(C is None, reason="the extension is not built (or TESTBENCH_PURE_PYTHON is set)")

# CAN FD frames (over 8 bytes): Intel and Motorola signals across 8-byte boundaries, a 53-bit
# signal, a Motorola counter and the checksum in the last byte, and 12 bytes, an FD length
FD_DBC = """VERSION ""
NS_ :
BS_:
BU_: A B
BO_ 1536 FD_MIXED: 64 A
 SG_ a : 0|32@1- (0.001,0) [-2147483.648|2147483.647] "" B
 SG_ b : 60|20@1+ (0.5,-100) [-100|524187.5] "" B
 SG_ c : 95|16@0- (0.01,0) [-327.68|327.67] "" B
 SG_ d : 200|53@1- (1e-09,0) [-4503599.627370496|4503599.627370495] "" B
 SG_ counter : 487|4@0+ (1,0) [0|15] "" B
 SG_ e : 495|12@0+ (1,0) [0|4095] "" B
 SG_ checksum : 504|8@1+ (1,0) [0|255] "" B
BO_ 1537 FD_TWELVE: 12 A
 SG_ x : 40|24@1- (0.1,0) [-838860.8|838860.7] "" B
 SG_ y : 71|16@0+ (1,0) [0|65535] "" B
 SG_ z : 80|16@1+ (1,5) [5|65540] "" B
"""
DRIVES_DBC = ROOT / "scenarios" / "systems" / "puma560_drives.dbc"
DRIVES = ROOT / "scenarios" / "systems" / "puma560_drives.yaml"
FRAMES = [
    "SENSOR_1",
    "COMMAND_2",
    "INERTIA_1",
    "TARGET_3",
    "TARGET_TIME",
    "MIXED",
    "FD_MIXED",
    "FD_TWELVE",
    "DRIVE_COMMAND",
    "TRAJECTORY",
    "ENCODER_3",
    "IO_arm_q_1",  # the rig's I/O frames: 64-bit signals, raw values beyond 2^53 (iolink.py)
    "IO_drive1_tau_1",
]


def test_the_installed_package_runs_the_c_hot_paths():
    """pip install builds the extension: a run here is not silently the slow one."""
    assert os.environ.get("TESTBENCH_PURE_PYTHON") or sp.active()


@pytest.fixture(scope="module")
def dbs():
    return [
        cantools.database.load_file(str(dbcgen.BENCH_DBC)),
        cantools.database.load_string(MOTOROLA_DBC),
        cantools.database.load_string(FD_DBC),
        cantools.database.load_file(str(DRIVES_DBC)),
        cantools.database.can.Database(messages=io_messages({("arm", "q"): 6}, fd=True)[0]),
        cantools.database.can.Database(messages=io_messages({("drive1", "tau"): 1}, fd=False)[0]),
    ]


def _message(dbs, frame):
    for db in dbs:
        try:
            return db.get_message_by_name(frame)
        except KeyError:
            pass
    raise KeyError(frame)


class _Budget(C.BusBudget if C is not None else object):
    pass


def _values(codec, rng, n):
    """Values across and beyond each signal's range, with exact half steps (rounding ties), half
    steps a few ulps off and near them (the tie-safe window), and the non-finite ones."""
    out = []
    for _ in range(n):
        row = []
        for s in codec.signals:
            lo, hi = s.raw_min * s.scale + s.offset, s.raw_max * s.scale + s.offset
            pick = rng.random()
            if pick < 0.1:
                x = (rng.randint(s.raw_min, s.raw_max) + 0.5) * s.scale + s.offset
            elif pick < 0.15:  # near half steps, inside and outside the tie window
                x = (rng.randint(s.raw_min, s.raw_max) + 0.5 + rng.uniform(-2e-6, 2e-6)) * s.scale + s.offset
            elif pick < 0.2:  # half steps a few ulps off
                x = (rng.randint(s.raw_min, s.raw_max) + 0.5) * s.scale + s.offset
                for _ in range(rng.randint(1, 4)):
                    x = math.nextafter(x, rng.choice([-math.inf, math.inf]))
            elif pick < 0.25:
                x = rng.choice([lo - 1e3 * abs(s.scale), hi + 1e3 * abs(s.scale), 1e300, -1e300])
            else:
                x = rng.uniform(lo, hi)
            row.append(x)
        out.append(row)
    return out


@pytest.mark.parametrize("frame", FRAMES)
def test_the_c_encoder_gives_the_python_encoders_bytes(dbs, frame):
    codec = FrameCodec(_message(dbs, frame))
    sources = {s.name: i for i, s in enumerate(codec.signals)}
    py = codec.compile_encoder(sources)
    c = c_tx_frame(codec, sources, _Budget(), "can0", 135)
    rng = random.Random(7)
    saturated = 0
    for k, vals in enumerate(_values(codec, rng, 3000)):
        try:
            want = py(vals, k & 15)
        except (ValueError, OverflowError):  # a value beyond a double once scaled (1e300 / 1e-9): both refuse it
            with pytest.raises(ValueError):
                c.encode(vals, k & 15)
            continue
        assert c.encode(vals, k & 15) == want, (frame, vals)
        saturated += want[1]
    assert saturated > 0  # the saturation flag was exercised, not only equal payloads
    for bad in (math.nan, math.inf, -math.inf):
        vals = [bad] * len(codec.signals)
        with pytest.raises((ValueError, OverflowError)):
            py(vals, 0)
        with pytest.raises(ValueError):
            c.encode(vals, 0)


@pytest.mark.parametrize("frame", FRAMES)
def test_the_c_receiver_gives_the_python_receivers_codes_values_and_counts(dbs, frame):
    codec = FrameCodec(_message(dbs, frame))
    names = [s.name for s in codec.signals]
    dst = list(range(len(names)))[::-1]
    sources = {s.name: i for i, s in enumerate(codec.signals)}
    encode = codec.compile_encoder(sources)
    inputs_py, inputs_c = np.zeros(len(names)), np.zeros(len(names))
    state = ReceiverState()
    py = codec.compile_receiver(names, dst, inputs_py, state)
    dlc, counter, checksum, seed = codec.c_layout()
    c = C.RxFrame(dlc, codec.c_rx_signals(names, dst), counter, checksum, seed, inputs_c)
    rng = random.Random(11)
    codes = set()
    counter_value = 0
    for vals in _values(codec, rng, 3000):
        if not all(math.isfinite(x) and abs(x) < 1e200 for x in vals):
            continue
        data, _ = encode(vals, counter_value)
        pick = rng.random()
        if pick < 0.1:  # corruption
            data[rng.randrange(dlc)] ^= 1 << rng.randrange(8)
        elif pick < 0.2:  # a random payload: range errors, repeats, gaps
            data = bytearray(rng.getrandbits(8) for _ in range(dlc))
        counter_value = (counter_value + rng.choice([1, 1, 1, 0, 2, 5])) & 15
        code_py, code_c = py(bytes(data)), c.accept(bytes(data))
        codes.add(code_py)
        assert code_c == code_py, (frame, data.hex())
        assert (c.last_counter, c.lost) == (state.last_counter, state.lost)
        assert inputs_c.tobytes() == inputs_py.tobytes()
    assert codes >= ({0, 1, 2} if codec.protected else {0})


@pytest.mark.parametrize("fd", [False, True])
def test_a_c_made_message_is_an_ordinary_python_can_message(fd):
    data = bytes(range(1, 33)) if fd else b"\x01\x02\x03\x04\x05\x06\x07\x08"
    made = C.make_message(1.25, 0x110, False, data, len(data), "can0", fd)
    plain = can.Message(
        timestamp=1.25,
        arbitration_id=0x110,
        is_extended_id=False,
        data=data,
        dlc=len(data),
        channel="can0",
        is_rx=False,
        is_fd=fd,
        bitrate_switch=fd,
    )
    assert type(made) is can.Message and made.equals(plain, timestamp_delta=None)
    for slot in can.Message.__slots__:
        if slot != "__weakref__":
            assert getattr(made, slot) == getattr(plain, slot), slot
    assert isinstance(made.data, bytearray) and str(made) == str(plain)


def _messages(path):
    out, meta = [], {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _, channel, m in reader.iter_messages(log_time_order=False):
            out.append((channel.topic, m.log_time, m.data))
        for md in reader.iter_metadata():
            meta[md.name] = {k: v for k, v in md.metadata.items() if k not in ("wall_time_s", "wall_start_ns")}
    return out, meta


NARROW = ("SG_ tau_1 : 0|32@1- (0.001,0) [-2147483.648|2147483.647]", "SG_ tau_1 : 0|32@1- (0.001,0) [-100|100]")


# The runs the C hot paths and their Python twins must log alike: Table I as it ships, over a lossy
# link, with faults (a babbling node: frames over the bit budget wait; a silenced controller: the
# watchdog; commands saturating at a narrowed DBC range), on the virtual bus and with no bus; and
# the PUMA drives (CAN FD frames sent and received in C, multi-rate nodes, typed FMU ports: the
# drives' Boolean enable, the master's step plan, the JSON rows and /can/signals in C).
SECOC_KEY = ROOT / "tests" / "data" / "secoc" / "bench.key"

TWIN_RUNS = {
    "lockstep": [str(TABLE1)],
    "link-model": [str(TABLE1), "--set", "can.drop=0.05", "--set", "can.corrupt=0.02", "--set", "can.latency_steps=1"],
    "faults": [
        str(TABLE1),
        "--set",
        "can.faults=[{kind: babble, id: 0, t: 1.0, until: 1.1}, {kind: silence, node: controller, t: 2.0, until: 2.2}]",
        "--set",
        "can.dbc={narrow}",
    ],
    "virtual": [str(TABLE1), "--set", "bus=virtual"],
    # secured frames (a fixed trip: the key's state file would give each mode its own), corrupted
    "secoc": [
        str(TABLE1),
        "--set",
        "can={data_bitrate: 4000000, corrupt: 0.02, secoc: {key: {key}, messages: ['COMMAND_*', 'SENSOR_*'], trip: 7}}",
    ],
    "no-bus": [str(TABLE1), "--set", "bus=none"],
    "drives": [str(DRIVES), "--set", "duration=0.3", "--set", "targets=[]", "--set", "expect={}"],
}

# Each mode's runs in one process of their own (the C-or-Python choice is made at import, once):
# testbench run's command line, through cli.main, its exit code kept.
_RUN_ALL = """
import contextlib, io, json, sys
from testbench import cli
codes = {}
for name, argv in json.loads(sys.argv[1]).items():
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            codes[name] = cli.main(argv)
        except SystemExit as e:
            codes[name] = e.code
print(json.dumps(codes))
"""


@pytest.fixture(scope="module")
def twin_logs(built_fmus, tmp_path_factory):
    """{mode: (the folder of its logs, {run: exit code})} for modes "c" and "python"."""
    folder = tmp_path_factory.mktemp("twins")
    narrow = folder / "narrow.dbc"
    narrow.write_text(dbcgen.BENCH_DBC.read_text().replace(*NARROW))
    out = {}
    for mode in ("c", "python"):
        (folder / mode).mkdir()
        runs = {
            name: [
                "run",
                *(a.replace("{narrow}", str(narrow)).replace("{key}", str(SECOC_KEY)) for a in argv),
                "-o",
                str(folder / mode / f"{name}.mcap"),
            ]
            for name, argv in TWIN_RUNS.items()
        }
        r = run_twin(mode, "-c", _RUN_ALL, json.dumps(runs), timeout=600)
        assert r.returncode == 0, r.stderr
        out[mode] = (folder / mode, json.loads(r.stdout.strip().splitlines()[-1]))
    return out


@pytest.mark.parametrize("name", [n for n in TWIN_RUNS if n != "drives"])
def test_a_run_with_the_c_hot_paths_logs_what_the_python_twins_log(twin_logs, name):
    (c_folder, c_codes), (py_folder, py_codes) = twin_logs["c"], twin_logs["python"]
    assert c_codes[name] in (0, 1) and py_codes[name] == c_codes[name], (c_codes, py_codes)
    (c_msgs, c_meta), (py_msgs, py_meta) = _messages(c_folder / f"{name}.mcap"), _messages(py_folder / f"{name}.mcap")
    assert len(c_msgs) > 3000
    assert c_msgs == py_msgs
    assert c_meta == py_meta
    if name == "faults":
        kinds = {json.loads(d)["detail"].get("error") or json.loads(d)["kind"] for t, _, d in c_msgs if t == "/events"}
        assert {"watchdog", "watchdog_cleared", "bus_overload", "saturated"} <= kinds
    if name == "secoc":  # (the corrupted secured frames: rejected by their MAC, in C as in Python)
        errors = [json.loads(d)["detail"].get("error") for t, _, d in c_msgs if t == "/events"]
        assert errors.count("mac") >= 20 and "freshness" in errors


def test_rate_watch_in_c_is_its_python_twin_nan_and_zero_rates_included():
    """The oscillation monitor's per-sample test (monitors.PyRateWatch and _speedups.RateWatch)."""
    from testbench.monitors import PyRateWatch

    rng = np.random.default_rng(7)
    for _ in range(300):
        n = int(rng.integers(1, 9))
        v, ref = np.zeros(n), np.zeros(n)
        c = sp.speedups.RateWatch(v.ctypes.data, ref.ctypes.data, n, (v, ref))
        py = PyRateWatch(v, ref)
        for _ in range(40):
            v[:] = rng.choice([-1.0, 0.0, 1.0, np.nan, 2.5, -3e-300], size=n)
            ref[:] = rng.choice([0.0, 1.0, -0.5], size=n)
            assert c() == py()
    with pytest.raises(ValueError, match="1 to 63 joints"):
        sp.speedups.RateWatch(v.ctypes.data, ref.ctypes.data, 64, None)


def test_the_c_finite_check_is_its_python_twin():
    """The master's end-of-step check: C all_finite against math.isfinite(values.dot(zeros))."""
    rng = np.random.default_rng(3)
    specials = [np.nan, np.inf, -np.inf, 0.0, -0.0, 1e308, -1e308, 5e-324]
    for n in [*list(range(9)), 40, 300]:
        zeros = np.zeros(n)
        for _ in range(60):
            v = rng.normal(size=n) * 10.0 ** rng.integers(-300, 300, size=n)
            if n:
                k = int(rng.integers(0, 3))
                v[rng.integers(0, n, size=k)] = rng.choice(specials, size=k)
            with np.errstate(invalid="ignore"):  # (inf * 0: what the twin relies on)
                twin = math.isfinite(v.dot(zeros))
            assert C.all_finite(v) is twin, v
    with pytest.raises(TypeError, match="float64"):
        C.all_finite(np.zeros(3, dtype=np.float32))


def test_a_system_run_with_the_c_hot_paths_logs_what_the_python_twins_log(twin_logs):
    """The PUMA drives (TWIN_RUNS)."""
    (c_folder, c_codes), (py_folder, py_codes) = twin_logs["c"], twin_logs["python"]
    assert c_codes["drives"] == py_codes["drives"] == 0, (c_codes, py_codes)
    (c_msgs, c_meta), (py_msgs, py_meta) = _messages(c_folder / "drives.mcap"), _messages(py_folder / "drives.mcap")
    topics = {t for t, _, _ in c_msgs}
    assert {"/can/signals", "/drive3/io", "/ctrl/signals", "/arm/joint_state", "/can/frames"} <= topics
    assert len(c_msgs) > 10_000
    assert c_msgs == py_msgs
    assert c_meta == py_meta


def test_the_c_tracking_errors_and_trajectory_are_their_python_twins():
    from testbench.components.trajectory import ExpSquareTrajectory
    from testbench.metrics import TrackingMonitor

    rng = np.random.default_rng(5)
    for n in (1, 3, 6):
        q, q_ref = np.zeros(n), np.zeros(n)
        c_mon, py_mon = TrackingMonitor(), TrackingMonitor()
        for mon, use_c in ((c_mon, True), (py_mon, False)):
            mon.q, mon.q_ref, mon.band_rad = q, q_ref, np.full(n, 0.01)
            mon.t0_ns, mon.h_ns = 0, 1000
            mon._max, mon._sq, mon._e, mon._abs = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
            mon._last_out_ns = np.full(n, -1, dtype=np.int64)
            mon.samples, mon.t_ns = 0, 0
            mon._c = (
                C.TrackingErrors(q, q_ref, mon._e, mon._max, mon._sq, mon.band_rad, mon._last_out_ns) if use_c else None
            )
        for k in range(400):
            q[:] = rng.normal(size=n) * 10.0 ** rng.integers(-6, 3, size=n)
            q_ref[:] = rng.normal(size=n) * 0.01
            if k in (50, 300):
                q[int(rng.integers(0, n))] = rng.choice([np.nan, np.inf])
            c_mon.sample(k * 1000)
            py_mon.sample(k * 1000)
            for x, y in ((c_mon._e, py_mon._e), (c_mon._max, py_mon._max), (c_mon._sq, py_mon._sq)):
                assert x.tobytes() == y.tobytes()
            assert (c_mon._last_out_ns == py_mon._last_out_ns).all()
        assert json.dumps(c_mon.as_dict()) == json.dumps(py_mon.as_dict())
    traj = ExpSquareTrajectory("trajectory", rng.normal(size=6), rng.normal(size=6), 2.0, t_start_ns=3_000_000)
    out = np.zeros(12)
    traj.bind(np.zeros(0), out)
    for t_ns in [*list(range(0, 5000000000, 37000001)), 2**40]:
        traj._set(t_ns)  # (C)
        got = out.copy()
        traj._set_python(max(0, t_ns - traj.t_start_ns) * 1e-9)  # (its Python twin)
        assert got.tolist() == out.tolist()


def test_the_c_budget_closing_is_its_python_twin():
    from testbench.can.budget import BitBudget, py_close_budgets

    rng = random.Random(11)
    c_buses = tuple(BitBudget(f"b{i}", "x", 1000.0 + i) for i in range(4))
    py_buses = tuple(BitBudget(f"b{i}", "x", 1000.0 + i) for i in range(4))
    for _ in range(200):
        for c, p in zip(c_buses, py_buses, strict=True):
            spent = rng.choice([0, 47, 130, 1000, 2000])
            c.bits_left -= spent
            p.bits_left -= spent
        C.close_budgets(c_buses)
        py_close_budgets(py_buses)
        for c, p in zip(c_buses, py_buses, strict=True):
            assert (c.bits_left, c.bits_total, c.bits_max, c.steps) == (p.bits_left, p.bits_total, p.bits_max, p.steps)


def _resolve(path: str):
    import importlib

    module, _, qualname = path.partition(":")
    obj = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj


def test_every_c_path_is_registered_with_its_twin_and_an_equality_test():
    """speedups.REGISTRY names every C path, its Python twin (which exists) and the tests that
    compare the two (which exist): a C path added without a twin and a test fails here."""
    import ast

    names = {n for n in dir(C) if not n.startswith("_")}
    registered = [p.name for p in sp.REGISTRY]
    assert len(registered) == len(set(registered))
    assert names == set(registered), f"not registered: {names - set(registered)}; gone: {set(registered) - names}"
    tests_of: dict[str, set[str]] = {}
    for p in sp.REGISTRY:
        assert _resolve(p.twin) is not None, p
        assert p.tests or p.name == "configure", f"{p.name}: no equality test"
        for t in p.tests:
            file, _, name = t.partition("::")
            if file not in tests_of:
                tree = ast.parse((ROOT / file).read_text())
                tests_of[file] = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
            assert name in tests_of[file], f"{p.name}: {t} does not exist"


def test_the_collector_sees_what_each_type_holds_and_frees_a_cycle_through_it():
    """pytype.h's traverse, clear and dealloc, type by type: gc.get_referents is what a type's
    traverse visits (a bound buffer's exporter too), and a cycle through each is freed by one
    collection, with the array it holds; the step plan's and its tap's cycle runs through them and
    a tuple alone (no clear of its own): only theirs break it."""
    import gc
    import weakref

    def ids(objs) -> list[int]:
        return [id(o) for o in objs]

    def tx_node(held):
        frames, sent = (), []
        node = C.TxNode(frames, sent, held, 0, 1, print)
        assert ids(gc.get_referents(node)) == ids([frames, sent, held, print])
        sent.append(node)

    def rx_node(held):
        sources, rx = ([held],), {}
        node = C.RxNode(sources, rx, 0, 1, print, False, len)
        assert ids(gc.get_referents(node)) == ids([sources, rx, print, len])
        sources[0].append(node)

    def step_plan(held):
        plan = C.StepPlan(held, 1, ())
        tap = C.StepTap("call", plan)
        plan.taps((tap,), ())
        assert held in gc.get_referents(plan) and ids(gc.get_referents(tap)) == ids([plan])

    def rate_watch(held):
        keep = [held]
        watch = C.RateWatch(held.ctypes.data, held.ctypes.data, 2, keep)
        assert ids(gc.get_referents(watch)) == ids([keep])
        keep.append(watch)

    for make in (tx_node, rx_node, step_plan, rate_watch):
        held = np.zeros(2)  # (weakref-able; the cycle holds it, nothing else does)
        gone = weakref.ref(held)
        make(held)
        del held
        gc.collect()
        assert gone() is None, make.__name__


def test_every_c_file_of_the_accelerator_compiles_without_a_warning():
    """-Wall -Wextra -Werror, each file of testbench/_speedups/ alone (setup.py builds them with
    -Wall -Wextra; a warning there would scroll past in pip's output)."""
    import sysconfig

    from testbench.fmubuild import compiler

    folder = ROOT / "testbench" / "_speedups"
    files = sorted(folder.glob("*.c"))
    assert {f.name for f in files} == {
        *(
            "module.c",
            "can.c",
            "tx.c",
            "rx.c",
            "rows.c",
            "frames.c",
            "reading.c",
            "fmi.c",
            "step.c",
            "taps.c",
            "monitors.c",
            "udp.c",
            "outbox.c",
            "clock.c",
            "pace.c",
            "sync.c",
            "nodecycle.c",
        ),
        "unity.c",
    }
    for f in files:
        r = subprocess.run(
            [
                compiler(),
                "-fsyntax-only",
                "-std=c11",
                "-O2",
                "-Wall",
                "-Wextra",
                "-Werror",
                "-ffp-contract=off",
                f"-I{sysconfig.get_paths()['include']}",
                str(f),
            ],
            capture_output=True,
            text=True,
        )
        assert r.returncode == 0, f"{f.name}:\n{r.stderr}"
        if f.name != "unity.c":  # (the one translation unit: it includes the others)
            assert f.read_text().startswith("/* ") and "twin" in f.read_text()[:600], (
                f"{f.name}: its header names its twin"
            )


# Rows the C reader must read as orjson does (whitespace anywhere, every kind of JSON number, the
# extremes of a double), and rows it must leave to the Python twin (its answer stays the twin's).
def _same(a, b):
    return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b, equal_nan=True))


def test_the_c_row_reader_reads_the_runs_logs_as_orjson_does(twin_logs):
    """Every joint-state topic of the C and the Python runs' logs, parse_rows against its twin."""
    from testbench.log import columns, joint_state_topic
    from testbench.log.index import read_topics

    read = 0
    for folder, _ in twin_logs.values():
        for log in sorted(folder.glob("*.mcap")):
            _, msgs = read_topics(log, [], more=joint_state_topic)
            for topic, messages in msgs.items():
                if not messages:
                    continue
                layout = columns.layout_of(messages[0][1])
                out = np.empty((len(messages), columns.width_of(layout)))
                assert C.parse_rows(messages, layout, out), (log, topic)
                assert _same(out, columns.py_read_rows(messages, layout)), (log, topic)
                read += len(messages)
    assert read > 30000
