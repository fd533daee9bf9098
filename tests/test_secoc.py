"""Secured frames (testbench/can/secoc.py, AUTOSAR SecOC's manner): the HMAC-SHA256 of C against
hashlib and hmac, the C and Python codecs' secured frames and verdicts alike, a secured run as the
unsecured one, forged, corrupted and replayed frames rejected and counted (a replay from an earlier
run and from earlier in the same run), the plant unmoved by them, the frame's bits in the
schedulability analysis, and bad keys refused at load."""

from __future__ import annotations

import hashlib
import hmac
import random
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, TABLE1
from conftest import run_cli_here as run_cli  # (no process boundary under test in these calls)
from test_log import read_log

from testbench import scenario
from testbench.build import build_master
from testbench.can import dbcgen
from testbench.can.codec import FrameCodec, ReceiverState
from testbench.can.lockstep import LockstepBus
from testbench.can.node import c_tx_frame
from testbench.can.schedule import frame_bits
from testbench.can.secoc import FRESHNESS, MAC, SecocConfig, next_trip
from testbench.speedups import speedups

KEY = ROOT / "tests" / "data" / "secoc" / "bench.key"
needs_c = pytest.mark.skipif(speedups is None, reason="the C extension is not built (TESTBENCH_PURE_PYTHON)")

# RFC 4231, HMAC-SHA-256 test cases 1-7 (case 5's output truncated to 128 bits, as the RFC gives it)
RFC4231 = [
    (b"\x0b" * 20, b"Hi There", "b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7"),
    (b"Jefe", b"what do ya want for nothing?", "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"),
    (b"\xaa" * 20, b"\xdd" * 50, "773ea91e36800e46854db8ebd09181a72959098b3ef8c122d9635514ced565fe"),
    (bytes(range(1, 26)), b"\xcd" * 50, "82558a389a443c0ea4cc819899f2083a85f0faa3e578f8077a2e3ff46729665b"),
    (b"\x0c" * 20, b"Test With Truncation", "a3b6167473100ee06e0c796c2955552b"),
    (
        b"\xaa" * 131,
        b"Test Using Larger Than Block-Size Key - Hash Key First",
        "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54",
    ),
    (
        b"\xaa" * 131,
        b"This is a test using a larger than block-size key and a larger than block-size data. The key needs to be "
        b"hashed before being used by the HMAC algorithm.",
        "9b09ffa71b942fcb27635fbcd5b0e944bfdc63644f0713938a7f51535c3a35e2",
    ),
]


@pytest.mark.parametrize("key,data,expected", RFC4231)
def test_hmac_sha256_of_c_and_of_python_give_rfc_4231s_values(key, data, expected):
    assert hmac.new(key, data, hashlib.sha256).hexdigest().startswith(expected)
    if speedups is not None:
        assert speedups.hmac_sha256(key, data).hex().startswith(expected)


@needs_c
def test_hmac_sha256_of_c_is_pythons_on_random_keys_and_messages_across_block_boundaries():
    rng = random.Random(41)
    lengths = [0, 1, 55, 56, 57, 63, 64, 65, 119, 120, 127, 128, 129, 300]
    for _ in range(400):
        key = rng.randbytes(rng.choice([1, 16, 32, 63, 64, 65, 200]))
        data = rng.randbytes(rng.choice([*lengths, rng.randrange(0, 600)]))
        assert speedups.hmac_sha256(key, data) == hmac.new(key, data, hashlib.sha256).digest()


def _config(**kw) -> SecocConfig:
    return SecocConfig(bytes.fromhex(KEY.read_text()), KEY, ("COMMAND_1",), **{"trip": 5, **kw})


def _codec(fd: bool = True, **kw) -> FrameCodec:
    import cantools

    db = cantools.database.load_file(str(dbcgen.BENCH_DBC))
    codec = FrameCodec(db.get_message_by_name("COMMAND_1"))
    codec.secure(_config(**kw), fd)
    return codec


def _receivers(codec: FrameCodec):
    """The Python receiver and (with the extension) the C one of a secured COMMAND_1."""
    py_inputs, c_inputs = np.zeros(1), np.zeros(1)
    py_state = ReceiverState()
    py = codec.compile_receiver(["tau_1"], [0], py_inputs, py_state)
    out = [(py, py_state, py_inputs)]
    if speedups is not None:
        dlc, counter, checksum, seed = codec.c_layout()
        c = speedups.RxFrame(
            dlc, codec.c_rx_signals(["tau_1"], [0]), counter, checksum, seed, c_inputs, codec.c_secoc()
        )
        out.append((c.accept, c, c_inputs))
    return out


