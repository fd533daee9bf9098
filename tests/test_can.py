"""The CAN network: bench DBC, codecs against cantools, E2E, the lockstep bus, link faults,
the watchdog, bad input, and the export of frames (testbench/can)."""

from __future__ import annotations

import math
import random

import can
import cantools
import pytest
from conftest import ROOT, SHORT_TABLE1, TABLE1
from conftest import run_cli_here as run_cli  # (no process boundary under test in these calls)
from test_log import read_log

from testbench import scenario
from testbench.build import build_master
from testbench.can import dbcgen
from testbench.can.codec import FrameCodec
from testbench.can.e2e import crc8
from testbench.execution import run

IMPULSES = ROOT / "scenarios" / "allen2011" / "impulses.yaml"


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    """table1's first three targets, 3 s: for the runs that need a bus but not the whole table."""
    path = tmp_path_factory.mktemp("short") / "short.yaml"
    path.write_text(SHORT_TABLE1)
    return path


def events(result, kind):
    return [e for e in result.events if e["kind"] == kind]


def summary(result):
    (s,) = events(result, "can_summary")
    return s["detail"]


@pytest.fixture(scope="module")
def bench_db():
    return cantools.database.load_file(str(dbcgen.BENCH_DBC))


# -- DBC and codec ----------------------------------------------------------------------------
def test_the_bench_dbc_is_what_the_generator_writes_and_cantools_reads_it(bench_db):
    assert dbcgen.BENCH_DBC.read_text() == dbcgen.dbc_text()
    assert dbcgen.DRIVES_DBC.read_text() == dbcgen.drives_dbc_text()  # scenarios/systems/puma560_drives.dbc
    names = {m.name for m in bench_db.messages}
    assert {"COMMAND_1", "SENSOR_6", "INERTIA_3", "FEEDFORWARD_2", "TARGET_4", "TARGET_TIME"} <= names
    for m in bench_db.messages:
        codec = FrameCodec(m)
        assert codec.protected and codec.dlc == 8 and codec.checksum_byte == 7
        assert m.senders and m.cycle_time in (2, 100)
    sensor = bench_db.get_message_by_name("SENSOR_1")
    assert sensor.get_signal_by_name("q_1").scale == 1e-6 and sensor.get_signal_by_name("v_1").scale == 1e-5
    assert bench_db.get_message_by_name("COMMAND_1").frame_id < sensor.frame_id  # commands win arbitration


def test_crc8_sae_j1850_check_value():
    assert crc8(b"123456789") == 0x4B


MOTOROLA_DBC = """VERSION ""
NS_ :
BS_:
BU_: A B
BO_ 1280 MIXED: 8 A
 SG_ temp : 7|12@0- (0.5,-40) [-1064|983.5] "degC" B
 SG_ speed : 16|16@1+ (0.01,0) [0|655.35] "rad/s" B
 SG_ flag : 39|3@0+ (1,0) [0|7] "" B
 SG_ counter : 52|4@1+ (1,0) [0|15] "" B
 SG_ checksum : 56|8@1+ (1,0) [0|255] "" B
"""


@pytest.mark.parametrize("frame", ["SENSOR_1", "COMMAND_2", "INERTIA_1", "TARGET_3", "TARGET_TIME", "MIXED"])
def test_compiled_codecs_agree_with_cantools_bit_for_bit(bench_db, frame):
    db = cantools.database.load_string(MOTOROLA_DBC) if frame == "MIXED" else bench_db
    m = db.get_message_by_name(frame)
    codec = FrameCodec(m)
    names = [s.name for s in codec.signals]
    enc = codec.compile_encoder({n: i for i, n in enumerate(names)})
    dec = codec.compile_decoder(names)
    rng = random.Random(frame)
    for trial in range(300):
        phys = []
        for s in codec.signals:
            raw = rng.randint(s.raw_min, s.raw_max)
            phys.append(raw * s.scale + s.offset + rng.uniform(-0.4, 0.4) * s.scale)
        counter = trial % 16
        data, flags = enc(phys, counter)
        assert flags == 0
        values = dict(cantools_decode := db.decode_message(m.frame_id, bytes(data), decode_choices=False))
        ours, cnt, ok, in_range = dec(data)
        assert ok and in_range and cnt == counter == cantools_decode["counter"]
        for n, x in zip(names, ours, strict=True):
            assert x == pytest.approx(values[n], abs=1e-9)
        # and cantools, given the same values and our counter and checksum, writes the same bytes
        expected = db.encode_message(
            m.frame_id, {**{n: values[n] for n in names}, "counter": counter, "checksum": data[7]}, strict=False
        )
        assert expected == bytes(data)


