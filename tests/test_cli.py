"""The command line, run as a user runs it: exit codes, the table, --json, bad input."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT, TABLE1, log_file
from conftest import run_cli_here as run_cli  # (no process boundary under test in these calls)
from test_log import read_log


def scenario_file(tmp_path, text: str, name: str = "s.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


BASE = """\
dt: 0.002
duration: 1.0
controller:
  fmu: pd
  params: {kp: 400.0, kd: 60.0}
targets:
  - {t: 0.5, q: [0.5], v: [0.0]}
  - {t: 1.0, q: [1.0], v: [0.0]}
"""


def test_table1_json_prints_the_figures(tmp_path, built_fmus):
    log = tmp_path / "t1.mcap"
    r = run_cli("run", str(TABLE1), "-o", str(log), "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["status"] == "ok" and out["steps"] == 4250
    assert len(out["targets"]) == 11 and out["targets"][0]["scored"] is False
    scored = [t["q_error"] for t in out["targets"] if t["scored"]]
    assert out["mean_q_error"] == pytest.approx(sum(scored) / len(scored))
    # (the factor is what the run took: 8.5 simulated seconds over its wall time; how fast this
    # machine is, benchmarks/bench_master.py's)
    assert out["wall_time_s"] > 0 and out["real_time_factor"] == pytest.approx(8.5 / out["wall_time_s"], rel=1e-6)
    assert out["log"] == str(log) and log.is_file()


def test_table_output_lists_every_target_and_the_means(tmp_path, built_fmus):
    r = run_cli("run", str(TABLE1), "-o", str(tmp_path / "x.mcap"), "--set", "controller.fmi=2")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].split()[:2] == ["target", "t"]
    assert [line.split()[0] for line in lines[1:12]] == [str(i) for i in range(11)]
    assert any(line.startswith("mean over 10 targets") for line in lines)
    assert "4250 steps" in r.stdout


def test_default_log_goes_to_runs(tmp_path, built_fmus):
    s = scenario_file(tmp_path, BASE, "mine.yaml")
    r = run_cli("run", str(s), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "runs" / "mine.mcap").is_file()


def test_the_default_log_is_named_after_the_scenario_and_never_replaces_another_files(tmp_path, built_fmus):
    """runs/<name:>.mcap; a rerun of the same file replaces its own log, and a second file of the
    same name (a copied scenario) is refused in one line saying how, its log left as it was."""
    a = scenario_file(tmp_path, "name: my run\n" + BASE, "a.yaml")
    b = scenario_file(tmp_path, "name: my run\n" + BASE.replace("kp: 400.0", "kp: 300.0"), "b.yaml")
    r = run_cli("run", str(a), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    log = tmp_path / "runs" / "my_run.mcap"
    first = log.read_bytes()
    r = run_cli("run", str(b), cwd=tmp_path)
    _assert_bad_input(r, "runs/my_run.mcap: holds a run of", "a.yaml, also named 'my_run'", "-o runs/my_run.mcap")
    assert log.read_bytes() == first
    assert run_cli("run", str(b), "-o", "runs/my_run.mcap", cwd=tmp_path).returncode == 0  # asked: replaced
    assert log.read_bytes() != first
    assert run_cli("run", str(b), cwd=tmp_path).returncode == 0  # now b's own log: a rerun replaces it
    (tmp_path / "runs" / "other.mcap").write_text("not a log")
    _assert_bad_input(
        run_cli("run", str(scenario_file(tmp_path, "name: other\n" + BASE, "c.yaml")), cwd=tmp_path),
        "runs/other.mcap: holds no log of this scenario",
    )
    # two files of one stem and no name: key: the name is the file's, and the refusal says so
    for folder in ("p", "q"):
        (tmp_path / folder).mkdir()
        scenario_file(tmp_path / folder, BASE, "x.yaml")
    assert run_cli("run", str(tmp_path / "p" / "x.yaml"), cwd=tmp_path).returncode == 0
    _assert_bad_input(run_cli("run", str(tmp_path / "q" / "x.yaml"), cwd=tmp_path), "named after its file")


def test_a_key_that_cannot_take_effect_is_an_error_or_a_warning(tmp_path, built_fmus):
    """gravity_compensation with a controller that has no tau_ff input once ran as without it, the
    same figures as false; now it is bad input naming the key and the controller's inputs.  Keys
    that only some other key makes act (monitor: without a trajectory, step_timeout without
    isolate, sweep: in run) are warnings naming them."""
    s = scenario_file(tmp_path, BASE + "plant: {params: {gravity: 9.81}}\ngravity_compensation: true\n")
    r = run_cli("run", str(s), "-o", str(tmp_path / "g.mcap"))
    _assert_bad_input(r, "s.yaml:10: gravity_compensation:", "no FMU has a tau_ff input", "q, v, q_target, v_target")
    assert not (tmp_path / "g.mcap").exists()
    r = run_cli("run", str(s), "-o", str(tmp_path / "p.mcap"), "--set", "controller={fmu: pid}", "--set", "expect={}")
    assert r.returncode == 0, r.stderr  # the PID reads g(q) as its tau_ff
    r = run_cli(
        "run",
        str(scenario_file(tmp_path, BASE + "monitor: {peaks: 4}\nsweep: {grid: {dt: [0.002]}}\n", "w.yaml")),
        "-o",
        str(tmp_path / "w.mcap"),
        "--set",
        "controller.step_timeout=3",
    )
    assert r.returncode == 0, r.stderr
    warned = [line for line in r.stderr.splitlines() if line.startswith("testbench: warning:")]
    assert len(warned) == 3, r.stderr
    assert "w.yaml:9: monitor: ignored" in warned[0] and "--set controller.step_timeout=3" in warned[1]
    assert "w.yaml:10: sweep: ignored by run" in warned[2]


def _assert_bad_input(r, *fragments):
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    for f in fragments:
        assert f in lines[0], lines[0]


@pytest.mark.parametrize(
    "text,fragments",
    [
        ("dt: 0.002\nduration: [1\n", ["s.yaml:3:1", "malformed YAML"]),
        (BASE + "colour: red\n", ["s.yaml:9", "colour: unknown key"]),
        (BASE.replace("dt: 0.002", "dt: soon"), ["s.yaml:1", "dt: Input should be a valid number"]),
        (BASE.replace("dt: 0.002", "dt: 0"), ["dt: Input should be greater than 0"]),
        (BASE.replace("dt: 0.002", "dt: -0.001"), ["dt: Input should be greater than 0"]),
        (BASE.replace("t: 1.0", "t: 0.4"), ["s.yaml:8", "target times must increase"]),
        (BASE.replace("q: [1.0]", "q: [1.0, 2.0]"), ["s.yaml:8", "targets[1].q", "expected 1 value(s)"]),
        (
            BASE.replace("kp: 400.0", "kq: 400.0"),
            ["s.yaml:5", "controller.params.kq", "pd_1.fmu has no parameter 'kq'"],
        ),
        (BASE.replace("fmu: pd", "fmu: pid2000"), ["controller.fmu", "unknown built-in controller 'pid2000'"]),
        (BASE + "plant: {model: arm1dof, params: {mass: -1}}\n", ["plant.params", "mass must be"]),
    ],
)
def test_bad_scenarios_exit_2_with_one_line(tmp_path, text, fragments, built_fmus):
    s = scenario_file(tmp_path, text)
    _assert_bad_input(run_cli("run", str(s), "-o", str(tmp_path / "x.mcap")), *fragments)
    assert not (tmp_path / "x.mcap").exists()


def test_missing_scenario_and_bad_set_exit_2(tmp_path):
    _assert_bad_input(run_cli("run", str(tmp_path / "none.yaml")), "scenario file not found")
    s = scenario_file(tmp_path, BASE)
    _assert_bad_input(run_cli("run", str(s), "--set", "nonsense"), "--set nonsense: expected key=value")


def test_bad_fmu_files_exit_2(tmp_path, me_only_fmu, damper_fmu):
    missing = scenario_file(tmp_path, BASE.replace("fmu: pd", "fmu: ./nope.fmu"), "a.yaml")
    _assert_bad_input(run_cli("run", str(missing)), "nope.fmu: FMU file not found")
    (tmp_path / "text.fmu").write_text("not a zip")
    not_zip = scenario_file(tmp_path, BASE.replace("fmu: pd", "fmu: text.fmu"), "b.yaml")
    _assert_bad_input(run_cli("run", str(not_zip)), "text.fmu: not an FMU: not a zip archive")
    shutil.copy(me_only_fmu, tmp_path / "me.fmu")
    me = scenario_file(tmp_path, BASE.replace("fmu: pd", "fmu: me.fmu"), "c.yaml")
    # (a Model Exchange FMU runs, integrated by the bench: tests/test_model_exchange.py; this one
    # has no binary)
    _assert_bad_input(run_cli("run", str(me)), "me.fmu: the FMU has no binary for this platform")
    # The damper's variables (u, y, c) do not match the default wiring.
    shutil.copy(damper_fmu, tmp_path / "damper.fmu")
    text = BASE.replace("fmu: pd", "fmu: damper.fmu").replace("params: {kp: 400.0, kd: 60.0}", "params: {c: 2.0}")
    mismatch = scenario_file(tmp_path, text, "d.yaml")
    _assert_bad_input(run_cli("run", str(mismatch)), "wiring", "input controller.u is not wired", "damper.fmu")


def test_third_party_fmu_runs_from_a_scenario_with_explicit_wiring(tmp_path, damper_fmu):
    shutil.copy(damper_fmu, tmp_path / "damper.fmu")
    text = """\
