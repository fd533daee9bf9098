"""YAML as scenarios read it: YAML 1.2 numbers, the line of every node, and limits (depth,
aliases, size) so that a hostile document is refused rather than expanded."""

from __future__ import annotations

import json
import os
import pickle
import re
import stat
import unicodedata
from pathlib import Path
from typing import Any

import yaml

from ..errors import BadInput


class Yaml12Loader(yaml.SafeLoader):
    """yaml.SafeLoader that also reads 1e3 and 1e-9 as floats (YAML 1.2 does; PyYAML's 1.1 rules
    would make them strings, a trap for gains and tolerances)."""


_FLOAT_1_2 = re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$")
Yaml12Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_1_2, list("-+0123456789"))

if getattr(yaml, "__with_libyaml__", False):

    class _Yaml12Composer(yaml.CSafeLoader):
        """The same resolution over libyaml's parser: a 2.6 MB document composes in a fraction of
        a second instead of 9-20 s (the limits below then apply to what it composed)."""

    _Yaml12Composer.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_1_2, list("-+0123456789"))
else:  # (PyYAML built without libyaml: the pure-Python parser)
    _Yaml12Composer = Yaml12Loader  # type: ignore[misc,assignment]  # (one name, whichever parser there is)


KeyPath = tuple[str | int, ...]  # a key's path in the document: ("controller", "params", "kp")
Lines = dict[KeyPath, tuple[str, int]]  # key path -> (file, line)

MAX_DEPTH = 64  # nesting of a scenario document
MAX_NODES = 1_000_000  # YAML nodes after alias expansion (an alias bomb is refused, not expanded)
MAX_FILE_BYTES = 16 * 1024 * 1024


class _Budget:
    def __init__(self, source: str) -> None:
        self.source, self.nodes = source, 0
        self.active: set[int] = set()
        self.loader = Yaml12Loader("")  # one loader for every scalar (one a scalar made 1e5-element lists slow)


def _construct(node: yaml.Node, path: KeyPath, lines: Lines, source: str, budget: _Budget | None = None) -> Any:
    if budget is None:
        budget = _Budget(source)
    budget.nodes += 1
    where = f"{budget.source}:{node.start_mark.line + 1}"
    if budget.nodes > MAX_NODES:
        raise BadInput(
            f"{where}: the document expands to more than {MAX_NODES:,} YAML nodes (aliases included): "
            f"too large for a scenario"
        )
    if len(path) > MAX_DEPTH:
        raise BadInput(f"{where}: nested deeper than {MAX_DEPTH} levels: not a scenario")
    if id(node) in budget.active:
        raise BadInput(f"{where}: an alias refers to a node that contains it (a recursive YAML structure)")
    lines.setdefault(path, (budget.source, node.start_mark.line + 1))
    if isinstance(node, (yaml.MappingNode, yaml.SequenceNode)):
        budget.active.add(id(node))
        try:
            return _construct_collection(node, path, lines, budget)
        finally:
            budget.active.discard(id(node))
    assert isinstance(node, yaml.ScalarNode)  # (the composer makes mappings, sequences and scalars only)
    return _scalar(node, budget)


def _construct_collection(node: yaml.Node, path: KeyPath, lines: Lines, budget: _Budget) -> Any:
    source = budget.source
    if isinstance(node, yaml.MappingNode):
        out = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                raise BadInput(f"{source}:{key_node.start_mark.line + 1}: mapping keys must be scalars")
            if key_node.tag == "tag:yaml.org,2002:merge":
                raise BadInput(
                    f"{source}:{key_node.start_mark.line + 1}: YAML merge keys (<<) are not supported "
                    f"in scenarios: use base: FILE to extend another scenario"
                )
            key = _scalar(key_node, budget)
            if key in out:
                raise BadInput(f"{source}:{key_node.start_mark.line + 1}: duplicate key {key!r}")
            out[key] = _construct(value_node, (*path, key), lines, source, budget)
        return out
    return [_construct(n, (*path, i), lines, source, budget) for i, n in enumerate(node.value)]


def _scalar(node: yaml.ScalarNode, budget: _Budget | None = None) -> Any:
    """The Python value of one scalar node, resolved as yaml.safe_load would."""
    loader = budget.loader if budget is not None else Yaml12Loader("")
    try:
        value = loader.construct_object(node, deep=True)
    except (yaml.YAMLError, ValueError) as e:  # a bad !!binary, a 5,000-digit integer, ...
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise BadInput(
            f"{budget.source if budget else '<scenario>'}:{node.start_mark.line + 1}: "
            f"not a value a scenario takes: {first}"
        ) from None
    finally:
        loader.constructed_objects.clear()
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 2**63:
        raise BadInput(
            f"{budget.source if budget else '<scenario>'}:{node.start_mark.line + 1}: the integer "
            f"{str(value)[:20]}... is too large (at most 2**63)"
        )
    if not isinstance(value, (str, int, float, bool, type(None))):
        raise BadInput(
            f"{budget.source if budget else '<scenario>'}:{node.start_mark.line + 1}: a "
            f"{type(value).__name__} value (tag {node.tag}) is not a value a scenario takes"
        )
    return value


