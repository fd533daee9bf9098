"""FMUs that crash, hang or flood their log (tests/data/fmus/hostile, built from source): with
``--isolate`` a failed run with the reason and a complete log; without, a one-line last word and
a log that ``verify --partial`` reads; in a rehearsal, a dead node fails the verdict."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import log_file, run_cli, run_cli_here, start_cli
from test_log import read_log as _read_log

from testbench import fmubuild, scenario
from testbench.can import lsbus
from testbench.components.fmu import FMUComponent
from testbench.components.fmu.events import read_bus_terminals
from testbench.components.isolated import IsolatedFMU
from testbench.errors import RunFailed
from testbench.execution import run


def read_log(path):
    """(messages by topic, the final testbench record)"""
    _, metadata, messages, _ = _read_log(path)
    return messages, metadata["testbench"]


MODES = {"segfault": 1, "abort": 2, "stack_overflow": 3, "exit": 4, "hang": 5, "flood": 6, "error": 7}


def hostile_scenario(
    tmp_path: Path, fmu: Path, mode: int, at: float = 0.5, duration: float = 2.0, extra: str = ""
) -> Path:
    path = tmp_path / f"hostile_{mode}.yaml"
    path.write_text(f"""name: hostile
dt: 0.002
duration: {duration}
plant:
  model: arm1dof
  params: {{mass: 10.0, length: 1.0, gravity: 0.0}}
controller:
  fmu: {fmu}
  params: {{mode: {mode}, at: {at}}}
