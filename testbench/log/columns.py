"""A topic's JSON rows read back as the columns of one float64 array.

A row is a message like ``{"t":0.25,"q":[..],"v":[..],"tau":[..]}``: its *layout* is its keys in
order, each with a width (0 for a number, n for an array of n).  ``read_rows(messages, layout)``
gives a (messages, total width) array, null read as NaN, or None where a message is not of that
layout (the caller then reads it as JSON, saying what it says of such a log).  ``joint_states``
cuts the arm's ``t, q, v, tau`` out of such an array.

The C path (_speedups' parse_rows, testbench/_speedups/reading.c) parses the text straight into
the array and takes only the writer's plain form; where it declines, or is not built, the Python
twin ``py_read_rows`` reads each message through orjson.  The two give the same array
(tests/test_speedups.py): a full-length log of the PUMA experiments, 200,001 rows, is read in a
fraction of what building their dicts took.
"""

from __future__ import annotations

import math

import numpy as np
import orjson

from ..speedups import speedups

Layout = tuple[tuple[bytes, int], ...]
JOINT_STATE_KEYS = (b"t", b"q", b"v", b"tau")


def layout_of(message: bytes) -> Layout | None:
    """The layout of one row (its keys in order, each 0 for a number or its array's length), or
    None when it is not a row of numbers and arrays of numbers."""
    try:
        row = orjson.loads(message)
    except orjson.JSONDecodeError:
        return None
    if type(row) is not dict or not row:
        return None
    layout = []
    for key, value in row.items():
        if type(value) is list:
            if not value:
                return None
            layout.append((key.encode(), len(value)))
        elif value is None or type(value) in (int, float):
            layout.append((key.encode(), 0))
        else:
            return None
    return tuple(layout)


def width_of(layout: Layout) -> int:
    return sum(w or 1 for _, w in layout)


def py_read_rows(messages: list[tuple[int, bytes]], layout: Layout) -> np.ndarray | None:
    """The Python twin of read_rows: every message through orjson."""
    keys = [k.decode() for k, _ in layout]
    out = np.empty((len(messages), width_of(layout)))
    for i, (_, data) in enumerate(messages):
        try:
            row = orjson.loads(data)
        except orjson.JSONDecodeError:
            return None
        if type(row) is not dict or list(row) != keys:
            return None
        cells: list[float] = []
        for key, (_, width) in zip(keys, layout, strict=True):
            value = row[key]
            values = [value] if width == 0 else value
            if width and (type(value) is not list or len(value) != width):
                return None
            for x in values:
                if x is None:
                    cells.append(math.nan)
                elif type(x) in (int, float):
                    cells.append(x)
                else:
                    return None
        try:
            out[i] = cells
        except OverflowError:  # (an integer beyond a double's range: no row of numbers this reads)
            return None
    return out


def read_rows(messages: list[tuple[int, bytes]], layout: Layout) -> np.ndarray | None:
    """(len(messages), width_of(layout)) float64, one row a message, null as NaN; None when a
    message is not a row of that layout."""
    if speedups is not None:
        out = np.empty((len(messages), width_of(layout)))
        if speedups.parse_rows(messages, layout, out):
            return out
    return py_read_rows(messages, layout)


def joint_states(messages: list[tuple[int, bytes]]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """``t`` (s, shape (rows,)), ``q``, ``v`` and ``tau`` (shape (rows, joints)) of joint-state
    messages, each a contiguous array; None unless every message is ``{"t":..,"q":[..],"v":[..],
    "tau":[..]}`` with the first one's joint count (the caller reads them as JSON)."""
    if not messages:
        return None
    layout = layout_of(messages[0][1])
    if layout is None or tuple(k for k, _ in layout) != JOINT_STATE_KEYS:
        return None
    joints = layout[1][1]
    if layout[0][1] != 0 or joints == 0 or layout[2][1] != joints or layout[3][1] != joints:
        return None
    rows = read_rows(messages, layout)
    if rows is None:
        return None
    j = joints
    return (
        np.ascontiguousarray(rows[:, 0]),
        np.ascontiguousarray(rows[:, 1 : 1 + j]),
        np.ascontiguousarray(rows[:, 1 + j : 1 + 2 * j]),
        np.ascontiguousarray(rows[:, 1 + 2 * j :]),
    )
