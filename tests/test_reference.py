"""The reference pages (docs/reference/) are what the code says now: generated from the scenario
schema, the parser and the log contract (testbench/reference.py), compared with the committed ones."""

from __future__ import annotations

from conftest import ROOT

from testbench import reference


def test_the_committed_reference_is_what_the_code_generates(tmp_path):
    stale = []
    for path in reference.write(tmp_path):
        committed = ROOT / "docs" / "reference" / path.name
        if not committed.is_file() or committed.read_text() != path.read_text():
            stale.append(path.name)
    assert not stale, f"docs/reference/{', '.join(stale)} stale: run python -m testbench.reference"


def test_the_reference_names_every_key_command_and_topic():
    from testbench.cli.parser import make_parser
    from testbench.log.contract import SCHEMAS
    from testbench.scenario.schema import Scenario

    page = reference.scenario_page()
    for model in reference.models_in(Scenario):
        assert f"## {model.__name__}" in page
        for name in model.model_fields:
            assert f"| `{name}` |" in page
    cli = reference.cli_page()
    sub = next(a for a in make_parser()._actions if hasattr(a, "choices") and a.choices)
    assert all(f"## testbench {name}" in cli for name in sub.choices)
    log = reference.log_page()
    assert all(f"## `{topic}`" in log for topic in SCHEMAS)
