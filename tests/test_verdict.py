"""A run's verdict (testbench/check/verify.py ``evaluate``, called by ``testbench run``): its exit code
says whether it met its scenario's expectations, and an unplanned safety reaction fails it."""

from __future__ import annotations

import json
import re

from conftest import ROOT, TABLE1
from conftest import run_cli_here as run_cli  # (no process boundary under test here)

from testbench import scenario
from testbench.build import build_master
from testbench.execution import FrameSink, run

WEN = ROOT / "scenarios" / "wen1990"
SILENCE = "can.faults=[{kind: silence, node: controller, t: 2.0, until: 2.5}]"


def test_an_unplanned_watchdog_fails_the_verdict_and_is_shown_with_its_time(built_fmus, tmp_path):
    r = run_cli("run", TABLE1, "-o", tmp_path / "w.mcap", "--set", SILENCE)
    assert r.returncode == 1 and "verdict FAIL" in r.stderr and "Traceback" not in r.stderr
    out = r.stdout
    assert re.search(r"FAIL  no unplanned safety reaction +watchdog x1", out), out
    assert "verdict: FAIL" in out
    times = [line.split() for line in out.splitlines() if line.strip().endswith("watchdog: plant")]
    assert times and 2.0 < float(times[0][0]) < 2.02  # N = 5 periods of 2 ms after the silence began
    assert any("fault (silence on)" in line for line in out.splitlines())
    assert any(line.startswith("events:") and "watchdog 1" in line and "fault 2" in line for line in out.splitlines())


def test_a_planned_watchdog_is_named_under_expect_events(built_fmus, tmp_path):
    r = run_cli(
        "run",
        TABLE1,
        "-o",
        tmp_path / "w.mcap",
        "--set",
        SILENCE,
        "--set",
        "expect={events: {watchdog: {min: 1, max: 1}}, mean_q_error: {max: 0.05}}",
        "--json",
    )
    assert r.returncode == 0, r.stdout
    out = json.loads(r.stdout)
    assert out["verdict"] == "pass" and out["event_counts"]["watchdog"] == 1
    assert {c["name"] for c in out["checks"]} >= {"no unplanned safety reaction", "events: watchdog", "mean_q_error"}


def test_a_run_without_a_log_is_judged_by_the_same_checks(built_fmus, tmp_path):
    loaded = scenario.load(TABLE1)
    with_log = run(loaded, tmp_path / "t.mcap")
    without = run(loaded, None)
    assert with_log.passed and without.passed
    strip = {
        "readable, CRCs valid",
        "CRCs recorded",
        "targets agree with the joint states",
        "complete",
        "messages as recorded",
    }  # the checks of a log as a file
    assert [(c.name, c.ok, c.value) for c in with_log.checks if c.name not in strip] == [
        (c.name, c.ok, c.value) for c in without.checks
    ]
    failing = run(scenario.load(TABLE1, ["expect={mean_q_error: {max: 1.0e-6}}"]), None)
    assert not failing.passed and [c.name for c in failing.checks if not c.ok] == ["mean_q_error"]


def test_events_are_counted_in_constant_memory(built_fmus):
    result = run(scenario.load(TABLE1), None)
    assert result.event_counts["replan"] > 400
    assert sum(e["kind"] == "replan" for e in result.events) == 20  # the first 20 kept, all counted


def test_without_a_log_the_frames_are_not_kept(built_fmus):
    master, _, _ = build_master(
        scenario.load(TABLE1, ["duration=1.0", "targets=[{t: 0.5, q: [0.0]}, {t: 1.0, q: [1.0]}]"])
    )
    master.observers.append(FrameSink(master.transport))
    master.run(500)
    assert master.transport.frames == []


