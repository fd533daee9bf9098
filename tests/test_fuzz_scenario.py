"""Scenario fuzzing with hypothesis: whatever the document, loading it (and building the run it
describes) either succeeds or raises BadInput with one line naming the file or option; never
another exception, never a hang.  ``pytest`` runs the CI budget (FUZZ_CI documents, counted in
docs/ROBUSTNESS.md); ``pytest -m fuzz`` runs FUZZ_NIGHTLY more."""

from __future__ import annotations

import copy
import functools
import math

import pytest
import yaml
from conftest import ROOT
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from testbench import scenario
from testbench.build import build_master
from testbench.errors import BadInput

SHIPPED = sorted((ROOT / "scenarios").rglob("*.yaml"))
# per test below: mutations (each that loads is also built), raw text, --set overrides: 2,300 in CI
FUZZ_CI = {"mutated": 1000, "text": 1000, "override": 300}
FUZZ_NIGHTLY = 20  # times as many with -m fuzz

HOSTILE_NUMBERS = [
    0,
    -1,
    1,
    0.5,
    1e-300,
    1e300,
    1e308,
    -1e308,
    2**63,
    2**64,
    -(2**63) - 1,
    10**400,
    math.inf,
    -math.inf,
    math.nan,
    1e9,
    9.3e9,
    1e20,
]
HOSTILE_STRINGS = [
    "",
    " ",
    "none",
    "nosuch",
    "../../../../etc/passwd",
    "/dev/zero",
    "\x00",
    "é",
    "\u202e",
    "a" * 5000,
    "{",
    "[",
    "*a",
    "&a",
    "!!binary",
    "1e3",
    "0x10",
    ".inf",
    "~",
    "yes",
    "socketcan:vcan0",
]

scalars = st.one_of(
    st.sampled_from(HOSTILE_NUMBERS),
    st.sampled_from(HOSTILE_STRINGS),
    st.booleans(),
    st.none(),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=30),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=6), st.dictionaries(st.text(max_size=12), inner, max_size=5)),
    max_leaves=25,
)


def _paths(data, prefix=()):
    """Every path into the document (dict keys and list indexes)."""
    yield prefix
    if isinstance(data, dict):
        for k, v in data.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            yield from _paths(v, (*prefix, i))


def _set(data, path, value):
    if not path:
        return value
    node = data
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return data


def _delete(data, path):
    if not path:
        return data
    node = data
    for k in path[:-1]:
        node = node[k]
    del node[path[-1]]
    return data


@st.composite
def mutated_documents(draw):
    """A shipped scenario with a few values replaced, deleted or added where they were."""
    path = draw(st.sampled_from(SHIPPED))
    data = copy.deepcopy(_shipped(path))
    for _ in range(draw(st.integers(1, 4))):
        paths = list(_paths(data))
        where = draw(st.sampled_from(paths))
        action = draw(st.sampled_from(["replace", "replace", "delete", "add"]))
        if action == "replace":
            data = _set(data, where, draw(values))
        elif action == "delete" and where:
            data = _delete(data, where)
        else:
            node = data
            for k in where:
                node = node[k]
            if isinstance(node, dict):
                node[draw(st.sampled_from(["t", "dt", "duration", "q", "extra", "periods", "bus", "node", "kind"]))] = (
                    draw(values)
                )
            elif isinstance(node, list):
                node.append(draw(values))
    text = _dump(data) if not isinstance(data, str) else data
    return path, text


@functools.cache
def _shipped(path):
    """A shipped file's data, parsed once (each example mutates a copy)."""
    return yaml.safe_load(path.read_text())


def _dump(data) -> str:
    """A mutated document's text: libyaml's emitter where PyYAML has it (the Python one was most
    of this test's time), else PyYAML's own."""
    dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
    return yaml.dump(data, Dumper=dumper, allow_unicode=True, default_flow_style=None)


