"""Hostile SSP archives (issue 41, "Trust"): a DTD or entity anywhere in the SSD, an SSV or an
FMU's modelDescription.xml, a zip entry whose recorded size or CRC lies, a zip bomb, zip slip, too
many entries.  Each, through the command line: exit 2, one line naming the archive and the entry,
nothing of /etc/passwd in it, no log.  The archives are made here with zipfile and struct."""

from __future__ import annotations

import io
import struct
import zipfile
from pathlib import Path

import pytest
from conftest import run_cli_here
from test_ssp import SSD, SSV

from testbench import fmubuild

DECLARATION = '<?xml version="1.0" encoding="UTF-8"?>'

# what goes after the XML declaration: each one a DTD, so refused wherever it stands
LATE_DOCTYPE = "<!--" + "x" * 5000 + "-->\n" + '<!DOCTYPE x SYSTEM "file:///etc/passwd">\n'
BILLION_LAUGHS = (
    '<!DOCTYPE lolz [<!ENTITY lol "lol">'
    + "".join(f'<!ENTITY lol{i} "{f"&lol{i - 1};" * 10 if i > 1 else "&lol;" * 10}">' for i in range(1, 10))
    + "]>\n"
)
XXE = '<!DOCTYPE x [<!ENTITY xxe SYSTEM "file:///etc/passwd">]>\n'
# where each one's entity is used (a name attribute: read back into a message if it expanded)
USES = {"late DOCTYPE": (LATE_DOCTYPE, None), "billion laughs": (BILLION_LAUGHS, "&lol9;"), "XXE": (XXE, "&xxe;")}


def with_dtd(xml: str, case: str, name_attr: str) -> str:
    """xml with the case's DTD after its declaration and its entity in the attribute name_attr="..."."""
    dtd, use = USES[case]
    out = xml.replace(DECLARATION, DECLARATION + "\n" + dtd, 1)
    return out.replace(f'{name_attr}="', f'{name_attr}="{use}', 1) if use else out


def model_description(fmu: Path) -> str:
    with zipfile.ZipFile(fmu) as z:
        return z.read("modelDescription.xml").decode()


def fmu_bytes(model: str, md: str | None = None) -> bytes:
    """A built FMU's bytes, its modelDescription.xml replaced by md if given."""
    src = fmubuild.build(model, 1, 2)
    if md is None:
        return src.read_bytes()
    buf = io.BytesIO()
    with zipfile.ZipFile(src) as z, zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as out:
        for info in z.infolist():
            out.writestr(info, md.encode() if info.filename == "modelDescription.xml" else z.read(info))
    return buf.getvalue()


def make_ssp(path: Path, ssd: str = SSD, ssv: str = SSV, pd: bytes | None = None, extra=()) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ssd)
        z.writestr("resources/arm.ssv", ssv)
        z.writestr("resources/pd_1.fmu", pd if pd is not None else fmu_bytes("pd"))
        z.writestr("resources/arm1dof_plant_1.fmu", fmu_bytes("arm1dof_plant"))
        for name, data in extra:
            z.writestr(name, data)
    return path


def refused_in_one_line(path: Path, tmp_path: Path, *fragments: str) -> str:
    log = tmp_path / "run.mcap"
    r = run_cli_here("run", path, "--set", "duration=0.01", "-o", log)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-2000:]
    (line,) = r.stderr.strip().splitlines()
    for fragment in fragments:
        assert fragment in line, line
    assert "root:" not in line and len(line) < 2000, line  # (nothing of /etc/passwd read into it)
    assert not log.exists()
    return line


@pytest.mark.parametrize("case", list(USES))
def test_a_dtd_in_the_ssd_is_refused_wherever_it_stands(tmp_path, built_fmus, case):
    ssp = make_ssp(tmp_path / "x.ssp", ssd=with_dtd(SSD, case, "name"))
    refused_in_one_line(ssp, tmp_path, f"{ssp}!SystemStructure.ssd:", "a DOCTYPE declaration: refused")


