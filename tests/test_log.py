"""The MCAP log, read back with the mcap library, against DESIGN.md's log contract."""

from __future__ import annotations

import hashlib
import json
from collections import defaultdict

import jsonschema
import pytest
from conftest import TABLE1
from mcap.reader import make_reader

from testbench import scenario
from testbench.execution import run
from testbench.log import CONTRACT_VERSION
from testbench.log.index import message_json
from testbench.metrics import TargetRow, target_errors


def read_log(path):
    """Summary, metadata, every topic's messages (log time ns, decoded JSON or protobuf bytes) and
    schemas, read by the mcap library.  Each topic's messages come in log-time order, ties in file
    order: what the library's log_time_order gives, read in file order and sorted stably per topic
    (its merge heap costs seconds on a log of 100,000 steps)."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        messages = defaultdict(list)
        schemas = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            # JSON topics decoded; the Foxglove SDK's protobuf ones (tests/test_foxglove.py) kept as bytes
            is_json = channel.message_encoding == "json"
            if channel.topic not in schemas:
                schemas[channel.topic] = (
                    schema.name,
                    schema.encoding,
                    json.loads(schema.data) if is_json else schema.data,
                    channel.message_encoding,
                )
            messages[channel.topic].append((message.log_time, message_json(message.data) if is_json else message.data))
    for topic_messages in messages.values():
        topic_messages.sort(key=lambda m: m[0])
    return summary, metadata, messages, schemas


@pytest.fixture(scope="module")
def table1_log(tmp_path_factory, built_fmus):
    path = tmp_path_factory.mktemp("log") / "table1.mcap"
    # the plain PD: its only events are the impulse's (the analytic PD adds replan events)
    loaded = scenario.load(
        TABLE1, ["controller.fmu=pd", "controller.params={kp: 500.0, kd: 81.65}", "impulses=[{t: 2.0, torque: 500.0}]"]
    )
    result = run(loaded, path)
    return loaded, result, path, read_log(path)


def test_one_joint_state_per_step_plus_the_initial_one(table1_log):
    loaded, result, _path, (summary, _meta, msgs, _schemas) = table1_log
    states = msgs["/plant/joint_state"]
    assert result.steps == loaded.n_steps == 4250
    assert len(states) == result.steps + 1
    assert summary.statistics.channel_message_counts  # indexed, with statistics
    # log_time is the simulated time in integer ns, on the step grid
    assert [t for t, _ in states[:3]] == [0, 2_000_000, 4_000_000]
    assert states[-1][0] == 8_500_000_000
    assert all(m["t"] == pytest.approx(t * 1e-9, abs=1e-12) for t, m in states[::97])
    assert set(states[0][1]) == {"t", "q", "v", "tau"}


def test_one_target_message_per_target(table1_log):
    loaded, result, _path, (_summary, _meta, msgs, _schemas) = table1_log
    targets = msgs["/targets"]
    assert [m["index"] for _, m in targets] == list(range(11))
    assert [t for t, _ in targets] == [scenario.seconds_to_ns(t.t) for t in loaded.spec.targets]
    # the same figures the run printed, recomputed from the log alone
    rows = [TargetRow.logged(t, m) for t, m in targets]
    first = msgs["/plant/joint_state"][0][1]
    from_log = target_errors(rows, initial_state=(first["q"], first["v"]))
    assert from_log.mean_q == result.errors.mean_q and from_log.mean_v == result.errors.mean_v
    assert from_log.scored == [False] + [True] * 10  # Table I's first target is the initial state


def test_events_record_the_impulse(table1_log):
    *_, (_summary, _meta, msgs, _schemas) = table1_log
    events = msgs["/events"]
    # the impulse, and the CAN network's summary at the end: no frame lost, corrupt or late
    assert [(t, m["kind"]) for t, m in events] == [(2_000_000_000, "impulse"), (8_500_000_000, "can_summary")]
    can = events[1][1]["detail"]
    assert can["errors"] == {} and can["dropped"] == 0 and can["watchdog_trips"] == 0
    assert can["buses"]["can0"]["deferred"] == 0 and 0 < can["buses"]["can0"]["max_load"] < 1
    assert events[0][1]["detail"] == {"joint": 1, "torque": 500.0, "duration": 0.002}
    # the torque shows in the joint state of the step it acted in, and only there
    states = dict(msgs["/plant/joint_state"])
    applied = states[2_002_000_000]["tau"][0] - states[2_004_000_000]["tau"][0]
    assert applied == pytest.approx(500.0, abs=50.0)


def test_schemas_are_valid_jsonschema_and_every_message_conforms(table1_log):
    *_, (_summary, _meta, msgs, schemas) = table1_log
    contract = {"/plant/joint_state", "/targets", "/events", "/controller/io", "/can/frames"}
    assert contract <= set(schemas)  # and the Foxglove topics beside them (tests/test_foxglove.py)
    for topic, (_name, encoding, schema, message_encoding) in schemas.items():
        if message_encoding == "protobuf":
            continue  # the Foxglove SDK's types: decoded with the SDK's schemas in test_foxglove.py
        assert encoding == "jsonschema" and message_encoding == "json"
        jsonschema.Draft202012Validator.check_schema(schema)
        validator = jsonschema.Draft202012Validator(schema)
        for _, m in msgs[topic]:
            validator.validate(m)


def test_metadata_holds_scenario_versions_fmu_hash_and_complete_flag(table1_log):
    _loaded, _result, _path, (_summary, meta, msgs, _schemas) = table1_log
    tb = meta["testbench"]
    assert tb["complete"] == "true" and tb["status"] == "ok" and tb["contract_version"] == CONTRACT_VERSION == "2"
    # the run's wall-clock start, in both records (a log cut short has the first): exports date frames by it
    assert tb["wall_start_ns"] == meta["testbench.start"]["wall_start_ns"] and len(tb["wall_start_ns"]) == 19
    assert tb["scenario_text"] == TABLE1.read_text()
    resolved = json.loads(tb["scenario_resolved"])
    assert resolved["impulses"] == [{"t": 2.0, "joint": 1, "torque": 500.0, "component": None}]
    assert resolved["resolved"]["dt_ns"] == 2_000_000
    versions = json.loads(tb["versions"])
    assert {"testbench", "pinocchio", "fmpy", "mcap", "python"} <= set(versions)
    (fmu,) = [c for c in json.loads(tb["components"]) if c["kind"] == "FMUComponent"]
    assert fmu["sha256"] == hashlib.sha256(open(fmu["path"], "rb").read()).hexdigest()
    assert fmu["fmiVersion"] == "3.0"
    counts = json.loads(tb["message_counts"])
    frames = counts.pop("/can/frames")
    contract = {t: counts[t] for t in ("/plant/joint_state", "/targets", "/events", "/controller/io")}
    assert contract == {"/plant/joint_state": 4251, "/targets": 11, "/events": 2, "/controller/io": 4250}
    assert counts["/log"] == 2 and counts["/controller/signals"] == 4250  # the Foxglove topics are counted too
    # SENSOR_1 and COMMAND_1 every step and after initialization, the rest on change
    assert 2 * 4251 < frames == len(msgs["/can/frames"]) < 2 * 4251 + 300
    assert "testbench.start" in meta and "complete" not in meta["testbench.start"]


def test_counts_match_the_summary(table1_log):
    *_, (summary, _meta, msgs, _schemas) = table1_log
    by_topic = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
    assert by_topic == {t: len(m) for t, m in msgs.items()} | {t: 0 for t in by_topic if t not in msgs}
    assert by_topic["/plant/joint_state"] == 4251
