"""The C of the bench under AddressSanitizer and UndefinedBehaviorSanitizer.

    python checks/sanitize.py [--keep DIR]

A copy of the checkout is built with ``-fsanitize=address,undefined -fno-omit-frame-pointer
-fno-sanitize-recover=all -Werror``: the accelerator (testbench/_speedups/) and every FMU the
project builds (fmus/, through ``$TESTBENCH_FMU_CFLAGS``).  Under them it runs:

1. the C-versus-Python equality tests (tests/test_speedups.py, test_rows.py, test_loops.py,
   test_child.py, test_port.py, test_pacing.py, test_sync.py and test_node.py's: every C path
   against its twin, whole runs byte for byte, the frames' records and the log made by a forked
   child, the shared bus's port on real sockets, the plant side's SYNC, the controller node's
   loop in its own process);
2. a Table I run (the analytic PD over CAN) and a CAN FD system run (the PUMA drives);
3. the FMI calling-sequence checker on every FMU (testbench/check/sequences.py), the project's and
   the tests' model folders' (tests/data/fmus);
4. the analytic PDs' planners (the seed's and the moving setpoint's) timed by
   benchmarks/replan_timing.c, executables built with them.

Every other C file of the checkout (the benchmarks' loops, the tests' FMUs and model folders) is
compiled with ``-Wall -Wextra -Werror`` and the sanitizers too: no warning anywhere.

CPython is not built with the sanitizers, so the ASan runtime is preloaded (``LD_PRELOAD``) and
``PYTHONMALLOC=malloc`` gives every Python object its own allocation, so that a write past a
bytes object or a tuple the C makes is caught, not absorbed by pymalloc's pools.  Leak detection
is off: CPython frees little at exit by design; checks/refcount_loop.py watches for leaks instead.
UBSan is fatal (``-fno-sanitize-recover=all``).  Every report goes to a file as well as stderr,
so that a finding in a subprocess a test expected to fail is not lost: any report file fails the
check.  Exit 0 clean, 1 a finding or a failed step.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SANITIZE = "-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all"
IGNORE = shutil.ignore_patterns(
    ".git", ".venv", "build", "runs", "__pycache__", "*.so", "*.egg-info", ".pytest_cache", ".ruff_cache"
)


# The C files no build above compiles: each compiled alone (the tests' model folders through the
# FMU builder, as the tests build them), every warning an error.
_OTHER_C = """
import subprocess, sys
from pathlib import Path
from testbench import fmubuild
cc, flags, out = {cc!r}, {flags!r}, Path({out!r})
out.mkdir(parents=True, exist_ok=True)
headers = str(fmubuild.fmi_headers())
for src, inc in (("benchmarks/floor/cyclic.c", []), ("tests/data/damper/damper.c", [headers]),
                 ("tests/data/planner_api.c", ["fmus/analytic_pd"]),
                 ("tests/data/ramp_api.c", ["fmus/analytic_pd_ramp"])):
    cmd = [cc, *flags, "-fPIC", *("-I" + i for i in inc), "-c", src, "-o", str(out / (Path(src).stem + ".o"))]
    if subprocess.run(cmd).returncode:
        sys.exit(src + ": warnings")
models = Path("tests/data/fmus")
for folder in sorted(p for p in models.iterdir() if p.is_dir()):
    spec = fmubuild.model_spec(folder.name, models)
    for joints in spec.joints:
        for version in spec.fmi_versions:
            fmubuild.build(folder.name, joints, version, out_dir=out / "fmus", models_dir=models)
