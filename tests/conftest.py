"""Session fixtures: the project's FMUs built once, and hand-made FMUs of other layouts."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
if sys.flags.dont_write_bytecode:
    # The CLI processes the suite starts import the package anew, and where PYTHONDONTWRITEBYTECODE
    # is set no import writes its bytecode: each compiled the package's hundred-odd modules again,
    # 0.4 s of CPU a process.  Written once here, as pip does for an installed wheel (a stale one
    # is redone, an up-to-date one left).
    import compileall

    for package in ("testbench", "plant"):
        compileall.compile_dir(ROOT / package, quiet=1)

from planners import planner_lib, ramp_lib  # noqa: E402, F401 (session fixtures: the planners' C as libraries)

from testbench import fmubuild  # noqa: E402 (after the bytecode above)

DATA = Path(__file__).resolve().parent / "data"

# the 1-DOF arm as a URDF (a uniform 1 m, 10 kg rod about its end: I = m L^2 / 3), for benches of a user's own
ROD_URDF = """<?xml version="1.0"?>
<robot name="rod">
  <link name="base"/>
  <link name="rod">
    <inertial>
      <origin xyz="0.5 0 0"/>
      <mass value="10.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.8333333333" iyz="0" izz="0.8333333333"/>
    </inertial>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="rod"/>
    <axis xyz="0 0 1"/>
    <limit lower="-10" upper="10" effort="1000" velocity="100"/>
  </joint>
</robot>
"""
TABLE1 = ROOT / "scenarios" / "allen2011" / "table1.yaml"
# Table I's first three targets, 3 s (a scenario's text): for the runs that need the arm on its bus
# but not the whole table
SHORT_TABLE1 = (
    f"base: {TABLE1}\nduration: 3.0\ntargets:\n  - {{t: 0.5, q: [0.0]}}\n"
    "  - {t: 1.25, q: [1.37], v: [0.35]}\n  - {t: 3.0, q: [-1.18], v: [-0.48]}\n"
)
# The PUMA drives system (six drive FMUs, a PID, a CAN FD bus of its own DBC) for 0.5 s, the arm
# held at rest, nothing expected: the --set arguments of a run that needs the system, not its targets
SHORT_DRIVES = (
    "--set",
    "duration=0.5",
    "--set",
    "targets=[{t: 0.5, q: [0, 0, 0, 0, 0, 0], v: [0, 0, 0, 0, 0, 0]}]",
    "--set",
    "expect={}",
)

# Table I as a system whose arm is ARM (an entry's rest: "fmu: arm1dof_plant", "model: arm1dof")
FMU_ARM = """
dt: 0.0005
duration: 3.0
arm: arm
bus: none
components:
  - {name: arm, ARM}
  - {name: ctrl, fmu: analytic_pd, period: 0.002}
wiring: {arm.tau: ctrl.tau, ctrl.q: arm.q, ctrl.v: arm.v, ctrl.m: arm.m}
targets:
  - {t: 1.25, q: [1.37],  v: [0.35]}
  - {t: 3.0,  q: [-1.18], v: [-0.48]}
impulses: [{t: 2.0, torque: 50.0}]
"""


@pytest.fixture(scope="session")
def built_fmus() -> Iterator[list[Path]]:
    """Every built-in controller at every joint count, FMI 2.0 and 3.0 (cached builds).  One
    pytest-xdist worker builds them; the others wait on the lock and find them built.  At the
    session's end each is the file it was: a test that rewrites a shared FMU in place, however
    briefly, changes the FMU of the other workers' runs (a replay then finds another sha256)."""
    import fcntl

    folder = fmubuild.build_dir()
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        paths = fmubuild.build_all()
    written = {p: p.stat().st_mtime_ns for p in paths}
    yield paths
    changed = [p.name for p, mtime in written.items() if p.stat().st_mtime_ns != mtime]
    assert not changed, f"a test rewrote the session's built FMUs in place: {changed} (change a copy in tmp_path)"


