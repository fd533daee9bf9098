"""End-to-end protection of a frame: a rolling counter and a CRC-8 checksum byte.

As vehicles use it (in the manner of AUTOSAR E2E profile 1): the sender increments a 4-bit
counter each time it sends the frame and writes a CRC-8/SAE-J1850 (polynomial 0x1D, initial value
0xFF, final XOR 0xFF; check value 0x4B for b"123456789") computed over the two bytes of the frame
ID (low byte first) and the payload without the checksum byte.  The receiver recomputes it: a
mismatch is corruption; a counter that skips is loss, one that repeats is a stale frame.
"""

from __future__ import annotations


def _table(poly: int) -> list[int]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return table


CRC8_TABLE = _table(0x1D)


def crc8_update(crc: int, data: bytes) -> int:
    """The running CRC-8/SAE-J1850 register after data (no final XOR)."""
    table = CRC8_TABLE
    for b in data:
        crc = table[crc ^ b]
    return crc


def crc8(data: bytes) -> int:
    """CRC-8/SAE-J1850 of data."""
    return crc8_update(0xFF, data) ^ 0xFF


def id_seed(frame_id: int) -> int:
    """The CRC register after the frame ID's two bytes: constant per frame, computed once."""
    return crc8_update(0xFF, bytes((frame_id & 0xFF, (frame_id >> 8) & 0xFF)))
