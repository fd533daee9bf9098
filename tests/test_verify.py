"""testbench verify over recorded logs, and the determinism of the logs themselves."""

from __future__ import annotations

import json
from pathlib import Path

from conftest import ROOT, SHORT_TABLE1, TABLE1, run_cli_here, run_pd
from conftest import run_cli_here as run_cli  # (no process boundary under test here)
from mcap.writer import Writer

from testbench.log import CONTRACT_VERSION


def verify(*args):
    return run_cli("verify", *map(str, args))


def test_a_good_run_passes_the_expectations_of_its_scenario(table1_log):
    r = verify(table1_log, "--json")
    assert r.returncode == 0, r.stdout
    out = json.loads(r.stdout)
    names = [c["name"] for c in out["checks"]]
    assert names == [
        "readable, CRCs valid",
        "CRCs recorded",
        "targets agree with the joint states",
        "complete",
        "messages as recorded",
        "run status",
        "no unplanned safety reaction",
        "mean_q_error",
        "mean_v_error",
    ]
    assert out["passed"] and all(c["ok"] for c in out["checks"])
    table = verify(table1_log).stdout
    assert table.splitlines()[-1] == "9 passed, 0 failed"


def test_a_failed_expectation_exits_1_and_says_which(table1_log, tmp_path):
    expect = tmp_path / "tight.yaml"
    expect.write_text(
        "expect:\n  mean_q_error: {max: 1.0e-6}\n  max_torque: {max: 1.0e6}\n"
        "  events: {replan: {min: 1}, impulse: {max: 0}}\n  target_v_error: {max: 1.0}\n"
    )
    r = verify(table1_log, "--expect", expect)
    assert r.returncode == 1, r.stdout
    lines = {line.split()[1]: line for line in r.stdout.splitlines()[:-1]}
    assert lines["mean_q_error"].startswith("FAIL") and "(expected <= 1e-06)" in lines["mean_q_error"]
    assert lines["max_torque"].startswith("PASS")
    assert r.stdout.splitlines()[-1] == "11 passed, 1 failed"


def test_max_torque_reads_the_bytes_as_json_would():
    from testbench.check.facts import _max_abs_torques

    states = [
        (0, b'{"t":0.0,"q":[1.0,2.0],"v":[0.0,0.0],"tau":[-3.5,2.0]}'),
        (1, b'{"t":0.002,"q":[1.0],"v":[0.0],"tau":[1e3,-4000.25]}'),
        (2, b'{"tau":[12.0],"t":0.004,"q":[1.0],"v":[0.0]}'),
    ]  # another layout: parsed as JSON
    assert _max_abs_torques(states, []) == (4000.25, 4000.25)
    assert _max_abs_torques([(0, b'{"t":0.0,"q":[0.0],"v":[0.0],"tau":[null]}')], []) == (float("inf"),) * 2
    # an impulse of -4000 on joint 2 in the step that ends at t=1: the command was -0.25 there
    assert _max_abs_torques(states, [(0, 1, -4000.0)]) == (4000.25, 1000.0)


def test_max_torque_and_event_counts_are_measured(tmp_path, built_fmus):
    log = tmp_path / "kick.mcap"
    assert run_pd(log, "impulses=[{t: 1.0, torque: 4321.0}, {t: 2.0, torque: -50.0}]", "expect={}").returncode == 0
    expect = tmp_path / "e.yaml"
    expect.write_text(
        "max_torque: {min: 4000.0, max: 5000.0}\nmax_commanded_torque: {max: 2000.0}\n"
        "events: {impulse: {min: 2, max: 2}, replan: {max: 0}}\n"
    )
    r = verify(log, "--expect", expect, "--json")
    assert r.returncode == 0, r.stdout
    checks = {c["name"]: c for c in json.loads(r.stdout)["checks"]}
    assert checks["max_torque"]["value"].startswith("431")  # 4321 less the PD's own torque at that step
    commanded = float(checks["max_commanded_torque"]["value"].split()[0])
    assert 0 < commanded < 2000  # the PD's own: the impulses are not the controller's
    assert checks["events: impulse"]["value"] == "2"


