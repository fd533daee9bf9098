"""XML from files of unknown origin (an SSP archive's SSD and SSV files, an FMU's
modelDescription.xml and terminalsAndIcons.xml): one parser, configured to refuse what makes XML
dangerous wherever it appears in the document.

``parse(data, where)`` gives the ElementTree root, or ``BadInput`` naming ``where`` (the file,
``archive!entry`` inside a zip) and the line: a DOCTYPE (after any comment or whitespace, not
only in the first bytes), an entity or notation declaration, a reference to an external entity
(an XXE reading ``/etc/passwd``), more than MAX_BYTES, elements nested deeper than MAX_DEPTH, or
XML that is not well-formed.  Refusing the DOCTYPE itself refuses every entity bomb and every
external entity, since entities are declared only there; the handlers for the declarations and
external references stand behind it.  Without a DOCTYPE, ``&name;`` is an undefined entity:
not well-formed.

expat directly, not ``xml.etree``'s parser: each element keeps its line (``lines``), so that
the callers' errors cite the element.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
import xml.parsers.expat

from .errors import BadInput

MAX_BYTES = 16 * 1024 * 1024  # of one XML file
MAX_DEPTH = 256  # of nested elements (an SSD's nested systems recurse through them)


class _Refused(Exception):
    """What a handler found, said where the parser stopped."""


def _refuse(what: str):
    def handler(*_args) -> None:
        raise _Refused(f"{what}: refused (a DTD or entity in XML from an archive: entity expansion, external files)")

    return handler


def parse(data: bytes, where: str, lines: dict[int, int] | None = None, max_bytes: int = MAX_BYTES) -> ET.Element:
    """The document's root element; lines (if given) gets id(element) -> its line for each element."""
    if len(data) > max_bytes:
        raise BadInput(f"{where}: {len(data):,} bytes: larger than an XML file this bench reads ({max_bytes:,})")
    builder = ET.TreeBuilder()
    parser = xml.parsers.expat.ParserCreate(namespace_separator="}")
    parser.SetParamEntityParsing(xml.parsers.expat.XML_PARAM_ENTITY_PARSING_NEVER)
    parser.StartDoctypeDeclHandler = _refuse("a DOCTYPE declaration")
    parser.EntityDeclHandler = _refuse("an entity declaration")
    parser.UnparsedEntityDeclHandler = _refuse("an entity declaration")
    parser.NotationDeclHandler = _refuse("a notation declaration")
    parser.ExternalEntityRefHandler = _refuse("an external entity")
    depth = 0

    def name(n: str) -> str:  # expat's "uri}local" is ElementTree's "{uri}local"
        return "{" + n if "}" in n else n

    def start(tag: str, attrs: dict[str, str]) -> None:
        nonlocal depth
        depth += 1
        if depth > MAX_DEPTH:
            raise _Refused(f"elements nested deeper than {MAX_DEPTH} levels")
        el = builder.start(name(tag), {name(k): v for k, v in attrs.items()})
        if lines is not None:
            lines[id(el)] = parser.CurrentLineNumber

    def end(tag: str) -> None:
        nonlocal depth
        depth -= 1
        builder.end(name(tag))

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CharacterDataHandler = builder.data
    try:
        parser.Parse(data, True)
        return builder.close()
    except _Refused as e:
        raise BadInput(f"{where}:{parser.CurrentLineNumber}: {e}") from None
    except (xml.parsers.expat.ExpatError, ET.ParseError) as e:
        raise BadInput(f"{where}: not well-formed XML: {e}") from None
