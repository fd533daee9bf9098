"""Schedulability of a scenario's buses, checked when the scenario loads.

Per bus: the bit rate its frames need at their periods, worst-case bit stuffing included, against
the bus's bitrate (a CAN FD frame's data phase counted at the data bit rate: its time in nominal
bit times, frame_bits); and each frame's worst-case response time by classic CAN response-time
analysis (Davis, Burns, Bril, Lukkien, "Controller Area Network (CAN) schedulability analysis:
refuted, revisited and revised", Real-Time Systems 35, 2007) against its deadline, its period.

A frame is one or two *streams* of the same ID: a cyclic frame is one stream of its period; an
on-change frame is its heartbeat (the DBC cycle) plus its changes, no closer than the sender's
outputs can change (every step unless the component says otherwise, e.g. the target source only at
its target times).  Both streams of one ID count as the other's higher priority: pessimistic by
at most one frame.

Analysis, for stream m in priority order (lower ID first), in bit times, with no release jitter
(the nodes send at step boundaries): blocking B_m = the longest lower-priority frame (a frame
already on the wire finishes); busy period t_m = B_m + sum over hp(m) and m of ceil(t_m / T_k) C_k;
for each instance q < ceil(t_m / T_m):  w = B_m + q C_m + sum over hp(m) of ceil((w + 1) / T_k) C_k,
R_m(q) = w - q T_m + C_m; R_m is the largest.  Over full load (U >= 1) the busy period never ends and
the bus is reported over capacity instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..errors import BadInput

FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)  # the payloads a CAN FD DLC can say


def frame_bits(dlc: int, extended: bool = False, fd: bool = False, data_ratio: float = 1.0) -> float:
    """Bits a data frame occupies on the wire, worst-case bit stuffing and the 3-bit interframe
    space included (Davis et al., 2007): 135 for 8 bytes with an 11-bit ID, 160 with a 29-bit one.

    A CAN FD frame (ISO 11898-1:2015) with bit-rate switch, in bit times of the nominal (arbitration)
    rate: the arbitration phase (SOF, ID, RRS, IDE, FDF, res, BRS; 17 bits, 37 with a 29-bit ID)
    with worst-case stuffing, and ACK, EOF and interframe space (12 bits) at the nominal rate; the
    data phase (ESI, DLC, the payload with worst-case dynamic stuffing, the stuff count, CRC-17 up
    to 16 bytes or CRC-21 beyond with their fixed stuff bits, the CRC delimiter) at the data rate,
    ``data_ratio`` = nominal / data bit rate."""
    if not fd:
        g = 54 if extended else 34
        return g + 8 * dlc + 13 + (g + 8 * dlc - 1) // 4
    arb = 37 if extended else 17
    nominal = arb + (arb - 1) // 4 + 12
    crc = 17 if dlc <= 16 else 21
    dynamic = 5 + 8 * dlc
    data = dynamic + (dynamic - 1) // 4 + 4 + crc + -(-(4 + crc) // 4) + 1
    return nominal + data * data_ratio


@dataclass(frozen=True)
class Stream:
    """One periodic (or sporadic, at least ``period_ns`` apart) flow of frames of one ID."""

    name: str  # the DBC frame's name
    frame_id: int
    extended: bool
    dlc: int
    period_ns: int
    kind: str = "cyclic"  # cyclic | heartbeat | on change
    fd: bool = False  # a CAN FD frame with bit-rate switch
    data_ratio: float = 1.0  # nominal / data bit rate (CAN FD)

    @property
    def bits(self) -> float:
        return frame_bits(self.dlc, self.extended, self.fd, self.data_ratio)


@dataclass
class FrameTiming:
    name: str
    frame_id: int
    kind: str
    period_s: float
    response_s: float  # worst case; inf where the analysis does not converge
    ok: bool

    def as_dict(self) -> dict:
        return {
            "frame": self.name,
            "id": self.frame_id,
            "kind": self.kind,
            "period_s": self.period_s,
            "response_s": self.response_s if math.isfinite(self.response_s) else None,
            "ok": self.ok,
        }


@dataclass
class BusSchedule:
    """The analysis of one bus: ``load`` is the fraction of the bitrate the frames need."""

    bus: str
    bitrate: int
    load: float
    frames: list[FrameTiming] = field(default_factory=list)

    @property
    def over_capacity(self) -> bool:
        return self.load >= 1.0

    @property
    def misses(self) -> list[FrameTiming]:
        return [f for f in self.frames if not f.ok]

    @property
    def worst(self) -> FrameTiming | None:
        """The frame with the least slack (response time over period)."""
        return max(self.frames, key=lambda f: f.response_s / f.period_s, default=None)

    def as_dict(self) -> dict:
        worst = self.worst
        return {
            "bus": self.bus,
            "bitrate": self.bitrate,
            "load": self.load,
            "schedulable": not self.misses and not self.over_capacity,
            "worst": worst.as_dict() if worst else None,
            "misses": [f.as_dict() for f in self.misses],
        }


def analyse(bus: str, bitrate: int, streams: list[Stream]) -> BusSchedule:
    """Load and worst-case response time of every stream on a bus of ``bitrate`` bit/s."""
    ns_per_bit = 1e9 / bitrate
    # times in bit times (floats: periods need not be whole bit times)
    order = sorted(streams, key=lambda s: (s.frame_id, s.period_ns))
    C = [s.bits for s in order]
    T = [s.period_ns / ns_per_bit for s in order]
    load = sum(c / t for c, t in zip(C, T, strict=True))
    out = BusSchedule(bus, bitrate, load)
    for m, s in enumerate(order):
        if load >= 1.0:
            response = math.inf
        else:
            # lower priority: a higher ID (a stream of the same ID counts as higher priority)
            blocking = max((C[k] for k in range(len(order)) if order[k].frame_id > s.frame_id), default=0)
            hp = [k for k in range(len(order)) if k != m and order[k].frame_id <= s.frame_id]
            response = _response(m, hp, blocking, C, T)
        out.frames.append(
            FrameTiming(
                s.name,
                s.frame_id,
                s.kind,
                s.period_ns * 1e-9,
                response * ns_per_bit * 1e-9,
                response <= T[m] * (1 + 1e-12),
            )
        )
    return out


def _response(m: int, hp: list[int], blocking: float, C: list[float], T: list[float]) -> float:
    """Davis et al. (2007), eqs. 7-12 with no jitter; bit times.  inf where it does not converge."""
    busy = blocking + C[m]
    for _ in range(10_000):
        nxt = blocking + sum(math.ceil(busy / T[k] - 1e-12) * C[k] for k in [*hp, m])
        if nxt == busy:
            break
        busy = nxt
    else:
        return math.inf
    worst = 0.0
    for q in range(max(1, math.ceil(busy / T[m] - 1e-12))):
        w = blocking + q * C[m]
        for _ in range(10_000):
            nxt = blocking + q * C[m] + sum(math.ceil((w + 1) / T[k] - 1e-12) * C[k] for k in hp)
            if nxt == w:
                break
            w = nxt
        else:
            return math.inf
        worst = max(worst, w - q * T[m] + C[m])
    return worst


def check(schedules: list[BusSchedule], where: str) -> None:
    """BadInput, one line, for the first bus over capacity or with a frame past its deadline."""
    for s in schedules:
        fix = (
            "pack signals into fewer frames, move frames to a second bus (can.buses), raise can.bitrate, "
            "or lengthen dt or the DBC cycle times; a scenario that studies overload says can.allow_overload: true"
        )
        if s.over_capacity:
            raise BadInput(
                f"{where}: bus {s.bus} is over capacity: its frames need {100 * s.load:.0f} % of "
                f"{s.bitrate / 1000:g} kbit/s (worst-case bit stuffing): {fix}"
            )
        if s.misses:
            f = s.misses[0]
            raise BadInput(
                f"{where}: bus {s.bus} ({100 * s.load:.0f} % load): frame {f.name} (0x{f.frame_id:X}) misses "
                f"its deadline: worst-case response {1e3 * f.response_s:.3f} ms against its period "
                f"{1e3 * f.period_s:.3f} ms (Davis et al. 2007)"
                + (f", and {len(s.misses) - 1} more" if len(s.misses) > 1 else "")
                + f": {fix}"
            )