def test_a_failed_run_fails_verification(tmp_path, built_fmus):
    log = tmp_path / "nan.mcap"
    assert run_pd(log, "bus=none", params="{kp: 1e308, kd: 0.0}").returncode == 1
    r = verify(log)
    assert r.returncode == 1
    assert any(line.startswith("FAIL  run status") and "failed (non-finite" in line for line in r.stdout.splitlines())


def _bad(r, fragment):
    assert r.returncode == 2 and "Traceback" not in r.stderr, (r.stdout, r.stderr)
    assert fragment in r.stderr, r.stderr


def test_truncated_logs_are_bad_input_unless_partial(tmp_path, built_fmus):
    log = tmp_path / "long.mcap"
    # a log longer than one 1 MB chunk, so that a cut leaves whole chunks behind
    assert (
        run_cli(
            "run", str(TABLE1), "-o", str(log), "--set", "dt=0.0005", "--set", "expect={mean_q_error: {max: 1.0}}"
        ).returncode
        == 0
    )
    data = log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.7)])
    _bad(verify(cut), "use --partial")
    r = verify(cut, "--partial", "--json")
    assert r.returncode == 1
    checks = {c["name"]: c for c in json.loads(r.stdout)["checks"]}
    assert not checks["readable, CRCs valid"]["ok"] and not checks["complete"]["ok"]
    assert checks["mean_q_error"]["value"] != "n/a (nothing in the log to measure it)"  # the early targets are there


def test_a_log_cut_off_before_its_first_step_passes_no_check(table1_log, tmp_path):
    """Nothing measured is no PASS: a log cut off in its first records once passed
    max_commanded_torque as 0 N m, and the event counts and safety reactions as none."""
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(table1_log.read_bytes()[:20_000])
    expect = tmp_path / "expect.yaml"
    expect.write_text("max_torque: {max: 6000}\nmax_commanded_torque: {max: 900}\nevents: {impulse: {max: 3}}\n")
    r = verify(cut, "--partial", "--expect", expect, "--json")
    assert r.returncode == 1, r.stderr
    checks = {c["name"]: c for c in json.loads(r.stdout)["checks"]}
    assert set(checks) >= {"max_torque", "max_commanded_torque", "events: impulse", "no unplanned safety reaction"}
    assert not any(c["ok"] for c in checks.values()), checks
    for name in ("max_torque", "max_commanded_torque", "events: impulse", "no unplanned safety reaction"):
        assert checks[name]["value"].startswith("n/a"), checks[name]