@pytest.fixture(scope="session")
def table1_log(tmp_path_factory, built_fmus) -> Path:
    """One Table I run as it ships (testbench run's log), shared by the tests that only read a
    log (verify, foxglove, schedule, ...): copy it before changing it."""
    log = tmp_path_factory.mktemp("table1") / "table1.mcap"
    r = run_cli_here("run", TABLE1, "-o", log)
    assert r.returncode == 0, r.stderr
    return log


def session_folder(tmp_path_factory, name: str) -> Path:
    """A folder of this test session that every pytest-xdist worker sees (the session's base
    temporary folder, above the workers' own), for what one worker makes and the others read."""
    base = tmp_path_factory.getbasetemp()
    folder = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / name
    folder.mkdir(exist_ok=True)
    return folder


# docs/CAMPAIGNS.md's sweep of seed 001's Figs. 1 and 2, as the page writes it, and Fig. 3's run as
# its file is written: the seed's experiments at full length, run once a session (below)
WEN1990_SWEEP = "testbench sweep scenarios/wen1990/fig1.yaml scenarios/wen1990/fig2.yaml -o runs/wen1990"
WEN1990_FIG3 = "testbench run scenarios/wen1990/fig3_kp20_ki50.yaml -o runs/fig3_kp20_ki50.mcap"
WEN1990_COMMANDS = {"sweep": WEN1990_SWEEP, "fig3": WEN1990_FIG3}


# The commands run one after the other in a process of their own, their results written whole
# when the last ends (result.json: {name: returncode, stdout, stderr})
_RUN_AND_SAY = """
import json, os, shlex, subprocess, sys
folder, commands = sys.argv[1], json.loads(sys.argv[2])
results = {}
for name, cmd in commands.items():
    argv = [sys.executable, "-m", "testbench", *shlex.split(cmd)[1:]]
    r = subprocess.run(argv, capture_output=True, text=True, cwd=folder)
    results[name] = {"returncode": r.returncode, "stdout": r.stdout, "stderr": r.stderr}
with open(os.path.join(folder, "result.json.part"), "w") as f:
    json.dump(results, f)
os.replace(os.path.join(folder, "result.json.part"), os.path.join(folder, "result.json"))
"""