@pytest.mark.parametrize("case", list(USES))
def test_a_dtd_in_an_ssv_is_refused_naming_the_archive_and_the_entry(tmp_path, built_fmus, case):
    ssp = make_ssp(tmp_path / "x.ssp", ssv=with_dtd(SSV, case, "name"))
    refused_in_one_line(ssp, tmp_path, f"{ssp}!resources/arm.ssv:", "a DOCTYPE declaration: refused")


@pytest.mark.parametrize("case", list(USES))
def test_a_dtd_in_an_fmus_model_description_inside_an_ssp_is_refused(tmp_path, built_fmus, case):
    md = with_dtd(model_description(fmubuild.build("pd", 1, 2)), case, "description")
    ssp = make_ssp(tmp_path / "x.ssp", pd=fmu_bytes("pd", md))
    refused_in_one_line(
        ssp, tmp_path, f"{ssp}!resources/pd_1.fmu!modelDescription.xml:", "a DOCTYPE declaration: refused"
    )


def test_an_entity_declaration_in_a_comment_or_a_value_is_not_a_declaration(tmp_path, built_fmus):
    """The parser, not a byte search: '<!ENTITY' in a comment or an attribute is text (the old
    check refused it)."""
    ssd = SSD.replace('name="loop">', 'name="loop" description="&lt;!ENTITY a b&gt;"><!-- <!ENTITY x "y"> -->', 1)
    r = run_cli_here("run", make_ssp(tmp_path / "x.ssp", ssd=ssd), "--set", "duration=0.01", "-o", tmp_path / "r.mcap")
    assert r.returncode == 0, r.stderr


# -- zip entries that lie: the central directory against the bytes ------------------------------


def central_entry(raw: bytes | bytearray, name: str) -> int:
    """The offset of name's central directory record."""
    at = raw.find(b"PK\x01\x02")
    while at >= 0:
        n = struct.unpack_from("<H", raw, at + 28)[0]
        if raw[at + 46 : at + 46 + n] == name.encode():
            return at
        at = raw.find(b"PK\x01\x02", at + 4)
    raise KeyError(name)


def patched(path: Path, name: str, **fields: int) -> Path:
    """The archive with name's central directory record changed: crc, compress_size, file_size."""
    raw = bytearray(path.read_bytes())
    at = central_entry(raw, name)
    for field, offset in (("crc", 16), ("compress_size", 20), ("file_size", 24)):
        if field in fields:
            struct.pack_into("<I", raw, at + offset, fields[field])
    path.write_bytes(bytes(raw))
    return path


def info_of(path: Path, name: str) -> zipfile.ZipInfo:
    with zipfile.ZipFile(path) as z:
        return z.getinfo(name)


def data_offset(path: Path, info: zipfile.ZipInfo) -> int:
    raw = path.read_bytes()
    n, extra = struct.unpack_from("<HH", raw, info.header_offset + 26)
    return info.header_offset + 30 + n + extra