def test_encoding_saturates_at_the_range_and_rejects_nan(bench_db):
    codec = FrameCodec(bench_db.get_message_by_name("SENSOR_1"))
    enc = codec.compile_encoder({"q_1": 0, "v_1": 1})
    data, flags = enc([100.0, 0.0], 0)  # 100 rad: beyond the 24-bit, 1 urad range
    assert flags == 1 and codec.compile_decoder(["q_1"])(data)[0][0] == pytest.approx(8.388607)
    with pytest.raises(ValueError):
        enc([float("nan"), 0.0], 0)


# -- the lockstep bus -------------------------------------------------------------------------
def test_encoding_is_tie_safe_a_half_step_a_few_ulps_off_rounds_as_the_half_step(bench_db):
    """A plant state that lands on a half step in exact arithmetic reaches the encoder a few ulps
    either side of it, by the last bits of whichever CPU computed it: both sides give one raw value,
    the half step's rounded half to even.  Farther than the window, plain rounding holds."""
    codec = FrameCodec(bench_db.get_message_by_name("SENSOR_1"))
    encode = codec.compile_encoder({"q_1": 0, "v_1": 1})
    q = codec.signal("q_1")
    for k in (-7, -4, 0, 3, 8, 268237, -268238):
        half = (k + 0.5) * q.scale
        even = k if k % 2 == 0 else k + 1
        raws = set()
        for x in (
            half,
            math.nextafter(half, math.inf),
            math.nextafter(half, -math.inf),
            half * (1 + 4e-16),
            half * (1 - 4e-16),
            (k + 0.5 + 5e-7) * q.scale,
            (k + 0.5 - 5e-7) * q.scale,
        ):
            payload, _ = encode([x, 0.0], 0)
            raws.add((int.from_bytes(payload, "little") >> q.shift) & q.mask)
        assert raws == {even & q.mask}, (k, raws)
        for x, want in (((k + 0.5 + 1e-4) * q.scale, k + 1), ((k + 0.5 - 1e-4) * q.scale, k)):
            payload, _ = encode([x, 0.0], 0)
            assert (int.from_bytes(payload, "little") >> q.shift) & q.mask == want & q.mask


def test_lockstep_is_a_python_can_interface_with_exact_id_filters():
    a = can.Bus(interface="lockstep", channel="t-lockstep")
    b = can.Bus(interface="lockstep", channel="t-lockstep", can_filters=[{"can_id": 0x110, "can_mask": 0x7FF}])
    c = can.Bus(interface="lockstep", channel="t-lockstep", receive_own_messages=True)
    try:
        for ident in (0x100, 0x110):
            a.send(can.Message(arbitration_id=ident, data=b"\x01\x02", is_extended_id=False, timestamp=0.5))
        assert a.recv(0) is None  # not its own
        got = b.recv(0)
        assert got.arbitration_id == 0x110 and got.timestamp == 0.5 and b.recv(0) is None  # filtered in "hardware"
        assert [m.arbitration_id for m in c.drain()] == [0x100, 0x110]
        c.send(can.Message(arbitration_id=0x7, data=b""))
        assert c.recv(0).arbitration_id == 0x7 and a.recv(0).arbitration_id == 0x7
    finally:
        for bus in (a, b, c):
            bus.shutdown()


# -- runs over the bus ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def table1_runs(built_fmus):
    direct = run(scenario.load(TABLE1, ["bus=none"]), None)
    bus = run(scenario.load(TABLE1), None)
    return direct, bus


