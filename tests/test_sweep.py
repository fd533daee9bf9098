"""testbench sweep: sweep blocks expanded deterministically, runs on a local pool of workers,
failures (failed verdicts, crashes, hangs) recorded as data, summaries, JUnit, resume."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest
from conftest import (  # (here: no process boundary under test)
    ROOT,
    TABLE1,
    build_damper,
    run_cli,
    run_cli_here,
    signalled_twice,
    start_cli,
)

from testbench.campaign import expand, run_sweep
from testbench.errors import BadInput
from testbench.log.recorded import RecordedRun

SWEEP = f"""base: {TABLE1}
name: swept
sweep:
  grid: {{controller.params.lock_steps: [10, 20]}}
  zip: {{controller.params.replan_q_tol: [1.0e-4, 2.0e-4], controller.params.replan_v_tol: [1.0e-3, 2.0e-3]}}
  random:
    n: 3
    seed: 7
    vary:
      impulses: {{choice: [[], [{{t: 2.126, torque: 5000.0}}]]}}
      plant.params.mass: {{normal: [10.0, 0.2]}}
      duration: {{uniform: [8.5, 9.0], grid: dt}}
"""


def write(tmp_path, text, name="swept.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_a_sweep_block_expands_into_the_same_runs_every_time(tmp_path):
    p = write(tmp_path, SWEEP)
    runs = expand(p)
    assert len(runs) == 2 * 2 * 3
    assert [r.id for r in runs] == [f"swept-{i:04d}" for i in range(12)]
    again = expand(p)
    assert [r.overrides for r in runs] == [r.overrides for r in again]  # same file, same runs
    assert (
        runs[0].values["controller.params.lock_steps"] == 10 and runs[-1].values["controller.params.lock_steps"] == 20
    )
    assert {r.values["controller.params.replan_q_tol"] * 10 for r in runs} == {
        r.values["controller.params.replan_v_tol"] for r in runs
    }  # zipped, not crossed
    for r in runs:  # snapped to the 2 ms grid, within the range
        d = r.values["duration"]
        assert 8.5 <= d <= 9.0 and round(d * 1e9) % 2_000_000 == 0
    masses = [r.values["plant.params.mass"] for r in runs[:3]]
    assert len(set(masses)) == 3 and masses == [r.values["plant.params.mass"] for r in runs[3:6]]  # one draw set
    assert runs[0].overrides[-1] == "sweep=null"


@pytest.mark.parametrize(
    "bad, fragment",
    [
        ("sweep: {zip: {dt: [0.001, 0.002], controller.params.lock_steps: [1]}}", "paired lists must have one length"),
        ("sweep: {grid: {controller.parms.kp: [1, 2]}}", "sweep: its first run does not load"),
        ("sweep: {random: {n: 2, vary: {dt: {uniform: [1, 2], choice: [1]}}}}", "give exactly one of uniform"),
        ("sweep: {random: {n: 2, vary: {dt: {uniform: [2, 1]}}}}", "with low <= high"),
        ("sweep: {grid: {dt: [0.002]}, zip: {dt: [0.002]}}", "dt is varied twice"),
        ("sweep: {grid: {dt: []}}", "sweep.grid.dt"),
        ("sweep: {random: {n: 0, vary: {dt: {uniform: [1, 2]}}}}", "sweep.random.n"),
    ],
)
def test_a_bad_sweep_block_is_exit_2_naming_the_key(tmp_path, bad, fragment):
    p = write(tmp_path, f"base: {TABLE1}\n{bad}\n", "bad.yaml")
    with pytest.raises(BadInput, match=fragment.replace(".", r"\.").replace("[", r"\[")):
        expand(p)
    r = run_cli_here("sweep", p, "-o", tmp_path / "out")
    assert r.returncode == 2 and fragment in r.stderr and "Traceback" not in r.stderr, r.stderr


@pytest.fixture(scope="module")
def swept(tmp_path_factory, built_fmus):
    d = tmp_path_factory.mktemp("sweep")
    p = write(d, SWEEP.replace("n: 3", "n: 2") + "expect: {mean_q_error: {max: 0.0015}, mean_v_error: {max: 0.0075}}\n")
    r = run_cli_here("sweep", p, "-o", d / "out", "--workers", "2", "--junit", d / "out" / "junit.xml", "--json")
    return p, d / "out", r


def test_a_sweep_runs_every_run_and_writes_its_summaries(swept):
    _path, out, r = swept
    assert r.returncode == 1, r.stderr  # some combinations miss the velocity aim: the exit code says so
    summary = json.loads(r.stdout)
    assert summary["runs"] == 8 and 0 < summary["passed"] < 8
    rows = list(csv.DictReader(open(out / "summary.csv")))
    assert [x["id"] for x in rows] == [f"swept-{i:04d}" for i in range(8)]
    assert {
        "controller.params.lock_steps",
        "plant.params.mass",
        "duration",
        "verdict",
        "mean_q_error",
        "target_v_error",
        "events.replan",
    } <= set(rows[0])
    assert all(x["verdict"] in ("pass", "fail") for x in rows)
    # each run's resolved scenario, in its log, is that run's
    for x in rows:
        rec = RecordedRun(out / "runs" / f"{x['id']}.mcap")
        assert rec.complete and rec.scenario["plant"]["params"]["mass"] == float(x["plant.params.mass"])
        assert rec.scenario["controller"]["params"]["lock_steps"] == int(x["controller.params.lock_steps"])
        assert rec.scenario["sweep"] is None
    failed = [x for x in rows if x["verdict"] == "fail"]
    assert all(float(x["mean_v_error"]) > 0.0075 or float(x["mean_q_error"]) > 0.0015 for x in failed)


def test_the_junit_report_has_a_testcase_a_run_and_failures_with_their_checks(swept):
    _, out, r = swept
    root = ET.parse(out / "junit.xml").getroot()
    cases = root.findall("./testsuite/testcase")
    assert len(cases) == 8 and root.get("tests") == "8"
    failures = [c for c in cases if c.find("failure") is not None]
    assert len(failures) == json.loads(r.stdout)["failed"] == int(root.get("failures"))
    assert all("mean_" in c.find("failure").get("message") for c in failures)
    assert "lock_steps=10" in cases[0].get("name")
    assert_valid_junit(out / "junit.xml")


def assert_valid_junit(path: Path) -> None:
    """Valid against junit-10.xsd, the Jenkins xUnit plugin's JUnit schema (tests/data, MIT)."""
    from lxml import etree

    schema = etree.XMLSchema(etree.parse(str(Path(__file__).parent / "data" / "junit-10.xsd")))
    doc = etree.parse(str(path))
    assert schema.validate(doc), [str(e) for e in schema.error_log][:5]


