"""``testbench export``: a run log's CAN frames in the formats CAN tools read.

The frames of ``/can/frames`` are written with python-can's own writers, so that CANoe/CANalyzer
(``asc``, ``blf``), can-utils (``candump``: the ``candump -l`` log format, replayable with
``canplayer``), SavvyCAN and spreadsheets (``csv``) open them.  Each frame keeps its kind as the log
records it (log contract version 2): an extended id, CAN FD, the bit-rate switch and the error state
indicator, in each format's own form (ASC ``CANFD`` lines, BLF CAN FD objects, candump
``ID##<flags><data>``).  python-can's CSV has no column for CAN FD: a log with FD frames is refused
in it, never cut to classic frames.  A version 1 log records no kind: its frames are exported as
classic frames with 11-bit ids where the id fits, and the export says so.

Times are absolute by default: the run's wall-clock start (the log's ``wall_start_ns``) plus each
frame's simulated time, so that a log lines up with a bench recording made at the same wall time
and the ASC header's date is its trigger block's.  ``relative`` gives the simulated times from 0.
ASC and BLF number channels: the log's buses get 1, 2, ... in the order they first appear (python-can
writes channel index + 1); candump keeps the bus name as the interface name.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

from ..errors import BadInput
from ..log.rows import FRAME_FLAGS

FORMATS = {"asc": ".asc", "blf": ".blf", "candump": ".log", "csv": ".csv"}
CAN_FD = ("asc", "blf", "candump")  # the formats with a form for CAN FD frames


@dataclass
class LoggedFrames:
    """A log's /can/frames messages and what is needed to put them on a time line."""

    frames: list[dict[str, Any]]
    version: str  # the log's contract version
    wall_start_ns: int | None  # the run's wall-clock start, ns since the epoch (None: not recorded)


def read_frames(log: Path) -> LoggedFrames:
    """The /can/frames messages of a log, in log-time order; BadInput when it has none."""
    from ..log.recorded import RecordedRun

    run = RecordedRun(log)  # BadInput: missing, not MCAP, damaged (every CRC checked), not a testbench log
    meta = run.meta  # reading the metadata is what checks the log is a testbench log (BadInput)
    frames = [m for _, m in run._messages("/can/frames")]
    if not frames:
        raise BadInput(f"{log}: has no /can/frames messages (was the run made with bus: none?)")
    start = meta.get("wall_start_ns")
    return LoggedFrames(frames, meta.get("contract_version", "1"), int(start) if start and start.isdigit() else None)


def _messages(logged: LoggedFrames, numbered: bool, offset_s: float) -> Iterator[Any]:
    import can

    classic = logged.version == "1"
    channels: dict[str, int] = {}
    for i, fr in enumerate(logged.frames):
        try:
            data = bytes.fromhex(fr["data"])
            bus = fr["bus"]
            ident = int(fr["id"])
            if classic:
                extended, fd, brs, esi = ident > 0x7FF, False, False, False
            else:
                extended, fd, brs, esi = (fr[k] for k in FRAME_FLAGS)
                if not all(isinstance(x, bool) for x in (extended, fd, brs, esi)):
                    raise TypeError("the frame flags are not true/false")
        except (KeyError, ValueError, TypeError) as e:
            what = ", ".join(("t", "bus", "id", "dlc", "data (hex)", *(() if classic else FRAME_FLAGS)))
            raise BadInput(f"/can/frames message {i}: expected {what}: {e}") from None
        name = f"/can/frames message {i} (id 0x{ident:X} at {fr['t']} s)"
        if len(data) > 8 and not fd:
            raise BadInput(f"{name}: {len(data)} bytes in a frame not flagged CAN FD")
        if (brs or esi) and not fd:
            raise BadInput(f"{name}: bitrate_switch or error_state_indicator on a classic frame")
        if ident > (0x1FFFFFFF if extended else 0x7FF):
            raise BadInput(f"{name}: id 0x{ident:X} does not fit a {'29' if extended else '11'}-bit id")
        yield can.Message(
            timestamp=offset_s + float(fr["t"]),
            arbitration_id=ident,
            is_extended_id=extended,
            is_fd=fd,
            bitrate_switch=brs,
            error_state_indicator=esi,
            dlc=int(fr["dlc"]),
            data=data,
            channel=channels.setdefault(bus, len(channels)) if numbered else bus,
            is_rx=fr.get("sender") != "babbler",
        )