print("no warning")
"""


def runtime(cc: str, name: str) -> str:
    path = subprocess.run([cc, f"-print-file-name={name}"], capture_output=True, text=True, check=True).stdout.strip()
    if not os.path.isabs(path) or not os.path.exists(path):
        sys.exit(f"sanitize: {cc} has no {name} (install the compiler's sanitizer runtime, e.g. libasan8)")
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python checks/sanitize.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--keep", type=Path, help="work in this folder and keep it (default: a temporary one)")
    args = parser.parse_args(argv)
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or sys.exit("sanitize: no C compiler")
    work = args.keep.resolve() if args.keep else Path(tempfile.mkdtemp(prefix="testbench-sanitize-"))
    src, reports = work / "src", work / "reports"
    shutil.rmtree(src, ignore_errors=True)
    shutil.rmtree(reports, ignore_errors=True)
    shutil.copytree(ROOT, src, ignore=IGNORE)
    reports.mkdir(parents=True)

    env = dict(os.environ)
    env.update(
        CFLAGS=f"{SANITIZE} -O1 -g -Werror",
        LDFLAGS="-fsanitize=address,undefined",
        TESTBENCH_FMU_CFLAGS=f"{SANITIZE} -g -Werror",
        TESTBENCH_BUILD_DIR=str(work / "fmus"),
        PYTHONPATH=str(src),
    )
    env.pop("TESTBENCH_PURE_PYTHON", None)
    t0 = time.monotonic()

    def step(title: str, cmd: list[str], sanitized: bool = True) -> bool:
        print(f"sanitize: {title}", flush=True)
        e = dict(env)
        if sanitized:
            e.update(
                LD_PRELOAD=runtime(cc, "libasan.so"),
                PYTHONMALLOC="malloc",
                ASAN_OPTIONS=f"detect_leaks=0:halt_on_error=1:log_path={reports / 'asan'}",
                UBSAN_OPTIONS=f"halt_on_error=1:print_stacktrace=1:log_path={reports / 'ubsan'}",
            )
        r = subprocess.run(cmd, cwd=src, env=e, check=False)
        if r.returncode != 0:
            print(f"sanitize: FAILED ({r.returncode}): {title}", flush=True)
        return r.returncode == 0

    py = sys.executable

    def pytest(*files: str) -> list[str]:
        return [py, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-o", "addopts=", "-n", "2", *files]

    ok = step("build the accelerator", [py, "setup.py", "-q", "build_ext", "--inplace"], sanitized=False)
    ok = ok and step(
        "the accelerator in use is the sanitized one",
        [
            py,
            "-c",
            "import sys, testbench.speedups as s, testbench._speedups as c; "
            f"sys.exit(0 if s.active() and c.__file__.startswith({str(src)!r}) else 'not the sanitized build')",
        ],
    )
    ok = ok and step(
        "build every FMU", [py, "-c", "from testbench import fmubuild; print(len(fmubuild.build_all()), 'FMUs')"]
    )
    flags = [*SANITIZE.split(), "-g", "-Wall", "-Wextra", "-Werror"]
    ok = ok and step(
        "every other C file, -Wall -Wextra -Werror",
        [py, "-c", _OTHER_C.format(cc=cc, flags=flags, out=str(work / "objects"))],
        sanitized=False,
    )
    ok = ok and step(
        "build the planner's timing loop",
        [cc, *flags, "-Ifmus/analytic_pd", "benchmarks/replan_timing.c", "-o", str(work / "replan_timing"), "-lm"],
        sanitized=False,
    )
    ok = ok and step(
        "build the moving-setpoint planner's timing loop",
        [
            cc,
            *flags,
            "-DRAMP",
            "-Ifmus/analytic_pd_ramp",
            "benchmarks/replan_timing.c",
            "-o",
            str(work / "replan_timing_ramp"),
            "-lm",
        ],
        sanitized=False,
    )
    if ok:
        built_fmus = [p for d in ("fmus", "objects") for p in (work / d).rglob("*.fmu")]
        results = [
            step(
                "the C-versus-Python equality tests",
                pytest(
                    "tests/test_speedups.py",
                    "tests/test_rows.py",
                    "tests/test_loops.py",
                    "tests/test_child.py",
                    "tests/test_port.py",
                    "tests/test_pacing.py",
                    "tests/test_sync.py",
                    "tests/test_node.py::test_the_c_cycle_of_the_controller_node_sends_what_its_python_twin_sends",
                ),
            ),
            step(
                "a Table I run",
                [py, "-m", "testbench", "run", "scenarios/allen2011/table1.yaml", "-o", str(work / "table1.mcap")],
            ),
            step(
                "a CAN FD system run (the PUMA drives)",
                [
                    py,
                    "-m",
                    "testbench",
                    "run",
                    "scenarios/systems/puma560_drives.yaml",
                    "-o",
                    str(work / "drives.mcap"),
                ],
            ),
            step(
                "FMI 3 event mode, FMI-LS-BUS nodes and the controllers' ECU variants (Table I runs as an ECU)",
                pytest("tests/test_lsbus_node.py", "tests/test_ecubuild.py"),
            ),
            step("the planner's timing loop", [str(work / "replan_timing"), "2000"], sanitized=False),
            step(
                "the moving-setpoint planner's timing loop",
                [str(work / "replan_timing_ramp"), "2000"],
                sanitized=False,
            ),
            step(
                "the FMI calling sequences of every FMU",
                [py, "-m", "testbench.check.sequences", *sorted(map(str, built_fmus))],
            ),
        ]
        ok = all(results)
    found = sorted(reports.iterdir())
    for path in found:
        print(f"sanitize: finding in {path}:\n{path.read_text(errors='replace')}", flush=True)
    verdict = ok and not found
    print(f"sanitize: {'clean' if verdict else 'NOT clean'} ({time.monotonic() - t0:.0f} s, in {work})")
    if verdict and not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    return 0 if verdict else 1


if __name__ == "__main__":
    sys.exit(main())