def test_table1_over_the_bus_costs_less_than_1e4_rad_of_quantization(table1_runs):
    direct, bus = table1_runs
    assert direct.status.ok and bus.status.ok
    assert abs(bus.errors.mean_q - direct.errors.mean_q) < 1e-4
    assert bus.errors.mean_q < 0.0015  # still the aim for table1
    s = summary(bus)
    assert s["errors"] == {} and s["dropped"] == 0 and s["watchdog_trips"] == 0
    assert s["received"]["plant"]["COMMAND_1"]["received"] == 4251  # after init and every step
    assert 0.1 < s["buses"]["can0"]["mean_load"] < 0.2  # two 135-bit frames a 2 ms step at 1 Mbit/s


def test_python_cans_virtual_bus_gives_the_same_run_as_lockstep(built_fmus, short, tmp_path):
    a, b = tmp_path / "lockstep.mcap", tmp_path / "virtual.mcap"
    run(scenario.load(short, ["impulses=[{t: 2.0, torque: 300.0}]"]), a)
    run(scenario.load(short, ["impulses=[{t: 2.0, torque: 300.0}]", "bus=virtual"]), b)
    sa, sb = read_log(a)[2], read_log(b)[2]
    assert sa["/plant/joint_state"] == sb["/plant/joint_state"]
    assert [m for _, m in sa["/can/frames"]] == [m for _, m in sb["/can/frames"]]


def test_several_buses_carry_the_frames_the_scenario_puts_on_them(built_fmus, short, tmp_path):
    log = tmp_path / "two.mcap"
    r = run(scenario.load(short, ["can.buses={drive: ['COMMAND_*', 'SENSOR_*'], aux: ['*']}"]), log)
    assert r.status.ok
    frames = [m for _, m in read_log(log)[2]["/can/frames"]]
    assert {f["bus"] for f in frames if f["id"] in (0x100, 0x110)} == {"drive"}
    assert {f["bus"] for f in frames if f["id"] >= 0x130} == {"aux"}
    single = run(scenario.load(short), None)
    assert r.errors.mean_q == single.errors.mean_q


def test_one_step_of_latency_and_five_percent_drop_are_measured(built_fmus, table1_runs):
    _, bus = table1_runs
    late = run(scenario.load(TABLE1, ["can.latency_steps=1"]), None)
    lossy = run(scenario.load(TABLE1, ["can.drop=0.05", "can.seed=7"]), None)
    assert late.status.ok and lossy.status.ok
    # a step late each way: worse than no latency, still a controlled arm
    assert bus.errors.mean_q < late.errors.mean_q < 0.05
    s = summary(lossy)
    assert 0.04 * 8700 < s["dropped"] < 0.06 * 8700
    lost = sum(f["lost"] for node in s["received"].values() for f in node.values())
    assert s["dropped"] - 5 <= lost <= s["dropped"]  # the receivers' counters see (nearly) every loss
    assert lossy.errors.mean_q < 0.05
    assert events(lossy, "can_error") and all(e["detail"]["error"] == "counter" for e in events(lossy, "can_error"))


def test_corrupted_frames_fail_the_checksum_and_are_held_over(built_fmus, short):
    r = run(scenario.load(short, ["can.corrupt=0.02", "can.seed=3"]), None)
    s = summary(r)
    assert s["corrupted"] > 50
    checksum = sum(n for k, n in s["errors"].items() if k.endswith("/checksum"))
    assert checksum == s["corrupted"]  # one flipped bit: CRC-8 catches every one
    assert r.status.ok


def test_the_watchdog_fires_within_n_plus_1_periods_of_controller_silence(built_fmus):
    r = run(
        scenario.load(
            TABLE1, ["can.faults=[{kind: silence, node: controller, t: 2.0, until: 2.5}]", "can.watchdog.periods=5"]
        ),
        None,
    )
    (trip,) = events(r, "watchdog")
    period = 0.002  # COMMAND_1's cycle time
    assert 2.0 < trip["t"] <= 2.0 + 6 * period + 1e-9
    assert trip["detail"]["frames"] == ["COMMAND_1"] and trip["detail"]["action"] == "continue"
    (cleared,) = events(r, "watchdog_cleared")
    assert 2.5 <= cleared["t"] <= 2.5 + 2 * period
    assert r.status.ok and summary(r)["watchdog_trips"] == 1


