"""Every shipped scenario states what it expects, and meets it: its run's verdict passes.

A scenario under scenarios/ is what a user copies and what the README points at: a run that went
wrong must never look like one that went right, so each carries an ``expect:`` block stating what
its seed or its physics says, and ``testbench run`` judges it (docs/decisions/0009-verdicts.md)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from conftest import ROOT, WEN1990_SWEEP

from testbench import scenario
from testbench.campaign import expand, run_sweep
from testbench.check.verify import verify
from testbench.execution import run
from testbench.log.recorded import RecordedRun

SCENARIOS = sorted((ROOT / "scenarios").rglob("*.yaml"))


def test_there_are_shipped_scenarios():
    assert len(SCENARIOS) >= 11


# A Monte-Carlo file's draws stand for it here by a sample: MONTE_CARLO_RUNS runs after its first
# DOCS_DRAWS and as many from its middle (its first controller's and a later one's).  docs/CAMPAIGNS.md's
# command, as tests/test_docs.py shortens it, runs the first DOCS_DRAWS draws of each controller:
# the two samples do not overlap.  (The whole campaign is the campaign's own measurement.)
MONTE_CARLO_RUNS = 20
DOCS_DRAWS = 4
# Sweeps whose every run a guide's command runs at full length, its exit code their verdicts
# (docs/CAMPAIGNS.md's WEN1990_SWEEP, run once a session by the wen1990_sweep fixture): here their
# file is judged as written, once.
SWEPT_BY_THE_DOCS = {"wen1990/fig1.yaml", "wen1990/fig2.yaml"}
# Files whose run as written is, step for step, one of the session's full-length wen1990 runs
# (tests/conftest.py WEN1990_COMMANDS): a run of the sweep, the same scenario but for its name and
# its expect: and sweep: blocks (the test says so from the run's log), or Fig. 3's run itself.  They
# are judged on that run's log by their own expectations, as testbench run judges its own run (its
# verdict is verify's).  {file: (the session fixture, the log in the folder it gives)}
SAME_RUN_AS_THE_SESSIONS = {
    "wen1990/base.yaml": ("wen1990_sweep", "runs/fig1-0000.mcap"),
    "wen1990/fig1.yaml": ("wen1990_sweep", "runs/fig1-0000.mcap"),
    "wen1990/fig2.yaml": ("wen1990_sweep", "runs/fig2-0001.mcap"),
    "wen1990/fig3_kp20_ki50.yaml": ("wen1990_fig3", ""),
}
NOT_THE_RUN = {"name", "description", "expect", "sweep"}


def test_the_docs_run_the_first_draws_this_file_leaves_out():
    from test_docs import SHORTENED

    (extra,) = [v for k, v in SHORTENED.items() if "impulses_mc.yaml" in k]
    assert extra == ["--set", f"sweep.random.n={DOCS_DRAWS}"]


def test_the_sweeps_left_to_the_docs_are_run_by_them():
    text = (ROOT / "docs" / "CAMPAIGNS.md").read_text()
    line = next(x for x in text.splitlines() if x.startswith("testbench sweep scenarios/wen1990/"))
    assert all(f"scenarios/{name}" in line for name in SWEPT_BY_THE_DOCS) and "--set" not in line
    assert line == WEN1990_SWEEP


def _judged_on_the_sessions_run(loaded, fixture: str, log_in: str, request) -> list:
    """The checks of ``loaded``'s expectations on a session run's log, once the log shows that
    run is this file's run as written."""
    result, made = request.getfixturevalue(fixture)
    assert result.returncode in (0, 1), result.stdout[-2000:] + result.stderr  # (a verdict, not bad input)
    log = made / log_in if log_in else made
    theirs = RecordedRun(log).scenario
    mine = loaded.spec.model_dump(mode="json")
    assert {k: v for k, v in mine.items() if k not in NOT_THE_RUN} == {
        k: v for k, v in theirs.items() if k not in NOT_THE_RUN | {"resolved"}
    }
    return verify(log, expect=loaded.spec.expect)


def _name(path: Path) -> str:
    return str(path.relative_to(ROOT / "scenarios"))


@pytest.mark.parametrize(
    "path",
    [
        pytest.param(p, id=_name(p), marks=[pytest.mark.wen1990_sweep] if _name(p) in SAME_RUN_AS_THE_SESSIONS else [])
        for p in SCENARIOS
    ],
)
def test_every_shipped_scenario_states_what_it_expects_and_passes(path, tmp_path, built_fmus, request):
    loaded = scenario.load(path)
    assert loaded.spec.expect, f"{path.name} has no expect: block"
    assert set(loaded.spec.expect) - {"status", "events"}, "it expects no measured quantity"
    if (same := SAME_RUN_AS_THE_SESSIONS.get(_name(path))) is not None:
        checks = _judged_on_the_sessions_run(loaded, *same, request)
    else:
        checks = run(loaded, tmp_path / "run.mcap").checks  # the scenario as written (a sweep block aside)
    failed = [(c.name, c.value, c.expected) for c in checks if not c.ok]
    assert checks and not failed, failed


# The shipped sweeps no guide's command runs whole (the two Monte-Carlo files): found by their
# sweep: block, checked below to be sweeps
SWEPT_HERE = [p for p in SCENARIOS if re.search(r"^sweep:", p.read_text(), re.M) and _name(p) not in SWEPT_BY_THE_DOCS]


@pytest.mark.slow
@pytest.mark.parametrize("path", SWEPT_HERE, ids=_name)
def test_the_runs_of_a_shipped_sweep_pass(path, tmp_path, built_fmus):
    """Every run of a shipped sweep passes its file's expectations (a Monte-Carlo file's by its
    sample, MONTE_CARLO_RUNS twice).  Slow (pytest -m slow; .ci/run): 40 runs a file, where the
    suite judges the file as written above and the docs' command its first draws."""
    loaded = scenario.load(path)
    assert loaded.spec.sweep is not None
    runs = expand(path)
    if loaded.spec.sweep.random is not None:
        mid = len(runs) // 2
        runs = runs[DOCS_DRAWS : DOCS_DRAWS + MONTE_CARLO_RUNS] + runs[mid : mid + MONTE_CARLO_RUNS]
    swept = run_sweep(runs, tmp_path / "sweep", workers=2)
    bad = [(r["id"], r["failures"]) for r in swept.rows if r["verdict"] != "pass"]
    assert swept.passed and not bad, bad


def test_the_shipped_sweeps_are_each_run_by_a_test_or_a_guide():
    swept = {_name(p) for p in SCENARIOS if scenario.load(p).spec.sweep is not None}
    assert swept == {_name(p) for p in SWEPT_HERE} | SWEPT_BY_THE_DOCS and SWEPT_HERE