def test_corrupted_chunks_fail_their_crc(table1_log, tmp_path):
    data = bytearray(table1_log.read_bytes())
    data[len(data) // 2] ^= 0xFF  # inside the (single, compressed) chunk
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    _bad(verify(bad), "flipped.mcap: corrupt MCAP")
    # every command that reads a log checks it first: no "identical" replay, no partial export
    for cmd in (
        ["replay", bad],
        ["export", bad, "--format", "csv", "-o", tmp_path / "f.csv"],
        ["report", bad, "-o", tmp_path / "fig"],
    ):
        _bad(run_cli(*map(str, cmd)), "flipped.mcap: corrupt MCAP")
    assert not (tmp_path / "f.csv").exists()


def test_a_log_that_claims_a_run_it_does_not_hold_fails(tmp_path):
    """Only a final record saying complete and ok: not the log of a run."""
    path = tmp_path / "claims.mcap"
    with open(path, "wb") as f:
        w = Writer(f, enable_data_crcs=True)
        w.start()
        w.add_metadata("testbench", {"contract_version": CONTRACT_VERSION, "complete": "true", "status": "ok"})
        w.finish()
    r = verify(path, "--json")
    assert r.returncode == 1
    (check,) = [c for c in json.loads(r.stdout)["checks"] if c["name"] == "messages as recorded"]
    assert not check["ok"] and check["value"] == "the final record has no message counts"


def test_malformed_metadata_is_bad_input(table1_log, tmp_path):
    path = tmp_path / "malformed.mcap"
    with open(path, "wb") as f:
        w = Writer(f, enable_data_crcs=True)
        w.start()
        w.add_metadata(
            "testbench",
            {
                "contract_version": CONTRACT_VERSION,
                "complete": "true",
                "status": "ok",
                "scenario_resolved": "{not json",
                "message_counts": "{}",
            },
        )
        w.finish()
    _bad(verify(path), "malformed metadata: scenario_resolved is not JSON")
    _bad(run_cli("replay", path), "malformed.mcap")  # (it has no /controller/io either: said first)


def test_replay_runs_only_the_fmu_the_log_recorded(tmp_path, built_fmus):
    """Another file at the recorded path is refused.  The FMU is this test's own copy: the shared
    build's, rewritten in place, would be another FMU under the other workers' runs."""
    fmu = tmp_path / "controller.fmu"
    fmu.write_bytes((ROOT / "build" / "fmus" / "fmi3" / "analytic_pd_1.fmu").read_bytes())
    (tmp_path / "short.yaml").write_text(SHORT_TABLE1)
    log = tmp_path / "short.mcap"
    assert run_cli("run", tmp_path / "short.yaml", "--set", f"controller.fmu={fmu}", "-o", log).returncode == 0
    original = fmu.read_bytes()
    fmu.write_bytes(original + b"\0")  # another file at the recorded path
    _bad(run_cli("replay", log), "is not the one the log recorded (sha256 differs)")
    fmu.write_bytes(original)
    assert run_cli("replay", log).returncode == 0


def test_other_files_and_contract_versions_are_bad_input(tmp_path):
    (tmp_path / "text.mcap").write_text("hello")
    _bad(verify(tmp_path / "text.mcap"), "text.mcap")
    _bad(verify(tmp_path / "none.mcap"), "log file not found")
    for name, meta in (("other-tool.mcap", None), ("v0.mcap", {"contract_version": "0"})):
        with open(tmp_path / name, "wb") as f:
            w = Writer(f)
            w.start()
            if meta:
                w.add_metadata("testbench", meta)
            w.finish()
    _bad(verify(tmp_path / "other-tool.mcap"), "not a testbench log")
    _bad(verify(tmp_path / "v0.mcap"), "contract version '0'")


def test_a_log_of_the_previous_contract_version_is_read_and_said_to_be(tmp_path):
    """Version 1 (before /can/frames recorded each frame's kind): the golden Table I log passes,
    and the readable check says how its frames are read."""
    r = verify(ROOT / "tests" / "golden" / "table1_analytic_pd.mcap")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "contract version 1: its CAN frames are read as classic frames" in r.stdout


def test_unknown_metrics_are_bad_input(table1_log, tmp_path):
    e = tmp_path / "e.yaml"
    e.write_text("mean_speed: {max: 1}\n")
    _bad(verify(table1_log, "--expect", e), "unknown metric 'mean_speed'")
    e.write_text("max_torque: {below: 1}\n")
    _bad(verify(table1_log, "--expect", e), "expected bounds like")
    s = tmp_path / "s.yaml"
    s.write_text(TABLE1.read_text().replace("expect:", "expect:\n  wobble: {max: 1}", 1))
    r = run_cli("run", str(s))
    _bad(r, "unknown metric 'wobble'")


def test_the_same_scenario_gives_a_byte_identical_log_but_for_the_wall_clock(tmp_path, built_fmus):
    from conftest import ROOT

    logs = []
    for name in ("a", "b"):
        log = tmp_path / f"{name}.mcap"
        assert run_cli("run", str(ROOT / "scenarios" / "allen2011" / "impulses.yaml"), "-o", str(log)).returncode == 0
        logs.append(log.read_bytes())
    a, b = logs
    assert len(a) == len(b)
    differing = [i for i, (x, y) in enumerate(zip(a, b, strict=True)) if x != y]
    field = a.index(b"wall_time_s")
    wall = set(range(field + len(b"wall_time_s") + 4, field + len(b"wall_time_s") + 4 + 15))  # after its 4-byte length
    # and the wall-clock start, 19 digits in each of the two metadata records
    at = -1
    while (at := a.find(b"wall_start_ns", at + 1)) >= 0:
        wall |= set(range(at + len(b"wall_start_ns") + 4, at + len(b"wall_start_ns") + 4 + 19))
    # and the data-section CRC, which covers those bytes: 4 bytes at the end of the DataEnd record
    import struct

    summary_start = struct.unpack_from("<Q", a, len(a) - 8 - 29 + 9)[0]
    crc = range(summary_start - 4, summary_start)
    assert differing and all(i in wall or i in crc for i in differing), differing


def _log_with_frames(path, frames):
    """A log of this contract carrying /can/frames messages as the contract defines them."""
    from testbench.log import CONTRACT_VERSION

    with open(path, "wb") as f:
        w = Writer(f, enable_data_crcs=True)
        w.start()
        w.add_metadata("testbench.start", {"contract_version": CONTRACT_VERSION, "scenario_resolved": "{}"})
        sid = w.register_schema("testbench.CanFrame", "jsonschema", b"{}")
        cid = w.register_channel("/can/frames", "json", sid)
        for t_ns, frame_id in frames:
            msg = {"t": t_ns * 1e-9, "bus": "can0", "id": frame_id, "dlc": 8, "data": "00" * 8, "sender": "plant"}
            w.add_message(cid, t_ns, json.dumps(msg).encode(), t_ns)
        w.flush()
        counts = {"/plant/joint_state": 0, "/targets": 0, "/events": 0, "/can/frames": len(frames)}
        w.add_metadata(
            "testbench",
            {
                "contract_version": CONTRACT_VERSION,
                "complete": "true",
                "status": "ok",
                "scenario_resolved": "{}",
                "message_counts": json.dumps(counts),
            },
        )
        w.finish()


def test_can_frame_periods_are_checked_per_frame_id(tmp_path):
    frames = [(k * 2_000_000, 0x101) for k in range(100)] + [(k * 10_000_000 + 1000, 0x201) for k in range(20)]
    frames[50] = (frames[50][0] + 700_000, 0x101)  # one frame 0.7 ms late: two intervals off by 0.7 ms
    log = tmp_path / "frames.mcap"
    _log_with_frames(log, sorted(frames))
    expect = tmp_path / "e.yaml"
    expect.write_text(
        'can_frame_period:\n  "0x101": {period: 0.002, tol: 0.001}\n  0x201: {period: 0.01, tol: 0.0001}\n'
    )
    r = verify(log, "--expect", expect, "--json")
    assert r.returncode == 0, r.stdout
    checks = {c["name"]: c for c in json.loads(r.stdout)["checks"]}
    assert checks["can_frame_period 0x101"]["value"].startswith("99 intervals, worst 0.0027")
    expect.write_text(
        'can_frame_period:\n  "0x101": {period: 0.002, tol: 0.0005}\n  "0x301": {period: 0.002, tol: 0.001}\n'
    )
    r = verify(log, "--expect", expect, "--json")
    assert r.returncode == 1
    checks = {c["name"]: c for c in json.loads(r.stdout)["checks"]}
    assert not checks["can_frame_period 0x101"]["ok"]
    assert checks["can_frame_period 0x301"]["value"] == "no two frames of that ID in /can/frames"
    expect.write_text('can_frame_period:\n  "zz": {period: 0.002, tol: 0.001}\n')
    _bad(verify(log, "--expect", expect), "is not a frame ID")


def test_expectations_are_checked_like_keys(tmp_path, built_fmus):
    """An unknown event kind or metric is exit 2 at load with a did-you-mean and the line; null
    removes an inherited bound."""
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"base: {TABLE1}\nexpect:\n  events: {{watchdgo: {{max: 1}}}}\n")
    r = run_cli_here("run", bad, "-o", tmp_path / "bad.mcap")
    assert r.returncode == 2 and f"{bad}:3" in r.stderr and "did you mean 'watchdog'?" in r.stderr, r.stderr
    assert not (tmp_path / "bad.mcap").exists()
    r = run_cli_here("run", TABLE1, "-o", tmp_path / "m.mcap", "--set", "expect.max_torqe={max: 1}")
    assert r.returncode == 2 and "did you mean 'max_torque'?" in r.stderr, r.stderr
    # a base's bound taken away by null: in a file, and by --set
    strict = tmp_path / "strict.yaml"
    strict.write_text(f"base: {TABLE1}\nexpect: {{max_torque: {{max: 1.0}}}}\n")
    loose = tmp_path / "loose.yaml"
    loose.write_text("base: strict.yaml\nexpect: {max_torque: null}\n")
    assert run_cli_here("run", strict, "-o", tmp_path / "s.mcap").returncode == 1
    r = run_cli_here("run", loose, "-o", tmp_path / "l.mcap", "--json")
    assert r.returncode == 0 and "max_torque" not in {c["name"] for c in json.loads(r.stdout)["checks"]}
    assert run_cli_here("run", strict, "-o", tmp_path / "s2.mcap", "--set", "expect.max_torque=null").returncode == 0