def test_tracking_metrics_per_joint_in_the_text_the_json_and_expect(built_fmus, tmp_path):
    args = ["run", WEN / "fig3_kp20_ki50.yaml", "-o", tmp_path / "f.mcap", "--set", "duration=0.5"]
    r = run_cli(*args, "--set", "expect={max_tracking_error: {max: [0.001, 0.001, 0.0001]}, settling_time: {max: 0.1}}")
    assert r.returncode == 1, r.stdout  # in half a second joint 1 has not settled into 0.1 mrad
    lines = r.stdout.splitlines()
    head = next(i for i, x in enumerate(lines) if x.startswith("tracking"))
    joint1 = lines[head + 1].split()
    assert "max |e| [rad]" in lines[head] and joint1[0] == "1" and joint1[4] == "never"
    assert float(joint1[1]) >= float(joint1[2]) > 0  # max |e| >= RMS e
    assert any(x.startswith("PASS  max_tracking_error") for x in lines)
    assert any(x.startswith("FAIL  settling_time") and "never settled" in x for x in lines)
    out = json.loads(run_cli(*args, "--json", "--set", "expect={rms_tracking_error: {max: 1.0}}").stdout)
    t = out["tracking"]
    assert len(t["max_tracking_error"]) == 3 and t["band"] == [1e-4] * 3
    assert all(0 < r <= m for r, m in zip(t["rms_tracking_error"], t["max_tracking_error"], strict=True))
    r = run_cli(*args, "--set", "expect={max_tracking_error: {max: [0.1, 0.1]}}")
    assert r.returncode == 1 and "(bounds for 2 joints, the run has 3)" in r.stdout


def test_expectations_that_cannot_be_checked_are_bad_input(built_fmus):
    for override, fragment in (
        ("expect={status: broken}", "status: expected one of ok, failed, interrupted"),
        ("expect={settling_time: {max: [1, x]}}", "settling_time.max: expected a finite number"),
        ("expect={mean_q_eror: {max: 1}}", "unknown metric 'mean_q_eror'"),
    ):
        r = run_cli("run", TABLE1, "--set", override)
        assert r.returncode == 2 and fragment in r.stderr and "Traceback" not in r.stderr, (override, r.stderr)


def test_compare_keeps_each_scenarios_gains_shows_tracking_and_survives_a_bad_pairing(built_fmus, tmp_path):
    short = ["--set", "duration=0.5"]
    kp10 = tmp_path / "kp10.yaml"
    kp10.write_text(f"base: {WEN / 'base.yaml'}\ncontroller: {{params: {{kp: 10.0}}}}\n")
    r = run_cli("compare", WEN / "base.yaml", kp10, "-o", tmp_path, "--json", *short, "--set", "expect={}")
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    assert [x["controller"] for x in rows] == ["pid", "pid"]  # each scenario's own controller
    kp1, kp10 = (x["max_tracking_error"] for x in rows)
    assert kp10 < 0.5 * kp1  # the gains of each file were used: Fig. 1's tenfold Kp
    # a pairing that cannot run (a 1-joint FMU on the 3-joint arm) is a row of its own; the others stay
    r = run_cli(
        "compare",
        WEN / "base.yaml",
        "-o",
        tmp_path,
        *short,
        "--set",
        "expect={}",
        "--controllers",
        "pid",
        ROOT / "build" / "fmus" / "fmi3" / "pd_1.fmu",
    )
    assert r.returncode == 1
    lines = r.stdout.splitlines()
    assert "max |e| [rad]" in lines[0] and lines[1].split()[1] == "pid" and lines[1].endswith("PASS")
    assert "ERROR:" in lines[2] and "built for 1 joint(s)" in lines[2]


