"""Foxglove: the log's well-known topics decode with the Foxglove SDK's own schemas and say what
the run did; the layout names topics the log has; --live serves the same messages to a real
WebSocket client (the Foxglove SDK protocol, subprotocol foxglove.sdk.v1)."""

from __future__ import annotations

import base64
import json
import math
import re
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, TABLE1, start_cli
from conftest import run_cli_here as run_cli  # (no process boundary under test in these calls)
from mcap.reader import make_reader

from testbench import scenario
from testbench.execution import run

PUMA = ROOT / "scenarios" / "wen1990" / "puma560_pid.yaml"


def protobuf_decoder(schema_name: str, data: bytes):
    """FromString of the message type a FileDescriptorSet (an MCAP protobuf schema) defines."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for fd in descriptor_pb2.FileDescriptorSet.FromString(data).file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name)).FromString


def read(path):
    """{topic: [(log_time, data)]}, {topic: (schema name, encoding, schema data)}."""
    msgs, schemas = {}, {}
    with open(path, "rb") as f:
        # (file order, then each topic sorted stably by log time: the library's log-time order,
        # without its merge heap)
        for schema, channel, m in make_reader(f).iter_messages(log_time_order=False):
            msgs.setdefault(channel.topic, []).append((m.log_time, m.data))
            schemas[channel.topic] = (schema.name, schema.encoding, schema.data)
    for topic_messages in msgs.values():
        topic_messages.sort(key=lambda m: m[0])
    return msgs, schemas


@pytest.fixture(scope="module")
def puma_log(tmp_path_factory, built_fmus):
    path = tmp_path_factory.mktemp("fox") / "puma.mcap"
    run(scenario.load(PUMA, ["duration=0.5", "targets=[]", "expect={}"]), path)
    return path


def test_the_well_known_topics_carry_the_sdks_schemas_and_decode(table1_log):
    import foxglove.messages as fm

    from testbench.viz.topics import WELL_KNOWN

    msgs, schemas = read(table1_log)
    assert set(WELL_KNOWN) == {"/log", "/tf", "/robot", "/joint_states"}
    for topic, message in WELL_KNOWN.items():
        sdk = getattr(fm, message).get_schema()
        name, encoding, data = schemas[topic]
        assert (name, encoding, data) == (sdk.name, "protobuf", bytes(sdk.data)), topic
        decode = protobuf_decoder(name, data)
        assert all(decode(d) is not None for _, d in msgs[topic])


def test_json_topics_validate_against_their_schemas(table1_log):
    import jsonschema

    msgs, schemas = read(table1_log)
    for topic in ("/controller/signals", "/can/signals", "/can/load"):
        _name, encoding, data = schemas[topic]
        assert encoding == "jsonschema"
        schema = json.loads(data)
        jsonschema.validators.validator_for(schema).check_schema(schema)
        validator = jsonschema.validators.validator_for(schema)(
            schema
        )  # (made once: validate() checks the schema each call)
        for _, d in msgs[topic][:500]:
            validator.validate(json.loads(d))


def test_log_has_every_event_at_a_level_by_its_meaning(table1_log):
    msgs, schemas = read(table1_log)
    decode = protobuf_decoder(*schemas["/log"][::2])
    logs = [(t, decode(d)) for t, d in msgs["/log"]]
    events = [(t, json.loads(d)) for t, d in msgs["/events"]]
    assert len(logs) == len(events) > 0
    for (t, log), (te, ev) in zip(sorted(logs, key=lambda x: x[0]), sorted(events, key=lambda x: x[0]), strict=True):
        assert t == te and log.timestamp.seconds * 10**9 + log.timestamp.nanos == t
        assert log.message.startswith(ev["kind"])
    levels = {log.message.split(":")[0]: log.level for _, log in logs}
    assert levels["replan"] == 1 and levels["unreachable"] == 3 and levels["can_summary"] == 2
    assert all(log.file.endswith("table1.yaml") for _, log in logs)


def test_tf_and_joint_states_follow_the_plant(table1_log):
    msgs, schemas = read(table1_log)
    states = {t: json.loads(d) for t, d in msgs["/plant/joint_state"]}
    tf = protobuf_decoder(*schemas["/tf"][::2])
    times = [t for t, _ in msgs["/tf"]]
    # 60 Hz: one every 9 steps of 2 ms (the first step at or after each 1/60 s)
    assert len(times) == pytest.approx(8.5 * 60, abs=2) and max(np.diff(times)) <= 18_000_000
    for t, d in msgs["/tf"][::20]:
        (transform,) = tf(d).transforms
        assert (transform.parent_frame_id, transform.child_frame_id) == ("world", "joint1")
        q = states[t]["q"][0]
        # arm1dof turns about z: the rotation is (0, 0, sin q/2, cos q/2)
        assert transform.rotation.z == pytest.approx(math.sin(q / 2), abs=1e-12)
        assert transform.rotation.w == pytest.approx(math.cos(q / 2), abs=1e-12)
    js = protobuf_decoder(*schemas["/joint_states"][::2])
    for t, d in msgs["/joint_states"][::20]:
        (joint,) = js(d).joints
        assert joint.name == "joint1"
        assert (joint.position, joint.velocity, joint.effort) == tuple(states[t][k][0] for k in ("q", "v", "tau"))


def test_robot_draws_the_rod_of_the_arm(table1_log):
    msgs, schemas = read(table1_log)
    update = protobuf_decoder(*schemas["/robot"][::2])(msgs["/robot"][0][1])
    (entity,) = update.entities
    assert entity.frame_id == "joint1" and entity.frame_locked
    (rod,) = entity.cylinders
    assert rod.size.z == pytest.approx(1.0)  # the 1 m rod: twice its centre of mass
    assert rod.pose.position.x == pytest.approx(0.5)


def test_puma_tf_composes_to_pinocchios_forward_kinematics(puma_log):
    import pinocchio as pin

    import plant

    msgs, schemas = read(puma_log)
    tf = protobuf_decoder(*schemas["/tf"][::2])
    states = {t: json.loads(d) for t, d in msgs["/plant/joint_state"]}
    model = plant.load("puma560")
    data = model.createData()
    t, d = msgs["/tf"][-1]
    transforms = {x.child_frame_id: x for x in tf(d).transforms}
    assert list(transforms) == [f"joint{k}" for k in range(1, 7)]
    pose = pin.SE3.Identity()
    for k in range(1, 7):
        x = transforms[f"joint{k}"]
        quat = pin.Quaternion(x.rotation.w, x.rotation.x, x.rotation.y, x.rotation.z)
        pose = pose * pin.SE3(quat.matrix(), np.array([x.translation.x, x.translation.y, x.translation.z]))
    pin.forwardKinematics(model, data, np.array(states[t]["q"]))
    assert np.allclose(pose.homogeneous, data.oMi[6].homogeneous, atol=1e-12)
    robot = protobuf_decoder(*schemas["/robot"][::2])(msgs["/robot"][0][1])
    assert len(robot.entities) == 6


SPECIAL = [0.0, -0.0, 1.0, -2.5e-300, 5e-324, 1e308, math.inf, -math.inf, math.nan, 0.1 + 0.2]


@pytest.mark.parametrize("seed", range(4))
def test_tf_and_joint_states_by_hand_are_the_sdks_bytes(seed):
    """viz/wire.py's FrameTransforms and JointStates are the bytes the SDK's encoder makes: zeros
    (both signs) left out, NaN and infinities written, long and empty frame names, a time of
    whole seconds, of none and of many."""
    import foxglove.messages as fm

    from testbench.viz import wire

    rng = np.random.default_rng(seed)
    values = SPECIAL + list(rng.normal(0, 3, 40)) + [float(x) for x in rng.integers(-3, 3, 10)]
    for t_ns in (0, 999_999_999, 1_000_000_000, 7_250_000_000, 4_000_000_000_123):
        names = [("world", "shoulder"), ("", "a" * 150), ("link_é", "")]
        nums = [float(rng.choice(values)) for _ in range(7 * len(names) + 3 * len(names))]
        s, ns = divmod(t_ns, 1_000_000_000)
        stamp = fm.Timestamp(sec=s, nsec=ns)
        sdk_tf = fm.FrameTransforms(
            transforms=[
                fm.FrameTransform(
                    timestamp=stamp,
                    parent_frame_id=p,
                    child_frame_id=c,
                    translation=fm.Vector3(x=nums[7 * i], y=nums[7 * i + 1], z=nums[7 * i + 2]),
                    rotation=fm.Quaternion(x=nums[7 * i + 3], y=nums[7 * i + 4], z=nums[7 * i + 5], w=nums[7 * i + 6]),
                )
                for i, (p, c) in enumerate(names)
            ]
        ).encode()
        head = wire.field(1, wire.timestamp(t_ns))
        mine_tf = b"".join(
            wire.frame_transform(head, wire.string(2, p) + wire.string(3, c), *nums[7 * i : 7 * i + 7])
            for i, (p, c) in enumerate(names)
        )
        assert mine_tf == bytes(sdk_tf)
        js = nums[7 * len(names) :]
        sdk_js = fm.JointStates(
            timestamp=stamp,
            joints=[
                fm.JointState(name=c, position=js[3 * i], velocity=js[3 * i + 1], effort=js[3 * i + 2])
                for i, (_, c) in enumerate(names)
            ],
        ).encode()
        mine_js = head + b"".join(
            wire.joint_state(wire.string(1, c), js[3 * i], js[3 * i + 1], js[3 * i + 2])
            for i, (_, c) in enumerate(names)
        )
        assert mine_js == bytes(sdk_js)


@pytest.mark.parametrize("slack", ["ample", "none"])
def test_a_paced_runs_viewer_topics_drawn_in_its_slack_are_its_steps_own(tmp_path, built_fmus, slack):
    """A paced run draws /tf, /joint_states, /robot and /log in the slack before its deadlines
    (McapLogger.defer, idle): the same messages at the same log times as drawn in their steps,
    whether the slack fits every one (ample) or none (the queue fills to LATER_MAX, the oldest
    goes whatever the time, the log's end draws the rest)."""
    import time

    from testbench.build import build_master
    from testbench.execution import run_logger

    loaded = scenario.load(PUMA, ["duration=1.6", "targets=[]", "expect={}"])

    class Slack:  # (PaceToWallClock's call, without its clock)
        def __init__(self, logger) -> None:
            self.logger = logger

        def attach(self, master) -> None:
            pass

        def before_step(self, t_ns: int, h_ns: int) -> None:
            until = time.perf_counter_ns() + 10**12 if slack == "ample" else 0
            self.logger.idle(until, time.perf_counter_ns)

    def log(path, deferred: bool):
        master, monitor, _ = build_master(loaded)
        logger = run_logger(loaded, master, monitor, path)
        if deferred:
            logger.defer()
            master.manipulators.append(Slack(logger))
        master.observers.append(logger)
        assert master.run(loaded.n_steps).status == "ok"
        return read(path)[0]

    inline, later = log(tmp_path / "inline.mcap", False), log(tmp_path / "later.mcap", True)
    for topic, least in (("/tf", 90), ("/joint_states", 90), ("/robot", 2), ("/log", 1)):
        assert len(inline[topic]) >= least and later[topic] == inline[topic], topic


@pytest.mark.parametrize("model", ["arm1dof", "puma560"])
def test_robot_encoded_once_is_the_sdks_scene_at_every_time(model):
    """viz/scene.py's /robot: the entities encoded once without their time, the time put in front
    of each at each call, is the SceneUpdate the SDK encodes with the time in every entity."""
    import foxglove.messages as fm

    import plant
    from testbench.viz.scene import robot_entities, robot_scene, scene_entities

    pin_model = getattr(plant, model).build()
    names = [pin_model.names[j] for j in range(1, pin_model.njoints)]
    entities = robot_entities(fm, pin_model, names)
    assert len(entities) == len(names)
    for t_ns in (0, 1_000_000_000, 3_000_000_007):
        s, ns = divmod(t_ns, 1_000_000_000)
        sdk = fm.SceneUpdate(entities=scene_entities(fm, pin_model, names, fm.Timestamp(sec=s, nsec=ns))).encode()
        assert robot_scene(entities, t_ns) == bytes(sdk)


def test_named_signals_are_the_controller_io_by_port_name(table1_log):
    msgs, _ = read(table1_log)
    io = {t: json.loads(d) for t, d in msgs["/controller/io"]}
    signals = [(t, json.loads(d)) for t, d in msgs["/controller/signals"]]
    assert len(signals) == len(io)
    for t, s in signals[::50]:
        assert s["outputs"]["tau"] == [io[t]["y"][0]]
        assert s["inputs"]["q"] == [io[t]["u"][0]]


def test_can_signals_decode_frames_in_physical_units(table1_log):
    msgs, _ = read(table1_log)
    frames = [json.loads(d) for _, d in msgs["/can/frames"]]
    signals = [json.loads(d) for _, d in msgs["/can/signals"]]
    assert len(signals) == len(frames)  # no corruption in table1: every frame decodes
    states = {round(json.loads(d)["t"] * 1e9): json.loads(d) for _, d in msgs["/plant/joint_state"]}
    sensor = [s for s in signals if s["frame"] == "SENSOR_1"]
    assert sensor and all(s["sender"] == "plant" for s in sensor)
    for s in sensor[::100]:
        # the sensor frame of a step carries q of the step's start, quantised by the DBC
        q = states[round(s["t"] * 1e9)]["q"][0]
        assert s["signals"]["q_1"] == pytest.approx(q, abs=1e-5)
    loads = [json.loads(d)["load"] for _, d in msgs["/can/load"]]
    assert loads and all(0 < x < 1 for x in loads)


def test_topics_can_be_turned_off(tmp_path, built_fmus):
    path = tmp_path / "plain.mcap"
    run(scenario.load(TABLE1, ["foxglove={topics: false}"]), path)
    msgs, _ = read(path)
    assert not {"/log", "/tf", "/robot", "/controller/signals", "/can/signals"} & set(msgs)


def test_the_layout_plots_topics_the_log_has(table1_log, tmp_path):
    out = tmp_path / "layout.json"
    r = run_cli("foxglove-layout", table1_log, "-o", out)
    assert r.returncode == 0, r.stderr
    layout = json.loads(out.read_text())
    text = json.dumps(layout)
    msgs, _ = read(table1_log)
    paths = [p["value"] for p in _plot_paths(layout)]
    assert paths
    for p in paths:
        topic = p.split("{")[0].rsplit(".", 1)[0] if "{" not in p else p.split("{")[0]
        topic = topic.split(".")[0]
        assert topic in msgs, p
    assert '"/robot"' in text and '"/log"' in text
    puma = run_cli("foxglove-layout", PUMA, "-o", tmp_path / "puma.json")
    assert puma.returncode == 0 and "6 joint(s)" in puma.stderr
    assert run_cli("foxglove-layout", tmp_path / "nosuch.mcap", "-o", tmp_path / "x.json").returncode == 2


def _plot_paths(node):
    if isinstance(node, dict):
        if node.get("panelType") == "Plot":
            yield from node["config"]["paths"]
        for v in node.values():
            yield from _plot_paths(v)
    elif isinstance(node, list):
        for v in node:
            yield from _plot_paths(v)


def test_live_serves_the_runs_messages_to_a_websocket_client(tmp_path, built_fmus):
    from websockets.sync.client import connect

    log = tmp_path / "live.mcap"
    proc = start_cli(
        "run",
        str(TABLE1),
        "--live",
        "127.0.0.1:0",
        "--realtime-factor",
        "4",
        "-o",
        str(log),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    line = proc.stderr.readline()
    assert "live on ws://127.0.0.1:" in line, line
    url = line.split()[3]
    received: dict[str, list] = {}
    with connect(url, subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:
        info = json.loads(ws.recv(timeout=10))
        assert info["op"] == "serverInfo" and info["name"] == "testbench"
        expected = {"/plant/joint_state", "/log", "/tf", "/robot", "/controller/signals", "/can/signals"}
        topics = {}
        while not expected <= set(topics):  # advertised as the log registers them, maybe one by one
            m = json.loads(ws.recv(timeout=10))
            if m["op"] == "advertise":
                topics.update({c["topic"]: c for c in m["channels"]})
        wanted = ["/plant/joint_state", "/tf", "/log"]
        ws.send(
            json.dumps(
                {
                    "op": "subscribe",
                    "subscriptions": [{"id": k, "channelId": topics[t]["id"]} for k, t in enumerate(wanted)],
                }
            )
        )
        try:
            while True:
                m = ws.recv(timeout=10)
                if isinstance(m, bytes) and m[0] == 1:
                    _, sub, t = struct.unpack_from("<BIQ", m)
                    received.setdefault(wanted[sub], []).append((t, m[13:]))
        except Exception:  # the run ended: the server closed the connection  # noqa: BLE001
            pass
    assert proc.wait(60) == 0, proc.stderr.read()
    msgs, schemas = read(log)
    assert len(received["/plant/joint_state"]) > 500
    for topic in wanted:
        logged = set(msgs[topic])
        assert set(received[topic]) <= logged, topic  # the same bytes at the same log times
    # the advertised protobuf schema is the log's (the SDK's), and decodes what was received
    tf_schema = base64.b64decode(topics["/tf"]["schema"])
    assert topics["/tf"]["schemaName"] == "foxglove.FrameTransforms" and tf_schema == schemas["/tf"][2]
    decode = protobuf_decoder("foxglove.FrameTransforms", tf_schema)
    assert all(decode(d).transforms[0].child_frame_id == "joint1" for _, d in received["/tf"])
    times = [t for t, _ in received["/plant/joint_state"]]
    assert times == sorted(times)  # served in the order of simulated time


def _waiting_live_run(log: Path) -> tuple[subprocess.Popen, str]:
    """Table I run with --live on a free port and --wait: the process and the server's URL."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "testbench", "run", str(TABLE1), "--live", "127.0.0.1:0", "--wait", "-o", str(log)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    line = proc.stderr.readline()
    assert "live on ws://127.0.0.1:" in line and "starts when a viewer subscribes" in line, line
    return proc, line.split()[3].rstrip(";")


def test_live_wait_holds_the_run_until_a_viewer_subscribes_and_it_sees_the_first_step(tmp_path, built_fmus):
    """--live --wait: nothing is stepped before a viewer subscribes (the run, as fast as it goes
    otherwise, is still there a second later), and that viewer receives the joint state of t0."""
    import time

    from websockets.sync.client import connect

    log = tmp_path / "waited.mcap"
    proc, url = _waiting_live_run(log)
    received = []
    # a viewer's panels: every topic at once (the server hears them one channel at a time)
    wanted = ["/plant/joint_state", "/tf", "/joint_states"]
    with connect(url, subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:
        topics = {}
        while not set(wanted) <= set(topics):
            m = json.loads(ws.recv(timeout=10))
            if m["op"] == "advertise":
                topics.update({c["topic"]: c for c in m["channels"]})
        time.sleep(1.0)
        assert proc.poll() is None  # held: a Table I run takes well under a second otherwise
        subs = [{"id": k, "channelId": topics[t]["id"]} for k, t in enumerate(wanted)]
        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        by_topic: dict[str, list[int]] = {t: [] for t in wanted}
        try:
            while True:
                m = ws.recv(timeout=10)
                if isinstance(m, bytes) and m[0] == 1:
                    _, sub, t = struct.unpack_from("<BIQ", m)
                    by_topic[wanted[sub]].append(t)
        except Exception:  # the run ended: the server closed the connection  # noqa: BLE001
            pass
        received = by_topic["/plant/joint_state"]
    assert proc.wait(60) == 0, proc.stderr.read()
    msgs, _ = read(log)
    assert received[0] == min(msgs["/plant/joint_state"])[0] == 0  # the state at t0: from the start
    for topic in wanted:  # every message of every topic subscribed, t0's included (509 of 510 of /tf before)
        assert by_topic[topic][0] == 0 and len(by_topic[topic]) == len(msgs[topic]), topic


def test_a_viewer_that_dies_is_not_printed_as_an_error(tmp_path, built_fmus):
    """A viewer killed mid-run (its connection reset, no close) is the viewer's business: the run
    goes on, and stderr does not say 'Connection reset by peer'."""
    import socket
    import time

    from websockets.sync.client import connect

    log = tmp_path / "gone.mcap"
    proc, url = _waiting_live_run(log)
    with connect(url, subprotocols=["foxglove.sdk.v1"], open_timeout=30) as ws:
        seen: set[str] = set()
        while "/tf" not in seen:  # (the Foxglove topics are advertised just before the run waits for a viewer)
            m = json.loads(ws.recv(timeout=30))
            seen |= {c["topic"] for c in m.get("channels", [])} if m["op"] == "advertise" else set()
    port = int(url.rsplit(":", 1)[1])
    s = socket.create_connection(("127.0.0.1", port), timeout=10)
    s.send(
        b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
        b"Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"
    )
    assert b"101" in s.recv(4096)
    time.sleep(0.3)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    s.close()  # a reset, as a killed viewer leaves
    time.sleep(0.5)
    proc.terminate()  # (it waits for a viewer that will not come)
    _, err = proc.communicate(timeout=30)
    assert "Connection reset" not in err and "Error receiving" not in err, err
    # stopped while it waited for a viewer: an interrupted run, its log finished and marked so
    assert "interrupted" in err and proc.returncode == 130, err
    from testbench.log.recorded import RecordedRun

    assert RecordedRun(log).complete and RecordedRun(log).status == "interrupted"


def test_wait_without_live_is_bad_input(tmp_path, built_fmus):
    r = subprocess.run(
        [sys.executable, "-m", "testbench", "run", str(TABLE1), "--wait"], capture_output=True, text=True
    )
    assert r.returncode == 2 and "--wait" in r.stderr and "--live" in r.stderr and "Traceback" not in r.stderr


def test_live_with_a_taken_port_is_bad_input(tmp_path, built_fmus):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = run_cli("run", TABLE1, "--live", f"127.0.0.1:{port}", "-o", tmp_path / "x.mcap", timeout=60)
    assert r.returncode == 2 and "cannot serve there" in r.stderr and "Traceback" not in r.stderr
    assert run_cli("run", TABLE1, "--live", "localhost:http", "-o", tmp_path / "y.mcap").returncode == 2


def test_realtime_factor_holds_a_lockstep_run_to_the_wall_clock(tmp_path, built_fmus):
    r = run_cli(
        "run",
        TABLE1,
        "--set",
        "duration=1.0",
        "--set",
        "targets=[{t: 0.5, q: [0.0]}, {t: 1.0, q: [0.2]}]",
        "--set",
        "expect={}",
        "--realtime-factor",
        "2",
        "-o",
        tmp_path / "p.mcap",
        "--json",
    )
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    # held: never ahead of twice real time (1 s simulated in no less than 0.5 s); how far behind it a
    # loaded machine falls is the machine's (no upper bound on the wall time: a busy one took longer)
    assert d["wall_time_s"] >= 0.49 and d["real_time_factor"] <= 2.05
    assert d["real_time_factor"] == pytest.approx(1.0 / d["wall_time_s"], rel=1e-6)
    assert run_cli("run", TABLE1, "--realtime-factor", "0", "-o", tmp_path / "q.mcap").returncode == 2


def test_a_layout_for_a_system_whose_arm_is_an_fmu(tmp_path, built_fmus):
    """The arm as a plant FMU (arm1dof_plant): the layout plots its /arm/joint_state, from the
    scenario and from its log alike, and only topics the log has (such a run logs the contract's
    topics: no /robot, /log or /<controller>/signals)."""
    from conftest import FMU_ARM

    path = tmp_path / "fmu_arm.yaml"
    path.write_text(FMU_ARM.replace("ARM", "fmu: arm1dof_plant").replace("impulses: [{t: 2.0, torque: 50.0}]\n", ""))
    log = tmp_path / "fmu_arm.mcap"
    assert run(scenario.load(path, ["duration=1.5", "targets=[{t: 1.25, q: [1.37], v: [0.35]}]"]), log).status.ok
    texts = []
    for source in (path, log):
        r = run_cli("foxglove-layout", source, "-o", tmp_path / "layout.json")
        assert r.returncode == 0, r.stderr
        assert "1 joint(s): joint1" in r.stderr
        texts.append((tmp_path / "layout.json").read_text())
    assert texts[0] == texts[1]
    paths = set(re.findall(r'"value": ?"([^"]+)"', texts[0]))
    assert paths == {"/arm/joint_state.q[0]", "/arm/joint_state.v[0]", "/arm/joint_state.tau[0]"}, paths
    topics = {c.topic for c in make_reader(open(log, "rb")).get_summary().channels.values()}
    assert {p.split(".")[0] for p in paths} <= topics
    assert "ThreeDee" not in texts[0] and '"/robot"' not in texts[0]
