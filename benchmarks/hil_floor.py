"""A scenario rehearsed beside the machine's floor (``bench_hil.py --scenario``), N runs interleaved.

Each run: first the floor, as many concurrent benchmarks/floor/cyclic.c loops as the rehearsal has
processes (the plant side and one a node), at the scenario's step, as long as the scenario, all
started together; then the rehearsal (``testbench rehearse``'s function, in this process, its node
processes its children); then the same scenario offline (``testbench run`` with the full log).
Reported per run and as min / median / max: deadline misses and p99 lateness of the rehearsal and
of the floor (its loops' median), overloaded steps, commands late, and the CPU of all the
rehearsal's processes together (this process's and its children's, from getrusage) beside the
offline ``testbench run``'s (a process of its own, with the full log), both from start to end
(each process's start-up included, as the commands cost), over the steps; then the issue's
ratios: misses / the floor's, p99 / the floor's, CPU / offline.
"""

from __future__ import annotations

import compileall
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import testbench
from testbench import scenario
from testbench.hil.groups import remote_groups
from testbench.hil.rehearse import rehearse


def _cpu_s() -> float:
    """CPU seconds of this process and of its children that ended."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def floor_together(exe: Path, period_s: float, seconds: float, loops: int) -> list[dict]:
    """``loops`` floor loops started together (each SCHED_FIFO where permitted), their JSON lines."""
    procs = [
        subprocess.Popen([str(exe), str(round(period_s * 1e6)), repr(seconds)], stdout=subprocess.PIPE, text=True)
        for _ in range(loops)
    ]
    return [json.loads(p.communicate()[0]) for p in procs]


def _spread(values: list[float]) -> dict:
    return {"min": min(values), "median": statistics.median(values), "max": max(values)}


FIGURES = (
    ("misses", ""),
    ("floor_misses", ""),
    ("late_p99_us", "us"),
    ("floor_late_p99_us", "us"),
    ("overloaded_steps", ""),
    ("commands_late", ""),
    ("cpu_us_a_step", "us"),
    ("offline_cpu_us_a_step", "us"),
)


def system_protocol(path: Path, runs: int, realtime: bool, floor_exe: Path, as_json: bool) -> int:
    # the package's bytecode written first, as pip writes an installed wheel's: where
    # PYTHONDONTWRITEBYTECODE is set (this machine's shell), each node process and the offline run
    # compiled the hundred-odd modules again, 0.4 s of CPU each, counted against the rehearsal
    # three times and against the offline run once
    compileall.compile_dir(Path(testbench.__file__).parent, quiet=1)
    loaded = scenario.load(path)
    steps = loaded.n_steps
    processes = 1 + len(remote_groups(loaded, None))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(runs):
            floor = floor_together(floor_exe, loaded.spec.dt, loaded.spec.duration, processes)
            cpu0, wall0 = _cpu_s(), time.perf_counter()
            result = rehearse(loaded, None, Path(tmp) / f"rehearsal-{i}.mcap", realtime=realtime)
            cpu_rehearsal, wall = _cpu_s() - cpu0, time.perf_counter() - wall0
            cpu0 = _cpu_s()
            offline = subprocess.run(
                [sys.executable, "-m", "testbench", "run", str(path), "-o", str(Path(tmp) / f"offline-{i}.mcap")],
                capture_output=True,
                text=True,
                check=False,  # (its verdict is reported, not raised)
            )
            cpu_offline = _cpu_s() - cpu0
            d = result.as_dict()
            row = {
                "status": d["status"],
                "steps": d["steps"],
                "misses": d["deadline_misses"],
                "late_p99_us": d["late_us"]["p99"],
                "overloaded_steps": d["frames"]["overloaded_steps"],
                "commands_late": d["frames"]["late"],
                "causes": d.get("miss_causes"),
                "floor_misses": statistics.median(f["misses"] for f in floor),
                "floor_misses_each": [f["misses"] for f in floor],
                "floor_late_p99_us": statistics.median(f["late_p99_us"] for f in floor),
                "floor_fifo": all(f["fifo"] for f in floor),
                "cpu_us_a_step": cpu_rehearsal / steps * 1e6,
                "wall_s": wall,
                "offline_cpu_us_a_step": cpu_offline / steps * 1e6,
                "offline_passed": offline.returncode == 0,
            }
            rows.append(row)
            if not as_json:
                print(
                    f"  run {i + 1}/{runs}: misses {row['misses']} (floor {row['floor_misses_each']}), p99 late "
                    f"{row['late_p99_us']:.0f} us (floor {row['floor_late_p99_us']:.0f}), overloaded "
                    f"{row['overloaded_steps']}, CPU {row['cpu_us_a_step']:.0f} us a step "
                    f"(offline {row['offline_cpu_us_a_step']:.0f}); causes {row['causes']}",
                    flush=True,
                )
    summary = {k: _spread([r[k] for r in rows]) for k, _ in FIGURES}
    med = {k: v["median"] for k, v in summary.items()}
    ratios = {
        "misses_over_floor": med["misses"] / max(1.0, med["floor_misses"]),
        "misses_pct": 100.0 * med["misses"] / steps,
        "late_p99_over_floor": med["late_p99_us"] / max(1.0, med["floor_late_p99_us"]),
        "cpu_over_offline": med["cpu_us_a_step"] / med["offline_cpu_us_a_step"],
    }
    out = {
        "scenario": str(path),
        "steps": steps,
        "dt_s": loaded.spec.dt,
        "processes": processes,
        "realtime": realtime,
        "runs": rows,
        "summary": summary,
        "ratios": ratios,
    }
    if as_json:
        print(json.dumps(out))
        return 0
    print(
        f"{runs} runs of {path.name}: {steps} steps at {loaded.spec.dt * 1e3:g} ms, {processes} processes"
        f"{' --realtime' if realtime else ''}, beside {processes} concurrent floor loops: min / median / max"
    )
    for k, unit in FIGURES:
        s = summary[k]
        print(f"  {k:<24} {s['min']:10.1f} {s['median']:10.1f} {s['max']:10.1f} {unit}")
    print(
        f"  medians: misses {ratios['misses_over_floor']:.2f}x the floor's ({ratios['misses_pct']:.2f} % of steps), "
        f"p99 lateness {ratios['late_p99_over_floor']:.2f}x the floor's, CPU {ratios['cpu_over_offline']:.2f}x offline"
    )
    sys.stdout.flush()
    return 0