def forge_shifted_joint_states(src: Path, dst: Path, shift: float = 0.05) -> None:
    """The issue's forgery: every /plant/joint_state q shifted, everything else as it was, written
    again with valid CRCs by the mcap library's own writer."""
    from mcap.reader import make_reader

    with open(src, "rb") as f_in, open(dst, "wb") as f_out:
        reader = make_reader(f_in)
        w = Writer(f_out, enable_data_crcs=True)
        w.start(profile="", library="forger")
        ids: dict = {}
        summary = reader.get_summary()
        for schema in summary.schemas.values():
            ids[("s", schema.id)] = w.register_schema(schema.name, schema.encoding, schema.data)
        for ch in summary.channels.values():
            ids[("c", ch.id)] = w.register_channel(ch.topic, ch.message_encoding, ids[("s", ch.schema_id)])
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            data = message.data
            if channel.topic == "/plant/joint_state":
                m = json.loads(data)
                m["q"] = [x + shift for x in m["q"]]
                data = json.dumps(m).encode()
            w.add_message(ids[("c", channel.id)], message.log_time, data, message.publish_time)
        for meta in reader.iter_metadata():
            w.add_metadata(meta.name, dict(meta.metadata))
        w.finish()


def test_a_log_with_one_topic_rewritten_fails_verification(table1_log, tmp_path):
    """Valid CRCs prove nothing about who wrote a log: the judged figures (/targets) are checked
    against the raw stream they come from (/plant/joint_state)."""
    forged = tmp_path / "forged.mcap"
    forge_shifted_joint_states(table1_log, forged)
    r = verify(forged, "--json")
    assert r.returncode == 1, r.stdout
    (check,) = [c for c in json.loads(r.stdout)["checks"] if c["name"] == "targets agree with the joint states"]
    assert not check["ok"] and "in /targets" in check["value"]
    r = verify(table1_log, "--json")
    assert r.returncode == 0


