"""``testbench node`` left running serves run after run: a plant side's run ends when the bus falls
silent (said on stderr), the FMU starts afresh on the next run's SYNC, and with --log each run
has a log of its own.  A node and two ``testbench hil`` runs after each other over the bench's
udp bus on 127.0.0.1, keyed on what the processes say, never on how fast the machine is."""

from __future__ import annotations

import json
import struct
import sys
import time

import can
from conftest import TABLE1, run_cli
from test_log import read_log

from testbench.can.dbcgen import BENCH_DBC
from testbench.hil.rehearse import NodeProcess, free_port


def _said(node: NodeProcess, text: str, within_s: float = 30) -> None:
    """Until a line of the node's stderr says text (the node says what it does; no timing assumed)."""
    deadline = time.monotonic() + within_s
    while not any(text in line for line in node.last_lines):
        assert time.monotonic() < deadline, list(node.last_lines)
        time.sleep(0.05)


def test_a_node_left_running_serves_a_second_hil_run(built_fmus, tmp_path):
    short = tmp_path / "short.yaml"
    short.write_text(
        f"base: {TABLE1}\nduration: 1.0\ntargets:\n  - {{t: 0.5, q: [0.0]}}\n  - {{t: 1.0, q: [0.3]}}\n"
        "can: {watchdog: {periods: 25}}\nexpect: {events: {deadline_miss: {max: 500}}}\n"
    )
    a, b = free_port(2), free_port(2)  # (SOCK_DGRAM)
    node_bus, plant_bus = f"udp:127.0.0.1:{a},peers=127.0.0.1:{b}", f"udp:127.0.0.1:{b},peers=127.0.0.1:{a}"
    argv = ["node", "analytic_pd", "--bus", node_bus, "--log", str(tmp_path / "node.mcap")]
    node = NodeProcess([sys.executable, "-m", "testbench", *argv]).start()
    try:
        reports = []
        for k in (1, 2):
            r = run_cli(
                "hil",
                short,
                "--bus",
                plant_bus,
                "-o",
                tmp_path / f"hil{k}.mcap",
                "--json",
                timeout=120,
            )
            assert r.returncode in (0, 1) and "controller ready" in r.stderr, r.stderr  # (1: a stall's watchdog)
            reports.append(json.loads(r.stdout))
            if k == 1:  # the node says the run ended once the bus is silent
                _said(node, "run 1 ended")
    finally:
        code = node.stop()
    assert all(d["status"] == "ok" and d["steps"] == 500 for d in reports), reports
    said = "\n".join(node.last_lines)
    assert "run 1 ended at t=" in said and "serving the next run" in said and "run 2 started" in said, said
    assert code == 0, said
    summary = json.loads(node.running.stdout.read())
    assert summary["runs"] == 2 and summary["status"] == "ok" and summary["steps"] >= 2 * 490, summary
    # a log a run: the first finished when the second started, the second when the node stopped
    for log, reason in ((tmp_path / "node.mcap", "run 1 ended"), (tmp_path / "node-2.mcap", "SIGTERM")):
        _, meta, msgs, _ = read_log(log)
        assert meta["testbench"]["complete"] == "true" and reason in meta["testbench"]["reason"], meta
        assert 490 <= len(msgs["/controller/io"]) <= 510
        times = [t for t, _ in msgs["/controller/io"]]
        assert times == sorted(times) and times[0] < 10_000_000  # each from its own run's start


