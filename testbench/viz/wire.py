"""The Foxglove messages written at the viewer's rate, in protobuf's wire format by hand.

``/tf``'s ``foxglove.FrameTransforms`` and ``/joint_states``' ``foxglove.JointStates`` are
written 60 times a simulated second, in the step of a paced loop.  Built as the SDK's objects
(one per transform, vector, quaternion, joint and timestamp) and encoded by it, a PUMA's took
110 us offline and 270 us in a 0.5 ms rehearsal step; these functions make the same bytes from
the numbers (tests/test_foxglove.py compares them with the SDK's encoder, zeros, negative zeros,
NaN and infinities included), a few microseconds a joint.

The rules the SDK's encoder keeps (proto3): fields in their number's order; a scalar equal to
its default (0, 0.0 and -0.0, the empty string) is left out, but an optional one that is set
is written whatever its value; a message field that is set is written even when empty; a
repeated message field is one record per element.
"""

from __future__ import annotations

import struct

_DOUBLE = struct.Struct("<d").pack


def varint(n: int) -> bytes:
    """An unsigned varint (a negative int64 as its two's complement, ten bytes)."""
    n &= (1 << 64) - 1
    out = bytearray()
    while n > 0x7F:
        out.append((n & 0x7F) | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


def field(number: int, payload: bytes) -> bytes:
    """A length-delimited field (a string, bytes or a message), written even when empty."""
    return varint(number << 3 | 2) + varint(len(payload)) + payload


def string(number: int, text: str) -> bytes:
    return field(number, text.encode()) if text else b""


def double(number: int, value: float) -> bytes:
    return b"" if value == 0.0 else varint(number << 3 | 1) + _DOUBLE(value)


def timestamp(t_ns: int) -> bytes:
    """google.protobuf.Timestamp's fields (seconds, nanos) of a time in ns."""
    seconds, nanos = divmod(t_ns, 1_000_000_000)
    return (b"\x08" + varint(seconds) if seconds else b"") + (b"\x10" + varint(nanos) if nanos else b"")


def frame_transform(
    stamp: bytes, frames: bytes, tx: float, ty: float, tz: float, x: float, y: float, z: float, w: float
) -> bytes:
    """One foxglove.FrameTransform record of FrameTransforms (field 1): stamp is
    ``field(1, timestamp(t))``, frames ``string(2, parent) + string(3, child)``."""
    translation = field(4, double(1, tx) + double(2, ty) + double(3, tz))
    rotation = field(5, double(1, x) + double(2, y) + double(3, z) + double(4, w))
    return field(1, stamp + frames + translation + rotation)


def present(number: int, value: float) -> bytes:
    """An optional double that is set: written whatever its value (JointState's numbers)."""
    return varint(number << 3 | 1) + _DOUBLE(value)


def joint_state(name: bytes, position: float, velocity: float, effort: float) -> bytes:
    """One foxglove.JointState record of JointStates (field 2): name is ``string(1, name)``;
    position, velocity and effort are optional doubles, set (written even when 0); acceleration
    is not set (left out)."""
    return field(2, name + present(2, position) + present(3, velocity) + present(5, effort))