TOKENS = [
    "name: x\n",
    "dt: ",
    "duration: ",
    "plant:\n  model: arm1dof\n",
    "controller:\n  fmu: pd\n",
    "targets:\n",
    "  - {t: 1, q: [0.0]}\n",
    "[",
    "]",
    "{",
    "}",
    ",",
    ": ",
    "- ",
    "\n",
    "  ",
    "&a ",
    "*a ",
    "!!binary ",
    "!!str ",
    "<<: ",
    "? ",
    "'",
    '"',
    "#",
    "|\n",
    ">\n",
    "1e308",
    "-.inf",
    ".nan",
    "0x",
    "99999999999999999999",
    "~",
    "base: ",
    "base: /dev/zero\n",
    "can:\n  faults:\n",
    "  - {kind: silence, node: nosuch, t: 1}\n",
    "\t",
    "\x00",
    "é",
    "%YAML 1.1\n",
    "---\n",
    "...\n",
    "expect: {status: ok}\n",
    "sweep:\n  grid: {dt: [0.001, 0.002]}\n",
]


@st.composite
def raw_texts(draw):
    return "".join(draw(st.lists(st.sampled_from(TOKENS), max_size=40)))


OVERRIDE_KEYS = [
    "dt",
    "duration",
    "plant.q0",
    "plant.params.mass",
    "controller.fmu",
    "controller.params.kp",
    "controller.isolate",
    "controller.step_timeout",
    "can.watchdog.periods",
    "can.latency_steps",
    "can.faults",
    "targets",
    "impulses",
    "bus",
    "expect",
    "sweep",
    "max_steps",
    "nosuch.key",
    "",
    "a..b",
    "targets.0.t",
    "plant.q0.5",
]


def _check(where, call):
    """call() succeeds or raises BadInput: one line a problem (at most MAX_PROBLEMS and a line
    saying how many more), the first naming where (a string, or any of a tuple: an override's
    consequence is said at the file line it breaks, e.g. --set max_steps=1 at duration:)."""
    try:
        return call()
    except BadInput as e:
        lines = str(e).strip().splitlines()
        assert len(lines) <= scenario.MAX_PROBLEMS + 1, lines
        names = where if isinstance(where, tuple) else (where,)
        assert any(n in lines[0] for n in names), (where, lines)
        return None


def _build(loaded):
    """Building the run a loaded scenario describes: BadInput or a master (its FMU not loaded)."""
    if loaded is None or loaded.spec.sweep is not None:
        return
    master = _check(str(loaded.path), lambda: build_master(loaded))
    del master


def _settings(n: int):
    return settings(
        max_examples=n,
        deadline=None,
        database=None,
        derandomize=True,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
    )


def _mutated(case):
    path, text = case
    loaded = _check(str(path), lambda: scenario.loads(text, path))
    _build(loaded)


def _text(text, tmp):
    path = tmp / "fuzz.yaml"
    _check(str(path), lambda: scenario.loads(text, path))


def _override(key, value):
    base = ROOT / "scenarios" / "allen2011" / "table1.yaml"
    rendered = yaml.safe_dump(value, default_flow_style=True, width=math.inf).strip().removesuffix("...").strip()
    option = f"{key}={rendered}"
    _check(("--set", str(base)), lambda: scenario.load(base, [option]))


@_settings(FUZZ_CI["mutated"])
@given(mutated_documents())
def test_mutated_shipped_scenarios_load_or_are_bad_input(case):
    _mutated(case)


@_settings(FUZZ_CI["text"])
@given(raw_texts())
def test_random_yaml_text_loads_or_is_bad_input(tmp_path_factory, text):
    _text(text, tmp_path_factory.getbasetemp())


@_settings(FUZZ_CI["override"])
@given(st.sampled_from(OVERRIDE_KEYS), values)
def test_random_overrides_load_or_are_bad_input(key, value):
    _override(key, value)


@pytest.mark.fuzz
@_settings(FUZZ_CI["mutated"] * FUZZ_NIGHTLY)
@given(mutated_documents())
def test_nightly_mutated(case):
    _mutated(case)


@pytest.mark.fuzz
@_settings(FUZZ_CI["text"] * FUZZ_NIGHTLY)
@given(raw_texts())
def test_nightly_text(tmp_path_factory, text):
    _text(text, tmp_path_factory.getbasetemp())


@pytest.mark.fuzz
@_settings(FUZZ_CI["override"] * FUZZ_NIGHTLY)
@given(st.sampled_from(OVERRIDE_KEYS), values)
def test_nightly_override(key, value):
    _override(key, value)
