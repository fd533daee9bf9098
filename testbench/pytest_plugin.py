"""pytest plugin (entry point ``pytest11``): tests over your own recorded logs.

    def test_my_run(testbench_log):
        assert testbench_log.complete and testbench_log.status == "ok"
        assert testbench_log.target_errors.mean_q < 0.0015
        assert not testbench_log.events("instability")

    pytest --testbench-log runs/allen2011-table1.mcap --testbench-log 'runs/sweep/*.mcap'

Every test that takes ``testbench_log`` runs once per log (a ``RecordedRun``, see
testbench/log/recorded.py).  Logs come from ``--testbench-log`` (files, directories, globs;
repeatable) or the ini option ``testbench_logs``.  A test asking for logs when none are given
fails with a message saying how to give them (it is not skipped: a missing log is a mistake).
"""

from __future__ import annotations

import glob
from pathlib import Path

import pytest

from .log.recorded import RecordedRun


def pytest_addoption(parser):
    group = parser.getgroup("testbench")
    group.addoption(
        "--testbench-log",
        action="append",
        default=[],
        metavar="PATH",
        help="a testbench MCAP log, a directory of them, or a glob (repeatable)",
    )
    parser.addini("testbench_logs", type="linelist", default=[], help="testbench logs or globs for testbench_log")


def _logs(config) -> list[Path]:
    found: list[Path] = []
    for spec in list(config.getoption("testbench_log")) + list(config.getini("testbench_logs")):
        p = Path(spec)
        if p.is_dir():
            found += sorted(p.glob("*.mcap"))
        elif any(c in spec for c in "*?["):
            found += sorted(Path(x) for x in glob.glob(spec))
        else:
            found.append(p)
    return found


def pytest_generate_tests(metafunc):
    if "testbench_log" in metafunc.fixturenames:
        logs = _logs(metafunc.config)
        params: list[Path | None] = list(logs) or [None]
        metafunc.parametrize(
            "testbench_log_path", params, ids=[p.name for p in logs] or ["no-log-given"], scope="session"
        )


@pytest.fixture(scope="session")
def testbench_log_path(request):
    return request.param


@pytest.fixture(scope="session")
def testbench_log(testbench_log_path) -> RecordedRun:
    if testbench_log_path is None:
        pytest.fail(
            "this test needs a testbench log: run pytest --testbench-log LOG.mcap "
            "(or set testbench_logs in the ini file)",
            pytrace=False,
        )
    return RecordedRun(testbench_log_path)
