"""The shipped scenarios (the seeds' experiments and the examples, with their DBCs), written out
where a user works: ``testbench examples DIR`` makes DIR/scenarios/ as a checkout has it, so that
every command of the docs runs from DIR with the package installed from a wheel.

A checkout reads them from its scenarios/; an installed wheel carries them as
testbench/shipped_scenarios/ (setup.py maps the folder into the package, as fmus/)."""

from __future__ import annotations

from pathlib import Path

from .errors import BadInput
from .fmubuild import CHECKOUT, PROJECT_ROOT

SOURCE = PROJECT_ROOT / "scenarios" if CHECKOUT else Path(__file__).resolve().parent / "shipped_scenarios"
SUFFIXES = (".yaml", ".dbc")  # what a scenario folder ships: scenarios and the DBCs they name


def shipped() -> list[Path]:
    """The shipped files, relative to the scenarios folder, in order."""
    if not SOURCE.is_dir():
        raise BadInput(f"the shipped scenarios are not at {SOURCE}: a broken installation (reinstall the package)")
    return sorted(p.relative_to(SOURCE) for p in SOURCE.rglob("*") if p.is_file() and p.suffix in SUFFIXES)


def write_examples(folder: Path, force: bool = False) -> tuple[list[Path], int]:
    """folder/scenarios/... written (the files written, the count of those already there as shipped).
    A file there that differs from the shipped one (an edited example) is kept: bad input naming
    it, before anything is written, unless force."""
    target = Path(folder) / "scenarios"
    files = shipped()
    if target.exists() and not target.is_dir():
        raise BadInput(f"{target}: there and not a folder; testbench examples writes the scenarios into it")
    changed = [
        rel for rel in files if (target / rel).exists() and (target / rel).read_bytes() != (SOURCE / rel).read_bytes()
    ]
    if changed and not force:
        more = f" and {len(changed) - 1} more" if len(changed) > 1 else ""
        raise BadInput(
            f"{target / changed[0]}{more}: already there and not as shipped (edited?); kept: --force replaces them"
        )
    written, same = [], 0
    for rel in files:
        dst = target / rel
        data = (SOURCE / rel).read_bytes()
        if dst.is_file() and dst.read_bytes() == data:
            same += 1
            continue
        dst.parent.mkdir(parents=True, exist_ok=True)
        dst.write_bytes(data)
        written.append(dst)
    return written, same
