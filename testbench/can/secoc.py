"""Secured frames in the manner of AUTOSAR SecOC: a truncated freshness value and a truncated MAC
after the frame's payload (the Python twin of testbench/_speedups/can.c's secured TxFrame and
RxFrame, and of fmus/common/hmac_sha256.h through hashlib and hmac).

A scenario names the frames (``can.secoc.messages``) and the key file.  On the wire a secured
frame (the Secured I-PDU) is its DBC payload (the Authentic I-PDU), then a trailer of
``freshness_bits + mac_bits`` bits read as one big-endian integer, left-aligned in whole bytes:
the truncated freshness value, then the truncated MAC; then zero padding up to the next length
the frame can have (a CAN FD length above 8 bytes).

- **Freshness value** (64 bits): the run's trip counter in the high 32 bits, the frame's message
  counter (0 for the run's first frame of that ID, +1 each frame sent) in the low 32.  The trip
  counter is new each run: it is read from the key's state file (``KEY.trip``), incremented and
  written back when the run is built, so that no two runs share a freshness value.
- **Truncated freshness value** (``freshness_bits``): the trip counter's low ``trip_bits`` bits,
  then the message counter's low ``freshness_bits - trip_bits`` bits.
- **MAC**: HMAC-SHA256 (key from the file) over the data ID (the CAN ID as 4 bytes big-endian,
  bit 31 set for a 29-bit ID), the authentic payload and the full freshness value (8 bytes
  big-endian); its ``mac_bits`` most significant bits are sent.
- **Receiver**: trip bits not this run's: ``freshness`` (a frame of another run).  Else the
  message counter is reconstructed from its low bits as the value nearest the last accepted
  (serial-number arithmetic): not ahead of it (a repeat, a replay, a frame older than half the
  counter's range): ``freshness``; then the MAC over the reconstructed full value: a mismatch is
  ``mac`` (a forged or corrupted frame, another key, a frame replayed from further back than half
  the range or from a run 2**trip_bits trips back; nonzero padding too, so that every bit of the
  frame is checked).  Only then the E2E checks of the payload.
"""

from __future__ import annotations

import fcntl
import fnmatch
import hashlib
import hmac
import os
import re
from dataclasses import dataclass
from pathlib import Path

from ..errors import BadInput

MAC, FRESHNESS = 4, 5  # receiver codes beside codec's 1-3 (checksum, repeated, range)
KEY_BYTES = (16, 64)  # a key of 128 to 512 bits
MAX_KEY_FILE = 4096
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)  # (as schedule.FD_LENGTHS)


def load_key(path: Path) -> bytes:
    """The key in a file: hex digits (whitespace and a trailing newline ignored), 16 to 64 bytes;
    BadInput naming the file for anything else."""
    path = Path(path)
    if not path.exists():
        raise BadInput(f"{path}: SecOC key file not found (can.secoc.key)")
    if not path.is_file():
        raise BadInput(f"{path}: SecOC key: not a regular file")
    if path.stat().st_size > MAX_KEY_FILE:
        raise BadInput(f"{path}: SecOC key: over {MAX_KEY_FILE} bytes; expected 32 to 128 hex digits")
    try:
        text = path.read_bytes().decode("ascii")
    except (OSError, UnicodeDecodeError) as e:
        raise BadInput(f"{path}: SecOC key: not readable as hex digits ({type(e).__name__})") from None
    digits = "".join(text.split())
    if not re.fullmatch(r"[0-9A-Fa-f]*", digits) or len(digits) % 2:
        raise BadInput(f"{path}: SecOC key: expected an even number of hex digits (e.g. 64 for 256 bits)")
    key = bytes.fromhex(digits)
    if not KEY_BYTES[0] <= len(key) <= KEY_BYTES[1]:
        raise BadInput(
            f"{path}: SecOC key: {len(key)} bytes; expected {KEY_BYTES[0]} to {KEY_BYTES[1]} "
            f"({2 * KEY_BYTES[0]} to {2 * KEY_BYTES[1]} hex digits)"
        )
    return key


def next_trip(state: Path) -> int:
    """The trip counter of a new run: the state file's value plus one, written back (under a lock:
    two runs started together get two trips).  BadInput naming the file when it cannot be kept."""
    return claim_trip(state, None)


def claim_trip(state: Path, trip: int | None, who: str = "") -> int:
    """The state file's next trip (``trip`` None), or ``trip`` itself if it is above every trip the
    file has recorded; either way written back under a lock, so that no trip is taken twice from
    one state file, whoever chose it.  BadInput naming the file for a trip not above its record
    (``who``: what asked, for the message), or a file that cannot be kept."""
    state = Path(state)
    try:
        fd = os.open(state, os.O_RDWR | os.O_CREAT, 0o600)
    except OSError as e:
        raise BadInput(f"{state}: SecOC trip counter: cannot open it ({e.strerror}); set can.secoc.trip") from None
    try:
        if not os.path.isfile(state):
            raise BadInput(f"{state}: SecOC trip counter: not a regular file")
        fcntl.flock(fd, fcntl.LOCK_EX)
        text = os.read(fd, 64).decode("ascii", "replace").strip()
        if text and not text.isdigit():
            raise BadInput(f"{state}: SecOC trip counter: expected a decimal integer, got {text[:20]!r}")
        last = int(text or 0)
        if trip is not None and trip <= last:
            raise BadInput(
                f"{state}: can.secoc.trip={trip}{who}: trip {last} or an earlier one was already run with this key, "
                f"and that run's recorded frames would verify again; give a trip above {last}, e.g. {last + 1}"
            )
        trip = last + 1 if trip is None else trip
        if trip >= 1 << 32:
            raise BadInput(f"{state}: SecOC trip counter: exhausted (2**32 trips): a new key is due")
        os.lseek(fd, 0, os.SEEK_SET)
        os.ftruncate(fd, 0)
        os.write(fd, f"{trip}\n".encode())
        os.fsync(fd)
        return trip
    finally:
        os.close(fd)