def test_a_second_sweep_resumes_what_is_done_and_reruns_what_changed(swept, tmp_path):
    path, out, first = swept
    r = run_cli_here("sweep", path, "-o", out, "--json")
    assert json.loads(r.stdout)["resumed"] == 8
    keys = (
        "id",
        "values",
        "verdict",
        "status",
        "failures",
        "mean_q_error",
        "mean_v_error",
        "target_q_error",
        "target_v_error",
        "event_counts",
    )
    again, before = json.loads(r.stdout)["rows"], json.loads(first.stdout)["rows"]
    assert [{k: x[k] for k in keys} for x in again] == [{k: x[k] for k in keys} for x in before]
    assert all(x["resume"] == "resumed" for x in again)
    # one value changed: only the runs it touches run again
    changed = write(tmp_path, path.read_text().replace("lock_steps: [10, 20]", "lock_steps: [10, 30]"))
    r = run_cli_here("sweep", changed, "-o", out, "--json")
    assert json.loads(r.stdout)["resumed"] == 4
    why = {x["resume"] for x in json.loads(r.stdout)["rows"]}
    assert why == {"resumed", "rerun: scenario changed (controller.params.lock_steps)"}


def test_crashes_and_hangs_are_recorded_and_the_sweep_goes_on(tmp_path, built_fmus):
    fmus = {}
    for name, defines in (("good", ()), ("crash", ("-DDAMPER_CRASH_AT=0.1",)), ("hang", ("-DDAMPER_HANG_AT=0.1",))):
        (tmp_path / name).mkdir()
        fmus[name] = build_damper(tmp_path / name, defines)
    text = f"""name: dampers
duration: 1.0
bus: none
controller: {{fmu: {fmus["good"]}, params: {{c: 2.0}}}}
plant: {{v0: [1.0]}}
wiring: {{controller.u: plant.v, plant.tau: controller.y}}
sweep:
  grid: {{controller.fmu: [{fmus["good"]}, {fmus["crash"]}, {fmus["hang"]}, {fmus["good"]}]}}
"""
    p = write(tmp_path, text, "dampers.yaml")
    r = run_cli(
        "sweep",
        p,
        "-o",
        tmp_path / "out",
        "--workers",
        "2",
        "--run-timeout",
        "3",  # (a good run takes a tenth of a second)
        "--json",
        "--junit",
        tmp_path / "junit.xml",
        timeout=120,
    )
    assert r.returncode == 1, r.stderr
    rows = json.loads(r.stdout)["rows"]
    assert [x["status"] for x in rows] == ["ok", "crashed", "timeout", "ok"]
    assert [x["verdict"] for x in rows] == ["pass", "fail", "fail", "pass"]
    assert "signal SIGSEGV" in rows[1]["reason"] and "--run-timeout" in rows[2]["reason"]
    # a crash and a timeout are errors (not failed verdicts), each with the time it ran
    cases = ET.parse(tmp_path / "junit.xml").getroot().findall("./testsuite/testcase")
    assert [c[0].tag for c in cases] == ["system-out", "error", "error", "system-out"]
    assert float(cases[2].get("time")) >= 3.0 and rows[2]["wall_s"] >= 3.0
    # resumed: each run keeps the wall time its log recorded
    again = json.loads(run_cli("sweep", p, "-o", tmp_path / "out", "--json", "--run-timeout", "3").stdout)["rows"]
    assert again[0]["resume"] == "resumed" and 0 < again[0]["wall_s"] < rows[0]["wall_s"] + 1


