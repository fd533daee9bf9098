"""Hostile scenario documents are bad input (exit 2, one line naming the file and line), never a
traceback, a hang or memory without end (issue: robustness, the scenario loader)."""

from __future__ import annotations

import os

import pytest
from conftest import TABLE1, run_cli, run_cli_here

from testbench import scenario
from testbench.errors import BadInput


def alias_bomb(flow: bool) -> str:
    """Six levels of ten aliases each (10**6 nodes from a few hundred bytes): as a block mapping,
    or as one flow sequence (what a --set value is)."""
    lists = ["&a [1,1,1,1,1,1,1,1,1,1]"] + [
        f"&{x} [{', '.join([f'*{p}'] * 10)}]" for p, x in zip("abcde", "bcdef", strict=True)
    ]
    last = "[" + ", ".join(["*f"] * 10) + "]"
    if flow:
        return "[" + ", ".join([*lists, last]) + "]"
    return "".join(f"{v[1]}: {v}\n" for v in lists) + f"g: {last}\n"


BOMB = alias_bomb(flow=False)

CASES = {
    "nested 600 deep": (
        "[" * 600 + "]" * 600,
        "nested deeper than 64 levels",
    ),  # (libyaml composes it; the depth limit says so)
    "a recursive alias": ("a: &a [*a]\n", "an alias refers to a node that contains it"),
    "an alias bomb": (BOMB, "more than 1,000,000 YAML nodes"),
    "a merge key": (f"base: {TABLE1}\nplant: &p {{model: arm1dof}}\ncontroller: {{<<: *p}}\n", "merge keys (<<)"),
    "bad !!binary": (f"base: {TABLE1}\nname: !!binary 'xx!'\n", "not a value a scenario takes"),
    "a 5,000-digit integer": (f"base: {TABLE1}\ncan: {{seed: {'9' * 5000}}}\n", "not a value a scenario takes"),
    "a 310-digit integer": (
        f"base: {TABLE1}\ncan: {{watchdog: {{periods: {'9' * 310}}}}}\n",
        "too large (at most 2**63)",
    ),
    "a date": (f"base: {TABLE1}\nname: 2020-01-01\n", "a date value"),
    "duration 1e308": (f"base: {TABLE1}\nduration: 1e308\n", "does not fit the integer-nanosecond clock"),
    "an impulse at 1e300 s": (f"base: {TABLE1}\nimpulses: [{{t: 1e300, torque: 1}}]\n", "integer-nanosecond clock"),
    "180 years": (f"base: {TABLE1}\nduration: 5.0e9\n", "more than max_steps = 100,000,000"),
    "NaN in a one-joint q0": (f"base: {TABLE1}\nplant: {{q0: [.nan]}}\n", "plant.q0: values must be finite"),
    "inf in a one-joint target": (f"base: {TABLE1}\ntargets: [{{t: 0.5, q: [.inf]}}]\n", "values must be finite"),
    "silence of no node": (
        f"base: {TABLE1}\ncan: {{faults: [{{kind: silence, node: nosuch, t: 1.0}}]}}\n",
        "no component 'nosuch' to silence",
    ),
    "a billion babble frames a step": (
        f"base: {TABLE1}\ncan: {{faults: [{{kind: babble, t: 1.0, frames_per_step: 1000000000}}]}}\n",
        "frames_per_step: Input should be less than or equal to 10000",
    ),
    "a latency of a million steps": (
        f"base: {TABLE1}\ncan: {{latency_steps: 1000000}}\n",
        "less than or equal to 10000",
    ),
    "watchdog 1e20 periods": (f"base: {TABLE1}\ncan: {{watchdog: {{periods: 1e20}}}}\n", "a valid integer"),
    "watchdog 1e7 periods": (
        f"base: {TABLE1}\ncan: {{watchdog: {{periods: 10000000}}}}\n",
        "less than or equal to 1000000",
    ),
    "base /dev/zero": ("base: /dev/zero\n", "not a regular file"),
    "a NUL byte in base": ('base: "a\\0b"\n', "a path with a NUL byte"),
}