duration: 0.2
plant: {v0: [1.0]}
controller: {fmu: damper.fmu, params: {c: 2.0}}
wiring: {controller.u: plant.v, plant.tau: controller.y}
"""
    s = scenario_file(tmp_path, text + "bus: none\n")
    r = run_cli("run", str(s), "-o", str(tmp_path / "d.mcap"), "--json")
    assert r.returncode == 0, r.stderr
    *_, msgs, _ = read_log(tmp_path / "d.mcap")
    v_end = msgs["/plant/joint_state"][-1][1]["v"][0]
    exact = (1 - 2.0 * 0.002 / (10 / 3)) ** 100
    assert v_end == pytest.approx(exact, rel=1e-12)
    # Over the bus its output y has no signal of the bench DBC's naming: the scenario maps it.
    s = scenario_file(tmp_path, text, "bus.yaml")
    _assert_bad_input(run_cli("run", str(s)), "controller.y[1] is wired but no frame", "can.signals")
    s = scenario_file(tmp_path, text + "can: {signals: {'controller.y[1]': COMMAND_1.tau_1}}\n", "mapped.yaml")
    r = run_cli("run", str(s), "-o", str(tmp_path / "b.mcap"), "--json")
    assert r.returncode == 0, r.stderr
    *_, msgs, _ = read_log(tmp_path / "b.mcap")
    assert {m["id"] for _, m in msgs["/can/frames"]} == {0x100, 0x110}  # COMMAND_1 and SENSOR_1
    # quantized: v to 10 urad/s, tau to 1 mN m
    assert msgs["/plant/joint_state"][-1][1]["v"][0] == pytest.approx(exact, abs=2e-4)


def test_a_non_finite_run_exits_1_with_a_complete_readable_log(tmp_path, built_fmus):
    s = scenario_file(tmp_path, BASE)
    log = tmp_path / "nan.mcap"
    r = run_cli("run", str(s), "-o", str(log), "--set", "controller.params.kp=1e308", "--set", "bus=none")
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and "non-finite" in r.stderr
    _summary, meta, msgs, _ = read_log(log)
    assert meta["testbench"]["complete"] == "true"
    assert meta["testbench"]["status"] == "failed"
    assert "non-finite" in meta["testbench"]["reason"]
    assert [m["kind"] for _, m in msgs["/events"]] == ["nonfinite"]
    states = msgs["/plant/joint_state"]
    assert len(states) == int(meta["testbench"]["steps"]) + 1 < 10  # stopped at once
    assert states[-1][1]["tau"] == [None]  # inf written as null: still JSON
    assert all(None not in m["q"] for _, m in states[:-1])


def test_help_lists_the_commands():
    r = run_cli("--help")
    assert r.returncode == 0 and "run" in r.stdout and "fmus" in r.stdout
    r = run_cli("run", "--help")
    assert "--set" in r.stdout and "--json" in r.stdout and "-o" in r.stdout
    r = run_cli("frobnicate")
    assert r.returncode == 2


def test_fmus_list_and_build(tmp_path):
    r = run_cli("fmus", "list")
    assert r.returncode == 0 and {"pd", "analytic_pd"} <= {line.split()[0] for line in r.stdout.splitlines()}
    # (named models: the command's path; every model built at once is the built_fmus fixture's)
    # (one name: its six builds, every joint count in both versions, and nothing else)
    r = run_cli("fmus", "build", "pd", "-o", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.glob("fmi*/*.fmu")) == [
        f"fmi{v}/pd_{n}.fmu" for v in (2, 3) for n in (1, 3, 6)
    ]


def test_report_writes_figures_and_refuses_what_is_not_a_log(tmp_path, built_fmus):
    logs = []
    for name, overrides in (("a", []), ("b", ["--set", "impulses=[{t: 0.7, torque: 200.0}]"])):
        log = tmp_path / f"{name}.mcap"
        assert run_cli("run", str(TABLE1), "-o", str(log), *overrides).returncode == 0
        logs.append(str(log))
    out = tmp_path / "figs"
    r = run_cli("report", *logs, "-o", str(out))
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in out.iterdir())
    assert names == ["a.png", "b.png", "overlay_joint1.png"]  # the trajectory family only when asked
    assert all((out / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and (out / n).stat().st_size > 10_000 for n in names)
    vec = tmp_path / "vec"
    r = run_cli("report", logs[1], "-o", str(vec), "--format", "svg,pdf", "--family", "--joints", "1")
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in vec.iterdir()) == ["b.pdf", "b.svg", "trajectory_family.pdf", "trajectory_family.svg"]
    svg = (vec / "b.svg").read_text()
    # the legend names the impulse with its size, the title scenario, controller and bus
    assert "impulse (+200 N m, joint 1)" in svg and "allen2011-table1: analytic_pd, bus lockstep" in svg
    assert (vec / "b.pdf").read_bytes()[:5] == b"%PDF-"
    _assert_bad_input(run_cli("report", logs[0], "-o", str(vec), "--joints", "2"), "--joints 2", "joints 1..1")
    _assert_bad_input(run_cli("report", logs[0], "-o", str(vec), "--format", "gif"), "--format gif")
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    _assert_bad_input(run_cli("report", str(tmp_path / "junk.mcap"), "-o", str(out)), "junk.mcap", "not an MCAP file")
    _assert_bad_input(run_cli("report", str(tmp_path / "none.mcap"), "-o", str(out)), "log file not found")
    _assert_bad_input(run_cli("report", str(tmp_path / "none.mcap"), "-o", str(tmp_path / "new")), "not found")
    assert not (tmp_path / "new").exists()  # (no empty folder left for a log that was not there)


def test_interrupting_a_run_exits_130_with_its_log_finished_and_marked(tmp_path, built_fmus):
    import signal
    import time

    long = ROOT / "scenarios" / "wen1990" / "base.yaml"  # 10 s simulated, a few seconds of wall time
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        log = tmp_path / f"{sig.name}.mcap"
        # (SIGINT back to its default in the child: a shell's background job starts with it ignored,
        # and Python then keeps ignoring it, as any program would)
        p = subprocess.Popen(
            [sys.executable, "-m", "testbench", "run", str(long), "-o", str(log)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # noqa: PLW1509 (the child runs no thread yet)
        )
        deadline = time.monotonic() + 30
        while not (log_file(log).exists() and log_file(log).stat().st_size > 0) and time.monotonic() < deadline:
            time.sleep(0.05)  # the run has started: its log is open
        time.sleep(0.3)
        assert p.poll() is None, "the run ended before it could be interrupted"
        p.send_signal(sig)
        out, err = p.communicate(timeout=60)
        assert p.returncode == 130, (sig, out, err)
        assert "Traceback" not in err and "the log is finished and marked" in err
        _, meta, _, _ = read_log(log)
        assert meta["testbench"]["complete"] == "true" and meta["testbench"]["status"] == "interrupted"


def test_with_json_an_error_is_json_too(tmp_path):
    r = run_cli("run", tmp_path / "missing.yaml", "--json")
    assert r.returncode == 2 and "scenario file not found" in r.stderr
    out = json.loads(r.stdout)
    assert out["error"] == "error" and out["exit_code"] == 2 and "scenario file not found" in out["message"]
    r = run_cli("verify", ROOT / "README.md", "--json")
    assert r.returncode == 2 and json.loads(r.stdout)["message"].endswith(
        "not an MCAP file (it does not start with the MCAP magic bytes)"
    )


def test_a_text_file_is_not_an_mcap_file_for_any_command():
    for cmd in (["verify"], ["replay"], ["report", "-o", "/tmp"]):
        r = run_cli(cmd[0], ROOT / "README.md", *cmd[1:])
        assert r.returncode == 2 and "README.md: not an MCAP file" in r.stderr, (cmd, r.stderr)


def test_replay_with_nothing_to_compare_is_bad_input(tmp_path, built_fmus):
    log = tmp_path / "open.mcap"
    assert (
        run_cli(
            "run", TABLE1, "-o", log, "--set", "bus=none", "--set", "wiring={plant.tau: null}", "--set", "expect={}"
        ).returncode
        == 0
    )  # the arm never moves, and nothing was expected of it
    r = run_cli("replay", log)
    assert r.returncode == 2 and "wired no controller output to another component: nothing to compare" in r.stderr


def test_a_long_run_shows_a_progress_bar_on_a_terminal_only(tmp_path, built_fmus):
    import os
    import pty

    long = ROOT / "scenarios" / "wen1990" / "base.yaml"
    import fcntl
    import struct
    import termios

    master, slave = pty.openpty()  # stderr a terminal (80 columns), stdout a pipe
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    p = subprocess.Popen(
        [sys.executable, "-m", "testbench", "run", str(long), "-o", str(tmp_path / "p.mcap"), "--set", "duration=2.0"],
        stdout=subprocess.PIPE,
        stderr=slave,
        text=True,
    )
    os.close(slave)
    seen = bytearray()

    def drain():  # the terminal side, read while the run writes to it
        while True:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # EIO: the run closed its end
                return
            if not chunk:
                return
            seen.extend(chunk)

    import threading

    reader = threading.Thread(target=drain)
    reader.start()
    out, _ = p.communicate(timeout=120)
    reader.join(timeout=10)
    os.close(master)
    assert p.returncode == 0, out
    assert b"step" in seen and b"%" in seen and b"40.0k" in seen  # tqdm's bar over the 40,000 steps
    assert "step/s" not in out  # nothing of it on stdout
    r = run_cli("run", long, "-o", tmp_path / "q.mcap", "--set", "duration=2.0")  # stderr a pipe: no bar
    assert r.returncode == 0 and "step/s" not in r.stderr and "%|" not in r.stderr


def test_an_interruption_caught_inside_exec_code_still_exits_130(tmp_path):
    """The signal handlers raise testbench.errors.Interrupted, a KeyboardInterrupt subclass: CPython
    3.11 takes an exact KeyboardInterrupt that leaves exec'd code (a dataclass made at an import,
    where an early SIGTERM often lands) for an unhandled Ctrl-C even when it is caught, and a
    ``python -m`` process then ends by SIGINT (-2) whatever main returned.  (The early-SIGTERM
    test below failed so about one time in five.)"""
    package = tmp_path / "stopper"
    package.mkdir()
    (package / "__main__.py").write_text(
        "import sys\n"
        "from testbench.errors import Interrupted\n"
        "KIND = {'bare': KeyboardInterrupt, 'ours': Interrupted}[sys.argv[1]]\n"
        "def main():\n"
        "    try:\n"
        "        exec('raise KIND(\"stopped by SIGTERM\")', {'KIND': KIND})\n"
        "    except KeyboardInterrupt:\n"
        "        return 130\n"
        "    return 0\n"
        "sys.exit(main())\n"
    )
    ours = subprocess.run([sys.executable, "-m", "stopper", "ours"], cwd=tmp_path, capture_output=True, text=True)
    assert ours.returncode == 130, ours.stderr
    if sys.version_info[:2] == (3, 11):  # the trap itself, as this interpreter has it
        bare = subprocess.run([sys.executable, "-m", "stopper", "bare"], cwd=tmp_path, capture_output=True)
        assert bare.returncode == -2


def test_sigterm_from_the_first_instant_is_an_interrupted_run_not_a_silent_kill(tmp_path, built_fmus):
    """SIGTERM as soon as the command's Python code has its handler (long before the run starts)
    is exit 130 with one line, not rc 143 in silence; a log, if one was begun, stays readable."""
    import signal
    import subprocess
    import time

    for attempt in range(3):  # (three moments: at the handler, then a little later each time)
        log = tmp_path / f"early{attempt}.mcap"
        proc = subprocess.Popen(
            [sys.executable, "-m", "testbench", "run", str(TABLE1), "-o", str(log), "--set", "duration=30"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        while proc.poll() is None:  # its SIGTERM handler installed: the bit of signal 15 in SigCgt
            status = Path(f"/proc/{proc.pid}/status").read_text()
            caught = int(next(x for x in status.splitlines() if x.startswith("SigCgt:")).split()[1], 16)
            if caught & (1 << (signal.SIGTERM - 1)):
                break
        time.sleep(0.1 * attempt)
        proc.send_signal(signal.SIGTERM)
        _out, err = proc.communicate(timeout=60)
        assert proc.returncode == 130, (proc.returncode, err)
        assert "interrupted" in err and "Traceback" not in err, err
        if log.exists():
            from testbench.log.recorded import RecordedRun

            assert RecordedRun(log).status in ("interrupted", "unknown")


def test_a_log_path_that_would_do_harm_is_exit_2_before_anything_runs(tmp_path, built_fmus):
    """-o naming an input (directly, by a symlink or a hard link), a folder, a FIFO or a device;
    a FIFO given to the readers: one line, exit 2, nothing overwritten, nothing hangs."""
    import os

    scenario = tmp_path / "s.yaml"
    shutil.copy(TABLE1, scenario)
    text = scenario.read_text()
    (tmp_path / "link.yaml").symlink_to(scenario)
    os.link(scenario, tmp_path / "hard.yaml")
    base = tmp_path / "ext.yaml"
    base.write_text("base: s.yaml\nname: extended\n")
    os.mkfifo(tmp_path / "f.mcap")
    cases = [
        (scenario, "s.yaml", "that is the scenario"),
        (scenario, "link.yaml", "that is the scenario"),
        (scenario, "hard.yaml", "that is the scenario"),
        (base, "s.yaml", "a scenario it extends"),
        (scenario, ".", "a folder"),
        (scenario, "f.mcap", "a FIFO"),
        (scenario, "/dev/null", "a device"),
    ]
    for path, out, said in cases:
        r = run_cli("run", path, "-o", tmp_path / out if not out.startswith("/") else out)
        assert r.returncode == 2 and said in r.stderr and len(r.stderr.strip().splitlines()) == 1, (out, r.stderr)
    assert scenario.read_text() == text  # nothing overwritten
    fmu = ROOT / "build" / "fmus" / "fmi3" / "analytic_pd_1.fmu"
    copy = tmp_path / "ctrl.fmu"
    shutil.copy(fmu, copy)
    r = run_cli("run", scenario, "--set", f"controller.fmu={copy}", "-o", copy)
    assert r.returncode == 2 and "that is the FMU of controller" in r.stderr, r.stderr
    log = tmp_path / "ok.mcap"
    assert run_cli("run", scenario, "-o", log).returncode == 0
    for out, said in ((tmp_path / "f.mcap", "a FIFO"), (log, "that is the log")):  # export's -o too
        r = run_cli("export", log, "--format", "csv", "-o", out)
        assert r.returncode == 2 and said in r.stderr, r.stderr
    for args in (
        ("verify", tmp_path / "f.mcap"),
        ("verify", tmp_path / "f.mcap", "--partial"),
        ("report", tmp_path / "f.mcap", "-o", tmp_path / "fig"),
    ):
        r = run_cli(*args)
        assert r.returncode == 2 and "a FIFO" in r.stderr, (args, r.stderr)


SECONDS_OPTIONS = [
    ("hil", "--duration"),
    ("hil", "--startup-timeout"),
    ("rehearse", "--duration"),
    ("rehearse", "--startup-timeout"),
    ("node", "--duration"),
    ("node", "--period"),
    ("sweep", "--run-timeout"),
    ("run", "--step-timeout"),
]


@pytest.mark.parametrize("command,option", SECONDS_OPTIONS)
def test_an_option_in_seconds_takes_a_finite_number_above_0_or_is_bad_input(command, option, capsys):
    """nan once ran a rehearsal into a traceback and a node forever; -1 ended a node at once "ok"."""
    from testbench.cli.parser import make_parser

    parser = make_parser()
    given = [command, "s.yaml", *(["--bus", "udp:127.0.0.1:9"] if command in ("hil", "node") else [])]
    for bad in ("nan", "inf", "-1", "0", "soon"):
        with pytest.raises(SystemExit) as e:
            parser.parse_args([*given, option, bad])
        assert e.value.code == 2
        said = capsys.readouterr().err
        assert f"argument {option}: expected seconds > 0, got '{bad}'" in said, said
    args = parser.parse_args([*given, option, "2.5"])
    assert getattr(args, option[2:].replace("-", "_")) == 2.5


def test_a_reader_that_ends_the_pipe_ends_the_command_without_a_traceback(table1_log):
    """testbench verify LOG | head: stdout closed before the command writes ends it as SIGPIPE
    would (exit 141), without a Python traceback on stderr."""
    p = subprocess.Popen(
        [sys.executable, "-m", "testbench", "verify", str(table1_log)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert p.stdout is not None and p.stderr is not None
    p.stdout.close()  # (before the interpreter has even started: the first write meets a closed pipe)
    err = p.stderr.read().decode()
    assert p.wait(120) == 141, err
    assert "Traceback" not in err and "BrokenPipe" not in err, err