# Documents parsed before, as pickles (a fresh copy each time: the loader changes the data).  A
# campaign loads one file with a thousand override sets; the pure-Python YAML parser was 90 % of it.
_PARSED: dict[tuple[str, str], bytes] = {}
_PARSED_MAX = 64


def parse_yaml(text: str, source: str) -> tuple[Any, Lines]:
    """The YAML document as Python data and a map from key path to line number."""
    key = (text, source)
    hit = _PARSED.get(key)
    if hit is not None:
        parsed: tuple[Any, Lines] = pickle.loads(hit)
        return parsed
    out = _parse_yaml(text, source)
    if len(text) > 40:  # (a --set value is parsed once: not worth keeping)
        if len(_PARSED) >= _PARSED_MAX:
            _PARSED.pop(next(iter(_PARSED)))
        _PARSED[key] = pickle.dumps(out, protocol=pickle.HIGHEST_PROTOCOL)
    return out


def _parse_yaml(text: str, source: str) -> tuple[Any, Lines]:
    try:
        _prescan(text, source)
        node = yaml.compose(text, Loader=_Yaml12Composer)
    except RecursionError:
        raise BadInput(f"{source}: nested too deeply to be a scenario") from None
    except yaml.reader.ReaderError as e:  # a control character: named, with its line and column, on one line
        line = text.count("\n", 0, e.position) + 1
        column = e.position - (text.rfind("\n", 0, e.position) + 1) + 1
        code = e.character if isinstance(e.character, int) else ord(e.character)
        name = (
            unicodedata.name(chr(code), "a control character")
            if code >= 32
            else ("NUL" if code == 0 else "a control character")
        )
        raise BadInput(f"{source}:{line}:{column}: U+{code:04X} ({name}) is not allowed in a scenario") from None
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        where = f"{source}:{mark.line + 1}:{mark.column + 1}" if mark else source
        raise BadInput(f"{where}: malformed YAML: {e.problem or e.context}") from None
    except yaml.YAMLError as e:
        raise BadInput(f"{source}: malformed YAML: {e}") from None
    lines: Lines = {}
    if node is None:
        return None, lines
    return _construct(node, (), lines, source), lines


def _line(mark: Any) -> int:
    """A mark's line, 1-based (0: the event has none)."""
    return mark.line + 1 if mark is not None else 0


def _prescan(text: str, source: str) -> None:
    """The node count with aliases expanded, from libyaml's event stream, before anything is
    composed: an alias bomb is refused as soon as the count passes MAX_NODES (a 2.6 MB alias
    list in under a second; composing and constructing it first took 9-20 s).  An alias to a
    collection still open is a recursive structure, refused here too."""
    stack: list[list[Any]] = []  # open collections: [expanded size so far, anchor]
    anchors: dict[str, int] = {}
    running = 0
    for event in yaml.parse(text, Loader=_Yaml12Composer):
        if isinstance(event, (yaml.ScalarEvent, yaml.AliasEvent, yaml.SequenceStartEvent, yaml.MappingStartEvent)):
            if isinstance(event, yaml.AliasEvent):
                if any(anchor == event.anchor for _, anchor in stack):
                    raise BadInput(
                        f"{source}:{_line(event.start_mark)}: an alias refers to a node that contains "
                        f"it (a recursive YAML structure)"
                    )
                size = anchors.get(event.anchor or "", 1)
            else:
                size = 1
            running += size
            if running > MAX_NODES:
                raise BadInput(
                    f"{source}:{_line(event.start_mark)}: the document expands to more than "
                    f"{MAX_NODES:,} YAML nodes (aliases included): too large for a scenario"
                )
            if isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
                stack.append([1, event.anchor])
                continue
            if isinstance(event, yaml.ScalarEvent) and event.anchor is not None:
                anchors[event.anchor] = 1
            if stack:
                stack[-1][0] += size
        elif isinstance(event, (yaml.SequenceEndEvent, yaml.MappingEndEvent)) and stack:
            size, anchor = stack.pop()
            if anchor is not None:
                anchors[anchor] = size
            if stack:
                stack[-1][0] += size


def read_text(path: Path, what: str = "scenario file") -> str:
    """A scenario (or base) file's text: a regular file of at most MAX_FILE_BYTES in UTF-8, or
    BadInput (a FIFO would block, /dev/zero never end)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise BadInput(f"{path}: {what} not found") from None
    except (OSError, ValueError) as e:  # ValueError: a NUL byte in the path
        raise BadInput(f"{path!r}: cannot read the {what}: {e}") from None
    if not stat.S_ISREG(st.st_mode):
        raise BadInput(f"{path}: not a regular file (a FIFO, device or folder): a {what} is a YAML file")
    if st.st_size > MAX_FILE_BYTES:
        raise BadInput(f"{path}: {st.st_size:,} bytes: larger than a {what} can be ({MAX_FILE_BYTES:,})")
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise BadInput(
            f"{path}: not UTF-8 text (byte {e.start}: {data[e.start : e.start + 1]!r}); save the {what} as UTF-8"
        ) from None
    except OSError as e:
        raise BadInput(f"{path}: cannot read the {what}: {e.strerror or e}") from None


def json_quote(text: str) -> str:
    return json.dumps(text)
