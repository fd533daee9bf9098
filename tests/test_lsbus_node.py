"""FMI 3 event mode and clocks (testbench/components/fmu/events.py) and FMI-LS-BUS FMUs on the
bench's buses (testbench/can/lsbus_node.py), with tests/data/fmus/ls_bus_node built from source:
a node of the fmi-ls-bus-examples demo's shape (a Transmit of id 0x1 with 4 bytes every 300 ms
through a triggered output clock)."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli_here
from fmpy.validation import validate_fmu
from mcap.reader import make_reader

from testbench import fmubuild
from testbench.can import lsbus
from testbench.components.fmu.component import FMUComponent
from testbench.components.fmu.events import read_bus_terminals
from testbench.errors import BadInput

DATA = Path(__file__).parent / "data"
NODE = DATA / "fmus" / "ls_bus_node"
MS = 1_000_000  # ns
OUTPUTS = ["rx_frames", "rx_last_id", "rx_bytes", "confirms", "arbitration_lost", "bus_errors", "sent", "samples"]
# (then last_sample_s, bursts, last_burst_s)


@pytest.fixture(scope="session")
def node_fmu(tmp_path_factory) -> Path:
    return fmubuild.build("ls_bus_node", 1, 3, out_dir=tmp_path_factory.mktemp("lsbus"), models_dir=DATA / "fmus")


class Host:
    """A clock host that records what the FMU's output clocks give and ticks its Rx clock with
    operations the test queues."""

    def __init__(self) -> None:
        self.sent: list[tuple[int, list]] = []
        self.queue: list[tuple[int, dict[int, bytes]]] = []

    def clocks_due(self, t_ns):
        due, self.queue = self.queue, []
        return due

    def clock_ticked(self, t_ns, clock, values):
        for data in values.values():
            self.sent.append((t_ns, lsbus.decode(data)))


def _stepped(path: Path, h_ns: int, n: int, params=None, queue_at=None):
    """The FMU stepped n steps of h_ns with a Host; queue_at: {step: operations for Rx_Data}."""
    c = FMUComponent("ecu", path, params or {})
    host = Host()
    c.events.host = host
    outs = np.zeros(sum(p.size for p in c.outputs))
    c.bind(np.zeros(0), outs)
    c.initialize(0)
    t = read_bus_terminals(c.path, c.md)["CanChannel"]
    try:
        for k in range(n):
            if queue_at and k in queue_at:
                host.queue.append((t.rx_clock, {t.rx_data: lsbus.encode(queue_at[k])}))
            c.step(k * h_ns, h_ns)
    finally:
        c.terminate()
    return dict(zip([p.name for p in c.outputs], outs.tolist(), strict=True)), host, c.events


def test_the_builder_writes_event_mode_clocks_terminals_and_the_manifest(node_fmu):
    assert validate_fmu(str(node_fmu)) == []
    with zipfile.ZipFile(node_fmu) as z:
        md = z.read("modelDescription.xml").decode()
        terminals = z.read("terminalsAndIcons/terminalsAndIcons.xml").decode()
        manifest = z.read("extra/org.fmi-standard.fmi-ls-bus/fmi-ls-manifest.xml").decode()
    assert 'hasEventMode="true"' in md
    assert 'intervalVariability="constant" intervalDecimal="0.1" shiftDecimal="0.05"' in md
    assert "mimeType='application/org.fmi-standard.fmi-ls-bus.can; version=\"1.0.0\"'" in md
    assert 'terminalKind="org.fmi-ls-bus.network-terminal"' in terminals
    assert 'memberName="Tx_Clock"' in terminals and 'isBusSimulationFMU="false"' in manifest
    c = FMUComponent("ecu", node_fmu)
    t = read_bus_terminals(c.path, c.md)["CanChannel"]
    assert (t.rx_data, t.tx_data, t.rx_clock, t.tx_clock) == (0, 1, 2, 3)


def test_events_inside_a_step_are_handled_at_their_own_times_and_the_grid_stays(node_fmu):
    # 7 ms steps: neither the sends (every 300 ms) nor the sample clock (0.05 s + k 0.1 s) fall on the grid
    out, host, events = _stepped(node_fmu, 7 * MS, 143, queue_at={50: [lsbus.CanTransmit(0x123, b"\x05\x06")]})
    assert [t for t, ops in host.sent if any(isinstance(o, lsbus.CanTransmit) for o in ops)] == [
        300 * MS,
        600 * MS,
        900 * MS,
    ]
    assert host.sent[0] == (0, [lsbus.Configuration(lsbus.ARBITRATION_LOST_BEHAVIOR, lsbus.BUFFER_AND_RETRANSMIT)])
    assert host.sent[1][1] == [lsbus.CanTransmit(1, b"\x01\x02\x03\x04")]
    assert out["samples"] == 10 and out["last_sample_s"] == pytest.approx(0.95, abs=1e-9)
    # the countdown clock: each tick 0.25 s after the one before, as the FMU says after each
    assert out["bursts"] == 4 and out["last_burst_s"] == pytest.approx(1.0, abs=1e-9)
    assert (out["rx_frames"], out["rx_last_id"], out["rx_bytes"]) == (1, 0x123, 11)
    assert events.ticks == {"CanChannel.Tx_Clock": 4, "sample": 10, "CanChannel.Rx_Clock": 1, "burst": 4}


def test_an_fmu_with_no_event_of_its_own_steps_on_the_grid_and_its_scheduled_clocks_still_tick(node_fmu):
    out, host, _ = _stepped(node_fmu, 2 * MS, 500, params={"tx_period": 0.0})
    assert out["sent"] == 0 and [ops for _, ops in host.sent] == [
        [lsbus.Configuration(lsbus.ARBITRATION_LOST_BEHAVIOR, lsbus.BUFFER_AND_RETRANSMIT)]
    ]
    assert out["samples"] == 10


def test_an_fmu_whose_clocks_cannot_tick_or_whose_clocked_variables_are_not_binary_is_refused(node_fmu, tmp_path):
    md = zipfile.ZipFile(node_fmu).read("modelDescription.xml").decode()

    def rewritten(name: str, text: str) -> Path:
        out = tmp_path / name
        with zipfile.ZipFile(node_fmu) as src, zipfile.ZipFile(out, "w") as dst:
            for item in src.infolist():
                data = text.encode() if item.filename == "modelDescription.xml" else src.read(item)
                dst.writestr(item, data)
        return out

    with pytest.raises(BadInput, match=r"Clock variables .* without event mode \(hasEventMode\)"):
        FMUComponent("c", rewritten("no-events.fmu", md.replace(' hasEventMode="true"', "")))
    clocked = md.replace('<Float64 name="rx_frames" ', '<Float64 name="rx_frames" clocks="2" ')
    with pytest.raises(BadInput, match=r"rx_frames is a clocked Float64 output: the bench exchanges clocked Binary"):
        FMUComponent("c", rewritten("clocked.fmu", clocked))


def _scenario(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.yaml"
    p.write_text(text.replace("NODE", str(NODE)))
    return p


def _log(path: Path):
    """The log's /can/frames, its events, and each component's last outputs."""
    frames, events, last = [], [], {}
    with open(path, "rb") as f:
        for _, ch, msg in make_reader(f).iter_messages(topics=["/can/frames", "/events", "/a/io", "/b/io", "/ecu/io"]):
            d = json.loads(msg.data)
            if ch.topic == "/can/frames":
                frames += d if isinstance(d, list) else [d]
            elif ch.topic == "/events":
                events.append(d)
            elif ch.topic.endswith("/io"):
                last[ch.topic.split("/")[1]] = d["y"]
    return frames, events, {k: dict(zip(OUTPUTS, v, strict=False)) for k, v in last.items()}


TWO_NODES = """
dt: 0.002
duration: 1.0
components:
  - name: a
    fmu: NODE
    params: PARAMS
    can: {CanChannel: can0}
  - name: b
    fmu: NODE
    params: {tx_period: 0.0}
    can: {CanChannel: can0}