targets:
  - {{t: {duration / 2}, q: [0.5]}}
  - {{t: {duration}, q: [0.5]}}
{extra}""")
    return path


def leftover_extractions(tmp: Path) -> list[str]:
    return [p.name for p in tmp.iterdir() if p.name.startswith("testbench-fmu-")]


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize(
    "kind, reason",
    [
        ("segfault", "killed by SIGSEGV"),
        ("abort", "killed by SIGABRT"),
        ("stack_overflow", "killed by SIGSEGV"),
        ("exit", "exited with code 3"),
        ("hang", "did not return within 1 s"),
    ],
)
def test_an_isolated_fmu_that_dies_or_hangs_is_a_failed_run_with_a_complete_log(
    hostile_fmus, tmp_path, fmi, kind, reason, monkeypatch
):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    path = hostile_scenario(tmp_path, hostile_fmus[fmi], MODES[kind])
    log = tmp_path / "run.mcap"
    # the run in this process (the FMU's child process is the boundary under test), its temporary
    # folder and its child's where the test looks
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    monkeypatch.setenv("TMPDIR", str(tmp))
    r = run_cli_here("run", path, "--isolate", "--step-timeout", "1", "-o", log)
    assert r.returncode == 1, r.stderr
    assert reason in r.stderr and "step 250" in r.stderr and f"fmi{fmi}DoStep" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    msgs, meta = read_log(log)  # complete, every CRC checked
    assert meta["status"] == "failed" and reason in meta["reason"] and meta["complete"] == "true"
    assert len(msgs["/plant/joint_state"]) == 251  # the initial state and the 250 steps before the crash
    assert "failure" in [m["kind"] for _, m in msgs["/events"]]
    assert leftover_extractions(tmp) == []  # the parent removed the extraction, whatever the child did


def test_an_isolated_fmu_error_status_keeps_the_fmus_own_message(hostile_fmus, tmp_path):
    path = hostile_scenario(tmp_path, hostile_fmus[3], MODES["error"])
    r = run_cli_here("run", path, "--isolate", "-o", tmp_path / "e.mcap")
    assert r.returncode == 1
    assert "fmi3DoStep at t=0.5 s returned error (hostile: failing on purpose at t=0.5)" in r.stderr


def test_isolation_gives_the_same_run_bit_for_bit(hostile_fmus, tmp_path):
    path = hostile_scenario(tmp_path, hostile_fmus[3], 0)
    plain = run(scenario.load(path), tmp_path / "plain.mcap")
    isolated = run(scenario.load(path, ["controller.isolate=true"]), tmp_path / "isolated.mcap")
    assert plain.passed and isolated.passed
    a, _ = read_log(tmp_path / "plain.mcap")
    b, meta = read_log(tmp_path / "isolated.mcap")
    for topic in ("/plant/joint_state", "/controller/io", "/can/frames"):
        assert a[topic] == b[topic], topic
    components = json.loads(meta["components"])
    assert [c.get("isolated") for c in components if c["name"] == "controller"] == [True]


def test_step_timeout_needs_isolate(hostile_fmus, tmp_path):
    r = run_cli_here(
        "run", hostile_scenario(tmp_path, hostile_fmus[3], 0), "--step-timeout", "1", "-o", tmp_path / "x.mcap"
    )
    assert r.returncode == 2 and "--step-timeout: only with --isolate" in r.stderr


@pytest.mark.parametrize("isolate", [False, True])
def test_an_fmu_flooding_its_log_is_capped_and_counted(hostile_fmus, tmp_path, isolate):
    path = hostile_scenario(tmp_path, hostile_fmus[3], MODES["flood"], at=1.0)
    log = tmp_path / "flood.mcap"
    r = run_cli_here("run", path, "-o", log, *(["--isolate"] if isolate else []))
    assert r.returncode == 0, r.stderr  # warnings are not failures
    msgs, meta = read_log(log)
    lines = [m for _, m in msgs["/events"] if m["kind"] == "fmu_log"]
    # 200 lines a step over 500 steps: 20 a step kept, the run's cap 10,000, the rest counted
    assert len(lines) == 10_000
    assert json.loads(meta["metrics"])["fmu_log_dropped"] == 500 * 200 - 10_000
    assert "further lines are counted" in lines[19]["detail"]["note"]
    assert log.stat().st_size < 3_000_000  # unbounded: 6.7 MB (the 2,000 lines a step: 67 MB)


def test_a_crash_in_this_process_says_so_in_one_line_and_leaves_a_readable_log(hostile_fmus, tmp_path):
    """Without --isolate a segfault kills the run; what was written before is on disk (chunks of at
    most 1 s are flushed), and the process says what happened instead of nothing."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    path = hostile_scenario(tmp_path, hostile_fmus[3], MODES["segfault"], at=5.0, duration=8.0)
    log = tmp_path / "crash.mcap"
    r = run_cli("run", path, "-o", log, timeout=120, env={"TMPDIR": str(tmp)})
    assert r.returncode == -signal.SIGSEGV
    assert "testbench: killed by SIGSEGV" in r.stderr and "verify --partial" in r.stderr and "--isolate" in r.stderr
    v = run_cli_here("verify", "--partial", log, "--json")
    assert v.returncode == 1  # readable (not 2), and failed: incomplete
    checks = {c["name"]: c for c in json.loads(v.stdout)["checks"]}
    assert checks["complete"]["ok"] is False
    from testbench.check.facts import _read_partial

    assert not log.exists() and log_file(log).name.endswith(".partial")  # never a half file under its name
    part = _read_partial(log_file(log), "test")
    assert part["started"]["scenario_text"] == path.read_text()
    # the leftover extraction of the crashed run is removed by the next run
    assert leftover_extractions(tmp) != []
    ok = run_cli(
        "run",
        hostile_scenario(tmp_path, hostile_fmus[3], 0),
        "-o",
        tmp_path / "ok.mcap",
        env={"TMPDIR": str(tmp)},
        timeout=120,
    )
    assert ok.returncode == 0, ok.stderr
    assert leftover_extractions(tmp) == []


def _last_state_time(log: Path) -> float:
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    channels, last = {}, -1.0
    try:
        for rec in StreamReader(open(log, "rb"), skip_magic=False, emit_chunks=False).records:
            if isinstance(rec, Channel):
                channels[rec.id] = rec.topic
            elif isinstance(rec, Message) and channels.get(rec.channel_id) == "/plant/joint_state":
                last = max(last, rec.log_time * 1e-9)
    except Exception:  # noqa: BLE001 (the truncation point of a killed run: keep what came before it)
        pass
    return last


