"""testbench.untrusted_xml: the one parser of XML from archives refuses a DTD wherever it stands,
entities, external entities and deep nesting, and keeps each element's line."""

from __future__ import annotations

import re

import pytest

from testbench.errors import BadInput
from testbench.untrusted_xml import MAX_DEPTH, parse


@pytest.mark.parametrize(
    "doc, said",
    [
        (
            b"<!--" + b"x" * 5000 + b'-->\n<!DOCTYPE a SYSTEM "file:///etc/passwd"><a/>',
            "f.xml:2: a DOCTYPE declaration",
        ),
        (b"  \n\n<!DOCTYPE a []><a/>", "f.xml:3: a DOCTYPE declaration"),
        (b'<!DOCTYPE a [<!ENTITY e SYSTEM "file:///etc/passwd">]><a>&e;</a>', "f.xml:1: a DOCTYPE declaration"),
        (b'<!DOCTYPE a [<!ENTITY % p SYSTEM "http://example.invalid/x">%p;]><a/>', "f.xml:1: a DOCTYPE declaration"),
        (b"<a>&undefined;</a>", "f.xml: not well-formed XML: undefined entity"),
        (
            b"<a>" * (MAX_DEPTH + 1) + b"</a>" * (MAX_DEPTH + 1),
            f"f.xml:1: elements nested deeper than {MAX_DEPTH} levels",
        ),
        (b"<a><b></a>", "f.xml: not well-formed XML: mismatched tag"),
    ],
    ids=["after a 5 kB comment", "after blank lines", "XXE", "parameter entity", "undefined", "deep", "mismatched"],
)
def test_refused_with_the_line(doc, said):
    with pytest.raises(BadInput, match="^" + re.escape(said)) as e:
        parse(doc, "f.xml")
    assert "root:" not in str(e.value)


def test_a_plain_document_keeps_namespaces_text_and_lines():
    lines: dict[int, int] = {}
    root = parse(b'<?xml version="1.0"?>\n<r xmlns="http://x/">\n  <c k="&lt;!ENTITY">t&amp;</c>\n</r>', "f", lines)
    (child,) = list(root)
    assert root.tag == "{http://x/}r" and child.get("k") == "<!ENTITY" and child.text == "t&"
    assert lines[id(root)] == 2 and lines[id(child)] == 3


def test_size_limit():
    with pytest.raises(BadInput, match="f: 101 bytes: larger than an XML file this bench reads"):
        parse(b"<a>" + b"x" * 94 + b"</a>", "f", max_bytes=100)