# The documents that would exhaust memory or time if the loader let them through run in their own
# process, with a timeout: a regression fails the test instead of the test session.  The others
# run in this process through cli.main (the same exit code and stderr).
EXHAUSTING = {
    "nested 600 deep",
    "an alias bomb",
    "duration 1e308",
    "180 years",
    "a billion babble frames a step",
    "a latency of a million steps",
    "base /dev/zero",
}


def test_the_exhausting_documents_are_cases():
    assert set(CASES) >= EXHAUSTING


@pytest.mark.parametrize("name", sorted(CASES))
def test_a_hostile_document_is_one_line_of_bad_input(name, tmp_path, built_fmus):
    text, fragment = CASES[name]
    path = tmp_path / "hostile.yaml"
    path.write_text(text)
    cli = run_cli if name in EXHAUSTING else run_cli_here
    r = cli("run", path, "-o", tmp_path / "h.mcap", timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-2000:]
    (line,) = r.stderr.strip().splitlines()
    assert fragment in line and "hostile.yaml" in line, line
    assert not (tmp_path / "h.mcap").exists()  # caught before a log was opened


def test_special_and_undecodable_files_are_refused_without_blocking(tmp_path):
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    with pytest.raises(BadInput, match="not a regular file"):
        scenario.load(fifo)  # would block forever on read
    latin = tmp_path / "latin.yaml"
    latin.write_bytes(b"name: caf\xe9\n")
    with pytest.raises(BadInput, match=r"not UTF-8 text \(byte 9"):
        scenario.load(latin)
    big = tmp_path / "big.yaml"
    with open(big, "wb") as f:
        f.truncate(scenario.MAX_FILE_BYTES + 1)
    with pytest.raises(BadInput, match="larger than a scenario file can be"):
        scenario.load(big)


FLOW_BOMB = alias_bomb(flow=True)


def test_set_values_have_the_documents_limits():
    with pytest.raises(BadInput, match=r"^--set impulses=\[&a .*:1: the document expands to more than 1,000,000"):
        scenario.load(TABLE1, ["impulses=" + FLOW_BOMB])
    with pytest.raises(BadInput, match=r"--set name=&a \[\*a\].*recursive"):
        scenario.load(TABLE1, ["name=&a [*a]"])


def test_a_long_list_loads(tmp_path):
    """A 100,000-element list is a document, not a denial of service (one loader for its scalars)."""
    data, _ = scenario.parse_yaml("[" + ", ".join(["1.5"] * 100_000) + "]", "long.yaml")
    assert len(data) == 100_000 and data[-1] == 1.5


def test_max_steps_is_a_guard_the_scenario_can_raise(built_fmus):
    with pytest.raises(BadInput, match="more than max_steps = 1,000"):
        scenario.load(TABLE1, ["max_steps=1000"])
    assert scenario.load(TABLE1, ["max_steps=4250"]).n_steps == 4250


@pytest.mark.parametrize(
    "override, said",
    [
        ("monitor.settle_band=-1", "monitor.settle_band: Input should be greater than 0, got -1"),
        ("max_steps=9223372036854775808", "max_steps: Input should be less than or equal to 9223372036854775807"),
        ("expect.events={watchdog: {min: -1}}", "events.watchdog.min: a count: expected a whole number >= 0"),
        ("dt\n=0.001", "a key has no spaces or line breaks in it"),
        ("name=a\x01", ":1:2: U+0001 (a control character) is not allowed in a scenario"),
        ("impulses=[{t: 1.0, torque: 1.0, joint: [" + ",".join(["1"] * 20000) + "]}]", "(20,000 elements)"),
    ],
)
def test_an_error_line_is_one_bounded_line_without_validator_internals(tmp_path, override, said):
    r = run_cli_here("run", TABLE1, "--set", override, "-o", tmp_path / "x.mcap")
    assert r.returncode == 2 and said in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and len(r.stderr) < 600, r.stderr[:300]
    assert "function-after" not in r.stderr and "0x7f" not in r.stderr