def test_a_signed_log_is_checked_by_its_key_and_a_forgery_fails_both_ways(tmp_path, built_fmus):
    """run --sign KEY, verify --key KEY.pub: valid; another key, an unsigned log and the
    shifted-joint-states forgery of the signed log fail (the forgery on its digest and on its
    targets); keygen never overwrites a key."""
    keys = tmp_path / "keys"
    r = run_cli("keygen", keys / "me")
    assert r.returncode == 0 and (keys / "me.pub").is_file(), r.stderr
    assert (keys / "me").stat().st_mode & 0o077 == 0  # the private key: readable by its owner only
    assert run_cli("keygen", keys / "me").returncode == 2
    assert run_cli("keygen", keys / "other").returncode == 0
    log = tmp_path / "signed.mcap"
    assert run_cli("run", TABLE1, "-o", log, "--sign", keys / "me").returncode == 0

    def signature(*args) -> dict:
        r = verify(*args, "--json")
        return next(c for c in json.loads(r.stdout)["checks"] if c["name"] == "signature") | {"rc": r.returncode}

    ok = signature(log, "--key", keys / "me.pub")
    assert ok["ok"] and ok["value"].startswith("valid, by key") and ok["rc"] == 0
    other = signature(log, "--key", keys / "other.pub")
    assert not other["ok"] and "not by" in other["value"] and other["rc"] == 1
    forged = tmp_path / "forged.mcap"
    forge_shifted_joint_states(log, forged)
    r = verify(forged, "--key", keys / "me.pub", "--json")
    failed = {c["name"]: c["value"] for c in json.loads(r.stdout)["checks"] if not c["ok"]}
    # (the library's writer puts its chunk after the metadata: the records added after the signature)
    assert r.returncode == 1 and "records were added after it" in failed["signature"]
    assert "targets agree with the joint states" in failed
    plain = tmp_path / "plain.mcap"
    assert run_cli("run", TABLE1, "-o", plain).returncode == 0
    assert signature(plain, "--key", keys / "me.pub")["value"] == "the log is not signed"
    r = run_cli("run", TABLE1, "-o", tmp_path / "x.mcap", "--sign", keys / "me.pub")
    assert r.returncode == 2 and "not a private key" in r.stderr


