"""Frame codecs laid out from the DBC once and compiled to straight-line Python.

A ``FrameCodec`` is made from a cantools message: for every signal its bit position in the
payload read as one little-endian integer (Motorola signals are placed through a byte reversal),
its raw integer limits (the bit length intersected with the DBC's minimum/maximum) and its scale
and offset.  ``compile_encoder``/``compile_decoder`` then write a function with every constant
inlined (the way ``collections.namedtuple`` builds its class), so that the hot path does a few
integer operations a signal and no lookups: measured against cantools' ``encode_message`` /
``decode_message`` in ``benchmarks/bench_can.py``, and checked bit for bit against them in
tests/test_can.py.

Encoding rounds to the nearest raw step and saturates at the raw limits (reported, never
raised).  Rounding is tie-safe: a value within ``TIE`` (1e-6) of a raw step from a half step counts
as the half step and rounds half to even, so that the last bits of the value (which differ between
CPUs and libms) cannot decide which way it goes.  Plant states do land on half steps: on the 1-DOF
arm of seed 000, the quantized torques times h / I put the velocity on a lattice that meets the
half steps of its signal (docs/decisions/0008-reproducible-across-machines.md); decoding reports a value outside
the DBC range.  Frames with a ``counter`` signal and an
8-bit byte-aligned ``checksum`` signal get end-to-end protection (e2e.py); a frame the scenario
secures (``secure``) carries a SecOC trailer after its payload (secoc.py), checked before the rest.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

from .e2e import CRC8_TABLE, id_seed
from .secoc import SecocConfig, Secured

COUNTER, CHECKSUM = "counter", "checksum"

# how close to a half raw step a value counts as the half step (in raw steps), as _speedups/can.c's
TIE = 1e-6

# encoder flags (bits of the second value an encoder returns)
SATURATED = 1


class TxSignal(NamedTuple):
    """A sent signal as the C TxFrame takes it (testbench/_speedups/can.c parse_signals)."""

    src: int  # index into the sender's output values; -1: raw 0 clamped into range
    shift: int  # bit position in the payload read as one integer
    length: int  # bits
    signed: bool
    scale: float
    offset: float
    raw_min: int
    raw_max: int
    big_endian: bool


class RxSignal(NamedTuple):
    """A received signal as the C RxFrame takes it (testbench/_speedups/can.c parse_signals)."""

    dst: int  # index into the receiver's input buffer
    shift: int
    length: int
    signed: bool
    mode: int  # as compile_decoder decides: 0 the raw integer, 1 raw / divisor (a decimal step), 2 raw * scale
    divisor: float
    scale: float
    offset: float
    ranged: bool  # minimum and maximum hold (a value outside is a range error)
    minimum: float
    maximum: float
    big_endian: bool


class ReceiverState:
    """What a receiver knows of its frame: the last counter (-1 before the first frame), frames
    lost by the counter's count, the step of the last good frame, good frames, and for a secured
    frame the last accepted SecOC message counter.  (The C receiver, testbench/_speedups/can.c
    RxFrame, has the same attributes.)"""

    __slots__ = ("fv_last", "last_counter", "last_valid", "lost", "received")

    def __init__(self) -> None:
        self.last_counter, self.lost, self.last_valid, self.received = -1, 0, -1, 0
        self.fv_last = -1


@dataclass(frozen=True)
class SignalLayout:
    """Where one signal sits: shift and mask in the payload as a little-endian integer."""

    name: str
    shift: int
    length: int
    signed: bool
    scale: float
    offset: float
    raw_min: int
    raw_max: int
    minimum: float | None  # physical range from the DBC, for the receiver's check
    maximum: float | None
    big_endian: bool
    unit: str = ""

    @property
    def mask(self) -> int:
        return (1 << self.length) - 1


@functools.lru_cache(maxsize=512)
def _code_of(source: str, filename: str):
    """The compiled code of a generated codec function: a run builds the same frames' codecs as
    the run before it (a campaign's every run), and compiling is a fifth of building a bench."""
    return compile(source, filename, "exec")


class FrameCodec:
    """One frame of the DBC: its ID, length, data signals and end-to-end signals."""

    def __init__(self, message, counter: str = COUNTER, checksum: str = CHECKSUM) -> None:
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.is_extended_id: bool = bool(message.is_extended_frame)
        self.dlc: int = message.length
        # a CAN FD frame: longer than 8 bytes, or marked FD in the DBC (VFrameFormat)
        self.is_fd: bool = bool(getattr(message, "is_fd", False)) or message.length > 8
        self.cycle_time_ms: int | None = message.cycle_time or None
        send = (message.send_type or "Cyclic").lower()
        # on change as well as cyclically: the DBC says spontaneous / event / on change
        self.on_change: bool = any(k in send for k in ("spontaneous", "event", "change", "write"))
        self.senders: list[str] = list(message.senders or [])
        layouts = {s.name: self._layout(s) for s in message.signals}
        self.counter = layouts.pop(counter, None)
        crc = layouts.pop(checksum, None)
        if crc is not None and (crc.length != 8 or crc.shift % 8):
            layouts[checksum] = crc  # not a checksum byte: an ordinary signal
            crc = None
        if (self.counter is None) != (crc is None):
            # protection needs both; a lone counter or checksum stays an ordinary signal
            for s in (self.counter, crc):
                if s is not None:
                    layouts[s.name] = s
            self.counter, crc = None, None
        self.checksum_byte: int | None = None if crc is None else crc.shift // 8
        self.protected: bool = crc is not None
        self.signals: list[SignalLayout] = list(layouts.values())
        self.crc_seed: int = id_seed(self.frame_id)
        self.secured: Secured | None = None  # SecOC (secure): the trailer after the payload
        self.wire_dlc: int = self.dlc  # bytes on the wire: the payload, and a secured frame's trailer

    def secure(self, cfg: SecocConfig, can_fd: bool) -> None:
        """Carry a SecOC trailer after the payload (secoc.py); the frame grows to the next length
        it can have (a CAN FD length past 8 bytes, ``can_fd``: the bus runs CAN FD).  BadInput
        naming the frame when it does not fit."""
        from ..errors import BadInput

        sec = Secured(cfg, self.frame_id, self.is_extended_id, self.dlc, self.is_fd or can_fd, self.name)
        what = (
            f"can.secoc: frame {self.name} secured is {self.dlc} + {sec.trailer} bytes "
            f"({cfg.freshness_bits}-bit freshness value, {cfg.mac_bits}-bit MAC)"
        )
        if sec.wire < 0:
            raise BadInput(f"{what}: past CAN FD's 64; shorten can.secoc.mac_bits or freshness_bits, or the frame")
        if sec.wire > 8 and not can_fd:
            raise BadInput(
                f"{what}: past a classic frame's 8: set can.data_bitrate to send it as CAN FD ({sec.wire} bytes), "
                f"or shorten can.secoc.mac_bits or freshness_bits"
            )
        self.secured = sec
        self.wire_dlc = sec.wire
        self.is_fd = self.is_fd or sec.wire > 8

    def c_secoc(self) -> tuple | None:
        """The SecOC layout as the C TxFrame and RxFrame take it, None for an unsecured frame."""
        return None if self.secured is None else self.secured.c_secoc()

    def _layout(self, s) -> SignalLayout:
        n = self.dlc if hasattr(self, "dlc") else 8
        if s.byte_order == "big_endian":
            # cantools' start bit of a Motorola signal is its most significant bit, numbered
            # byte * 8 + bit-in-byte; in the payload read big-endian that bit sits at this position:
            msb = (n - 1 - s.start // 8) * 8 + s.start % 8
            shift = msb - s.length + 1
        else:
            shift = s.start
        lo_raw = -(1 << (s.length - 1)) if s.is_signed else 0
        hi_raw = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
        scale = float(s.scale or 1)
        offset = float(s.offset or 0)
        # the DBC's physical range narrows the raw range the sender may use
        lo_phys, hi_phys = s.minimum, s.maximum
        if lo_phys is not None and hi_phys is not None and lo_phys < hi_phys:
            a = (lo_phys - offset) / scale
            b = (hi_phys - offset) / scale
            # (the DBC's decimal limits divided by the scale land a rounding error off the integer)
            lo_raw = max(lo_raw, math.ceil(min(a, b) - 1e-6))
            hi_raw = min(hi_raw, math.floor(max(a, b) + 1e-6))
        else:
            lo_phys = hi_phys = None
        return SignalLayout(
            s.name,
            shift,
            s.length,
            bool(s.is_signed),
            scale,
            offset,
            lo_raw,
            hi_raw,
            lo_phys,
            hi_phys,
            s.byte_order == "big_endian",
            s.unit or "",
        )

    def signal(self, name: str) -> SignalLayout:
        for s in self.signals:
            if s.name == name:
                return s
        raise KeyError(name)

    # -- compiled hot path -----------------------------------------------------------------
    def _crc_lines(self, indent: str, target: str) -> list[str]:
        body = [f"{indent}c = {self.crc_seed}"]
        for i in range(self.dlc):
            if i != self.checksum_byte:
                body.append(f"{indent}c = T[c ^ d[{i}]]")
        body.append(f"{indent}{target} = c ^ 255")
        return body

    def compile_encoder(self, sources: dict[str, int]):
        """``encode(vals, counter) -> (bytearray, flags)``: the payload with each mapped signal
        read from ``vals[sources[name]]``; signals not in ``sources`` send raw 0 (clamped into range).
        Raises ValueError or OverflowError for a NaN or infinite value."""
        n = self.dlc
        lines = ["def encode(vals, counter):", "    flags = 0", "    word = 0", "    wbe = 0"]
        for s in self.signals:
            target = "wbe" if s.big_endian else "word"
            if s.name in sources:
                expr = f"vals[{sources[s.name]}]"
                if s.offset:
                    expr = f"({expr} - {s.offset!r})"
                lines += [
                    f"    y = {expr} / {s.scale!r}",
                    "    r = round(y)",
                    "    d = y - r",
                    # tie-safe: near a half step, the half step, rounded half to even
                    f"    if d >= {0.5 - TIE!r} or d <= {TIE - 0.5!r}:",
                    "        r = r if d > 0 else r - 1",
                    "        r += r & 1",
                    f"    if r < {s.raw_min}:",
                    f"        r = {s.raw_min}",
                    f"        flags |= {SATURATED}",
                    f"    elif r > {s.raw_max}:",
                    f"        r = {s.raw_max}",
                    f"        flags |= {SATURATED}",
                ]
                lines.append(f"    {target} |= (r & {s.mask}) << {s.shift}")
            else:
                const = min(max(0, s.raw_min), s.raw_max)
                if const:
                    lines.append(f"    {target} |= {const & s.mask} << {s.shift}")
        if self.counter is not None:
            c = self.counter
            lines.append(f"    {'wbe' if c.big_endian else 'word'} |= (counter & {c.mask}) << {c.shift}")
        if any(s.big_endian for s in self.signals) or (self.counter is not None and self.counter.big_endian):
            lines.append(f"    word |= int.from_bytes(wbe.to_bytes({n}, 'big'), 'little')")
        lines.append(f"    d = bytearray(word.to_bytes({n}, 'little'))")
        if self.protected:
            lines += self._crc_lines("    ", f"d[{self.checksum_byte}]")
        lines.append("    return d, flags")
        return self._compile("\n".join(lines), "encode")

    def compile_decoder(self, names: list[str]):
        """``decode(data) -> (values, counter, crc_ok, in_range)``: the physical values of the
        named signals in that order; counter -1 and crc_ok True for an unprotected frame."""
        lines = ["def decode(d):", "    word = int.from_bytes(d, 'little')"]
        if any(self.signal(x).big_endian for x in names) or (self.counter is not None and self.counter.big_endian):
            lines.append("    wbe = int.from_bytes(d, 'big')")
        checks, outs = [], []
        for k, name in enumerate(names):
            s = self.signal(name)
            src = "wbe" if s.big_endian else "word"
            lines.append(f"    r = ({src} >> {s.shift}) & {s.mask}")
            if s.signed:
                lines.append(f"    if r & {1 << (s.length - 1)}:")
                lines.append(f"        r -= {1 << s.length}")
            inv = 1.0 / s.scale
            if s.scale == 1:
                expr = "r"
            elif abs(inv - round(inv)) < 1e-9 * inv:
                # a decimal step (0.001, 1e-6): dividing by its integer reciprocal gives the double
                # nearest the decimal value (r * 1e-6 can land one ulp off: 7260000 -> 7.260000000000001)
                expr = f"r / {round(inv)}"
            else:
                expr = f"r * {s.scale!r}"
            if s.offset:
                expr += f" + {s.offset!r}"
            lines.append(f"    x{k} = {expr}")
            outs.append(f"x{k}")
            if s.minimum is not None:
                checks.append(f"{s.minimum!r} <= x{k} <= {s.maximum!r}")
        if self.counter is not None:
            c = self.counter
            lines.append(f"    cnt = ({'wbe' if c.big_endian else 'word'} >> {c.shift}) & {c.mask}")
        else:
            lines.append("    cnt = -1")
        if self.protected:
            lines += self._crc_lines("    ", "c")
            lines.append(f"    ok = c == d[{self.checksum_byte}]")
        else:
            lines.append("    ok = True")
        lines.append(
            f"    return ({', '.join(outs)}{',' if len(outs) == 1 else ''}), cnt, ok, {' and '.join(checks) or 'True'}"
        )
        return self._compile("\n".join(lines), "decode")

    def compile_receiver(self, names: list[str], dst: list[int], inputs, state: ReceiverState, decode=None):
        """``accept(d) -> code``: decode, check, and on success write the named signals' values
        into ``inputs[dst[i]]``.  Codes: 0 ok, 1 bad checksum, 2 repeated counter, 3 a value out
        of the DBC range, and for a secured frame (checked first) 4 its MAC fails, 5 it is not
        fresh (nothing written for 1-5).  ``state.last_counter``, ``state.lost`` and
        ``state.fv_last`` are updated in place."""
        decode = decode or self.compile_decoder(names)  # (one the caller compiled for the same names)
        lines = ["def accept(d):"]
        if self.secured is not None:
            lines += [
                "    code, fv = verify(d, state.fv_last)",
                "    if code:",
                "        return code",
                "    state.fv_last = fv",
                f"    d = d[:{self.dlc}]",
            ]
        lines += ["    values, cnt, ok, in_range = decode(d)", "    if not ok:", "        return 1"]
        if self.counter is not None:
            lines += [
                "    last = state.last_counter",
                "    state.last_counter = cnt",
                "    if last >= 0:",
                f"        gap = (cnt - last) & {self.counter.mask}",
                "        if gap != 1:",
                "            if gap == 0:",
                "                return 2",
                "            state.lost += gap - 1",
            ]
        lines += ["    if not in_range:", "        return 3"]
        for k, i in enumerate(dst):
            lines.append(f"    inputs[{i}] = values[{k}]")
        lines.append("    return 0")
        verify = self.secured.verify if self.secured is not None else None
        return self._compile("\n".join(lines), "accept", decode=decode, inputs=inputs, state=state, verify=verify)

    # -- the same layouts for the C hot path (testbench/_speedups/can.c) -------------------------
    def c_layout(self) -> tuple:
        """(dlc, counter (shift, length, big_endian) | None, checksum byte | -1, CRC seed)"""
        c = self.counter
        return (
            self.dlc,
            None if c is None else (c.shift, c.length, c.big_endian),
            -1 if self.checksum_byte is None else self.checksum_byte,
            self.crc_seed,
        )

    def c_tx_signals(self, sources: dict[str, int]) -> list[TxSignal]:
        """Per signal, as TxFrame takes it."""
        return [
            TxSignal(
                sources.get(s.name, -1),
                s.shift,
                s.length,
                s.signed,
                s.scale,
                s.offset,
                s.raw_min,
                s.raw_max,
                s.big_endian,
            )
            for s in self.signals
        ]

    def c_rx_signals(self, names: list[str], dst: list[int]) -> list[RxSignal]:
        """Per named signal, as RxFrame takes it."""
        out = []
        for name, i in zip(names, dst, strict=True):
            s = self.signal(name)
            inv = 1.0 / s.scale
            if s.scale == 1:
                mode, divisor = 0, 1.0
            elif abs(inv - round(inv)) < 1e-9 * inv:
                mode, divisor = 1, float(round(inv))
            else:
                mode, divisor = 2, 1.0
            ranged = s.minimum is not None
            out.append(
                RxSignal(
                    i,
                    s.shift,
                    s.length,
                    s.signed,
                    mode,
                    divisor,
                    s.scale,
                    s.offset,
                    ranged,
                    s.minimum if ranged and s.minimum is not None else 0.0,
                    s.maximum if ranged and s.maximum is not None else 0.0,
                    s.big_endian,
                )
            )
        return out

    def _compile(self, source: str, name: str, **env):
        namespace = {"T": CRC8_TABLE, **env}
        exec(_code_of(source, f"<{self.name} {name}>"), namespace)
        fn = namespace[name]
        fn.source = source
        return fn


def frame_codec(message, secoc: SecocConfig | None = None, can_fd: bool = False) -> FrameCodec:
    """The codec of a DBC message, secured (SecOC) if can.secoc names it (``can_fd``: the bus runs
    CAN FD); BadInput naming the frame when its trailer does not fit."""
    from .secoc import secures

    codec = FrameCodec(message)
    if secoc is not None and secures(secoc, message.name):
        codec.secure(secoc, can_fd)
    return codec