def _start_wen1990_runs(tmp_path_factory) -> subprocess.Popen | None:
    """WEN1990_COMMANDS started in the background in the session's shared folder, unless a worker
    started them already: the process, or None."""
    import fcntl
    import json

    folder = session_folder(tmp_path_factory, "wen1990_sweep")
    with open(folder / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if (folder / "started").exists():
            return None
        for name in ("scenarios", "build"):  # (the command's relative paths, as in the docs' scratch folders)
            (folder / name).symlink_to(ROOT / name)
        (folder / "started").write_text(str(os.getpid()))
        # (niced: it takes the CPU the tests leave, and a real-time test beside it keeps its own)
        return subprocess.Popen(
            [sys.executable, "-c", _RUN_AND_SAY, str(folder), json.dumps(WEN1990_COMMANDS)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            preexec_fn=lambda: os.nice(10),  # noqa: PLW1509 (the child runs no thread yet)
        )


@pytest.fixture(scope="session", autouse=True)
def _wen1990_sweep_started_early(request, tmp_path_factory):
    """The sweep the tests marked wen1990_sweep read, started at a worker's first test (after the
    FMUs are built), so that it runs beside the other tests instead of holding up the first
    test that needs it.  The worker that started it waits for it at its end."""
    if not any(item.get_closest_marker("wen1990_sweep") for item in request.session.items):
        yield
        return
    request.getfixturevalue("built_fmus")
    proc = _start_wen1990_runs(tmp_path_factory)
    yield
    if proc is not None:
        try:
            proc.wait(timeout=900)
        finally:
            if proc.poll() is None:
                proc.kill()


def _wen1990_result(tmp_path_factory, name: str) -> tuple[subprocess.CompletedProcess, Path]:
    """WEN1990_COMMANDS[name]'s result, once they have run (started here if no worker started
    them), and the path its last argument names in the shared folder."""
    import json
    import shlex
    import time

    folder = session_folder(tmp_path_factory, "wen1990_sweep")
    proc = _start_wen1990_runs(tmp_path_factory)
    result = folder / "result.json"
    deadline = time.monotonic() + 900
    while not result.exists():
        if proc is not None and proc.poll() is not None and not result.exists():
            pytest.fail(f"the wen1990 runs' runner ended ({proc.returncode}) without their results")
        assert time.monotonic() < deadline, f"no result of {list(WEN1990_COMMANDS.values())} in 900 s"
        time.sleep(0.2)
    done = json.loads(result.read_text())[name]
    argv = shlex.split(WEN1990_COMMANDS[name])
    return subprocess.CompletedProcess(argv, done["returncode"], done["stdout"], done["stderr"]), folder / argv[-1]


@pytest.fixture(scope="session")
def wen1990_sweep(tmp_path_factory, built_fmus) -> tuple[subprocess.CompletedProcess, Path]:
    """WEN1990_SWEEP run once a session, at full length (8 runs of 200,000 steps, each judged by
    its own expectations; about a minute here), in a real process and its worker pool: its
    result, and the folder of its runs' logs and summaries.  docs/CAMPAIGNS.md's test checks
    the command's exit code, tests/test_wen1990.py reads the logs, tests/test_scenarios.py judges
    three files on its runs.  Started early by _wen1990_sweep_started_early (or here, if no test
    was marked); this waits for its result."""
    return _wen1990_result(tmp_path_factory, "sweep")


@pytest.fixture(scope="session")
def wen1990_fig3(tmp_path_factory, built_fmus) -> tuple[subprocess.CompletedProcess, Path]:
    """WEN1990_FIG3, run with WEN1990_SWEEP: its result and its log (tests/test_scenarios.py
    judges the file on it, tests/test_wen1990.py reads it)."""
    return _wen1990_result(tmp_path_factory, "fig3")


def build_damper(out: Path, defines: tuple[str, ...] = ()) -> Path:
    """tests/data/damper as an FMU in out/; defines (-D...) make misbehaving builds of it."""
    folder, suffix = fmubuild._platform_folder(2)
    lib = out / f"damper{suffix}"
    subprocess.run(
        [
            fmubuild.compiler(),
            "-shared",
            "-fPIC",
            "-O2",
            *defines,
            f"-I{fmubuild.fmi_headers()}",
            str(DATA / "damper" / "damper.c"),
            "-o",
            str(lib),
        ],
        check=True,
    )
    path = out / "damper.fmu"
    with zipfile.ZipFile(path, "w") as z:
        z.write(DATA / "damper" / "modelDescription.xml", "modelDescription.xml")
        z.write(lib, f"binaries/{folder}/damper{suffix}")
    return path


@pytest.fixture(scope="session")
def damper_fmu(tmp_path_factory) -> Path:
    """A third-party style FMI 2.0 FMU (tests/data/damper): y = -c u, variables u, y, c."""
    return build_damper(tmp_path_factory.mktemp("damper"))


# the Modelica Reference-FMUs' sources, vendored (BSD-2-Clause, its LICENSE.txt)
REFERENCE_FMUS = DATA / "third_party" / "reference_fmus"
_INTERFACE_ELEMENTS = {"me": "ModelExchange", "cs": "CoSimulation", "se": "ScheduledExecution"}


def build_reference_fmu(
    out: Path,
    model: str,
    fmi: int,
    keep: tuple[str, ...] = ("me", "cs", "se"),
    folder: Path | None = None,
    glue: Path | None = None,
) -> Path:
    """A Reference-FMUs model built as its CMake build builds it (its model.c with the shared
    src/ glue, -DFMI_VERSION, its config.h), its model description keeping only the interfaces
    in keep (``me``, ``cs``, ``se``): a Model-Exchange-only variant is the same binary under a
    description that offers Model Exchange only.  folder: a model written against the same glue
    elsewhere (tests/data/me_arm1dof), else the Reference-FMUs' model of that name; glue: a C file
    compiled instead of src/fmiXFunctions.c (tests/data/step_events, which includes it)."""
    import re

    platform_folder, suffix = fmubuild._platform_folder(fmi)
    src = REFERENCE_FMUS
    where = folder or src / model
    variant = f"{model}_fmi{fmi}" + (f"_{glue.stem}" if glue else "")
    lib = out / variant / f"{model}{suffix}"  # (one build a model, version and glue: the variants share it)
    lib.parent.mkdir(exist_ok=True)
    if not lib.exists():
        subprocess.run(
            [
                fmubuild.compiler(),
                "-shared",
                "-fPIC",
                "-O2",
                f"-DFMI_VERSION={fmi}",
                "-DDISABLE_PREFIX",
                f"-I{src / 'include'}",
                f"-I{src / 'src'}",
                f"-I{where}",
                str(where / "model.c"),
                str(glue or src / "src" / f"fmi{fmi}Functions.c"),
                str(src / "src" / "cosimulation.c"),
                "-o",
                str(lib),
                "-lm",
            ],
            check=True,
        )
    md = (where / f"FMI{fmi}.xml").read_text()
    for kind, element in _INTERFACE_ELEMENTS.items():
        if kind not in keep:  # (an element with or without children)
            md = re.sub(rf"<{element}\b[^>]*?(/>|>.*?</{element}>)", "", md, flags=re.S)
    path = out / f"{variant}_{''.join(keep)}.fmu"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", md)
        z.write(lib, f"binaries/{platform_folder}/{model}{suffix}")
    return path


@pytest.fixture(scope="session")
def reference_fmus(tmp_path_factory) -> dict[tuple[str, int, str], Path]:
    """The Reference-FMUs the tests run, by (model, FMI version, interfaces kept): BouncingBall,
    VanDerPol, Dahlquist and Stair as they are ("mecs") and Model Exchange only ("me"), FMI 2 and
    3; Clocks (FMI 3, scheduled execution: "se"); and the tests' own Model Exchange arm
    (tests/data/me_arm1dof), "me" and with step events ("me_steps").  Built once a session in a
    folder every pytest-xdist worker sees (the first under the lock builds, two compilers at once;
    the others find them built), never rebuilt under a worker reading them."""
    import fcntl
    from concurrent.futures import ThreadPoolExecutor

    out = session_folder(tmp_path_factory, "reference_fmus")
    wanted: dict[tuple[str, int, str], tuple] = {}
    for model in ("BouncingBall", "VanDerPol", "Dahlquist", "Stair"):
        for fmi in (2, 3):
            for keep in (("me", "cs"), ("me",)):
                wanted[model, fmi, "".join(keep)] = (model, fmi, keep)
    wanted["Clocks", 3, "se"] = ("Clocks", 3, ("se",))
    for fmi in (2, 3):  # the 1-DOF arm as a Model Exchange plant (written here, on the same glue)
        arm = DATA / "me_arm1dof"
        wanted["me_arm1dof", fmi, "me"] = ("me_arm1dof", fmi, ("me",), arm)
        steps = DATA / "step_events" / "step_events.c"
        wanted["me_arm1dof", fmi, "me_steps"] = ("me_arm1dof", fmi, ("me",), arm, steps)
    with open(out / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        built = out / "built.json"
        if built.is_file():
            return {k: out / name for k, name in zip(wanted, json.loads(built.read_text()), strict=True)}
        # one of each binary first, two at once (the variants of a binary share it), then the rest
        firsts: dict[tuple, tuple] = {}
        for args in wanted.values():
            firsts.setdefault((args[0], args[1], *args[3:]), args)
        with ThreadPoolExecutor(max_workers=2) as pool:
            list(pool.map(lambda a: build_reference_fmu(out, *a), firsts.values()))
        fmus = {k: build_reference_fmu(out, *args) for k, args in wanted.items()}
        built.write_text(json.dumps([p.name for p in fmus.values()]))
        return fmus


@pytest.fixture(scope="session")
def me_only_fmu(tmp_path_factory) -> Path:
    """An FMU archive that offers model exchange only."""
    path = tmp_path_factory.mktemp("me") / "me_only.fmu"
    md = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="me" guid="{00000000-0000-0000-0000-000000000001}"
    numberOfEventIndicators="0">
  <ModelExchange modelIdentifier="me"/>
  <ModelVariables>
    <ScalarVariable name="x" valueReference="0" causality="output" variability="continuous"><Real/></ScalarVariable>
  </ModelVariables>
  <ModelStructure><Outputs><Unknown index="1"/></Outputs></ModelStructure>
</fmiModelDescription>
"""
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", md)
    return path


# What a machine's load can make a real-time run count, each a safety event of its verdict: deadline
# misses, a watchdog tripped by a stall past its periods, frames a stall piled up (bus_overload).
# The rehearsals' tests hold a verdict to these counts, not the counts to a machine's speed.
LOAD_EVENTS = ("deadline_miss", "watchdog", "bus_overload")


def log_file(path) -> Path:
    """The file a run's log is in: its path once the run finished it, else the file the run is
    writing, or a killed run left, beside it (``<name>.<pid>.partial``, the newest)."""
    from testbench.log.target import partials_of

    path = Path(path)
    if path.exists():
        return path
    left = partials_of(path)
    return left[0] if left else path


def run_cli(
    *args, cwd: Path | None = None, timeout: float | None = None, env: dict | None = None, preexec_fn=None
) -> subprocess.CompletedProcess:
    """The real command line, in a subprocess (arguments may be paths; env: variables to add):
    for what needs a process boundary (signals, crashes, real time, installs, exit codes of the
    interpreter itself)."""
    return subprocess.run(
        [sys.executable, "-m", "testbench", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout,
        env={**os.environ, **env} if env else None,
        preexec_fn=preexec_fn,
    )


def run_twin(mode: str, *argv, cwd: Path = ROOT, timeout: float) -> subprocess.CompletedProcess:
    """``python *argv`` in a subprocess with the C hot paths (mode "c") or their Python twins
    alone ("python": TESTBENCH_PURE_PYTHON=1, read once at import: a process each)."""
    env = {**os.environ, "TESTBENCH_PURE_PYTHON": "1" if mode == "python" else ""}
    return subprocess.run(
        [sys.executable, *map(str, argv)], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )


def start_cli(*args, **popen) -> subprocess.Popen:
    """The real command line started, not waited for (arguments may be paths; popen: Popen's
    keywords): for a test that signals it, reads it as it runs, or runs beside it."""
    return subprocess.Popen([sys.executable, "-m", "testbench", *map(str, args)], **popen)


def signalled_twice(proc: subprocess.Popen, pause: float, timeout: float) -> tuple[str, str]:
    """SIGTERM, pause s, SIGTERM again (the second signal cuts what the first let finish); its
    stdout and stderr once it ended, which must be with 130 (interrupted)."""
    import signal

    proc.send_signal(signal.SIGTERM)
    time.sleep(pause)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=timeout)
    assert proc.returncode == 130, stdout + stderr
    return stdout, stderr


def run_cli_here(*args, cwd: Path | None = None, timeout: float | None = None) -> subprocess.CompletedProcess:
    """The same command line in this process, through testbench.cli.main (its stdout, stderr and
    exit code as run_cli gives them; argparse's exit too): for commands where no process boundary
    is under test, without an interpreter start and the imports each (a second or more here).
    timeout: accepted for run_cli's signature, not enforced (a command that hangs hangs the test)."""
    import contextlib
    import io

    from testbench import cli

    out, err = io.StringIO(), io.StringIO()
    argv = list(map(str, args))
    old = os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = cli.main(argv)
            except SystemExit as e:  # argparse: usage errors (2), --help and --version (0)
                code = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    finally:
        os.chdir(old)
    return subprocess.CompletedProcess(["testbench", *argv], code, out.getvalue(), err.getvalue())


def run_pd(log: Path, *sets: str, params: str = "{kp: 500.0, kd: 81.65}") -> subprocess.CompletedProcess:
    """``testbench run`` of Table I with the plain PD controller (its params) into log, in this
    process (run_cli_here); sets: more --set KEY=VALUE, in order."""
    more = [arg for s in sets for arg in ("--set", s)]
    return run_cli_here(
        "run", TABLE1, "-o", log, "--set", "controller.fmu=pd", "--set", f"controller.params={params}", *more
    )


@pytest.fixture(scope="session")
def hostile_fmus(tmp_path_factory) -> dict[int, Path]:
    """tests/data/fmus/hostile (a PD that crashes, hangs or floods its log as its mode parameter
    says) built from source like the built-in controllers: {FMI version: path}."""
    out = tmp_path_factory.mktemp("hostile")
    return {v: fmubuild.build("hostile", 1, v, out_dir=out, models_dir=DATA / "fmus") for v in (2, 3)}


def checkout_changes() -> set[str] | None:
    """`git status --porcelain` of the checkout, a line a path (the ignored ones, runs/ and build/
    among them, are not listed): None where this is no git checkout."""
    try:
        r = subprocess.run(["git", "status", "--porcelain"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return set(r.stdout.splitlines()) if r.returncode == 0 else None


def pytest_sessionstart(session):
    if not hasattr(session.config, "workerinput"):  # (the session's controller, not an xdist worker)
        session.config._checkout_before = checkout_changes()


def pytest_sessionfinish(session, exitstatus):
    """The suite leaves the checkout as it found it: whatever the tests and the guides' commands
    write goes under runs/ (ignored) or a temporary folder, never beside the sources.  A path that
    `git status` lists now and did not at the start fails the session, named."""
    before = getattr(session.config, "_checkout_before", None)
    if before is None:
        return
    after = checkout_changes() or set()
    made = sorted(after - before)
    if made:
        writer = session.config.get_terminal_writer()
        writer.line()
        writer.line(
            "the test session changed the checkout (a test or a guide's command wrote beside the sources, "
            "or someone edited meanwhile): " + "; ".join(made),
            red=True,
        )
        if session.exitstatus == 0:
            session.exitstatus = pytest.ExitCode.TESTS_FAILED


# Tests that run only when asked for by their marker (pyproject.toml's markers say what each is):
# pytest -m slow, pytest -m fuzz.  .ci/run runs the slow ones after the suite.
ON_REQUEST = ("slow", "fuzz")
WEN1990_FIXTURES = {"wen1990_sweep", "wen1990_fig3"}


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """A test that reads the session's wen1990 runs is marked wen1990_sweep (they start early for
    it) and slow; the tests of ON_REQUEST are deselected unless -m names their marker."""
    for item in items:
        if WEN1990_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.wen1990_sweep)
        if item.get_closest_marker("wen1990_sweep"):
            item.add_marker(pytest.mark.slow)
    asked = config.getoption("markexpr") or ""
    for marker in ON_REQUEST:
        if marker in asked:
            continue
        left = [i for i in items if i.get_closest_marker(marker)]
        if left:
            config.hook.pytest_deselected(items=left)
            items[:] = [i for i in items if not i.get_closest_marker(marker)]


def libcosim_final_q(ssp_path: Path, steps: int = 500, step_ns: int = 1_000_000) -> float:
    """The arm's q[1] after ``steps`` of libcosim (CosimExecution.from_ssp_file) over an SSP, in a
    process of its own (libcosim's logging and its library stay out of the test's)."""
    import json

    code = f"""
import json
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
log_output_level(CosimLogLevel.ERROR)
ex = CosimExecution.from_ssp_file(ssp_path={str(ssp_path)!r}, step_size={step_ns})
arm = ex.slave_index_from_instance_name("arm")
vr = next(v.reference for v in ex.slave_variables(arm) if v.name.decode() == "q[1]")
obs = CosimObserver.create_last_value()
ex.add_observer(obs)
ex.step({steps})
print(json.dumps(obs.last_real_values(arm, [vr])[0]))
"""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout.strip().splitlines()[-1])