def test_tracking_figures_rewritten_in_the_final_record_fail_verification(tmp_path, built_fmus):
    """The tracking figures of a trajectory run are recomputed from the joint states."""
    from mcap.reader import make_reader

    log = tmp_path / "w.mcap"
    assert (
        run_cli(
            "run",
            ROOT / "scenarios" / "wen1990" / "base.yaml",
            "-o",
            log,
            "--set",
            "duration=0.5",
            "--set",
            "expect={}",
        ).returncode
        == 0
    )
    r = verify(log, "--json")
    assert r.returncode == 0, r.stdout
    forged = tmp_path / "forged.mcap"
    with open(log, "rb") as f_in, open(forged, "wb") as f_out:
        reader = make_reader(f_in)
        w = Writer(f_out, enable_data_crcs=True)
        w.start()
        summary = reader.get_summary()
        sid = {s.id: w.register_schema(s.name, s.encoding, s.data) for s in summary.schemas.values()}
        cid = {
            c.id: w.register_channel(c.topic, c.message_encoding, sid[c.schema_id]) for c in summary.channels.values()
        }
        for _, channel, message in reader.iter_messages(log_time_order=False):
            w.add_message(cid[channel.id], message.log_time, message.data, message.publish_time)
        for meta in reader.iter_metadata():
            data = dict(meta.metadata)
            if meta.name == "testbench":
                metrics = json.loads(data["metrics"])
                metrics["tracking"]["max_tracking_error"] = [x / 10 for x in metrics["tracking"]["max_tracking_error"]]
                data["metrics"] = json.dumps(metrics)
            w.add_metadata(meta.name, data)
        w.finish()
    r = verify(forged, "--json")
    (check,) = [
        c for c in json.loads(r.stdout)["checks"] if c["name"] == "tracking figures agree with the joint states"
    ]
    assert r.returncode == 1 and not check["ok"] and "max_tracking_error" in check["value"]