def test_a_folder_of_scenarios_is_one_sweep_and_run_ignores_the_block(tmp_path, built_fmus):
    write(
        tmp_path,
        f"base: {TABLE1}\nduration: 3.0\ntargets: [{{t: 0.5, q: [0.0]}}, {{t: 3.0, q: [1.0]}}]\n"
        "sweep: {grid: {controller.params.lock_steps: [10, 20]}}\n",
        "a.yaml",
    )
    write(tmp_path, f"base: {TABLE1}\n", "b.yaml")
    r = run_cli_here("sweep", tmp_path, "-o", tmp_path / "out", "--workers", "1")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "3 runs: 3 passed, 0 failed" in r.stdout
    assert sorted(p.name for p in (tmp_path / "out" / "runs").iterdir()) == ["a-0000.mcap", "a-0001.mcap", "b.mcap"]
    r = run_cli_here("run", tmp_path / "a.yaml", "-o", tmp_path / "a.mcap")
    assert r.returncode == 0 and RecordedRun(tmp_path / "a.mcap").scenario["controller"]["params"] == {}


def test_the_local_pool_and_a_direct_run_give_the_same_metrics(tmp_path, built_fmus):
    from testbench import scenario
    from testbench.execution import run

    p = write(tmp_path, SWEEP.replace("n: 3", "n: 1"))
    runs = expand(p)[:2]
    result = run_sweep(runs, tmp_path / "out", workers=2)
    for r, row in zip(runs, result.rows, strict=True):
        direct = run(scenario.load(r.scenario, r.overrides), None)
        assert row["mean_q_error"] == direct.errors.mean_q and row["mean_v_error"] == direct.errors.mean_v