def test_a_crash_loses_at_most_a_second_of_the_run(hostile_fmus, tmp_path):
    path = hostile_scenario(tmp_path, hostile_fmus[3], MODES["segfault"], at=6.5, duration=8.0)
    log = tmp_path / "crash.mcap"
    run_cli("run", path, "-o", log, timeout=120)
    assert 5.5 <= _last_state_time(log_file(log)) < 6.5


def test_a_crash_before_the_first_chunk_leaves_header_and_scenario(hostile_fmus, tmp_path):
    path = hostile_scenario(tmp_path, hostile_fmus[3], MODES["segfault"], at=0.01)
    log = tmp_path / "early.mcap"
    r = run_cli("run", path, "-o", log, timeout=120)
    assert r.returncode == -signal.SIGSEGV
    from testbench.check.facts import _read_partial

    part = _read_partial(log_file(log), "test")
    assert part["started"]["scenario_text"] == path.read_text()


def test_sigkill_leaves_a_log_verify_partial_reads(tmp_path):
    """A real SIGKILL mid-run: the chunks written so far are readable, the header and scenario too."""
    from conftest import TABLE1

    log = tmp_path / "killed.mcap"
    proc = start_cli(
        "run",
        str(TABLE1),
        "--set",
        "duration=600",
        "--set",
        "controller.fmu=pd",
        "--set",
        "targets=[{t: 600, q: [0.5]}]",
        "-o",
        str(log),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not log_file(log).exists() or log_file(log).stat().st_size < 200_000):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not log.exists() and _last_state_time(log_file(log)) > 1.0
    v = run_cli_here("verify", "--partial", log)  # (finds what the killed run left beside the name)
    assert v.returncode == 1 and "no final record" in v.stdout
    v = run_cli_here("verify", log)
    assert v.returncode == 2 and "a run killed while writing it left" in v.stderr
    # the next run of that name finishes its log in place and removes what the killed one left
    assert run_cli_here("run", TABLE1, "-o", log).returncode == 0
    assert log.exists() and list(tmp_path.glob("killed.mcap.*.partial")) == []


def test_a_rehearsal_whose_node_crashes_fails_naming_the_signal(hostile_fmus, tmp_path):
    from test_hil import WATCHDOG_PERIODS

    path = hostile_scenario(
        tmp_path,
        hostile_fmus[3],
        MODES["segfault"],
        at=0.4,
        duration=1.5,
        extra=f"can: {{watchdog: {{periods: {WATCHDOG_PERIODS}}}}}\n",
    )
    log = tmp_path / "r.mcap"
    r = run_cli("rehearse", path, "-o", log, timeout=120)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "the controller node killed by SIGSEGV" in r.stdout + r.stderr
    msgs, meta = read_log(log)
    died = [m for _, m in msgs["/events"] if m["kind"] == "node_died"]
    assert died and died[0]["detail"]["how"] == "killed by SIGSEGV"
    assert meta["status"] == "failed"


def _alive(pid: int) -> bool:
    try:
        return "State:\tZ" not in Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False


def _sleepers(since: float) -> list[int]:
    """Processes started since `since` (time.time()) by the hostile FMU's mode 9: a fork of a
    testbench process, so their command line is testbench's."""
    import os

    out = []
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            cmd = Path(f"/proc/{name}/cmdline").read_bytes()
            started = Path(f"/proc/{name}").stat().st_mtime
        except OSError:
            continue
        if b"hostile_9" in cmd and started >= since - 1 and _alive(int(name)):
            out.append(int(name))
    return out


