"""The rig's I/O frames: a physical link (``can.direct``) that crosses a process boundary.

In one process a drive's torque reaches the arm directly, as a shaft would carry it: no frame.
When a rehearsal runs the drives as processes of their own, that link crosses the bus's transport
as a hardware-in-the-loop rig carries it (its analog I/O, a motor emulator), not as a DBC frame:
here, on the same transport, as frames of the bench's own, made from the wiring alone so both
sides of the boundary make the same ones.

One message per source port (``IO_<component>_<port>_<n>``): its elements as 64-bit signed
integers of 1e-9 units (to +-9.2e9, steps of 1e-9: below anything a link carries), eight to a
CAN FD frame of 64 bytes (one to an 8-byte frame where the scenario has no CAN FD).  Extended IDs
0x1E000000 and up, from a CRC of the port's name, so no side needs to count the others' links.
(A drive unit's six drives send six frames a step: a frame has one sender component here.)
They are not the DBC's frames: no E2E, no schedulability analysis, no bus load.
"""

from __future__ import annotations

import zlib

from cantools.database.can import Message, Signal
from cantools.database.conversion import BaseConversion

from ..errors import BadInput
from .schedule import FD_LENGTHS

IO_BUS = "io"  # the name the rig's I/O goes by in can.buses and the log
BASE_ID = 0x1E000000
SCALE = 1e-9  # units per raw count


def io_messages(
    ports: dict[tuple[str, str], int], fd: bool
) -> tuple[list[Message], dict[tuple[str, str, int], tuple[str, str]]]:
    """The I/O messages of the source ports given ((component, port) -> element count), and the
    (frame, signal) carrying each element (component, port, 0-based element)."""
    per_frame = 8 if fd else 1
    messages, where = [], {}
    for (comp, port), size in sorted(ports.items()):
        slot = (zlib.crc32(f"{comp}.{port}".encode()) & 0xFFFFF) * 8
        for n, first in enumerate(range(0, size, per_frame)):
            if n >= 8:
                raise BadInput(
                    f"{comp}.{port}: {size} elements are more than a physical link across processes carries (64)"
                )
            elements = range(first, min(size, first + per_frame))
            name = f"IO_{comp}_{port}_{n + 1}"
            signals = []
            for j in elements:
                sig = f"io_{comp}_{port}_{j + 1}"
                signals.append(
                    Signal(
                        name=sig,
                        start=64 * (j - first),
                        length=64,
                        is_signed=True,
                        conversion=BaseConversion.factory(scale=SCALE),
                        byte_order="little_endian",
                    )
                )
                where[(comp, port, j)] = (name, sig)
            length = next(n_ for n_ in FD_LENGTHS if n_ >= 8 * len(signals))
            messages.append(
                Message(
                    frame_id=BASE_ID + slot + n,
                    name=name,
                    length=length,
                    signals=signals,
                    is_extended_frame=True,
                    is_fd=length > 8,
                    senders=[comp],
                )
            )
    return messages, where
