"""``testbench examples DIR``: the shipped scenarios and their DBCs written into DIR/scenarios/ as a
checkout has them (tests/test_install.py runs the docs' commands from such a folder with the
wheel installed); an edited example is kept unless --force."""

from __future__ import annotations

from conftest import ROOT, run_cli_here

from testbench import scenario


def test_examples_writes_every_shipped_scenario_and_keeps_an_edited_one(tmp_path):
    r = run_cli_here("examples", tmp_path)
    assert r.returncode == 0, r.stderr
    shipped = sorted(p.relative_to(ROOT) for p in (ROOT / "scenarios").rglob("*") if p.is_file())
    written = sorted(p.relative_to(tmp_path) for p in (tmp_path / "scenarios").rglob("*") if p.is_file())
    assert written == shipped and any(p.suffix == ".dbc" for p in written)
    for rel in written:
        assert (tmp_path / rel).read_bytes() == (ROOT / rel).read_bytes()
    # each loads from there, its base and DBC found beside it
    for rel in written:
        if rel.suffix == ".yaml":
            scenario.load(tmp_path / rel)
    edited = tmp_path / "scenarios" / "allen2011" / "table1.yaml"
    edited.write_text(edited.read_text() + "# mine\n")
    r = run_cli_here("examples", tmp_path)
    assert r.returncode == 2 and "table1.yaml: already there and not as shipped" in r.stderr, r.stderr
    assert edited.read_text().endswith("# mine\n")
    r = run_cli_here("examples", tmp_path, "--force")
    assert r.returncode == 0 and edited.read_bytes() == (ROOT / "scenarios" / "allen2011" / "table1.yaml").read_bytes()
    assert "16 already there" not in r.stderr and "already there as shipped" in r.stderr


def test_a_shipped_scenario_missing_here_says_how_to_get_it(tmp_path):
    r = run_cli_here("run", "scenarios/allen2011/table1.yaml", cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert "scenario file not found; it is a shipped scenario: testbench examples . writes them" in r.stderr