"""


def test_a_node_sending_id_1_every_300_ms_shows_exactly_that_and_another_node_receives_it(tmp_path):
    log = tmp_path / "two.mcap"
    r = run_cli_here("run", _scenario(tmp_path, TWO_NODES.replace("PARAMS", "{}")), "-o", log)
    assert r.returncode == 0, r.stdout + r.stderr
    frames, events, last = _log(log)
    assert [(f["t"], f["id"], f["dlc"], f["data"], f["sender"]) for f in frames] == [
        (pytest.approx(0.3 * k, abs=1e-9), 1, 4, bytes(range(k, k + 4)).hex(), "a") for k in (1, 2, 3)
    ]
    assert last["b"]["rx_frames"] == 3 and last["b"]["rx_bytes"] == 10 + 14 + 18
    assert last["a"]["confirms"] == 3 and last["a"]["sent"] == 3  # each frame confirmed after it was sent
    summary = next(e["detail"] for e in events if e["kind"] == "can_summary")
    assert summary["ls_bus"]["a"]["CanChannel"]["confirmed"] == 3 and summary["buses"]["can0"]["frames"] == 3


def test_a_frame_the_links_latency_holds_goes_on_the_bus_that_many_steps_later(tmp_path):
    """can.latency_steps: an LS-BUS node's frame is held by the link, put on the bus 5 steps
    (10 ms) after it was sent, stamped with that step's time, and received there."""
    log = tmp_path / "late.mcap"
    r = run_cli_here(
        "run", _scenario(tmp_path, TWO_NODES.replace("PARAMS", "{}") + "can: {latency_steps: 5}\n"), "-o", log
    )
    assert r.returncode == 0, r.stdout + r.stderr
    frames, _events, last = _log(log)
    assert [(f["t"], f["id"], f["sender"]) for f in frames] == [
        (pytest.approx(0.3 * k + 0.01, abs=1e-9), 1, "a") for k in (1, 2, 3)
    ]
    assert last["b"]["rx_frames"] == 3 and last["b"]["rx_bytes"] == 10 + 14 + 18