def flipped(path: Path, name: str) -> Path:
    """One byte in the middle of name's compressed data flipped."""
    info = info_of(path, name)
    raw = bytearray(path.read_bytes())
    raw[data_offset(path, info) + info.compress_size // 2] ^= 0xFF
    path.write_bytes(bytes(raw))
    return path


def renamed_locally(path: Path, name: str) -> Path:
    """name's local header naming another file (of the same length) than its central record."""
    info = info_of(path, name)
    raw = bytearray(path.read_bytes())
    at = info.header_offset + 30
    raw[at : at + len(name)] = name.upper().encode()
    path.write_bytes(bytes(raw))
    return path


LIES = {
    "a smaller recorded size": (
        lambda p, n: patched(p, n, file_size=info_of(p, n).file_size - 100),
        "Bad CRC-32",
    ),
    "a larger recorded size": (
        lambda p, n: patched(p, n, file_size=info_of(p, n).file_size + 100),
        "its central directory says",
    ),
    "a wrong CRC": (lambda p, n: patched(p, n, crc=info_of(p, n).CRC ^ 1), "Bad CRC-32"),
    "a corrupt deflate stream": (flipped, ""),
    "a truncated compressed size": (
        lambda p, n: patched(p, n, compress_size=info_of(p, n).compress_size // 2),
        "",
    ),
    "a local header naming another file": (renamed_locally, "differ"),
}


@pytest.mark.parametrize("entry", ["SystemStructure.ssd", "resources/arm.ssv", "resources/pd_1.fmu"])
@pytest.mark.parametrize("lie", list(LIES))
def test_an_entry_that_lies_is_one_line_naming_the_ssp_archive_and_the_entry(tmp_path, built_fmus, lie, entry):
    make, said = LIES[lie]
    ssp = make(make_ssp(tmp_path / "x.ssp"), entry)
    refused_in_one_line(ssp, tmp_path, f"{ssp}: damaged SSP archive: entry '{entry}'", said)


@pytest.mark.parametrize(
    "extra, said",
    [
        (
            [("resources/../../evil.txt", b"x")],
            "the SSP archive's entry 'resources/../../evil.txt' has a '..' component",
        ),
        ([("/tmp/testbench-evil", b"x")], "the SSP archive's entry '/tmp/testbench-evil' has an absolute path"),
        ([("resources/zeros.bin", bytes(40 << 20))], "the SSP archive's entry 'resources/zeros.bin' expands"),
        ([(f"resources/{i}.txt", b"") for i in range(10_001)], "the SSP archive has 10005 entries"),
    ],
    ids=["zip slip", "absolute path", "zip bomb", "too many entries"],
)
def test_an_unsafe_ssp_archive_is_called_an_ssp_archive(tmp_path, built_fmus, extra, said):
    ssp = make_ssp(tmp_path / "x.ssp", extra=extra)
    line = refused_in_one_line(ssp, tmp_path, str(ssp), said)
    assert "FMU archive" not in line


def test_an_unsafe_fmu_inside_an_ssp_is_called_an_fmu_archive_by_its_place_in_the_ssp(tmp_path, built_fmus):
    src = fmubuild.build("pd", 1, 2)
    buf = io.BytesIO()
    with zipfile.ZipFile(src) as z, zipfile.ZipFile(buf, "w") as out:
        for info in z.infolist():
            out.writestr(info, z.read(info))
        out.writestr("resources/../../evil.txt", b"x")
    ssp = make_ssp(tmp_path / "x.ssp", pd=buf.getvalue())
    refused_in_one_line(
        ssp, tmp_path, f"{ssp}!resources/pd_1.fmu: the FMU archive's entry 'resources/../../evil.txt' has a '..'"
    )


def test_a_scenario_naming_a_hostile_ssp_says_both(tmp_path, built_fmus):
    ssp = make_ssp(tmp_path / "x.ssp", ssv=with_dtd(SSV, "XXE", "name"))
    scenario = tmp_path / "s.yaml"
    scenario.write_text("name: s\nsystem: x.ssp\nduration: 0.01\ndt: 0.001\nbus: none\n")
    refused_in_one_line(scenario, tmp_path, "s.yaml:2: system: ", f"{ssp}!resources/arm.ssv:2: a DOCTYPE declaration")


def test_a_huge_attribute_is_cut_in_its_message(tmp_path, built_fmus):
    ssp = make_ssp(tmp_path / "x.ssp", ssd=SSD.replace('version="1.0" name="loop"', f'version="{"9" * 3_000_000}"'))
    refused_in_one_line(ssp, tmp_path, f"{ssp}!SystemStructure.ssd: SSP version '999", "(3,000,000 characters)")


def test_a_bare_ssd_over_16_mib_is_refused_before_it_is_read(tmp_path):
    from testbench import ssp
    from testbench.errors import BadInput

    big = tmp_path / "big.ssd"
    with open(big, "wb") as f:
        f.truncate(ssp.MAX_XML_BYTES + 1)
    with pytest.raises(BadInput, match=r"big.ssd: 16,777,217 bytes: larger than an SSP file this bench reads"):
        ssp.read(big)