def test_safe_torque_off_zeroes_the_torque_and_can_stop_the_run(built_fmus, tmp_path):
    log = tmp_path / "sto.mcap"
    r = run_cli(
        "run",
        TABLE1,
        "-o",
        log,
        "--set",
        "can.faults=[{kind: silence, node: controller, t: 2.0}]",
        "--set",
        "can.watchdog={periods: 3, action: stop}",
    )
    assert r.returncode == 1 and "watchdog" in r.stderr and "Traceback" not in r.stderr
    _, meta, msgs, _ = read_log(log)
    assert meta["testbench"]["complete"] == "true" and "safe torque off" in meta["testbench"]["reason"]
    (trip,) = [(t, m) for t, m in msgs["/events"] if m["kind"] == "watchdog"]
    assert msgs["/plant/joint_state"][-1][1]["tau"] == [0.0]
    assert msgs["/plant/joint_state"][-1][0] <= trip[0] + 2_000_000


def test_a_babbling_node_overloads_the_bus_starves_the_commands_and_trips_the_watchdog(built_fmus):
    r = run(scenario.load(TABLE1, ["can.faults=[{kind: babble, id: 0, t: 3.0, until: 3.1}]"]), None)
    s = summary(r)
    assert s["buses"]["can0"]["max_load"] == pytest.approx(1.0, abs=0.07)
    assert s["buses"]["can0"]["overflow"] > 0 and events(r, "bus_overload")
    (trip,) = events(r, "watchdog")
    assert 3.0 < trip["t"] < 3.1 and events(r, "watchdog_cleared")[0]["t"] > 3.1
    assert r.status.ok  # the run goes on: the scenario said continue


def test_bus_errors_are_counted_and_logged_never_a_crash(built_fmus, short):
    loaded = scenario.load(short)
    master, _, _ = build_master(loaded)
    seen = []

    class Events:
        def event(self, t, kind, detail):
            seen.append((kind, detail))

    master.observers.append(Events())
    net = master.transport
    net.open()
    try:
        plant = net.nodes["plant"]
        intruder = can.Bus(interface="lockstep", channel=net.buses["can0"].channel)
        good = FrameCodec(net.db.get_message_by_name("COMMAND_1")).compile_encoder({"tau_1": 0})
        data, _ = good([1.5], 0)
        intruder.send(can.Message(arbitration_id=0x100, data=data, is_extended_id=False))
        plant.receive(0)
        assert plant.component.input_buffer[0] == pytest.approx(1.5)
        bad_crc = bytearray(good([2.5], 1)[0])
        bad_crc[0] ^= 0x10
        wrong_dlc = good([3.5], 2)[0][:6]
        huge = FrameCodec(net.db.get_message_by_name("COMMAND_1"))
        for d in (bad_crc, wrong_dlc):
            intruder.send(can.Message(arbitration_id=0x100, data=d, is_extended_id=False))
        repeated = good([4.5], 0)[0]  # counter 0 again
        intruder.send(can.Message(arbitration_id=0x100, data=repeated, is_extended_id=False))
        plant.receive(2_000_000)
        assert plant.component.input_buffer[0] == pytest.approx(1.5)  # the last good value held
        kinds = [d["error"] for k, d in seen if k == "can_error"]
        assert kinds == ["checksum", "dlc", "repeated"]
        assert (huge.signals[0].raw_min, huge.signals[0].raw_max) == (-(2**31), 2**31 - 1)
        # a frame ID the DBC does not know, on the bus
        intruder.send(can.Message(arbitration_id=0x7AB, data=b"\x00", is_extended_id=False))
        net.frames.append((can.Message(arbitration_id=0x7AB, data=b"\x00"), "can0", "intruder"))
        net.frames_unchecked = True  # (as whatever puts a frame of any ID there says)
        net.take_frames()
        assert [d["error"] for k, d in seen if k == "can_error"][-1] == "unknown_id"
        intruder.shutdown()
    finally:
        net.close()


def test_a_received_value_outside_the_dbc_range_is_rejected(built_fmus, short, tmp_path):
    dbc = dbcgen.BENCH_DBC.read_text().replace(
        "SG_ tau_1 : 0|32@1- (0.001,0) [-2147483.648|2147483.647]", "SG_ tau_1 : 0|32@1- (0.001,0) [-100|100]"
    )
    (tmp_path / "narrow.dbc").write_text(dbc)
    r = run(scenario.load(short, [f"can.dbc={tmp_path / 'narrow.dbc'}"]), None)
    errs = summary(r)["errors"]
    # the sender saturates at the DBC range and says so; nothing out of range reaches the plant
    assert errs.get("controller/COMMAND_1/saturated", 0) > 0