def secures(cfg: SecocConfig | None, name: str) -> bool:
    """Whether can.secoc secures the frame ``name`` (its messages: names or globs)."""
    return cfg is not None and any(fnmatch.fnmatchcase(name, p) for p in cfg.messages)


@dataclass(frozen=True)
class SecocConfig:
    """The scenario's can.secoc, resolved: the key's bytes, the frames (names or globs), the bit
    lengths, and the run's trip counter (None until the run is built: CanNetwork asks the state
    file for it then, unless the scenario gives it)."""

    key: bytes
    key_path: Path
    messages: tuple[str, ...]
    mac_bits: int = 32
    freshness_bits: int = 24
    trip_bits: int = 8
    trip: int | None = None

    @property
    def state_path(self) -> Path:
        """The key holder's record of its trips (the simulation's and the plant side's)."""
        return self.key_path.with_name(self.key_path.name + ".trip")

    def node_state_path(self, node: str) -> Path:
        """A node process's record of the trips it ran (``testbench node``: its components'
        names), beside the key: a node's trip comes from its command line and must be new to it
        too, so that a node restarted with a spent trip does not take that run's frames again."""
        safe = re.sub(r"[^A-Za-z0-9_.-]", "-", node)[:100]
        return self.key_path.with_name(f"{self.key_path.name}.trip.{safe}")


def wire_length(authentic: int, trailer: int, fd: bool) -> int:
    """The frame's length on the wire for an authentic payload and a trailer (bytes): classic
    CAN up to 8, else the next CAN FD length; -1 past 64."""
    n = authentic + trailer
    if not fd and n <= 8:
        return n
    return next((x for x in FD_LENGTHS if x >= n), -1)


class Secured:
    """One secured frame: its layout and, for the twin, protect and verify."""

    def __init__(self, cfg: SecocConfig, frame_id: int, extended: bool, authentic: int, fd: bool, name: str) -> None:
        assert cfg.trip is not None  # (resolved when the network is built)
        self.name = name
        self.key = cfg.key
        self.mac_bits, self.freshness_bits, self.trip_bits = cfg.mac_bits, cfg.freshness_bits, cfg.trip_bits
        self.counter_bits = cfg.freshness_bits - cfg.trip_bits
        self.trip = cfg.trip
        self.authentic = authentic
        bits = cfg.freshness_bits + cfg.mac_bits
        self.trailer = -(-bits // 8)
        self.pad_shift = 8 * self.trailer - bits
        self.wire = wire_length(authentic, self.trailer, fd)
        self.data_id = ((frame_id | (1 << 31 if extended else 0)) & 0xFFFFFFFF).to_bytes(4, "big")
        self._hmac = hmac.new(self.key, self.data_id, hashlib.sha256)
        self.trip_tag = cfg.trip & ((1 << cfg.trip_bits) - 1)
        self.counter_mask = (1 << self.counter_bits) - 1

    def c_secoc(self) -> tuple:
        """As the C TxFrame and RxFrame take it: (key, wire length, freshness bits, trip bits,
        MAC bits, trip, data id)."""
        return (
            self.key,
            self.wire,
            self.freshness_bits,
            self.trip_bits,
            self.mac_bits,
            self.trip,
            int.from_bytes(self.data_id, "big"),
        )

    def mac(self, authentic: bytes, counter: int) -> int:
        """The truncated MAC (mac_bits) over the data ID, the payload and the full freshness value."""
        h = self._hmac.copy()
        h.update(authentic)
        h.update(((self.trip << 32) | counter).to_bytes(8, "big"))
        return int.from_bytes(h.digest(), "big") >> (256 - self.mac_bits)

    def protect(self, authentic: bytes, counter: int) -> bytearray:
        """The secured frame of an authentic payload sent with message counter ``counter``."""
        fv = (self.trip_tag << self.counter_bits) | (counter & self.counter_mask)
        trailer = ((fv << self.mac_bits) | self.mac(authentic, counter)) << self.pad_shift
        out = bytearray(authentic)
        out += trailer.to_bytes(self.trailer, "big")
        out += bytes(self.wire - len(out))
        return out

    def verify(self, d, last: int) -> tuple[int, int]:
        """(code, counter): 0 and the frame's message counter when it is fresh and its MAC holds;
        FRESHNESS or MAC (counter -1) otherwise.  ``last``: the last accepted counter, -1 for none."""
        n = self.authentic
        trailer = int.from_bytes(d[n : n + self.trailer], "big") >> self.pad_shift
        fv = trailer >> self.mac_bits
        if (fv >> self.counter_bits) != self.trip_tag:
            return FRESHNESS, -1
        delta = ((fv & self.counter_mask) - last) & self.counter_mask
        if delta == 0 or delta > (self.counter_mask >> 1) + 1:
            return FRESHNESS, -1  # not ahead of the last accepted
        counter = last + delta
        if counter >> 32:
            return FRESHNESS, -1  # (the message counter is exhausted: 2**32 frames of one ID in a run)
        if self.mac(d[:n], counter) != trailer & ((1 << self.mac_bits) - 1) or any(d[n + self.trailer :]):
            return MAC, -1  # (padding, which no MAC covers, must be zero: every bit is checked)
        return 0, counter