@pytest.mark.parametrize("how", ["in process", "isolated", "sweep"])
def test_an_fmus_forked_child_ends_with_the_run_and_never_holds_its_pipes(hostile_fmus, tmp_path, how):
    """Mode 9 forks a child that sleeps 120 s: the command returns at once all the same (its
    pipes are not held) and leaves no process behind."""
    t0 = time.time()
    path = hostile_scenario(tmp_path, hostile_fmus[3], 9, at=0.1, duration=0.5)
    args = {
        "in process": ("run", path, "-o", tmp_path / "r.mcap"),
        "isolated": ("run", path, "--isolate", "-o", tmp_path / "r.mcap"),
        "sweep": ("sweep", path, "-o", tmp_path / "sweep", "--workers", "1"),
    }[how]
    if how == "in process":  # the FMU does fork: a run through the API, in this process, keeps its child
        import os
        import signal

        from testbench import processes, scenario
        from testbench.execution import run

        before = set(processes.children_of(os.getpid()))
        run(scenario.load(path), None)
        forked = set(processes.children_of(os.getpid())) - before
        assert forked
        for pid in forked:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
    r = run_cli(*args, timeout=60)  # (a held pipe would be a TimeoutExpired here)
    assert r.returncode == 0, r.stdout + r.stderr
    deadline = time.monotonic() + 10
    while _sleepers(t0) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _sleepers(t0) == []


# -- FMI 3 event mode and FMI-LS-BUS FMUs (tests/data/fmus/ls_bus_node, its hostile modes) ------
LS_BUS_NODE = Path(__file__).parent / "data" / "fmus" / "ls_bus_node"
LS_BUS_ECUS = Path(__file__).parent.parent / "scenarios" / "systems" / "ls_bus_ecus.yaml"


def ls_bus_scenario(tmp_path: Path, params: str = "{}", extra: str = "") -> Path:
    """Two LS-BUS nodes on can0: a sends id 0x1 every 300 ms (params: its own), b listens."""
    path = tmp_path / "nodes.yaml"
    path.write_text(f"""dt: 0.002
duration: 1.0
components:
  - name: a
    fmu: {LS_BUS_NODE}
    params: {params}
    can: {{CanChannel: can0}}
  - name: b
    fmu: {LS_BUS_NODE}
    params: {{tx_period: 0.0}}
    can: {{CanChannel: can0}}
{extra}""")
    return path


def test_an_isolated_ls_bus_ecu_gives_the_run_in_process_frame_for_frame(tmp_path):
    """The shipped ECU scenario (the analytic PD as an FMI-LS-BUS ECU, its frames its own Transmit
    operations): isolated, every frame, joint state, output and figure is the in-process one."""
    plain = run(scenario.load(LS_BUS_ECUS), tmp_path / "plain.mcap")
    isolated = run(scenario.load(LS_BUS_ECUS, ["components.1.isolate=true"]), tmp_path / "isolated.mcap")
    assert plain.passed and isolated.passed, isolated.status
    assert isolated.errors == plain.errors and isolated.tracking == plain.tracking
    a, _ = read_log(tmp_path / "plain.mcap")
    b, meta = read_log(tmp_path / "isolated.mcap")
    assert len(a["/can/frames"]) > 8000  # (COMMAND_1 and the arm's frames: 8.5 s of them)
    for topic in ("/can/frames", "/arm/joint_state", "/ctrl/io", "/events"):
        assert a[topic] == b[topic], topic
    summary = next(m for _, m in b["/events"] if m["kind"] == "can_summary")["detail"]["ls_bus"]["ctrl"]
    assert summary["CanChannel"]["sent"] > 4000 and summary["CanChannel"]["received"] > 4000
    assert [c.get("isolated") for c in json.loads(meta["components"]) if c["name"] == "ctrl"] == [True]


