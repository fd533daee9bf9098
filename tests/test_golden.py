"""Golden-log regression: rerun each canonical scenario and compare every logged signal with the
reference in tests/golden/ (regenerated only on purpose: python tests/golden/regenerate.py).

Tolerances (docs/decisions/0008-reproducible-across-machines.md): every number within 1e-9 of its
field's largest magnitude over the golden run, plus 1e-12; times, event kinds and every other
discrete value exactly.  The runs are deterministic on one machine; the slack admits another CPU's,
compiler's or libm's last bits, and tests/test_reproducible.py proves it by changing them."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from conftest import ROOT
from mcap.reader import make_reader

sys.path.insert(0, str(Path(__file__).resolve().parent / "golden"))
from regenerate import CASES, GOLDEN

from testbench import scenario
from testbench.execution import run

TOPICS = ("/plant/joint_state", "/targets", "/events", "/controller/io")


def signals(path: Path) -> dict:
    out = {t: [] for t in TOPICS}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=list(TOPICS)):
            out[channel.topic].append((message.log_time, json.loads(message.data)))
    return out


def _numbers(x, prefix=""):
    """Flatten a message into (field, number) pairs and (field, other) pairs."""
    if isinstance(x, dict):
        for k in sorted(x):
            yield from _numbers(x[k], f"{prefix}.{k}" if prefix else k)
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from _numbers(v, f"{prefix}[{i}]")
    else:
        yield prefix, x


def test_golden_logs_fit_in_two_and_a_half_megabytes():
    sizes = [(GOLDEN / f"{name}.mcap").stat().st_size for name in CASES]
    assert len(sizes) == len(CASES) and sum(sizes) <= 2_500_000


RTOL, ATOL = 1e-9, 1e-12


def _scales(log: dict) -> dict:
    """The largest magnitude of every numeric field over a log: (topic, event kind, field) -> max |x|."""
    scale: dict = {}
    for topic, messages in log.items():
        for _, m in messages:
            for k, x in _numbers(m):
                if isinstance(x, float):
                    key = (topic, m.get("kind"), k)
                    scale[key] = max(scale.get(key, 0.0), abs(x))
    return scale


def assert_matches(got: dict, want: dict) -> None:
    """Every message of ``want`` in ``got``: same times, kinds and other discrete values exactly;
    each number within RTOL of its field's largest magnitude over the golden run plus ATOL (a
    signal that crosses zero is compared at its own scale, not its value's)."""
    scale = _scales(want)
    for topic in TOPICS:
        assert len(got[topic]) == len(want[topic]), (topic, len(got[topic]), len(want[topic]))
        for (t1, m1), (t2, m2) in zip(got[topic], want[topic], strict=True):
            assert t1 == t2, (topic, t1, t2)
            fields1, fields2 = dict(_numbers(m1)), dict(_numbers(m2))
            assert fields1.keys() == fields2.keys(), (topic, t1)
            for k, a in fields1.items():
                b = fields2[k]
                if isinstance(a, float) or isinstance(b, float):
                    tol = RTOL * scale.get((topic, m2.get("kind"), k), 0.0) + ATOL
                    ok = (a is None and b is None) or (a is not None and b is not None and abs(a - b) <= tol)
                    assert ok, f"{topic} at t={t1 * 1e-9:.6f} s, {k}: {a!r} against golden {b!r}"
                else:
                    assert a == b, f"{topic} at t={t1 * 1e-9:.6f} s, {k}: {a!r} against golden {b!r}"


@pytest.mark.parametrize("name", sorted(CASES))
def test_a_rerun_matches_its_golden_log(name, tmp_path, built_fmus):
    path, overrides = CASES[name]
    log = tmp_path / f"{name}.mcap"
    assert run(scenario.load(ROOT / path, overrides), log).status.ok
    assert_matches(signals(log), signals(GOLDEN / f"{name}.mcap"))


def test_a_changed_run_does_not_match(tmp_path, built_fmus):
    path, overrides = CASES["table1_analytic_pd"]
    log = tmp_path / "changed.mcap"
    assert run(scenario.load(ROOT / path, [*overrides, "controller.params.lock_steps=19"]), log).status.ok
    with pytest.raises(AssertionError, match=r"against golden|/events"):
        assert_matches(signals(log), signals(GOLDEN / "table1_analytic_pd.mcap"))
