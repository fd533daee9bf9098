"""Hostile FMU archives (built here from a real FMU): each is refused before extraction or
before the log opens, through the command line: exit 2, one line, no log, nothing left in $TMPDIR."""

from __future__ import annotations

import os
import shutil
import stat
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import TABLE1, run_cli, run_cli_here
from test_ssp_hostile import USES, info_of, patched, with_dtd

from testbench import fmubuild
from testbench.components.fmu import archive as fmuarchive


@pytest.fixture(scope="module")
def good_fmu(built_fmus) -> Path:
    return fmubuild.fmu_path("pd", 1, 3)


def members(fmu: Path) -> list[tuple[zipfile.ZipInfo, bytes]]:
    with zipfile.ZipFile(fmu) as z:
        return [(i, z.read(i)) for i in z.infolist()]


def rebuild(fmu: Path, out: Path, extra=(), replace=None, drop=()) -> Path:
    """A copy of fmu with entries dropped, replaced ({name: bytes}) or added ((ZipInfo | name, bytes))."""
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for info, data in members(fmu):
            if info.filename in drop:
                continue
            z.writestr(info, (replace or {}).get(info.filename, data))
        for info, data in extra:
            z.writestr(info, data)
    return out


def members_text(fmu: Path) -> str:
    with zipfile.ZipFile(fmu) as z:
        return z.read("modelDescription.xml").decode()


def symlink_entry(name: str, target: str) -> tuple[zipfile.ZipInfo, bytes]:
    info = zipfile.ZipInfo(name)
    info.create_system = 3
    info.external_attr = (stat.S_IFLNK | 0o777) << 16
    return info, target.encode()


def binary_name(fmu: Path) -> str:
    return next(i.filename for i, _ in members(fmu) if i.filename.startswith("binaries/"))


def corrupt_member(fmu: Path, out: Path) -> Path:
    """One byte of the binary's compressed data flipped: its CRC (or inflate) fails on extraction."""
    shutil.copy(fmu, out)
    with zipfile.ZipFile(out) as z:
        info = z.getinfo(binary_name(fmu))
    raw = bytearray(out.read_bytes())
    # local header: 30 bytes + name + extra; flip a byte in the middle of the data
    name_len = int.from_bytes(raw[info.header_offset + 26 : info.header_offset + 28], "little")
    extra_len = int.from_bytes(raw[info.header_offset + 28 : info.header_offset + 30], "little")
    at = info.header_offset + 30 + name_len + extra_len + info.compress_size // 2
    raw[at] ^= 0xFF
    out.write_bytes(bytes(raw))
    return out


def nul_in_name(fmu: Path, out: Path) -> Path:
    """An entry whose name holds a real NUL byte, in its local header and the central directory
    (zipfile cannot write one: the name is patched in the bytes)."""
    rebuild(fmu, out, extra=[("resources/evilZ.txt", b"x")])
    out.write_bytes(out.read_bytes().replace(b"resources/evilZ.txt", b"resources/evil\x00.txt"))
    return out