def test_the_frames_of_the_benchs_nodes_reach_the_fmu_and_its_frames_count_in_the_load(tmp_path):
    text = (Path(__file__).parent.parent / "scenarios" / "systems" / "table1_multirate.yaml").read_text()
    text = text.replace("duration: 8.5 ", "duration: 1.3 ").replace(
        "\nwiring:", "\n  - name: ecu\n    fmu: NODE\n    can: {CanChannel: can0}\n\nwiring:"
    )
    text = "\n".join(
        line for line in text.splitlines() if "{t: " not in line or "t: 0.5," in line or "t: 1.25," in line
    )
    log = tmp_path / "sys.mcap"
    r = run_cli_here("run", _scenario(tmp_path, text), "-o", log)
    assert r.returncode == 0, r.stdout + r.stderr
    frames, events, last = _log(log)
    summary = next(e["detail"] for e in events if e["kind"] == "can_summary")
    others = [f for f in frames if f["sender"] != "ecu"]
    ecu = [f for f in frames if f["sender"] == "ecu"]
    assert [f["t"] for f in ecu] == [pytest.approx(t, abs=1e-9) for t in (0.3, 0.6, 0.9, 1.2)]
    # every frame of the others before its last step reached it (the last step's after the run)
    assert summary["ls_bus"]["ecu"]["CanChannel"]["received"] == pytest.approx(len(others), abs=3)
    assert summary["buses"]["can0"]["frames"] == len(frames)
    assert last["ecu"]["rx_frames"] >= len(others) - 6


def test_a_lost_arbitration_is_said_or_the_frame_retransmitted_as_the_fmu_configured(tmp_path):
    # (40 steps of babble: its backlog stays within the bus's transmit queue, 64 frames)
    babble = "can: {faults: [{kind: babble, t: 0.25, until: 0.33}]}\nexpect: {events: {bus_overload: {min: 1}}}\n"
    for discard, want_lost in ((True, 1), (False, 0)):
        text = TWO_NODES.replace("PARAMS", f"{{discard_on_loss: {str(discard).lower()}}}") + babble
        log = tmp_path / f"babble-{discard}.mcap"
        r = run_cli_here("run", _scenario(tmp_path, text), "-o", log)
        assert r.returncode == 0, r.stdout + r.stderr
        frames, _, last = _log(log)
        mine = [f["t"] for f in frames if f["sender"] == "a"]
        assert last["a"]["arbitration_lost"] == want_lost
        if discard:  # the send inside the babble is gone, the FMU told so
            assert mine == [pytest.approx(t, abs=1e-9) for t in (0.6, 0.9)] and last["a"]["confirms"] == 2
        else:  # buffered: sent once the babble's backlog is through, then confirmed
            assert len(mine) == 3 and mine[0] > 0.33 and last["a"]["confirms"] == 3


def test_corrupted_frames_are_bus_errors_to_their_sender_and_lead_to_bus_off(tmp_path):
    text = TWO_NODES.replace("PARAMS", "{tx_period: 0.01}") + "can: {corrupt: 1.0}\n"
    log = tmp_path / "corrupt.mcap"
    r = run_cli_here("run", _scenario(tmp_path, text), "-o", log)
    assert r.returncode == 0, r.stdout + r.stderr
    frames, events, last = _log(log)
    assert frames == []  # every one failed its CRC: none reached the other node
    assert last["b"]["rx_frames"] == 0 and last["b"]["bus_errors"] > 0
    status = [e["detail"]["status"] for e in events if e["kind"] == "can_status"]
    assert status == ["error passive", "bus off"]  # +8 a bus error: 16 of them, then 32
    assert last["a"]["bus_errors"] == 32