def test_compare_swaps_any_fmu_of_a_system_and_checks_its_ports_before_any_run(tmp_path, capsys, built_fmus):
    from testbench import cli

    multirate = ROOT / "scenarios" / "systems" / "table1_multirate.yaml"
    short = [
        "--set",
        "duration=3.0",
        "--set",
        "targets=[{t: 1.25, q: [1.37], v: [0.35]}, {t: 3.0, q: [-1.18], v: [-0.48]}]",
    ]
    code = cli.main(
        ["compare", str(multirate), "--swap", "ctrl=hermite_pd", "-o", str(tmp_path / "ok"), *short, "--json"]
    )
    rows = json.loads(capsys.readouterr().out)
    assert code == 0
    assert [r["controller"] for r in rows] == ["own", "ctrl=hermite_pd"]
    assert all(r["status"] == "ok" for r in rows)
    assert rows[1]["mean_q_error"] > rows[0]["mean_q_error"]  # the stiff tracker, not the analytic PD
    assert (tmp_path / "ok" / "table1_multirate-ctrl-hermite_pd.mcap").is_file()
    # a swap whose ports do not fit the wiring, or a name that is no FMU component: exit 2, one
    # line, before anything runs (no log written)
    for swap, said in (
        ("ctrl=drive", "wiring: ctrl has no input 'v'"),
        ("arm=pd", "no FMU component 'arm'"),
        ("ctrl", "expected NAME=FMU"),
    ):
        code = cli.main(["compare", str(multirate), "--swap", swap, "-o", str(tmp_path / "bad"), *short])
        err = capsys.readouterr().err
        assert code == 2 and said in err and f"--swap {swap}" in err and len(err.strip().splitlines()) == 1, err
        assert not (tmp_path / "bad").exists()
    # --controllers is the shorthand's --swap controller=...; on a system it says what to use
    code = cli.main(["compare", str(multirate), "--controllers", "pd", "-o", str(tmp_path / "bad")])
    assert code == 2 and "--swap NAME=FMU" in capsys.readouterr().err
    code = cli.main(["compare", str(TABLE1), "--swap", "controller=hermite_pd", "-o", str(tmp_path / "t1"), "--json"])
    rows = json.loads(capsys.readouterr().out)
    assert [r["controller"] for r in rows] == ["own", "controller=hermite_pd"] and code == 1
    assert [r["verdict"] for r in rows] == ["pass", "fail"] and rows[1]["reason"].startswith("mean_q_error")
    # relaxed by name: how the runs ended and their safety reactions only
    code = cli.main(
        [
            "compare",
            str(TABLE1),
            "--swap",
            "controller=hermite_pd",
            "-o",
            str(tmp_path / "t1"),
            "--json",
            "--only-status-and-safety",
        ]
    )
    rows = json.loads(capsys.readouterr().out)
    assert code == 0 and [r["expectations"] for r in rows] == ["status and safety only"] * 2
    assert rows[0]["seed_mean_q_error"] == 0.0037  # the shorthand's own controller: seed 000's figures beside it


def test_compare_judges_a_planned_watchdog_as_planned_for_every_controller(tmp_path, built_fmus):
    """A scenario that plans a watchdog plans it for whichever controller runs it: compare's
    verdict is run's."""
    planned = tmp_path / "planned.yaml"
    planned.write_text(f"base: {TABLE1}\ncan: {{faults: [{{kind: silence, node: controller, t: 2.0, until: 2.5}}]}}\n")
    plan = ["--set", "expect={mean_q_error: {max: 0.01}, events: {watchdog: {min: 1, max: 1}}}"]
    r = run_cli(
        "compare", planned, "--controllers", "analytic_pd", "hermite_pd", "-o", tmp_path / "out", "--json", *plan
    )
    rows = json.loads(r.stdout)
    assert [x["verdict"] for x in rows] == ["pass", "pass"], rows
    r = run_cli(
        "run",
        planned,
        "--set",
        "controller.fmu=hermite_pd",
        "--set",
        "controller.params={}",
        "-o",
        tmp_path / "run.mcap",
        *plan,
    )
    assert r.returncode == 0  # what run says of the same pairing
    # and without the plan, the watchdog is unplanned for both, said as the reason
    r = run_cli(
        "compare",
        planned,
        "--controllers",
        "analytic_pd",
        "hermite_pd",
        "-o",
        tmp_path / "out",
        "--json",
        "--set",
        "expect={mean_q_error: {max: 0.01}}",
    )
    assert [x["reason"] for x in json.loads(r.stdout)] == [
        "no unplanned safety reaction: watchdog x1 (expected none (a planned one is named under expect: events))"
    ] * 2


def test_compare_refuses_a_log_written_twice_and_a_controller_that_names_nothing(tmp_path, capsys, built_fmus):
    """Two scenario files of one name (copies in two folders): their runs would write one log,
    the second replacing the first's in silence; bad input before any run."""
    from testbench import cli

    text = TABLE1.read_text()
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "x.yaml").write_text(text)
    out = tmp_path / "cmp"
    code = cli.main(["compare", str(tmp_path / "a" / "x.yaml"), str(tmp_path / "b" / "x.yaml"), "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "would both write" in err and "x-analytic_pd.mcap" in err, err
    assert len(err.strip().splitlines()) == 1 and not out.exists()
    # a controller that names nothing: a typo, said as --controllers before any run (with the
    # did-you-mean), not a row blaming a --set the user never typed
    for name, said in (("analytic_pdd", "did you mean 'analytic_pd'?"), ("./nothere.fmu", "FMU file not found")):
        code = cli.main(["compare", str(TABLE1), "--controllers", "analytic_pd", name, "-o", str(out)])
        err = capsys.readouterr().err
        assert code == 2 and f"--controllers {name}: " in err and said in err and "--set" not in err, err
        assert not out.exists()
