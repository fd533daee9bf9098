"""The two kinds of failure the command line tells apart (DESIGN.md, exit codes), and how a
message shows what it is about.

``BadInput`` (exit 2): the user's files or options are wrong; the message names the file, field
or line and what was expected.  ``RunFailed`` (exit 1): the input was fine but the run or a check
failed; the log is still written and marked.  ``Interrupted`` (exit 130): a signal stopped it.

A message quotes what the input held through ``shown_value`` (a value cut to about
MAX_VALUE_CHARS with its size said), and the command line prints every line of a message
through ``bounded`` (at most MAX_MESSAGE_CHARS): a hostile file's 3 MB string or million-element
list is never echoed whole.
"""

from __future__ import annotations

import itertools

MAX_VALUE_CHARS = 200  # of one value a message quotes
MAX_MESSAGE_CHARS = 2000  # of one line of a message, whatever it quotes


class BadInput(Exception):
    """Bad input: exit code 2, a one-line message, no traceback."""


class RunFailed(Exception):
    """The run or a check failed: exit code 1."""


class Interrupted(KeyboardInterrupt):
    """A signal (SIGINT, SIGTERM, SIGHUP) stopped the command: exit code 130.

    A subclass on purpose: CPython marks an exception of exactly KeyboardInterrupt that leaves
    code run by exec (a dataclass or a named tuple being made, at any import) as unhandled even
    when it is caught further up, and then ends the process by SIGINT whatever main returned
    (returncode -2 where 130 was meant).  Every ``except KeyboardInterrupt`` still catches it."""


_BRACKETS = {list: "[]", tuple: "()", set: "{}", frozenset: "{}", dict: "{}"}


def shown_value(value: object, limit: int = MAX_VALUE_CHARS) -> str:
    """A value as a message quotes it: its repr, or, where that is longer than about limit
    characters, its start and its size: ``[0.1, 0.2, ... (120,000 elements)]``,
    ``'aaaa...' (3,800,000 characters)``.  Never builds the whole repr of a large value."""
    if isinstance(value, (str, bytes)):
        if len(value) <= limit:
            text = repr(value)
            if len(text) <= limit + 2:
                return text
        start = repr(value[: max(1, limit // 2)])
        unit = "characters" if isinstance(value, str) else "bytes"
        return f"{start[:-1]}...{start[-1]} ({len(value):,} {unit})"
    brackets = next((b for t, b in _BRACKETS.items() if isinstance(value, t)), None)
    if brackets is not None:
        assert isinstance(value, (list, tuple, set, frozenset, dict))
        items = iter(value.items()) if isinstance(value, dict) else iter(value)
        parts: list[str] = []
        used = 0
        for item in itertools.islice(items, limit):
            budget = max(limit - used, 8)
            if isinstance(item, tuple) and isinstance(value, dict):
                part = f"{shown_value(item[0], budget)}: {shown_value(item[1], budget)}"
            else:
                part = shown_value(item, budget)
            if parts and used + len(part) > limit:
                break
            parts.append(part)  # (the first always: a nested value shows its start)
            used += len(part) + 2
        if len(parts) == len(value):
            if isinstance(value, (set, frozenset)) and not parts:
                return repr(value)
            text = ", ".join(parts) + ("," if isinstance(value, tuple) and len(value) == 1 else "")
            return f"{brackets[0]}{text}{brackets[1]}"
        n = len(value)
        unit = ("key" if isinstance(value, dict) else "element") + ("s" if n != 1 else "")
        return f"{brackets[0]}{', '.join([*parts, '...'])} ({n:,} {unit}){brackets[1]}"
    try:
        text = repr(value)
    except ValueError:  # an integer too long for its decimal repr (Python's 4,300-digit limit)
        return f"an integer of {value.bit_length():,} bits" if isinstance(value, int) else "a value"
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text):,} characters)"


def bounded(message: object, limit: int = MAX_MESSAGE_CHARS) -> str:
    """A message as the command line prints it: each line at most limit characters, a longer one
    cut with its length said (the last guard: a value quoted whole somewhere is still cut here)."""
    lines = str(message).split("\n")
    out = []
    for line in lines:
        if len(line) > limit:
            tail = f"... (a line of {len(line):,} characters, cut)"
            line = line[: limit - len(tail)] + tail
        out.append(line)
    return "\n".join(out)