@pytest.mark.parametrize("bits", [(32, 24, 8), (24, 8, 0), (64, 16, 4), (28, 4, 2), (128, 64, 32)])
def test_the_c_and_python_codecs_secure_alike_and_reject_every_flipped_bit(bits):
    mac_bits, freshness_bits, trip_bits = bits
    codec = _codec(mac_bits=mac_bits, freshness_bits=freshness_bits, trip_bits=trip_bits)
    sec = codec.secured
    assert (
        sec is not None
        and codec.is_fd
        and codec.wire_dlc == min(n for n in (12, 16, 20, 24, 32) if n >= 8 + sec.trailer)
    )
    encode = codec.compile_encoder({"tau_1": 0})
    frames = []
    for n, tau in enumerate([1.5, -20.25, 300.0, 0.0]):
        payload, _ = encode([tau], n)
        wire = sec.protect(bytes(payload), n)
        assert len(wire) == codec.wire_dlc and wire[: codec.dlc] == payload
        if speedups is not None:
            tx = c_tx_frame(codec, {"tau_1": 0}, speedups.BusBudget(), "can0", 1.0)
            assert tx.protect(bytes(payload), n) == wire
        frames.append((tau, wire))
    receivers = _receivers(codec)
    for tau, wire in frames:
        for i in range(8 * len(wire)):  # one bit flipped anywhere: never accepted, the same verdict in C
            bad = bytearray(wire)
            bad[i // 8] ^= 0x80 >> (i % 8)
            codes = {accept(bad) for accept, _, _ in receivers}
            assert len(codes) == 1 and codes.pop() in (1, MAC, FRESHNESS)
        codes = [accept(wire) for accept, _, _ in receivers]  # the genuine frame after them: accepted
        assert codes == [0] * len(receivers)
        assert [inputs[0] for _, _, inputs in receivers] == [tau] * len(receivers)
        states = {(st.fv_last, st.last_counter, st.lost) for _, st, _ in receivers}
        assert len(states) == 1 and states.pop()[0] == frames.index((tau, wire))
        assert [accept(wire) for accept, _, _ in receivers] == [FRESHNESS] * len(receivers)  # seen: a replay


def test_a_flipped_payload_or_mac_bit_is_mac_a_flipped_freshness_bit_is_freshness_or_mac():
    codec = _codec()
    sec = codec.secured
    payload, _ = codec.compile_encoder({"tau_1": 0})([12.0], 0)
    wire = sec.protect(bytes(payload), 0)
    for accept, _, _ in _receivers(codec):
        for byte in (0, 3, 8 + 3, 8 + 6):  # payload, payload, MAC, MAC (after the 3 freshness bytes)
            bad = bytearray(wire)
            bad[byte] ^= 1
            assert accept(bad) == MAC
        bad = bytearray(wire)
        bad[8] ^= 1  # the trip bits: a frame of another run
        assert accept(bad) == FRESHNESS


def test_a_secured_frame_that_does_not_fit_is_refused_naming_it():
    from testbench.errors import BadInput

    with pytest.raises(BadInput, match=r"frame COMMAND_1 secured is 8 \+ 7 bytes.*can.data_bitrate"):
        _codec(fd=False)
    assert _codec(mac_bits=256, freshness_bits=64, trip_bits=32).wire_dlc == 48  # the longest trailer: 40 bytes


def test_the_trip_counter_grows_each_run_and_a_bad_state_file_is_named(tmp_path):
    from testbench.errors import BadInput

    state = tmp_path / "k.trip"
    assert [next_trip(state) for _ in range(3)] == [1, 2, 3]
    state.write_text("twelve\n")
    with pytest.raises(BadInput, match=r"k\.trip: SecOC trip counter: expected a decimal integer"):
        next_trip(state)


# -- runs ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def secured(tmp_path_factory):
    """A scenario of table1's first 3 s over CAN FD with COMMAND_1 secured, the key copied beside
    it (its trip counter's state file is written there), and the same unsecured."""
    folder = tmp_path_factory.mktemp("secoc")
    shutil.copy(KEY, folder / "bench.key")
    common = (
        f"base: {TABLE1}\nduration: 3.0\ntargets:\n  - {{t: 0.5, q: [0.0]}}\n"
        "  - {t: 1.25, q: [1.37], v: [0.35]}\n  - {t: 3.0, q: [-1.18], v: [-0.48]}\n"
    )
    (folder / "plain.yaml").write_text(common + "can: {data_bitrate: 4000000}\n")
    (folder / "secured.yaml").write_text(
        common + "can:\n  data_bitrate: 4000000\n  secoc: {key: bench.key, messages: [COMMAND_1]}\n"
    )
    return folder


class Recorder:
    """An observer keeping the plant's applied torque each step."""

    def __init__(self) -> None:
        self.tau: list[float] = []

    def start(self, master) -> None:
        self.view = master.signal("plant.tau_applied")

    def sample(self, t_ns: int) -> None:
        self.tau.append(float(self.view[0]))

    def event(self, t_ns, kind, detail) -> None:
        pass

    def finish(self, status) -> None:
        pass


class Injector:
    """An attacker on the plant's bus: before each step it puts the frames the step will send onto
    the bus first, through a python-can handle of its own (before step k over [t_k, t_k+1), the
    recorded frames stamped up to t_k+1: the plant reads each before the genuine frame of its
    time)."""

    def __init__(self, frames: list[tuple[int, int, bytes]]) -> None:
        self.frames = frames  # (t_ns, id, data)
        self.sent = 0

    def attach(self, master) -> None:
        self.master = master
        self.handle = None

    def before_step(self, t_ns: int, h_ns: int) -> None:
        import can

        if self.handle is None:
            self.handle = LockstepBus(channel=self.master.transport.buses["can0"].channel, fd=True)
        while self.sent < len(self.frames) and self.frames[self.sent][0] <= t_ns + h_ns:
            _, ident, data = self.frames[self.sent]
            self.handle.send(can.Message(arbitration_id=ident, data=data, is_extended_id=False, is_fd=len(data) > 8))
            self.sent += 1


PUSHED = "impulses=[{t: 1.0, torque: 300.0}]"  # the earlier run: its commands differ from 1 s on


def _run(path: Path, overrides=(), inject=None, log: Path | None = None):
    """(status, the plant's torques, can_summary, events) of a run; inject: frames an attacker sends."""
    from testbench.execution import EventList

    loaded = scenario.load(path, list(overrides))
    master, monitor, _ = build_master(loaded)
    rec, events = Recorder(), EventList()
    master.observers += [rec, monitor, events]
    if log is not None:
        from testbench.execution import run_info
        from testbench.log.logger import McapLogger

        master.observers.append(McapLogger(str(log), run_info(loaded, master), monitor))
    if inject is not None:
        master.manipulators.append(Injector(inject))
    status = master.run(loaded.n_steps)
    return status, np.array(rec.tau), events.can_summary, events.events


def _commands(log: Path) -> list[tuple[int, int, bytes]]:
    frames = read_log(log)[2]["/can/frames"]
    return [(t, m["id"], bytes.fromhex(m["data"])) for t, m in frames if m["id"] == 0x100]


def test_a_secured_run_is_the_unsecured_run_its_frames_longer_and_its_bits_in_the_analysis(
    built_fmus, secured, tmp_path
):
    log = tmp_path / "s.mcap"
    status, tau, summary, _ = _run(secured / "secured.yaml", log=log)
    plain_status, plain_tau, _, _ = _run(secured / "plain.yaml")
    assert status.ok and plain_status.ok
    assert np.array_equal(tau, plain_tau)  # the same commands reach the arm
    assert summary["errors"] == {} and summary["received"]["plant"]["COMMAND_1"]["received"] == 1501
    commands = _commands(log)
    assert len(commands) == 1501 and {len(d) for _, _, d in commands} == {16}
    assert len({d[8:] for _, _, d in commands}) == len(commands)  # every trailer its own
    # the schedulability analysis counts the secured frame's 16 bytes, with bit-rate switch
    loaded = scenario.load(secured / "secured.yaml")
    master, _, _ = build_master(loaded)
    (bus,) = master.transport.schedules
    master_plain, _, _ = build_master(scenario.load(secured / "plain.yaml"))
    (bus_plain,) = master_plain.transport.schedules
    grown = (frame_bits(16, fd=True, data_ratio=0.25) - frame_bits(8)) / 2000  # one frame a 2 ms step at 1 Mbit/s
    assert bus.load - bus_plain.load == pytest.approx(grown, rel=1e-9)


def test_frames_replayed_from_an_earlier_run_are_rejected_as_not_fresh_and_the_arm_is_unmoved(
    built_fmus, secured, tmp_path
):
    earlier = tmp_path / "earlier.mcap"
    assert _run(secured / "secured.yaml", [PUSHED], log=earlier)[0].ok
    recorded = _commands(earlier)  # (valid MACs and E2E: frames of a trip past, other torques)
    clean_status, clean_tau, _, _ = _run(secured / "secured.yaml")
    status, tau, summary, events = _run(secured / "secured.yaml", inject=recorded)
    assert clean_status.ok and status.ok
    assert np.array_equal(tau, clean_tau)  # the plant did not see one of them
    sent = len(recorded)  # (every one: the last, stamped at the end, before the last step)
    assert summary["errors"] == {"plant/COMMAND_1/freshness": sent}
    assert summary["received"]["plant"]["COMMAND_1"]["received"] == 1501
    logged = [e["detail"] for e in events if e["kind"] == "can_error"]
    assert len(logged) == 20 and {d["error"] for d in logged} == {"freshness"}


def test_without_secoc_the_same_replay_drives_the_arm(built_fmus, secured, tmp_path):
    """The attack the secured runs answer: old frames with a valid checksum and a cycling counter."""
    earlier = tmp_path / "earlier.mcap"
    _run(secured / "plain.yaml", [PUSHED], log=earlier)
    _, clean_tau, _, _ = _run(secured / "plain.yaml")
    _, tau, summary, _ = _run(secured / "plain.yaml", inject=_commands(earlier))
    # each replayed frame comes first with the counter the genuine one then repeats: the genuine is dropped
    assert summary["errors"]["plant/COMMAND_1/repeated"] > 1400
    assert np.max(np.abs(tau - clean_tau)) > 10.0  # N m: the earlier run's commands drive the arm


def test_a_frame_replayed_within_the_run_is_rejected_as_not_fresh(built_fmus, secured):
    """An attacker listening on the bus sends each command frame again a step later."""
    import can

    class Echo(Injector):
        def before_step(self, t_ns, h_ns):
            if self.handle is None:
                channel = self.master.transport.buses["can0"].channel
                self.handle = LockstepBus(channel=channel, fd=True, can_filters=[{"can_id": 0x100, "can_mask": 0x7FF}])
            heard = []
            while (m := self.handle.recv(0)) is not None:
                heard.append(m)
            for m in heard:
                self.handle.send(can.Message(arbitration_id=m.arbitration_id, data=m.data, is_fd=True))
                self.sent += 1

    clean_status, clean_tau, _, _ = _run(secured / "secured.yaml")
    assert clean_status.ok
    loaded = scenario.load(secured / "secured.yaml")
    master, monitor, _ = build_master(loaded)
    rec, echo = Recorder(), Echo([])
    from testbench.execution import EventList

    events = EventList()
    master.observers += [rec, monitor, events]
    master.manipulators.append(echo)
    assert master.run(loaded.n_steps).ok
    summary = events.can_summary
    assert echo.sent > 1400
    assert summary["errors"] == {"plant/COMMAND_1/freshness": echo.sent}
    assert np.array_equal(np.array(rec.tau), clean_tau)


def test_corrupted_secured_frames_fail_their_mac_and_are_counted(built_fmus, secured):
    status, _, summary, _ = _run(secured / "secured.yaml", ["can.corrupt=0.02", "can.seed=3"])
    assert status.ok and summary["corrupted"] > 50
    command = summary["errors"].get("plant/COMMAND_1/mac", 0) + summary["errors"].get("plant/COMMAND_1/freshness", 0)
    others = sum(n for k, n in summary["errors"].items() if k.endswith("/checksum"))
    assert command > 10 and command + others == summary["corrupted"]  # every flipped bit caught


@pytest.mark.parametrize(
    "key_text,said",
    [
        (None, "SecOC key file not found"),
        ("not hex at all\n", "expected an even number of hex digits"),
        ("abcd\n", "SecOC key: 2 bytes; expected 16 to 64"),
    ],
)
def test_a_missing_or_malformed_key_file_is_exit_2_naming_it(secured, tmp_path, key_text, said):
    folder = tmp_path / "s"
    folder.mkdir()
    shutil.copy(secured / "secured.yaml", folder / "s.yaml")
    if key_text is not None:
        (folder / "bench.key").write_text(key_text)
    r = run_cli("run", folder / "s.yaml")
    assert r.returncode == 2, r.stderr
    line = r.stderr.strip()
    assert "\n" not in line and "Traceback" not in line
    assert str(folder / "bench.key") in line and said in line


def test_secured_frames_that_do_not_fit_a_classic_bus_and_unknown_frames_are_exit_2(secured):
    r = run_cli("run", secured / "secured.yaml", "--set", "can.data_bitrate=null")
    assert r.returncode == 2 and "frame COMMAND_1 secured" in r.stderr and "can.data_bitrate" in r.stderr
    r = run_cli("run", secured / "secured.yaml", "--set", "can.secoc.messages=[NOPE_*]")
    assert r.returncode == 2 and "can.secoc.messages[0]: 'NOPE_*' names no frame" in r.stderr


# -- the ECU variant of a controller (fmus/common/ecu.c) ----------------------------------------
@pytest.fixture(scope="module")
def ecu_scenario(secured):
    """The analytic PD as its ECU variant (docs/LS-BUS.md) for 2 s, its command and its sensor and
    target frames secured."""
    path = secured / "ecu.yaml"
    path.write_text(
        f"base: {ROOT / 'scenarios' / 'systems' / 'ls_bus_ecus.yaml'}\nduration: 2.0\n"
        "targets: [{t: 0.5, q: [0.0]}, {t: 1.25, q: [1.37], v: [0.35]}, {t: 2.0, q: [-1.18], v: [-0.48]}]\n"
        "expect: {}\ncan:\n  data_bitrate: 4000000\n"
        "  secoc: {key: bench.key, messages: [COMMAND_1, SENSOR_1, 'TARGET_*']}\n"
    )
    return path


def _ecu_run(path: Path, overrides=(), inject=None, log=None):
    from testbench.execution import EventList

    loaded = scenario.load(path, list(overrides))
    master, monitor, _ = build_master(loaded)

    class Q(Recorder):
        def start(self, master):
            self.view = master.signal("arm.q")

    rec, events = Q(), EventList()
    master.observers += [rec, monitor, events]
    if log is not None:
        from testbench.execution import run_info
        from testbench.log.logger import McapLogger

        master.observers.append(
            McapLogger(str(log), run_info(loaded, master), monitor, plant_name="arm", plants=["arm"])
        )
    if inject is not None:
        master.manipulators.append(Injector(inject))
    status = master.run(loaded.n_steps)
    ports = {p.name for p in master.by_name["ctrl"].outputs}  # (the counts of SecOC with secured frames only)
    counts = {
        n: float(master.signal(f"ctrl.{n}")[0])
        for n in ("ecu_rx_frames", "ecu_rx_mac", "ecu_rx_freshness")
        if n in ports
    }
    return status, np.array(rec.tau), events.can_summary, counts


def test_an_ecu_variant_secures_its_frames_and_rejects_sensor_frames_replayed_from_an_earlier_run(
    built_fmus, secured, ecu_scenario, tmp_path
):
    status, q, summary, counts = _ecu_run(ecu_scenario)
    plain_status, plain_q, _, _ = _ecu_run(ecu_scenario, ["can.secoc=null"])
    assert status.ok and plain_status.ok
    assert np.array_equal(q, plain_q)  # the same run: the ECU's MACs hold at the arm, the arm's at the ECU
    assert summary["errors"] == {} and counts["ecu_rx_mac"] == counts["ecu_rx_freshness"] == 0
    earlier = tmp_path / "earlier.mcap"
    _ecu_run(ecu_scenario, [PUSHED.replace("}]", ", component: arm}]")], log=earlier)
    sensors = [
        (t, i, bytes.fromhex(m["data"])) for t, m in read_log(earlier)[2]["/can/frames"] if (i := m["id"]) == 0x110
    ]
    attacked_status, attacked_q, _, attacked = _ecu_run(ecu_scenario, inject=sensors)
    assert attacked_status.ok and np.array_equal(attacked_q, q)  # the controller never saw them
    # every one rejected but the last, stamped at the run's end, which no later step of the ECU reads
    assert attacked["ecu_rx_freshness"] == len(sensors) - 1 and attacked["ecu_rx_mac"] == 0
    assert attacked["ecu_rx_frames"] == counts["ecu_rx_frames"]