# -- bad input ----------------------------------------------------------------------------------
def test_a_dbc_that_does_not_parse_is_exit_2_naming_it(tmp_path):
    (tmp_path / "bad.dbc").write_text("BO_ 12 BROKEN 8 X\n SG_ nope\n")
    s = tmp_path / "s.yaml"
    s.write_text(TABLE1.read_text().replace("expect:", "can: {dbc: bad.dbc}\nexpect:"))
    r = run_cli("run", s)
    assert r.returncode == 2 and "bad.dbc: not a valid DBC file" in r.stderr and "Traceback" not in r.stderr
    assert "can.dbc" in r.stderr
    r = run_cli("run", s, "--set", "can.dbc=missing.dbc")
    assert r.returncode == 2 and "missing.dbc: DBC file not found" in r.stderr


@pytest.mark.parametrize(
    "mapping, fragment",
    [
        ("{'controller.tau[1]': NOFRAME.tau_1}", "no frame 'NOFRAME'"),
        ("{'controller.tau[1]': COMMAND_1.nosignal}", "frame COMMAND_1 of"),
        ("{'controller.tau[1]': nosignal}", "has no signal 'nosignal'"),
        ("{'controller.tau[2]': COMMAND_1.tau_1}", "[1] to [1]; [2] is outside"),
        ("{'nobody.tau[1]': COMMAND_1.tau_1}", "no component 'nobody'"),
        ("{'controller.tau[1]': counter}", "is in several frames"),
    ],
)
def test_a_signal_map_naming_what_the_dbc_lacks_is_exit_2(mapping, fragment):
    r = run_cli("run", TABLE1, "--set", f"can.signals={mapping}")
    assert r.returncode == 2 and fragment in r.stderr and "can.signals" in r.stderr, r.stderr
    assert r.stderr.startswith(f"testbench: error: --set can.signals={mapping}: "), r.stderr  # the option, not a line
    assert "Traceback" not in r.stderr


def test_an_unknown_bus_interface_is_exit_2():
    r = run_cli("run", TABLE1, "--set", "bus=socketcan")
    assert r.returncode == 2 and "bus" in r.stderr and "Traceback" not in r.stderr


# -- export ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def frames_log(built_fmus, short, tmp_path_factory):
    log = tmp_path_factory.mktemp("export") / "frames.mcap"
    run(scenario.load(short, ["can.buses={drive: ['COMMAND_*', 'SENSOR_*'], aux: ['*']}"]), log)
    return log


@pytest.mark.parametrize("fmt", ["asc", "blf", "candump", "csv"])
def test_export_writes_frames_python_can_reads_back_the_same(frames_log, tmp_path, fmt):
    out = tmp_path / f"frames.{fmt}"
    r = run_cli("export", frames_log, "--format", fmt, "-o", out, "--relative")
    assert r.returncode == 0, r.stderr
    logged = [m for _, m in read_log(frames_log)[2]["/can/frames"]]
    reader = can.CanutilsLogReader(out) if fmt == "candump" else can.LogReader(out)
    back = list(reader)
    assert len(back) == len(logged) > 1000
    buses: dict[str, int] = {}
    for a in logged:  # ASC and BLF number the buses in the order they first appear
        buses.setdefault(a["bus"], len(buses))
    for a, b in zip(logged, back, strict=True):
        assert b.arbitration_id == a["id"] and b.dlc == a["dlc"] and bytes(b.data).hex() == a["data"]
        assert b.timestamp == pytest.approx(a["t"], abs=1e-6)
        assert not b.is_fd and not b.is_extended_id and not a["is_fd"] and not a["is_extended_id"]
        if fmt in ("asc", "blf"):
            assert b.channel == buses[a["bus"]]
        elif fmt == "candump":
            assert b.channel == a["bus"]


# CAN FD as other tools read it: the PUMA drives' 32- and 64-byte frames with a bit-rate switch
DRIVES = ROOT / "scenarios" / "systems" / "puma560_drives.yaml"