def test_a_control_character_in_a_file_is_named_with_its_line_and_column(tmp_path):
    p = tmp_path / "nul.yaml"
    p.write_bytes(b"dt: 0.002\nname: ab\x00c\n")
    r = run_cli_here("run", p, "-o", tmp_path / "x.mcap")
    assert r.returncode == 2 and f"{p}:2:9: U+0000 (NUL) is not allowed" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_a_large_alias_list_is_refused_before_it_is_composed():
    """The issue's 2.6 MB alias list: refused on the event stream, in about a second here (it took
    9-20 s); the time is said, not asserted (a shared machine)."""
    import time

    from testbench.errors import BadInput
    from testbench.scenario.yamlio import parse_yaml

    big = "a: &a [" + ",".join(["1.5"] * 500_000) + "]\nb: [" + ",".join(["*a"] * 200_000) + "]\n"
    t0 = time.perf_counter()
    with pytest.raises(BadInput, match=r"x:2: the document expands to more than 1,000,000 YAML nodes"):
        parse_yaml(big, "x")
    print(f"refused in {time.perf_counter() - t0:.2f} s")


def _numbers(n: int) -> str:
    return "[" + ", ".join(["0.5"] * n) + "]"


HUGE = {
    "huge strings and lists in several fields": (
        f"base: {TABLE1}\nname: {'a' * 3_000_000}\ncontroller: {{fmu: {'b' * 1_000_000}}}\n"
        f"plant: {{params: {{mass: {_numbers(300_000)}}}}}\nwiring: {{'controller.q[1]': {'c' * 1_000_000}}}\n",
        [
            (2, "name: String should have at most 4096 characters, got 'aaa", "(3,000,000 characters)"),
            (3, "controller.fmu: String should have at most 4096 characters", "(1,000,000 characters)"),
            (4, "plant.params.mass: Input should be a valid number, got [0.5, 0.5", "(300,000 elements)"),
            (5, "wiring.controller.q[1]: String should have at most 4096 characters", "(1,000,000 characters)"),
        ],
    ),
    "a 1,000,000-element targets list": (
        f"base: {TABLE1}\ntargets: {_numbers(1_000_000)}\n",
        [(2, "the document expands to more than 1,000,000 YAML nodes", "")],
    ),
    "a 200,000-element targets list": (
        f"base: {TABLE1}\ntargets: {_numbers(200_000)}\n",
        [(2, "targets[9]: expected a mapping (keys: t, q, v)", "got 0.5"), (-1, "... and 199,990 more", "")],
    ),
    "a 100,000-element bound of an expectation": (
        f"base: {TABLE1}\nexpect: {{mean_q_error: {{max: {_numbers(100_000)}}}}}\n",
        [(2, "expect: mean_q_error.max: expected a finite number, got [0.5, 0.5", "(100,000 elements)]")],
    ),
    "a path with a 300-byte name": (
        f"base: {TABLE1}\ncan: {{dbc: {'d' * 300}.dbc}}\n",
        [(2, "can.dbc: not a path a file can have: a name of 304 bytes in it (at most 255)", "(304 characters)")],
    ),
}


@pytest.mark.parametrize("name", list(HUGE))
def test_a_huge_value_is_cut_in_its_message_which_still_names_the_line_and_the_field(tmp_path, name):
    """Issue 41: a message echoed a huge list whole (3.8 MB of stderr for one scenario), and a
    300-byte file name was an ENAMETOOLONG traceback; each line is now one problem under 2 kB
    that names file:line and the key, its value cut with its size said."""
    text, expected = HUGE[name]
    path = tmp_path / "big.yaml"
    path.write_text(text)
    r = run_cli_here("run", path, "-o", tmp_path / "x.mcap")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[:2000]
    lines = r.stderr.strip().splitlines()
    assert all(len(line) < 2000 for line in lines) and len(lines) <= scenario.MAX_PROBLEMS + 1, [len(x) for x in lines]
    for line_no, field, size in expected:
        at = f"big.yaml{f':{line_no}' if line_no > 0 else ''}: {field}"
        assert any(at in line and size in line for line in lines), (field, lines)
    assert not (tmp_path / "x.mcap").exists()


def test_a_huge_set_value_is_cut_in_its_message(tmp_path):
    r = run_cli_here("run", TABLE1, "--set", "name=" + "a" * 1_000_000, "-o", tmp_path / "x.mcap")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[:2000]
    (line,) = r.stderr.strip().splitlines()
    assert line.startswith("testbench: error: --set name=aaa") and "(1,000,000 characters)" in line and len(line) < 2000