def _scripted_plant_side(node_bus: str, plant_bus: str, env: dict[str, str], steps: int):
    """A controller node driven by a plant side of the test's own, step by step: each step the
    frames it reads (every signal a value of the step) and SYNC, then its commands awaited before
    the next step, so that the run is the same whatever the machine's speed.  Step 40's first frame
    has a bad CRC, step 55 brings a remote frame with data in its record (a request: no data, so the
    wrong length), step 60 a SYNC with a bad CRC before its good one, step 70's counters skip one,
    and step 100's SYNC skips a period (the node catches up).  Returns the node's commands (ID,
    data) in order, and its last line (once the run ended, the bus silent for
    ControllerNode.RUN_GAP_S)."""
    import os

    from testbench import fmubuild
    from testbench.can.udp import UdpBus
    from testbench.hil.node import ControllerNode

    fmu = fmubuild.build("analytic_pd", 1, 2)  # (the session's build: built_fmus)
    shape = ControllerNode(fmu, node_bus, BENCH_DBC, 0.002, {})  # (its frames, as the node maps them)
    frames = [
        (codec, codec.compile_encoder({s.name: i for i, s in enumerate(codec.signals)}))
        for codec, _, _ in shape.rx.values()
    ]
    sync = shape.sync_codec
    encode_sync = sync.compile_encoder({"t_sync": 0})
    commands = {codec.frame_id for codec, *_ in shape.tx_frames}
    old = dict(os.environ)
    os.environ.update(env)
    try:
        node = NodeProcess([sys.executable, "-m", "testbench", "node", str(fmu), "--bus", node_bus], fork=False).start()
    finally:
        os.environ.clear()
        os.environ.update(old)
    plant = UdpBus(channel=plant_bus.partition(":")[2].split(",")[0], peers=plant_bus.split("peers=")[1])
    got: list[tuple[int, bytes]] = []
    try:
        counter, t = 0, 0
        for k in range(steps):
            for j, (codec, encode) in enumerate(frames):
                # (the arm's mass 10 kg, the target's time ahead, the states a slow sweep)
                fixed = {"m_1": 10.0, "t_target": 1.0 + 0.5 * (k // 50)}
                values = [fixed.get(s.name, 0.01 * ((k + 3 * i) % 50)) for i, s in enumerate(codec.signals)]
                data, _ = encode(values, counter + (1 if k >= 70 else 0))
                if k == 40 and j == 0:
                    data[-1] ^= 0xFF  # (a bad CRC: rejected, said)
                plant.send(can.Message(arbitration_id=codec.frame_id, data=data, is_extended_id=codec.is_extended_id))
                if k == 55 and j == 0:  # (the record's RTR flag, 2, with eight bytes after it)
                    raw = struct.pack("<dIBB", 0.0, codec.frame_id, 2, len(data)) + bytes(data)
                    plant._sock.sendto(raw, ("127.0.0.1", int(node_bus.split(",")[0].rsplit(":", 1)[1])))
            data, _ = encode_sync([t * 1e-9], counter)
            if k == 60:
                bad = bytearray(data)
                bad[-1] ^= 0xFF
                plant.send(can.Message(arbitration_id=sync.frame_id, data=bad))
            plant.send(can.Message(arbitration_id=sync.frame_id, data=data))
            counter = (counter + 1) & 15
            want = len(commands)
            deadline = time.monotonic() + 10
            while want and time.monotonic() < deadline:
                m = plant.recv(0.5)
                if m is not None and m.arbitration_id in commands:
                    got.append((m.arbitration_id, bytes(m.data)))
                    want -= 1
            assert not want, (k, got[-4:], list(node.last_lines))
            t += 2_000_000 * (2 if k == 100 else 1)
        # the run over once the bus is silent (said): its counts are final then, whatever a stop
        # would have cut short
        _said(node, "run 1 ended")
    finally:
        code = node.stop()
        plant.shutdown()
    out = node.running.stdout.read().strip()
    assert code == 0 and out, (env, code, out, "\n".join(node.last_lines))
    return got, json.loads(out.splitlines()[-1])


def test_the_c_cycle_of_the_controller_node_sends_what_its_python_twin_sends(built_fmus):
    """The controller node's loop in C (_speedups.NodeCycle: its frames taken from the port, its
    FMU stepped on SYNC, its commands sent at once) and its Python twin (TESTBENCH_PURE_PYTHON=1)
    send the same commands, byte for byte, for the same steps, a bad CRC, a counter gap and a
    SYNC gap among them; each says how it stepped and counts the same frames lost."""
    runs = {}
    for mode, env in (("c", {}), ("python", {"TESTBENCH_PURE_PYTHON": "1"})):
        a, b = free_port(2), free_port(2)  # (SOCK_DGRAM)
        runs[mode] = _scripted_plant_side(
            f"udp:127.0.0.1:{a},peers=127.0.0.1:{b}", f"udp:127.0.0.1:{b},peers=127.0.0.1:{a}", env, 150
        )
    (c, c_said), (py, py_said) = runs["c"], runs["python"]
    assert len(c) == len(py) >= 150 and c == py
    assert c_said["loop"] == "a C call a step" and py_said["loop"] == "a Python loop a frame"
    for key in ("steps", "lost", "errors", "sent"):
        assert c_said[key] == py_said[key], (key, c_said, py_said)
    assert c_said["lost"] >= 1 and {"SENSOR_1/checksum", "SENSOR_1/dlc", "SYNC/checksum"} <= set(c_said["errors"]), (
        c_said
    )


def test_a_controller_node_flooded_with_frames_stops_on_sigterm(built_fmus):
    """A started controller node (its loop in C) that a peer floods with frames, none of them SYNC,
    still ends on SIGTERM, cleanly: its loop hands Python a turn when its wait's time is up, even
    while frames keep coming."""
    import threading

    from testbench import fmubuild
    from testbench.can.udp import UdpBus
    from testbench.hil.node import ControllerNode

    a, b = free_port(2), free_port(2)  # (SOCK_DGRAM)
    fmu = fmubuild.build("analytic_pd", 1, 2)
    node_bus = f"udp:127.0.0.1:{a},peers=127.0.0.1:{b}"
    shape = ControllerNode(fmu, node_bus, BENCH_DBC, 0.002, {})
    encoders = [(c, c.compile_encoder({s.name: i for i, s in enumerate(c.signals)})) for c, _, _ in shape.rx.values()]
    node = NodeProcess([sys.executable, "-m", "testbench", "node", str(fmu), "--bus", node_bus], fork=False).start()
    plant = UdpBus(channel=f"127.0.0.1:{b}", peers=f"127.0.0.1:{a}")
    flooding = threading.Event()
    sender = None
    try:
        for codec, encode in encoders:  # (every input heard, then SYNC(0): the node starts)
            data, _ = encode([10.0 if s.name == "m_1" else 1.0 for s in codec.signals], 0)
            plant.send(can.Message(arbitration_id=codec.frame_id, data=data, is_extended_id=codec.is_extended_id))
        data, _ = shape.sync_codec.compile_encoder({"t_sync": 0})([0.0], 0)
        plant.send(can.Message(arbitration_id=shape.sync_codec.frame_id, data=data))
        assert plant.recv(10) is not None  # its first command: started

        def flood() -> None:
            codec, encode = encoders[0]
            k = 1
            while not flooding.is_set():
                data, _ = encode([10.0 if s.name == "m_1" else 1.0 for s in codec.signals], k & 15)
                plant.send(can.Message(arbitration_id=codec.frame_id, data=data))
                k += 1

        sender = threading.Thread(target=flood, daemon=True)
        sender.start()
        time.sleep(0.5)
        node.proc.terminate()
        node.proc.wait(10)  # (a node that never took a turn would be killed by stop() below: -9)
    finally:
        flooding.set()
        if sender is not None:  # (done sending before its socket closes)
            sender.join(10)
        code = node.stop()
        plant.shutdown()
    said = json.loads(node.running.stdout.read().strip().splitlines()[-1])
    assert code == 0 and said["reason"] == "stopped by SIGTERM" and said["loop"] == "a C call a step", said
