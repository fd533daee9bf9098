"""A finished run leaves nothing behind: its master, network, CAN nodes and components are freed
by the cycle collector (weak references dead after ``gc.collect()``) and no object of the C
accelerator outlives it, with the C paths and with their Python twins (``TESTBENCH_PURE_PYTHON=1``,
chosen at import, hence a child interpreter a mode).  This is what keeps a sweep worker's memory
flat over thousands of runs (benchmarks/bench_memory.py measures the RSS)."""

from __future__ import annotations

import json

import pytest
from conftest import ROOT, TABLE1, run_twin

DRIVES = ROOT / "scenarios" / "systems" / "puma560_drives.yaml"

# Runs each case through testbench.execution.run, keeping weak references to what build_master made,
# then reports which are still alive after gc.collect() and which _speedups objects remain.
PROBE = r"""
import gc, json, sys, weakref
from testbench import scenario
from testbench import execution as run_mod

refs = []
built = run_mod.build_master

def build_and_watch(loaded, *args, **kwargs):
    master, monitor, controller = built(loaded, *args, **kwargs)
    network = master.transport
    held = [master, monitor, network, *master.components]
    if network is not None:
        held += list(network.nodes.values())
    refs.extend((type(o).__qualname__, weakref.ref(o)) for o in held if o is not None)
    return master, monitor, controller

run_mod.build_master = build_and_watch
verdicts = []
for path, sets, log in json.loads(sys.argv[1]):
    result = run_mod.run(scenario.load(path, sets), log)
    verdicts.append(result.passed)
    del result
gc.collect()
print(json.dumps({
    "verdicts": verdicts,
    "watched": len(refs),
    "alive": sorted(name for name, r in refs if r() is not None),
    "speedups_alive": sorted(type(o).__name__ for o in gc.get_objects()
                             if type(o).__module__ == "testbench._speedups"),
}))
"""


@pytest.mark.parametrize("mode", ["c", "python"])
def test_a_finished_run_is_collected_whole(mode, tmp_path, built_fmus):
    cases = [
        (str(TABLE1), [], str(tmp_path / "table1.mcap")),
        (str(TABLE1), [], None),  # without a log: the frame sink instead of the logger
        (
            str(DRIVES),
            ["duration=0.2", "targets=[{t: 0.2, q: [0, 0, 0, 0, 0, 0], v: [0, 0, 0, 0, 0, 0]}]", "expect={}"],
            str(tmp_path / "drives.mcap"),
        ),
    ]
    r = run_twin(mode, "-c", PROBE, json.dumps(cases), cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["verdicts"][0] and out["verdicts"][2], out
    # the master, network, nodes, plant, FMUs and sources of each of the three runs were watched
    assert out["watched"] >= 3 * 4, out
    assert out["alive"] == [], f"still alive after the run: {out['alive']}"
    assert out["speedups_alive"] == [], f"C objects left: {out['speedups_alive']}"