@pytest.fixture(scope="module")
def fd_log(built_fmus, tmp_path_factory):
    log = tmp_path_factory.mktemp("fd") / "drives.mcap"
    assert run(scenario.load(DRIVES, ["duration=0.2", "targets=[]", "expect={}"]), log).status.ok
    return log


def _reader(path, fmt):
    return can.CanutilsLogReader(path) if fmt == "candump" else can.LogReader(path)


@pytest.mark.parametrize("fmt", ["asc", "blf", "candump"])
def test_an_fd_log_exports_as_fd_frames_that_python_can_and_cantools_read_back(fd_log, tmp_path, fmt):
    """Every frame keeps its length, CAN FD flag and bit-rate switch in each format, and the DBC
    decodes what is read back to the values of /can/signals."""
    out = tmp_path / f"drives.{fmt}"
    r = run_cli("export", fd_log, "--format", fmt, "-o", out)
    assert r.returncode == 0, r.stderr
    msgs = read_log(fd_log)[2]
    logged = [m for _, m in msgs["/can/frames"]]
    decoded = [m for _, m in msgs["/can/signals"]]
    back = list(_reader(out, fmt))
    assert len(back) == len(logged) > 1000 and sum(m["is_fd"] for m in logged) == len(logged)
    db = cantools.database.load_file(str(ROOT / "scenarios" / "systems" / "puma560_drives.dbc"))
    by_frame = {}
    for d in decoded:
        by_frame.setdefault((d["t"], d["id"]), d["signals"])
    checked = 0
    for a, b in zip(logged, back, strict=True):
        assert b.is_fd and b.bitrate_switch and not b.error_state_indicator and not b.is_extended_id
        assert b.arbitration_id == a["id"] and len(b.data) == a["dlc"] and bytes(b.data).hex() == a["data"]
        want = by_frame.get((a["t"], a["id"]))
        if want is not None and checked < 300:
            got = db.decode_message(b.arbitration_id, bytes(b.data), decode_choices=False)
            for name, value in want.items():
                assert got[name] == pytest.approx(value, rel=1e-9, abs=1e-12), (a["id"], name)
            checked += 1
    assert checked == 300


def test_times_are_the_runs_wall_clock_from_its_start_and_the_asc_header_agrees(fd_log, tmp_path):
    from testbench.can.export import asc_date
    from testbench.log.recorded import RecordedRun

    start_s = int(RecordedRun(fd_log).meta["wall_start_ns"]) * 1e-9
    assert abs(start_s - __import__("time").time()) < 3600  # a wall-clock time, not 0 (1970)
    first_t = next(m for _, m in read_log(fd_log)[2]["/can/frames"])["t"]
    run_cli("export", fd_log, "--format", "candump", "-o", tmp_path / "abs.log")
    run_cli("export", fd_log, "--format", "candump", "-o", tmp_path / "rel.log", "--relative")
    assert next(iter(_reader(tmp_path / "abs.log", "candump"))).timestamp == pytest.approx(start_s + first_t, abs=1e-6)
    assert next(iter(_reader(tmp_path / "rel.log", "candump"))).timestamp == pytest.approx(first_t, abs=1e-6)
    run_cli("export", fd_log, "--format", "asc", "-o", tmp_path / "d.asc")
    lines = (tmp_path / "d.asc").read_text().splitlines()
    date = asc_date(start_s + first_t)
    assert lines[0] == f"date {date}" and f"Begin Triggerblock {date}" in lines
    first = next(iter(can.ASCReader(tmp_path / "d.asc", relative_timestamp=False)))
    assert first.timestamp == pytest.approx(start_s + first_t, abs=1e-3)  # (ASC dates to the ms)


def test_csv_refuses_an_fd_log_and_writes_nothing(fd_log, tmp_path):
    r = run_cli("export", fd_log, "--format", "csv", "-o", tmp_path / "x.csv")
    assert r.returncode == 2 and "no column for CAN FD" in r.stderr and "asc, blf, candump" in r.stderr, r.stderr
    assert not (tmp_path / "x.csv").exists() and len(r.stderr.strip().splitlines()) == 1