def test_isolated_event_mode_fmus_on_a_bus_and_off_it_give_the_run_in_process(tmp_path):
    """Two LS-BUS nodes (sends, receipts, confirmations, their scheduled and countdown clocks) and
    one event-mode FMU on no bus: the same logs isolated."""
    nodes = ls_bus_scenario(tmp_path)
    alone = tmp_path / "alone.yaml"
    alone.write_text(f"dt: 0.002\nduration: 1.0\nbus: none\ncomponents:\n  - name: a\n    fmu: {LS_BUS_NODE}\n")
    for path, topics in ((nodes, ("/can/frames", "/a/io", "/b/io", "/events")), (alone, ("/a/io",))):
        plain = run(scenario.load(path), tmp_path / "plain.mcap")
        isolated = run(scenario.load(path, ["components.0.isolate=true"]), tmp_path / "isolated.mcap")
        assert plain.passed and isolated.passed, isolated.status
        a, _ = read_log(tmp_path / "plain.mcap")
        b, _ = read_log(tmp_path / "isolated.mcap")
        for topic in topics:
            assert a[topic] == b[topic], (path.name, topic)
    last = b["/a/io"][-1][1]["y"]  # (the lone FMU's: rx_frames, confirms, sent, samples, bursts)
    assert [last[i] for i in (0, 3, 6, 7, 9)] == [0, 0, 3, 10, 4]


@pytest.mark.parametrize(
    "kind, reason",
    [
        (1, "FMU a's process killed by SIGSEGV in fmi3UpdateDiscreteStates at t=0.5 s (step 249)"),
        (2, "FMU a: fmi3UpdateDiscreteStates at t=0.5 s (step 249) did not return within 1 s (step_timeout)"),
        # the FMU writes to its process's line to the bench itself (in fmi3UpdateDiscreteStates; the
        # call named is the one its process is in when the bench reads it: it may have gone on)
        (10, "FMU a's process sent a message of an unknown kind ('Z') in fmi3"),
        (11, "FMU a's process sent a message over 64 MiB in fmi3"),
    ],
    ids=["segfault", "hang", "garbage", "endless message"],
)
def test_an_isolated_ls_bus_fmu_dying_hanging_or_lying_in_an_event_is_a_failed_run_naming_the_call(
    tmp_path, kind, reason, monkeypatch
):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    monkeypatch.setenv("TMPDIR", str(tmp))
    log = tmp_path / "run.mcap"
    # (its countdown clock ticks at 0.5 s: the first event from hostile_at on)
    path = ls_bus_scenario(tmp_path, f"{{hostile: {kind}, hostile_at: 0.5}}")
    r = run_cli_here("run", path, "--isolate", "--step-timeout", "1", "-o", log)
    assert r.returncode == 1, r.stderr
    assert reason in r.stderr and "at t=0.5 s (step 249)" in r.stderr and "Traceback" not in r.stderr, r.stderr
    msgs, meta = read_log(log)  # complete, every CRC checked, and marked failed
    assert meta["status"] == "failed" and reason in meta["reason"] and meta["complete"] == "true"
    assert [(f["t"], f["sender"]) for _, f in msgs["/can/frames"]] == [(pytest.approx(0.3, abs=1e-9), "a")]
    assert msgs["/a/io"][-1][0] == 496_000_000  # (every row up to the step that never ended, as in process)
    assert leftover_extractions(tmp) == []


def test_a_crash_in_process_recommends_isolate_only_while_an_fmu_ran_here_and_then_it_works(tmp_path):
    """The LS-BUS FMU's segfault in fmi3UpdateDiscreteStates kills the bench; the last word names
    --isolate, and --isolate does make it a failed run.  A bench whose every FMU is isolated and
    that dies all the same (SIGSEGV sent to it) recommends nothing it already does."""
    path = ls_bus_scenario(tmp_path, "{hostile: 1, hostile_at: 0.5}")
    r = run_cli("run", path, "-o", tmp_path / "crash.mcap", timeout=120)
    assert r.returncode == -signal.SIGSEGV
    assert "testbench: killed by SIGSEGV (an FMU crashed in this process? a, b ran here)" in r.stderr, r.stderr
    assert "--isolate makes a crashing FMU a failed run" in r.stderr
    r = run_cli("run", path, "--isolate", "-o", tmp_path / "isolated.mcap", timeout=120)
    assert r.returncode == 1 and "killed by SIGSEGV in fmi3UpdateDiscreteStates" in r.stderr, r.stderr

    log = tmp_path / "long.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "testbench", "run", str(LS_BUS_ECUS), "--isolate", "-o", str(log)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (log_file(log).exists() and log_file(log).stat().st_size > 50_000):
        time.sleep(0.05)
    proc.send_signal(signal.SIGSEGV)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGSEGV
    assert "(every FMU of this run had a process of its own: the crash is the bench's)" in err, err
    assert "--isolate" not in err and "verify --partial" in err