_DAYS = ("Mon", "Tue", "Wed", "Thu", "Fri", "Sat", "Sun")
_MONTHS = ("Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec")


def asc_date(timestamp: float) -> str:
    """A time as CANoe dates an ASC file, in local time: ``Thu Dec 17 03:24:37.812 pm 2026``
    (12-hour with am/pm, English names whatever the locale: what can-utils' asc2log and
    python-can's reader parse)."""
    dt = datetime.fromtimestamp(timestamp)
    hour = dt.hour % 12 or 12
    return (
        f"{_DAYS[dt.weekday()]} {_MONTHS[dt.month - 1]} {dt.day:02d} {hour:02d}:{dt.minute:02d}:{dt.second:02d}."
        f"{dt.microsecond // 1000:03d} {'pm' if dt.hour >= 12 else 'am'} {dt.year}"
    )


def _asc_dated(path: Path, first_timestamp: float) -> None:
    """python-can dates the ASC header with the export's wall time and the trigger block with the
    first frame's, in a 24-hour form: both are given the first frame's date, in CANoe's own form,
    so that the header agrees with its trigger block and asc2log reads it."""
    date = asc_date(first_timestamp)
    text = path.read_text()
    text = re.sub(r"^date .+$", f"date {date}", text, count=1, flags=re.M)
    text = re.sub(r"^Begin Triggerblock .+$", f"Begin Triggerblock {date}", text, count=1, flags=re.M)
    path.write_text(text)


def export(log: str | Path, fmt: str, out: str | Path, relative: bool = False) -> tuple[int, list[str]]:
    """Write the log's frames to out in fmt (asc | blf | candump | csv): how many, and what the
    user should know (an old log's frames read as classic, times relative for want of a start)."""
    import can

    if fmt not in FORMATS:
        raise BadInput(f"--format {fmt}: expected one of {', '.join(FORMATS)}")
    from ..log.contract import CLASSIC_FRAMES
    from ..log.target import check_output

    out = Path(out)
    check_output(out, {"the log": Path(log)}, "-o", "an export")
    logged = read_frames(Path(log))
    notes = []
    if logged.version == "1":
        notes.append(f"{log}: a log of contract version 1: {CLASSIC_FRAMES}")
    if relative:
        offset_s = 0.0
    elif logged.wall_start_ns is None:
        offset_s = 0.0
        notes.append(f"{log}: records no wall-clock start (a log from before it did): times are from 0")
    else:
        offset_s = logged.wall_start_ns * 1e-9
    messages = list(_messages(logged, numbered=fmt in ("asc", "blf"), offset_s=offset_s))  # every frame checked first
    if fmt not in CAN_FD and any(m.is_fd for m in messages):
        n_fd = sum(m.is_fd for m in messages)
        raise BadInput(
            f"--format {fmt}: python-can's {fmt.upper()} has no column for CAN FD, and {log} holds {n_fd} CAN FD "
            f"frames: export them as {', '.join(CAN_FD)}"
        )
    writer: can.Listener
    if fmt == "asc":
        writer = can.ASCWriter(out)
    elif fmt == "blf":
        writer = can.BLFWriter(out)
    elif fmt == "candump":
        writer = can.CanutilsLogWriter(out)
    else:
        writer = can.CSVWriter(out)
    try:
        for msg in messages:
            writer.on_message_received(msg)
    finally:
        writer.stop()
    if fmt == "asc":
        _asc_dated(out, messages[0].timestamp)
    return len(messages), notes