def test_an_old_log_exports_its_frames_as_classic_and_says_so(tmp_path):
    """A log of contract version 1 (the golden Table I log) records no frame kind and no wall start."""
    old = ROOT / "tests" / "golden" / "table1_analytic_pd.mcap"
    r = run_cli("export", old, "--format", "candump", "-o", tmp_path / "old.log")
    assert r.returncode == 0, r.stderr
    assert "contract version 1" in r.stderr and "classic" in r.stderr and "times are from 0" in r.stderr
    back = list(_reader(tmp_path / "old.log", "candump"))
    assert back and not any(m.is_fd or m.is_extended_id for m in back) and back[0].timestamp < 1.0


def _v2_log(path, frame: dict):
    import json

    from mcap.writer import Writer

    from testbench.log import CONTRACT_VERSION

    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata("testbench.start", {"contract_version": CONTRACT_VERSION, "scenario_resolved": "{}"})
        cid = w.register_channel("/can/frames", "json", w.register_schema("testbench.CanFrame", "jsonschema", b"{}"))
        base = {"t": 0.001, "bus": "can0", "id": 0x100, "dlc": 8, "data": "00" * 8, "sender": "plant"}
        flags = {"is_extended_id": False, "is_fd": False, "bitrate_switch": False, "error_state_indicator": False}
        w.add_message(cid, 1_000_000, json.dumps({**base, **flags, **frame}).encode(), 1_000_000)
        w.finish()
    return path


@pytest.mark.parametrize(
    "frame, said",
    [
        ({"dlc": 64, "data": "00" * 64}, "64 bytes in a frame not flagged CAN FD"),
        ({"bitrate_switch": True}, "bitrate_switch or error_state_indicator on a classic frame"),
        ({"id": 0x800}, "does not fit a 11-bit id"),
        ({"is_fd": "yes"}, "not true/false"),
    ],
)
def test_a_frame_whose_flags_contradict_it_is_bad_input_and_nothing_is_written(tmp_path, frame, said):
    log = _v2_log(tmp_path / "odd.mcap", frame)
    r = run_cli("export", log, "--format", "blf", "-o", tmp_path / "x.blf")
    assert r.returncode == 2 and said in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "x.blf").exists()


@pytest.mark.skipif(not __import__("shutil").which("log2asc"), reason="can-utils not installed (.ci/run installs it)")
def test_can_utils_round_trips_the_fd_export(fd_log, tmp_path):
    """log2asc of the candump export, asc2log of the ASC export: every frame survives whole, with
    its CAN FD flags, and log2asc prints its date banner once."""
    import subprocess

    run_cli("export", fd_log, "--format", "candump", "-o", tmp_path / "d.log")
    run_cli("export", fd_log, "--format", "asc", "-o", tmp_path / "d.asc")
    logged = [m for _, m in read_log(fd_log)[2]["/can/frames"]]
    buses = sorted({m["bus"] for m in logged})
    r = subprocess.run(
        ["log2asc", "-I", str(tmp_path / "d.log"), "-O", str(tmp_path / "via.asc"), *buses],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    via = (tmp_path / "via.asc").read_text()
    assert via.count("CANFD") == len(logged) and via.count("\ndate ") + via.startswith("date ") == 1
    r = subprocess.run(
        ["asc2log", "-I", str(tmp_path / "d.asc"), "-O", str(tmp_path / "back.log")], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    back = list(can.CanutilsLogReader(tmp_path / "back.log"))
    assert len(back) == len(logged)
    t0 = back[0].timestamp  # (asc2log dates the log by the ASC header where its locale reads it, else now)
    for a, b in zip(logged, back, strict=True):
        assert b.is_fd and b.bitrate_switch and bytes(b.data).hex() == a["data"] and b.arbitration_id == a["id"]
        assert b.timestamp - t0 == pytest.approx(a["t"] - logged[0]["t"], abs=2e-6)


def test_export_of_a_log_without_frames_is_exit_2(built_fmus, short, tmp_path):
    log = tmp_path / "direct.mcap"
    run(scenario.load(short, ["bus=none"]), log)
    r = run_cli("export", log, "--format", "asc", "-o", tmp_path / "x.asc")
    assert r.returncode == 2 and "no /can/frames" in r.stderr
