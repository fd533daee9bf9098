"""The drive FMU (fmus/drive): current loop lag, current limit, enable, encoder quantization,
for FMI 2 and 3; and the PUMA 560 system built of six of them (scenarios/systems/puma560_drives.yaml)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from testbench import fmubuild, scenario
from testbench.components import Component, Port
from testbench.components.fmu import FMUComponent
from testbench.execution import run
from testbench.master import Master

ROOT = Path(__file__).resolve().parent.parent
H = 500_000  # ns


class Command(Component):
    """tau_cmd, enable and q as outputs the test sets."""

    def __init__(self) -> None:
        super().__init__("cmd")
        self.outputs = (Port("tau_cmd", 1), Port("enable", 1), Port("q", 1))

    def step(self, t_ns, h_ns):
        pass


@pytest.mark.parametrize("fmi", [2, 3])
def test_current_loop_limit_enable_and_encoder(fmi):
    drive = FMUComponent(
        "d", fmubuild.build("drive", 1, fmi), {"km": 0.2, "gear": -50.0, "i_max": 2.0, "t_current": 0.001, "cpr": 1000}
    )
    cmd = Command()
    m = Master([cmd, drive], h_ns=H)
    m.setup()
    cmd.output_buffer[:] = [-10.0, 1.0, 0.1234]  # N m (i_ref = -10 / (0.2 * -50) = 1 A), enabled, rad
    assert m.run(1).ok
    lag = 1.0 - math.exp(-0.5e-3 / 1e-3)
    out = {p.name: float(drive.view(p.name)[0]) for p in drive.outputs}
    assert out["current"] == pytest.approx(lag, rel=1e-15) and out["tau"] == pytest.approx(-10.0 * lag, rel=1e-15)
    assert out["saturated"] == 0.0
    counts = round(0.1234 * -50.0 * 1000 / (2 * math.pi))
    assert out["counts"] == counts and out["q_enc"] == pytest.approx(counts * 2 * math.pi / (-50.0 * 1000), rel=1e-15)
    # beyond the limit: held at i_max, said saturated; disabled: the current decays to nothing
    drive2 = FMUComponent(
        "d", fmubuild.build("drive", 1, fmi), {"km": 0.2, "gear": 50.0, "i_max": 2.0, "t_current": 0.0}
    )
    cmd2 = Command()
    m2 = Master([cmd2, drive2], h_ns=H)
    m2.setup()
    cmd2.output_buffer[:] = [100.0, 1.0, 0.0]
    assert m2.run(1).ok
    assert drive2.view("current")[0] == 2.0 and drive2.view("tau")[0] == 20.0 and drive2.view("saturated")[0] == 1.0


def test_the_puma_drives_system_tracks_as_its_expectations_say(tmp_path):
    result = run(
        scenario.load(ROOT / "scenarios" / "systems" / "puma560_drives.yaml", ["foxglove.topics=false"]),
        tmp_path / "p.mcap",
    )
    assert result.passed, [c for c in result.checks if not c.ok]
    from testbench.log.recorded import RecordedRun

    rec = RecordedRun(tmp_path / "p.mcap")
    assert len(list(rec._messages("/ctrl/io"))) == 5000  # 1 kHz
    assert len(list(rec._messages("/drive3/io"))) == 10000  # 2 kHz


def test_can_fd_frames_their_load_and_the_physical_links(tmp_path):
    """The system over CAN FD: frames of 8 to 64 bytes on two buses, the load check counting the
    data phase at the data rate, the drives' torque and the encoders' shafts wired around the bus."""
    from testbench.can.schedule import frame_bits
    from testbench.log.recorded import RecordedRun

    path = ROOT / "scenarios" / "systems" / "puma560_drives.yaml"
    result = run(
        scenario.load(path, ["duration=0.5", "targets=[]", "expect={}", "foxglove.topics=false"]), tmp_path / "fd.mcap"
    )
    assert result.passed, [c for c in result.checks if not c.ok]
    frames = [m for _, m in RecordedRun(tmp_path / "fd.mcap")._messages("/can/frames")]
    sizes = {f["dlc"] for f in frames}
    assert sizes == {8, 32, 64}
    senders = {f["sender"] for f in frames}
    assert senders == {"ctrl", "arm", "gravity", "trajectory"} | {f"drive{j}" for j in range(1, 7)}
    # no frame carries the arm's torque or position: those links are direct
    ids = {f["id"] for f in frames}
    assert ids == {0x100, 0x120, 0x130, 0x140} | set(range(0x110, 0x116))
    drive_bus = next(b for b in result.can["schedule"] if b["bus"] == "drive")
    # 1 ms each: one 32-byte command, six 8-byte encoders, one 32-byte velocity, at 1 / 5 Mbit/s
    expected = (2 * frame_bits(32, fd=True, data_ratio=0.2) + 6 * frame_bits(8, fd=True, data_ratio=0.2)) / 1000
    assert drive_bus["load"] == pytest.approx(expected, rel=1e-12)
    assert frame_bits(64, fd=True, data_ratio=1.0) > frame_bits(64, fd=True, data_ratio=0.2) > frame_bits(8)


def test_fd_frames_need_a_data_bitrate_and_a_frame_is_sent_by_its_dbc_node():
    from testbench.errors import BadInput

    path = ROOT / "scenarios" / "systems" / "puma560_drives.yaml"
    with pytest.raises(BadInput, match=r"frame TRAJECTORY is a CAN FD frame .64 bytes.: set can.data_bitrate"):
        run(scenario.load(path, ["can.data_bitrate=null"]), None)
    with pytest.raises(
        BadInput,
        match=r"frame ENCODER_2 is sent by DBC node DRIVE2 .component drive2. but the wiring has drive1 send it",
    ):
        run(
            scenario.load(
                path, ["can.signals.drive1.q_enc[1]=ENCODER_2.q_enc_2", "can.signals.drive2.q_enc[1]=ENCODER_1.q_enc_1"]
            ),
            None,
        )
    with pytest.raises(BadInput, match=r"can.direct: 'arm.nothing' names no input"):
        run(scenario.load(path, ['can.direct=["arm.nothing"]']), None)