def test_a_configuration_is_honoured_or_refused_by_name(tmp_path):
    ok = run_cli_here(
        "run", _scenario(tmp_path, TWO_NODES.replace("PARAMS", "{baud_rate: 1000000}")), "-o", tmp_path / "ok.mcap"
    )
    assert ok.returncode == 0, ok.stdout + ok.stderr
    bad = run_cli_here(
        "run", _scenario(tmp_path, TWO_NODES.replace("PARAMS", "{baud_rate: 500000}")), "-o", tmp_path / "bad.mcap"
    )
    assert bad.returncode == 1
    assert "FMU a: terminal CanChannel at t=0 s: Configuration asks for a CAN baud rate of 500000 bit/s" in bad.stderr
    assert "bus can0 runs at 1000000 bit/s (can.bitrate)" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.parametrize(
    ("mode", "says"),
    [
        (1, r"Tx_Data: operation at byte 0 \(OP code 0x0010\): CAN Transmit: total length 18 but data length 4"),
        (2, r"Tx_Data: operation at byte 0 \(OP code 0x0077\): unknown OP code"),
        (
            3,
            r"Tx_Data: operation at byte 0 \(OP code 0x0010\): CAN Transmit: 9 data bytes; a CAN frame carries at most",
        ),
    ],
)
@pytest.mark.parametrize("isolate", [False, True], ids=["in process", "isolated"])
def test_a_malformed_operation_fails_the_run_naming_the_fmu_and_the_operation(tmp_path, mode, says, isolate):
    params = f"{{malformed: {mode}" + (", tx_length: 9}" if mode == 3 else "}")
    log = tmp_path / "bad.mcap"
    scenario = _scenario(tmp_path, TWO_NODES.replace("PARAMS", params))
    r = run_cli_here("run", scenario, "-o", log, *(["--isolate"] if isolate else []))
    assert r.returncode == 1, r.stdout + r.stderr
    assert "FMU a: terminal CanChannel at t=0.3 s" in r.stderr
    import re

    assert re.search(says, r.stderr), r.stderr
    assert "Traceback" not in r.stderr
    verdict = run_cli_here("verify", log)
    assert verdict.returncode == 1 and "run status" in verdict.stdout  # the log says the run failed


def test_a_terminal_or_bus_that_is_not_there_is_bad_input_naming_the_key(tmp_path):
    wrong = TWO_NODES.replace("PARAMS", "{}").replace(
        "{CanChannel: can0}\n  - name: b", "{Powertrain: can0}\n  - name: b"
    )
    r = run_cli_here("run", _scenario(tmp_path, wrong))
    assert r.returncode == 2 and "components[0].can.Powertrain" in r.stderr
    assert "has no FMI-LS-BUS CAN terminal 'Powertrain' (its CAN terminals: CanChannel)" in r.stderr
    r = run_cli_here(
        "run",
        _scenario(tmp_path, TWO_NODES.replace("PARAMS", "{}").replace("can0}\n  - name: b", "can9}\n  - name: b")),
    )
    assert r.returncode == 2 and "no bus 'can9' (can.buses: can0)" in r.stderr


@pytest.mark.parametrize("isolate", [False, True], ids=["in process", "isolated"])
@pytest.mark.parametrize(
    ("mode", "says"),
    [
        (3, "fmi3UpdateDiscreteStates at t=0.5 s gave nextEventTime=nan with nextEventTimeDefined: not a number"),
        (4, "fmi3UpdateDiscreteStates at t=0.5 s gave nextEventTime=inf with nextEventTimeDefined: infinite"),
        (5, "fmi3UpdateDiscreteStates at t=0.5 s gave nextEventTime=-1.0 with nextEventTimeDefined: not after t=0.5 s"),
        (6, "fmi3UpdateDiscreteStates at t=0.5 s gave nextEventTime=0.5 with nextEventTimeDefined: not after t=0.5 s"),
        (7, "fmi3GetBinary at t=0.6 s: CanChannel.Tx_Data is NULL with a size of 32 bytes"),
        (8, "fmi3GetBinary at t=0.6 s: CanChannel.Tx_Data is 2049 bytes, over its maxSize of 2048"),
        (9, "fmi3DoStep at t=0.498 s returned early with lastSuccessfulTime=nan: not a time"),
    ],
    ids=["nan", "inf", "past", "now", "null", "oversized", "early-nan"],
)
def test_an_event_mode_value_that_is_no_time_or_no_value_fails_the_run_naming_the_call_and_the_value(
    tmp_path, mode, says, isolate
):
    """What an event-mode FMU's calls give back is checked before it is used: a defined next event
    time (the node's own: its next send) that is NaN, infinite or not after the event; a Binary
    value NULL with a size, or over its maxSize (read, either could crash the bench); an early
    return at no time.  In process and isolated alike (the checks run where the FMU's calls are)."""
    log = tmp_path / "bad.mcap"
    scenario = _scenario(tmp_path, TWO_NODES.replace("PARAMS", f"{{hostile: {mode}, hostile_at: 0.5}}"))
    r = run_cli_here("run", scenario, "-o", log, *(["--isolate"] if isolate else []))
    assert r.returncode == 1, r.stdout + r.stderr
    assert f"testbench: run failed: FMU a: {says}" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    verdict = run_cli_here("verify", log)
    assert verdict.returncode == 1 and "run status" in verdict.stdout  # the log is whole and says the run failed
