"""The ECU variant of a controller (testbench/ecubuild.py, fmus/common/ecu.c): the same controller
as a signal-level FMU behind the bench's codec and as an FMI-LS-BUS ECU with the DBC's codec
inside it gives the same run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import ROOT, run_cli_here
from fmpy.validation import validate_fmu
from mcap.reader import make_reader

from testbench import ecubuild, fmubuild
from testbench.can.dbcgen import BENCH_DBC
from testbench.can.e2e import crc8
from testbench.errors import BadInput

RTOL, ATOL = 1e-9, 1e-12  # the golden logs' tolerance (tests/test_golden.py)
SYSTEM = ROOT / "scenarios" / "systems" / "table1_multirate.yaml"


def _short(text: str, duration: float = 3.0) -> str:
    """table1_multirate cut to its first targets (those up to duration)."""
    lines = []
    for line in text.splitlines():
        if line.strip().startswith("- {t: ") and float(line.split("t:")[1].split(",")[0]) > duration:
            continue
        lines.append(line.replace("duration: 8.5 ", f"duration: {duration} "))
    return "\n".join(lines) + "\n"


def _as_ecu(text: str) -> str:
    """The same system with the controller as an ECU on can0 (its inputs come off the bus)."""
    text = text.replace("    period: 0.002", "    can: {CanChannel: can0}\n    period: 0.002", 1)
    return text.replace("wiring: {arm.tau: ctrl.tau, ctrl.q: arm.q, ctrl.v: arm.v}", "wiring: {arm.tau: ctrl.tau}")


def _topics(path: Path, topics: list[str]) -> dict[str, list]:
    out: dict[str, list] = {t: [] for t in topics}
    with open(path, "rb") as f:
        for _, ch, msg in make_reader(f).iter_messages(topics=topics):
            out[ch.topic].append((msg.log_time, json.loads(msg.data)))
    return out


def _run(tmp_path: Path, name: str, text: str) -> Path:
    (tmp_path / name).write_text(text)
    log = tmp_path / f"{name}.mcap"
    r = run_cli_here("run", tmp_path / name, "-o", log)
    assert r.returncode == 0, r.stdout + r.stderr
    return log


def test_the_ecu_variant_is_a_valid_fmi3_fmu_with_its_inputs_as_locals():
    path = ecubuild.build_ecu(fmubuild.model_spec("analytic_pd"), 1, BENCH_DBC)
    assert validate_fmu(str(path)) == []
    from fmpy import read_model_description

    md = read_model_description(str(path))
    causality = {v.name: v.causality for v in md.modelVariables}
    assert causality["q[1]"] == causality["q_target[1]"] == "local"
    assert causality["tau[1]"] == "output" and causality["CanChannel.Tx_Clock"] == "output"
    assert md.coSimulation.hasEventMode


def test_the_controller_as_an_ecu_and_behind_the_benchs_codec_give_one_run(tmp_path):
    text = _short(SYSTEM.read_text())
    signal = _run(tmp_path, "signal.yaml", text)
    ecu = _run(tmp_path, "ecu.yaml", _as_ecu(text))
    topics = ["/arm/joint_state", "/targets"]
    a, b = _topics(ecu, topics), _topics(signal, topics)
    _agree(a, b, "/arm/joint_state", ("q", "v", "tau"))
    _agree(a, b, "/targets", ("q", "v"))
    frames = _topics(ecu, ["/can/frames"])["/can/frames"]
    sent = [f for _, m in frames for f in (m if isinstance(m, list) else [m]) if f["sender"] == "ctrl"]
    assert sent and {f["id"] for f in sent} == {0x100}  # COMMAND_1, from the ECU's own codec


def _agree(a: dict, b: dict, topic: str, fields: tuple[str, ...]) -> None:
    """The two logs' messages of a topic at the same times, each field within the golden tolerance."""
    assert [t for t, _ in a[topic]] == [t for t, _ in b[topic]] and a[topic]
    for field in fields:
        scale = max(abs(x) for _, m in b[topic] for x in m[field])
        worst = max(
            abs(x - y)
            for (_, m1), (_, m2) in zip(a[topic], b[topic], strict=True)
            for x, y in zip(m1[field], m2[field], strict=True)
        )
        assert worst <= RTOL * scale + ATOL, (topic, field, worst)


def test_the_puma_pid_as_an_ecu_on_its_two_buses_gives_the_signal_level_run(tmp_path):
    """scenarios/wen1990/puma560_pid.yaml (drive and aux buses): the ECU variant has a terminal a
    bus, named after it, and the run is the signal-level one."""
    short = ["--set", "duration=0.6", "--set", "targets=[]", "--set", "expect={}"]
    logs = []
    for name, extra in (
        ("signal", []),
        ("ecu", ["--set", "controller.can.drive=drive", "--set", "controller.can.aux=aux"]),
    ):
        log = tmp_path / f"{name}.mcap"
        r = run_cli_here("run", ROOT / "scenarios" / "wen1990" / "puma560_pid.yaml", *short, *extra, "-o", log)
        assert r.returncode == 0, r.stdout + r.stderr
        logs.append(_topics(log, ["/plant/joint_state"]))
    _agree(logs[1], logs[0], "/plant/joint_state", ("q", "v", "tau"))


def test_the_ecu_rejects_the_corrupted_frames_it_reads_as_the_benchs_receivers_do(tmp_path):
    text = _short(SYSTEM.read_text(), 1.5).replace("duration: 1.5", "duration: 1.5\ncan: {corrupt: 0.02, seed: 3}")
    log = _run(tmp_path, "corrupt.yaml", _as_ecu(text))
    got = _topics(log, ["/can/frames", "/ctrl/io"])
    reads = {0x110, 0x140, 0x14F, 0x130}  # SENSOR_1, TARGET_1, TARGET_TIME, INERTIA_1
    bad = 0
    last_t = got["/ctrl/io"][-1][0]
    for _, m in got["/can/frames"]:
        for f in m if isinstance(m, list) else [m]:
            data = bytes.fromhex(f["data"])
            # a frame sent before the controller's last step began reached it
            if f["id"] in reads and round(f["t"] * 1e9) <= last_t:
                ident = bytes((f["id"] & 0xFF, f["id"] >> 8))
                bad += crc8(ident + data[:7]) != data[7]
    outputs = got["/ctrl/io"][-1][1]["y"]
    rejected = outputs[-2]  # ecu_rx_frames, ecu_rx_rejected, ecu_tx_frames are its last outputs
    assert bad > 0 and rejected == bad


def test_a_dbc_that_carries_none_of_its_outputs_is_refused(tmp_path):
    dbc = tmp_path / "other.dbc"
    dbc.write_text('VERSION ""\n\nBU_: A\n\nBO_ 1 OTHER: 8 A\n SG_ x : 0|8@1+ (1,0) [0|255] "" A\n')
    with pytest.raises(BadInput, match=r"no output of analytic_pd has a signal in the DBC"):
        ecubuild.build_ecu(fmubuild.model_spec("analytic_pd"), 1, dbc)