CASES = {
    "NUL byte": (nul_in_name, "a NUL byte in its name"),
    "absolute path": (lambda f, o: rebuild(f, o, extra=[("/tmp/testbench-evil", b"x")]), "an absolute path"),
    "dot-dot": (lambda f, o: rebuild(f, o, extra=[("resources/../../evil", b"x")]), "a '..' component"),
    "drive letter": (lambda f, o: rebuild(f, o, extra=[("C:\\evil.txt", b"x")]), "an absolute path"),
    "symlink": (lambda f, o: rebuild(f, o, extra=[symlink_entry("resources/etc", "/etc")]), "a symbolic link"),
    "ratio bomb": (lambda f, o: rebuild(f, o, extra=[("resources/zeros.bin", bytes(40 << 20))]), "zip bomb"),
    "no binary": (lambda f, o: rebuild(f, o, drop=(binary_name(f),)), "no binary for this platform"),
    "not a library": (
        lambda f, o: rebuild(f, o, replace={binary_name(f): b"\x7fELF but not really"}),
        "cannot load the FMU's binary",
    ),
    "bad CRC": (corrupt_member, "damaged FMU archive"),
    # a DTD in the model description (tests/test_ssp_hostile.py has the SSP's): refused before FMPy's
    # lxml reads it, naming the archive and the entry
    **{
        f"model description: {case}": (
            lambda f, o, case=case: rebuild(
                f, o, replace={"modelDescription.xml": with_dtd(members_text(f), case, "description").encode()}
            ),
            f"hostile.fmu!modelDescription.xml:{3 if case == 'late DOCTYPE' else 2}: a DOCTYPE declaration: refused",
        )
        for case in USES
    },
    "a lying recorded size": (
        lambda f, o: patched(
            rebuild(f, o), binary_name(f), file_size=info_of(rebuild(f, o), binary_name(f)).file_size + 1
        ),
        "damaged FMU archive: entry 'binaries/",
    ),
    "a lying model description": (
        lambda f, o: patched(rebuild(f, o), "modelDescription.xml", crc=0),
        "damaged FMU archive: entry 'modelDescription.xml': Bad CRC-32",
    ),
    "truncated": (lambda f, o: (o.write_bytes(f.read_bytes()[: f.stat().st_size // 2]), o)[1], "not a zip archive"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_hostile_archive_is_refused_before_any_log_or_extraction_remains(good_fmu, tmp_path, case, monkeypatch):
    make, expected = CASES[case]
    fmu = make(good_fmu, tmp_path / "hostile.fmu")
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    log = tmp_path / "run.mcap"
    # in this process (no process boundary under test: the archive is refused before it loads),
    # with its temporary folder where the test looks
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    r = run_cli_here("run", TABLE1, "--set", f"controller.fmu={fmu}", "-o", log)
    assert r.returncode == 2, r.stderr
    assert expected in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not log.exists()  # bad input is caught before the log is opened
    assert os.listdir(tmp) == []  # nothing extracted, or the extraction removed
    assert not Path("/tmp/testbench-evil").exists()


def test_the_total_size_limit_refuses_a_bomb_and_can_be_raised(good_fmu, tmp_path, monkeypatch):
    big = rebuild(good_fmu, tmp_path / "big.fmu", extra=[("resources/table.bin", os.urandom(3 << 20))])
    monkeypatch.setenv("TESTBENCH_FMU_MAX_BYTES", str(2 << 20))
    with pytest.raises(fmuarchive.BadInput, match="expands to more than 2097152 bytes"):
        fmuarchive.check(big, 3, "pd_1")
    monkeypatch.setenv("TESTBENCH_FMU_MAX_BYTES", str(8 << 20))
    fmuarchive.check(big, 3, "pd_1")
    folder = fmuarchive.extract(big)
    try:
        assert (Path(folder) / "resources" / "table.bin").stat().st_size == 3 << 20
    finally:
        shutil.rmtree(folder)


def test_stale_extractions_of_ended_processes_are_removed(tmp_path):
    import subprocess
    import sys

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)
    stale = tmp_path / f"{fmuarchive.PREFIX}{pid}-abc"
    stale.mkdir()
    (stale / "binaries").mkdir()
    mine = tmp_path / f"{fmuarchive.PREFIX}{os.getpid()}-def"  # a live process's: kept
    mine.mkdir()
    assert fmuarchive.remove_stale(str(tmp_path)) == 1
    assert not stale.exists() and mine.exists()


def test_an_isolated_fmu_whose_binary_does_not_load_is_bad_input_too(good_fmu, tmp_path):
    fmu = rebuild(good_fmu, tmp_path / "broken.fmu", replace={binary_name(good_fmu): b"\x7fELF but not really"})
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    log = tmp_path / "run.mcap"
    r = run_cli(
        "run", TABLE1, "--set", f"controller.fmu={fmu}", "--isolate", "-o", log, env={"TMPDIR": str(tmp)}, timeout=120
    )
    assert r.returncode == 2 and "cannot load the FMU's binary" in r.stderr, r.stderr
    assert not log.exists() and os.listdir(tmp) == []


def _with_model_description(fmu: Path, out: Path, edit) -> Path:
    with zipfile.ZipFile(fmu) as z:
        md = z.read("modelDescription.xml").decode()
    return rebuild(fmu, out, replace={"modelDescription.xml": edit(md).encode()})


@pytest.mark.parametrize(
    "edit, said",
    [
        (
            lambda md: md.replace('name="v[1]" valueReference="1"', 'name="v[1]" valueReference="0"'),
            "'q[1]' and 'v[1]' share value reference 0: two variables the bench sets (input, input)",
        ),
        (
            lambda md: md.replace('name="tau[1]" valueReference="6"', 'name="tau[1]" valueReference="0"'),
            "'q[1]' and 'tau[1]' share value reference 0: an input cannot be an alias of an output",
        ),
    ],
)
def test_an_fmi2_model_description_with_conflicting_aliases_is_refused(built_fmus, tmp_path, edit, said):
    """FMI 2 allows aliases (one value reference, one base type); not two inputs, nor an input
    and an output (FMI 3 refuses any shared reference)."""
    fmu = _with_model_description(fmubuild.fmu_path("pd", 1, 2), tmp_path / "alias.fmu", edit)
    r = run_cli_here("run", TABLE1, "--set", f"controller.fmu={fmu}", "-o", tmp_path / "run.mcap")
    assert r.returncode == 2 and said in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_aliases_are_other_names_of_one_variable(reference_fmus, tmp_path):
    """The Reference BouncingBall (FMI 3), whose h has the <Alias> h_ft, as FMPy validates it: an
    output alias is an output port reading the same value reference; a parameter's alias names
    the same parameter (give one of the two).  An FMI 2 alias (the tests' Model Exchange arm's
    position, q's value reference) is read so too.  Two variables of their own sharing a value
    reference stay refused in FMI 3."""
    from fmpy.validation import validate_fmu

    from testbench.components import total_size
    from testbench.components.fmu import FMUComponent, ModelExchangeFMU
    from testbench.errors import BadInput

    ball = reference_fmus["BouncingBall", 3, "mecs"]
    assert validate_fmu(str(ball)) == []
    c = FMUComponent("ball", ball)
    assert [p.name for p in c.outputs] == ["h", "v", "h_ft"]
    c.bind(np.zeros(total_size(c.inputs)), np.zeros(total_size(c.outputs)))
    c.initialize(0)
    try:
        for k in range(100):
            c.step(k * 10_000_000, 10_000_000)
            h, _, h_ft = c.output_buffer
            assert h_ft == h
        assert h < 0.9  # it fell
    finally:
        c.terminate()

    def named_restitution(md: str) -> str:
        return md.replace(
            'max="1" description="Coefficient of restitution"/>', 'max="1"><Alias name="restitution"/></Float64>'
        )

    renamed = _with_model_description(ball, tmp_path / "renamed.fmu", named_restitution)
    c = FMUComponent("ball", renamed, {"restitution": 0.5})
    assert [(vrs, values) for vrs, values, _, _ in c._param_values] == [([6], [0.5])]
    assert "restitution" in c.parameter_names() and "e" in c.parameter_names()
    with pytest.raises(BadInput, match="parameters 'e' and 'restitution' are one variable"):
        FMUComponent("ball", renamed, {"e": 0.6, "restitution": 0.5})
    shared = _with_model_description(
        ball,
        tmp_path / "shared.fmu",
        lambda md: md.replace('name="e" valueReference="6"', 'name="e" valueReference="5"'),
    )
    with pytest.raises(BadInput, match="'g' and 'e' share value reference 5: FMI 3 gives every variable"):
        FMUComponent("ball", shared)

    for fmi in (2, 3):
        arm = ModelExchangeFMU("arm", reference_fmus["me_arm1dof", fmi, "me"])
        names = [p.name for p in arm.outputs]
        assert names == ["q", "v", "m", "tau_applied", "position"]
        arm.bind(np.zeros(total_size(arm.inputs)), np.zeros(total_size(arm.outputs)))
        arm.input_buffer[:] = 1.0
        arm.initialize(0)
        try:
            arm.step(0, 100_000_000)
        finally:
            arm.terminate()
        q, position = arm.output_buffer[0], arm.output_buffer[4]
        assert q > 0 and position == q
