"""An SSP's files: where they are read from (an ``.ssp`` archive, or the folder of a bare ``.ssd``)
and their XML, parsed as untrusted input with each element's line kept for the errors.

``SspSource`` reads the files an SSD names (its SSV files, its FMUs) from the archive or beside the
bare file: the archive's entries go through testbench.components.fmu.archive's checks (said as the
SSP archive's: zip slip, bombs, an entry whose size or CRC lies), and an FMU inside it is extracted
into a folder named by the archive's sha256 and checked as an FMU archive named
``x.ssp!resources/pd.fmu``.  ``parse_xml`` goes through testbench.untrusted_xml (no DOCTYPE or
entity declaration anywhere, at most MAX_XML_BYTES a file); ``at_line`` says an element's
``file:line``.  testbench.ssp (the system) and testbench.ssp_params (its parameter bindings) read
through them.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from .errors import BadInput

MAX_XML_BYTES = 16 * 1024 * 1024
SSD_NAME = "SystemStructure.ssd"

# id(element) -> its line, for every element parse_xml made (an element alive has its own entry)
_LINES: dict[int, int] = {}


def local(tag: str) -> str:
    """An element's tag without its namespace."""
    return tag.rsplit("}", 1)[-1]


def children(el: ET.Element | None, name: str) -> list[ET.Element]:
    """The element's children of one local name (none of no element)."""
    return [c for c in el if local(c.tag) == name] if el is not None else []


def child(el: ET.Element | None, name: str) -> ET.Element | None:
    found = children(el, name)
    return found[0] if found else None


def parse_xml(data: bytes, where: str) -> ET.Element:
    """An SSD or SSV file's root (testbench.untrusted_xml: no DTD or entity anywhere), each
    element's line kept for at_line."""
    from .untrusted_xml import parse

    return parse(data, where, _LINES, MAX_XML_BYTES)


def at_line(where: str, el: ET.Element | None) -> str:
    """'file:line' of an element (the file alone where its line is not known)."""
    line = _LINES.get(id(el)) if el is not None else None
    return f"{where}:{line}" if line is not None else where


class SspSource:
    """Where the SSD's relative paths lead: into an archive, or beside a bare .ssd."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.zip: zipfile.ZipFile | None = None
        self.base = path.parent
        self.digest: str | None = None  # the archive's sha256 (its FMUs' extraction folder), once read
        if path.suffix.lower() == ".ssp":
            from .components.fmu.archive import check_entries, open_archive

            if not zipfile.is_zipfile(path):
                raise BadInput(f"{path}: not an SSP archive (not a zip file)")
            self.zip = open_archive(path, "SSP")
            check_entries(path, self.zip, "SSP")

    def name_of(self, rel: str) -> str:
        """How errors name a file the SSD refers to: ``x.ssp!rel``, or its path beside the .ssd."""
        return f"{self.path}!{rel}" if self.zip is not None else str(self.base / rel)

    def read(self, rel: str, where: str) -> bytes:
        rel = rel.removeprefix("./")
        if self.zip is not None:
            from .components.fmu.archive import read_entry

            if rel not in self.zip.NameToInfo:
                raise BadInput(f"{where}: {rel} is not in {self.path}")
            return read_entry(self.path, self.zip, rel, "SSP", MAX_XML_BYTES)
        p = self.base / rel
        if not p.is_file():
            raise BadInput(f"{where}: {rel} not found beside {self.path}")
        if p.stat().st_size > MAX_XML_BYTES:
            raise BadInput(f"{where}: {p} is larger than an SSP file this bench reads")
        return p.read_bytes()

    def fmu(self, rel: str, where: str) -> Path:
        """The FMU a component names, as a file: beside a bare .ssd, or extracted from the archive
        (once per archive content: a folder named by its sha256, under the build folder), its
        entries and model description checked as an FMU archive named ``x.ssp!rel``."""
        from .components.fmu.archive import check_fmu_archive, copy_entry

        rel = rel.removeprefix("./")
        if self.zip is None:
            p = self.base / rel
            if not p.is_file():
                raise BadInput(f"{where}: FMU {rel} not found beside {self.path}")
            return p.resolve()
        try:
            info = self.zip.getinfo(rel)
        except KeyError:
            raise BadInput(f"{where}: FMU {rel} is not in {self.path}") from None
        from .fmubuild import build_dir

        if self.digest is None:  # (once an archive, however many components it has)
            self.digest = hashlib.sha256(self.path.read_bytes()).hexdigest()[:16]
        folder = build_dir() / "ssp" / self.digest  # (under the build folder: $TESTBENCH_BUILD_DIR's own)
        target = folder / rel
        if not target.is_file():
            target.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=".part-")
            try:
                with os.fdopen(fd, "wb") as out:
                    copy_entry(self.path, self.zip, info, out.write, "SSP")
                os.replace(tmp, target)
            finally:
                if os.path.exists(tmp):
                    os.unlink(tmp)
        check_fmu_archive(target, f"{self.path}!{rel}")
        return target