def test_report_draws_a_sweep_folder(swept, tmp_path):
    _, out, _ = swept
    r = run_cli_here("report", out, "-o", tmp_path / "fig")
    assert r.returncode == 0, r.stderr
    assert r.stderr == "" and "PosixPath" not in r.stdout  # no warnings, paths one a line
    names = sorted(p.name for p in (tmp_path / "fig").iterdir())
    assert sorted(Path(x).name for x in r.stdout.split()) == names  # each figure's path on a line
    assert {
        "sweep_overlay.png",
        "sweep_controller.params.lock_steps.png",
        "sweep_plant.params.mass.png",
        "sweep_duration.png",
        "sweep_distribution.png",
    } <= set(names)
    assert all((tmp_path / "fig" / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for n in names)
    rows = json.loads((out / "summary.json").read_text())["rows"]
    assert all(len(x["targets"]["q_error"]) == 11 for x in rows)  # per target, for the distributions
    r = run_cli_here("report", tmp_path, "-o", tmp_path / "fig2")
    assert r.returncode == 2 and "not a sweep folder (no summary.json" in r.stderr


def test_a_2d_grid_gets_a_heatmap_and_its_lines_are_grouped(tmp_path, built_fmus):
    """Metric against one grid value: one labelled line for each value of the other; a heatmap
    over both; every axis with its unit, the FMU parameters' from their model description."""
    import warnings

    from testbench.report.sweep import SweepAxes, key_label, param_units, read_summary, report_sweep

    p = write(
        tmp_path,
        f"base: {TABLE1}\nduration: 1.3\ntargets: [{{t: 0.5, q: [0.0]}}, {{t: 1.25, q: [1.37]}}]\n"
        "sweep: {grid: {controller.params.lock_steps: [10, 40], "
        "controller.params.replan_q_tol: [1.0e-4, 1.0e-2]}}\nexpect: {}\n",
        "g2.yaml",
    )
    assert run_sweep(expand(p), tmp_path / "out", workers=2).passed
    rows = read_summary(tmp_path / "out")["rows"]
    axes = SweepAxes(rows)
    assert axes.levels == ["controller.params.lock_steps", "controller.params.replan_q_tol"] and not axes.drawn
    units = param_units(rows)
    assert key_label("controller.params.replan_q_tol", units) == "controller.params.replan_q_tol [rad]"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # (a tight_layout or offset warning is a figure that does not read)
        written = report_sweep(tmp_path / "out", tmp_path / "fig")
    names = {w.name for w in written}
    assert "sweep_heatmap_controller.params.lock_steps_controller.params.replan_q_tol.png" in names
    assert all(w.stat().st_size > 10_000 for w in written)


def test_a_monte_carlo_sweep_draws_its_distribution(tmp_path, built_fmus):
    p = write(
        tmp_path,
        f"base: {ROOT / 'scenarios' / 'allen2011' / 'impulses.yaml'}\nduration: 3.0\n"
        "targets: [{t: 0.5, q: [0.0]}, {t: 1.25, q: [1.37], v: [0.35]}, {t: 3.0, q: [-1.18], v: [-0.48]}]\n"
        "impulses: [{t: 2.0, torque: 5000.0}]\n"
        "sweep: {grid: {controller.fmu: [analytic_pd, hermite_pd, analytic_pd_ramp]}, random: {n: 12, seed: 1, "
        "vary: {impulses.0.t: {uniform: [1.252, 2.998], grid: dt}}}}\n"
        "expect: {events: {impulse: {min: 1, max: 1}}}\n",
        "mc.yaml",
    )
    r = run_cli_here("sweep", p, "-o", tmp_path / "out", "--workers", "2")
    assert r.returncode == 0, r.stdout + r.stderr
    rows = json.loads((tmp_path / "out" / "summary.json").read_text())["rows"]
    stiffness = {r["values"]["controller.fmu"]: r["mean_stiffness"] for r in rows}
    assert stiffness["hermite_pd"] == pytest.approx(1e5) and stiffness["analytic_pd_ramp"] == pytest.approx(250 / 3)
    r = run_cli_here("report", tmp_path / "out", "-o", tmp_path / "fig")
    assert r.returncode == 0 and (tmp_path / "fig" / "sweep_distribution.png").stat().st_size > 20_000
    # the runs report a stiffness: compliance against the velocity error, one point a controller
    assert (tmp_path / "fig" / "sweep_tradeoff.png").stat().st_size > 20_000


def test_a_resumed_sweep_runs_again_the_runs_whose_fmu_changed(tmp_path):
    """A run's complete log stands for it only while its FMUs are the ones it recorded (sha256):
    a controller whose C code was changed is rebuilt and its runs run again, with the new law."""
    from testbench.campaign import expand, run_sweep

    folder = tmp_path / "bench" / "my_pd"
    assert run_cli_here("new", "controller", folder).returncode == 0
    path = folder / "grid.yaml"  # (beside it: the bare name my_pd is a folder beside the scenario)
    path.write_text("base: my_pd.yaml\nsweep:\n  grid: {impulses: [[], [{t: 0.5, torque: 1.0}]]}\n")
    out = tmp_path / "out"
    first = run_sweep(expand(path), out, workers=1)
    assert first.passed and first.resumed == 0
    again = run_sweep(expand(path), out, workers=1)
    assert again.resumed == 2 and [r["mean_q_error"] for r in again.rows] == [r["mean_q_error"] for r in first.rows]
    c = folder / "my_pd" / "model.c"  # no torque at all: the arm stays where it started
    c.write_text(
        c.read_text().replace("m->r[VR_tau + i] = m->r[VR_kp + i]", "m->r[VR_tau + i] = 0.0 * m->r[VR_kp + i]")
    )
    changed = run_sweep(expand(path), out, workers=1)
    assert changed.resumed == 0 and not changed.passed
    assert all(r["mean_q_error"] > 0.1 for r in changed.rows)
    assert changed.reruns == {"rerun: FMU controller changed": ["grid-0000", "grid-0001"]}
    assert [r["resume"] for r in changed.rows] == ["rerun: FMU controller changed"] * 2


def test_a_run_that_was_interrupted_is_run_again_on_resume(tmp_path):
    """A campaign stopped by SIGTERM leaves its run in flight with a complete log marked
    interrupted: on resume that run is run, not kept as a failure for good."""
    from testbench import scenario
    from testbench.campaign import expand, run_sweep
    from testbench.execution import run
    from testbench.master import interrupt

    path = tmp_path / "grid.yaml"
    path.write_text(f"base: {TABLE1}\nsweep:\n  grid: {{impulses: [[], [{{t: 2.0, torque: 100.0}}]]}}\n")
    runs = expand(path)
    out = tmp_path / "out"
    assert run_sweep(runs, out, workers=1).passed
    log = Path(runs[1].task(out)["log"])

    def stop_midway(k: int, n: int) -> None:
        if k >= n // 2:
            interrupt("stopped by SIGTERM")

    cut = run(scenario.load(runs[1].scenario, runs[1].overrides), log, progress=stop_midway)
    assert cut.status.status == "interrupted"
    resumed = run_sweep(runs, out, workers=1)
    assert resumed.resumed == 1 and resumed.passed  # the interrupted one ran again, and passed
    assert [r["resume"] for r in resumed.rows] == ["resumed", "rerun: its log was interrupted"]


def test_a_misspelled_fmu_parameter_is_exit_2_before_any_run(tmp_path, built_fmus):
    """Every run is checked before the first one runs: its FMU parameters too."""
    p = write(
        tmp_path,
        f"base: {TABLE1}\nsweep:\n  grid: {{controller.params.lock_steps: [10, 20, 30]}}\n"
        "  zip: {controller.params.replan_q_tl: [1.0e-4]}\n",
        "typo.yaml",
    )
    r = run_cli_here("sweep", p, "-o", tmp_path / "out")
    assert r.returncode == 2, r.stdout + r.stderr
    assert r.stderr.count("error") == 1 and "Traceback" not in r.stderr
    assert "run typo-0000" in r.stderr and "controller.params.replan_q_tl" in r.stderr
    assert "did you mean 'replan_q_tol'?" in r.stderr
    assert not (tmp_path / "out" / "runs").exists()  # nothing ran


def _sweep_process(tmp_path, text: str, *args):
    import subprocess

    p = write(tmp_path, text, "signals.yaml")
    out = tmp_path / "out"
    proc = start_cli(
        "sweep",
        str(p),
        "-o",
        str(out),
        "--workers",
        "1",
        "--junit",
        str(out / "junit.xml"),
        *args,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    import time

    deadline = time.monotonic() + 120
    while not any((out / "runs").glob("*.mcap*")):  # the first run has started (its log being written)
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.02)
    return proc, out


def test_a_first_signal_lets_the_running_run_finish_and_writes_the_summaries(tmp_path, built_fmus):
    """SIGTERM: nothing more is dispatched, the run in flight finishes, the summaries and the
    JUnit file are written with the rest "not run", exit 130; report draws it; resume runs the rest."""
    import signal

    text = f"base: {TABLE1}\nsweep: {{grid: {{controller.params.lock_steps: [10, 11, 12, 13, 14]}}}}\n"
    proc, out = _sweep_process(tmp_path, text)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stdout + stderr
    assert "interrupted (stopped by SIGTERM)" in stderr and "Traceback" not in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and summary["stopped"] == "stopped by SIGTERM"
    assert summary["passed"] >= 1 and summary["not_run"] >= 1 and summary["interrupted"] == 0
    assert summary["passed"] + summary["failed"] + summary["not_run"] == 5
    verdicts = [x["verdict"] for x in csv.DictReader(open(out / "summary.csv"))]
    assert verdicts.count("not run") == summary["not_run"] and "not run" not in verdicts[: summary["passed"]]
    junit = ET.parse(out / "junit.xml").getroot()
    assert junit.get("skipped") is None and junit.get("failures") == "0"  # (junit-10.xsd: on each testsuite)
    assert sum(int(s.get("skipped")) for s in junit.findall("testsuite")) == summary["not_run"]
    assert_valid_junit(out / "junit.xml")
    r = run_cli_here("report", out, "-o", tmp_path / "fig")
    assert r.returncode == 0, r.stderr
    again = run_cli_here("sweep", tmp_path / "signals.yaml", "-o", out, "--json")
    assert again.returncode == 0, again.stdout
    assert json.loads(again.stdout)["resumed"] == summary["passed"], [
        x["resume"] for x in json.loads(again.stdout)["rows"]
    ]


def test_a_second_signal_cuts_the_running_run_with_its_log_finished(tmp_path, built_fmus):

    text = f"base: {TABLE1}\nduration: 3000.0\nsweep: {{grid: {{controller.params.lock_steps: [10, 11]}}}}\n"
    proc, out = _sweep_process(tmp_path, text)
    signalled_twice(proc, 0.3, 120)
    rows = json.loads((out / "summary.json").read_text())["rows"]
    assert [x["verdict"] for x in rows] == ["interrupted", "not run"]
    rec = RecordedRun(rows[0]["log"])
    assert rec.complete and rec.status == "interrupted"
    assert "cut short" in rec.meta["reason"]


def test_a_killed_sweep_leaves_no_worker_behind(tmp_path, built_fmus):
    """SIGKILL of the parent: its worker gets SIGTERM from the kernel, finishes the run's log as
    interrupted and exits, instead of running on as an orphan."""
    import subprocess
    import time

    text = f"base: {TABLE1}\nduration: 3000.0\n"
    proc, out = _sweep_process(tmp_path, text)
    children = subprocess.run(
        ["ps", "-o", "pid=", "--ppid", str(proc.pid)], capture_output=True, text=True
    ).stdout.split()
    assert children
    proc.kill()
    proc.wait(timeout=30)  # (not communicate: the worker holds the pipes until it has gone)

    def alive(pid: str) -> bool:
        try:
            return "State:\tZ" not in Path(f"/proc/{pid}/status").read_text()
        except FileNotFoundError:
            return False

    deadline = time.monotonic() + 30
    while any(alive(c) for c in children) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(alive(c) for c in children)
    rec = RecordedRun(out / "runs" / "signals.mcap")
    assert rec.complete and rec.status == "interrupted" and "process died" in rec.meta["reason"]


def test_a_changed_dbc_runs_again_with_the_reason(tmp_path, built_fmus):
    """The DBC is part of a run's key, as its FMUs are (and a URDF plant model's file)."""
    import shutil

    from testbench.can.network import CanConfig

    shutil.copy(CanConfig.dbc, tmp_path / "bench.dbc")
    p = write(
        tmp_path,
        f"base: {TABLE1}\nduration: 1.3\ntargets: [{{t: 0.5, q: [0.0]}}, {{t: 1.25, q: [1.37]}}]\n"
        "can: {dbc: bench.dbc}\nexpect: {}\n",
        "keyed.yaml",
    )
    assert run_sweep(expand(p), tmp_path / "out").passed
    assert run_sweep(expand(p), tmp_path / "out").resumed == 1
    with open(tmp_path / "bench.dbc", "a") as f:
        f.write('\nCM_ "a comment: the file changed";\n')
    again = run_sweep(expand(p), tmp_path / "out")
    assert again.resumed == 0 and again.rows[0]["resume"] == "rerun: DBC changed"
