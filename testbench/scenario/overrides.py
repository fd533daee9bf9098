"""``--set KEY=VALUE``: one assignment applied to a scenario's data before it is validated."""

from __future__ import annotations

from typing import Any

from ..errors import BadInput
from .yamlio import KeyPath, parse_yaml


def shown(option: str) -> str:
    """An option as a message shows it: as typed, or quoted with escapes if it holds a line break
    or another control character (a message stays one line a problem); cut at 200 characters,
    its length said."""
    text = option if option.isprintable() else repr(option)
    return text if len(text) <= 200 else f"{text[:197]}... ({len(option):,} characters)"


def key_path(key: str) -> KeyPath:
    """The key path a --set KEY names: its parts between dots, a number an element of a list;
    the keys of wiring and can.signals hold dots themselves ("controller.m", "controller.tau[1]"):
    what follows them is one key, e.g. --set wiring.controller.m=plant.m."""
    parts: list[str | int] = [int(p) if p.isdigit() else p for p in key.strip().split(".")]
    for prefix in (("wiring",), ("can", "signals")):
        n = len(prefix)
        if tuple(parts[:n]) == prefix and len(parts) > n + 1:
            parts = [*list(prefix), ".".join(map(str, parts[n:]))]
    return tuple(parts)


def apply_override(data: dict[Any, Any], assignment: str) -> KeyPath:
    """Apply one "a.b.c=value" (value parsed as YAML) to data; returns the key path."""
    key, eq, raw = assignment.partition("=")
    if not eq or not key.strip():
        raise BadInput(f"--set {shown(assignment)}: expected key=value, e.g. --set controller.params.kp=400")
    value, _ = parse_yaml(raw, f"--set {shown(assignment)}")  # with the document's limits (depth, aliases, sizes)
    if any(c.isspace() for c in key):
        raise BadInput(
            f"--set {shown(assignment)}: a key has no spaces or line breaks in it "
            f"({key!r}); e.g. --set controller.params.kp=400"
        )
    parts = list(key_path(key))
    node: Any = data
    for i, p in enumerate(parts):
        if isinstance(p, int) and not (isinstance(node, list) and p < len(node)):
            where = ".".join(map(str, parts[:i])) or "the scenario"
            raise BadInput(
                f"--set {shown(assignment)}: {'.'.join(map(str, parts[: i + 1]))} does not exist "
                f"({where} has no element {p}" + ("" if isinstance(node, list) else ": it is not a list") + ")"
            )
        if i == len(parts) - 1:
            break
        if isinstance(node, dict):
            node = node.setdefault(p, {})
        elif isinstance(node, list) and isinstance(p, int) and p < len(node):
            node = node[p]
        else:
            raise BadInput(f"--set {shown(assignment)}: {'.'.join(map(str, parts[: i + 1]))} does not exist")
    last = parts[-1]
    if isinstance(node, dict):
        node[last] = value
    elif isinstance(node, list) and isinstance(last, int) and last < len(node):
        node[last] = value
    else:
        raise BadInput(f"--set {shown(assignment)}: {key} does not exist")
    return tuple(parts)