class AskedHost:
    """A clock host that promises nothing (no due_once_a_step): every question the FMU's events ask
    is asked of it, across the process boundary when isolated.  It records the questions, queues
    Rx operations, and refuses the tick at refuse_at (as a node refuses a malformed Tx_Data)."""

    def __init__(self, refuse_at: int | None = None) -> None:
        self.asked: list[int] = []
        self.sent: list[tuple[int, str, list]] = []
        self.queue: list[tuple[int, dict[int, bytes]]] = []
        self.refuse_at = refuse_at

    def clocks_due(self, t_ns):
        self.asked.append(t_ns)
        due, self.queue = self.queue, []
        return due

    def clock_ticked(self, t_ns, clock, values):
        if t_ns == self.refuse_at:
            raise RunFailed(f"host: the tick of {clock.name} at {t_ns} ns refused")
        self.sent.append((t_ns, clock.name, [op for v in values.values() for op in lsbus.decode(v)]))


@pytest.fixture(scope="module")
def node_fmu(tmp_path_factory) -> Path:
    return fmubuild.build("ls_bus_node", 1, 3, out_dir=tmp_path_factory.mktemp("node"), models_dir=LS_BUS_NODE.parent)


def _stepped_with(component, host: AskedHost, steps: int = 143, h_ns: int = 7_000_000):
    """The node stepped with 7 ms steps (its sends and clock ticks inside the steps), a frame for
    its Rx_Data at step 50: (its last outputs, the event counts; or the error that stopped it)."""
    terminal = read_bus_terminals(component.path, component.md)["CanChannel"]
    component.events.host = host
    outputs = np.zeros(sum(p.size for p in component.outputs))
    component.bind(np.zeros(0), outputs)
    error = None
    try:
        component.initialize(0)
        for k in range(steps):
            if k == 50:
                host.queue.append(
                    (terminal.rx_clock, {terminal.rx_data: lsbus.encode([lsbus.CanTransmit(0x123, b"\5")])})
                )
            component.step(k * h_ns, h_ns)
    except RunFailed as e:
        error = str(e)
    finally:
        component.terminate()
    return outputs.tolist(), dict(component.events.ticks), error


@pytest.mark.parametrize("refuse_at", [None, 600_000_000], ids=["every question", "a tick refused"])
def test_a_host_that_promises_nothing_is_asked_every_question_across_the_boundary_as_in_process(node_fmu, refuse_at):
    here, there = AskedHost(refuse_at), AskedHost(refuse_at)
    plain = _stepped_with(FMUComponent("ecu", node_fmu), here)
    isolated = _stepped_with(IsolatedFMU("ecu", node_fmu), there)
    assert isolated == plain  # outputs, clock ticks, the error
    assert there.asked == here.asked and there.sent == here.sent
    outputs, ticks, error = plain
    sends = [t for t, _, ops in here.sent if any(isinstance(o, lsbus.CanTransmit) for o in ops)]
    if refuse_at is None:
        assert error is None and ticks["CanChannel.Tx_Clock"] == 4 and outputs[0] == 1  # (rx_frames)
        assert len(here.asked) > 143  # (each step's start, and each event inside one)
        assert sends == [300_000_000, 600_000_000, 900_000_000]
    else:  # refused at its second send: the run's reason the host's, the FMU stopped there
        assert error == "host: the tick of CanChannel.Tx_Clock at 600000000 ns refused"
        assert sends == [300_000_000] and here.asked[-1] == 600_000_000  # (the event asks first)
