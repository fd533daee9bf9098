"""The pytest plugin, as a user runs it: a test file over their own logs (pytester)."""

from __future__ import annotations

import pytest
from conftest import TABLE1, run_cli

from testbench.log.recorded import RecordedRun

pytest_plugins = ["pytester"]

USER_TEST = """
def test_my_run(testbench_log):
    assert testbench_log.complete and testbench_log.status == "ok"
    assert testbench_log.target_errors.mean_q < 0.0015
    assert not testbench_log.events("instability")
    states = testbench_log.joint_states()
    assert states["q"].shape == (4251, 1)
    assert testbench_log.max_torque < 5000


def test_its_expectations(testbench_log):
    checks = testbench_log.check({"mean_v_error": {"max": 0.010}})
    assert all(c.ok for c in checks), [c for c in checks if not c.ok]
"""


@pytest.fixture(scope="module")
def two_logs(tmp_path_factory, built_fmus):
    out = tmp_path_factory.mktemp("plugin")
    for name, extra in (("good", []), ("worse", ["--set", "controller.fmu=hermite_pd", "--set", "expect={}"])):
        assert run_cli("run", str(TABLE1), "-o", str(out / f"{name}.mcap"), *extra).returncode == 0
    return out


def test_a_user_test_runs_once_per_log_and_fails_where_the_run_is_worse(pytester, two_logs):
    pytester.makepyfile(test_user=USER_TEST)
    result = pytester.runpytest_subprocess("--testbench-log", str(two_logs), "-v")
    result.assert_outcomes(passed=2, failed=2)
    result.stdout.fnmatch_lines(["*test_my_run?good.mcap? PASSED*", "*test_my_run?worse.mcap? FAILED*"])


def test_logs_by_glob_and_ini(pytester, two_logs):
    pytester.makepyfile(test_user=USER_TEST)
    pytester.makeini(f"[pytest]\ntestbench_logs =\n    {two_logs}/good.mcap\n")
    pytester.runpytest_subprocess().assert_outcomes(passed=2)
    pytester.runpytest_subprocess("--testbench-log", f"{two_logs}/g*.mcap").assert_outcomes(passed=4)


def test_no_log_given_fails_with_how_to_give_one(pytester):
    pytester.makepyfile(test_user=USER_TEST)
    result = pytester.runpytest_subprocess()
    result.assert_outcomes(errors=2)  # a fixture that cannot be set up: an error, not a skip
    result.stdout.fnmatch_lines(["*needs a testbench log: run pytest --testbench-log LOG.mcap*"])


def test_recorded_run_reads_what_the_run_printed(two_logs):
    run = RecordedRun(two_logs / "good.mcap")
    assert run.scenario["name"] == "allen2011-table1"
    assert len(run.targets) == 11 and run.target_errors.scored[0] is False
    assert len(run.events("replan")) > 0 and all(e["kind"] == "replan" for e in run.events("replan"))
