"""``testbench export``: a run log's CAN frames in the formats CAN tools read.

The frames of ``/can/frames`` are written with python-can's own writers, so that CANoe/CANalyzer
(``asc``, ``blf``), can-utils (``candump``: the ``candump -l`` log format, replayable with
``canplayer``), SavvyCAN and spreadsheets (``csv``) open them.  Timestamps are the simulated
times in seconds from the start of the run.  ASC and BLF number channels: the log's buses get
1, 2, ... in the order they first appear (python-can writes channel index + 1); candump keeps
the bus name as the interface name.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import BadInput

FORMATS = {"asc": ".asc", "blf": ".blf", "candump": ".log", "csv": ".csv"}


def read_frames(log: Path) -> list[dict]:
    """The /can/frames messages of a log, in log-time order; BadInput when it has none."""
    from ..log.recorded import RecordedRun

    run = RecordedRun(log)  # BadInput: missing, not MCAP, damaged (every CRC checked), not a testbench log
    _ = run.meta  # reading the metadata is what checks the log is a testbench log (BadInput)
    frames = [m for _, m in run._messages("/can/frames")]
    if not frames:
        raise BadInput(f"{log}: has no /can/frames messages (was the run made with bus: none?)")
    return frames


def _messages(frames: list[dict], numbered: bool):
    import can

    channels: dict[str, int] = {}
    for i, fr in enumerate(frames):
        try:
            data = bytes.fromhex(fr["data"])
            bus = fr["bus"]
            channel = channels.setdefault(bus, len(channels)) if numbered else bus
            yield can.Message(
                timestamp=float(fr["t"]),
                arbitration_id=int(fr["id"]),
                is_extended_id=int(fr["id"]) > 0x7FF,
                dlc=int(fr["dlc"]),
                data=data,
                channel=channel,
                is_rx=fr.get("sender") != "babbler",
            )
        except (KeyError, ValueError, TypeError) as e:
            raise BadInput(f"/can/frames message {i}: expected t, bus, id, dlc, data (hex): {e}") from None


def export(log: str | Path, fmt: str, out: str | Path) -> int:
    """Write the log's frames to out in fmt (asc | blf | candump | csv); returns how many."""
    import can

    if fmt not in FORMATS:
        raise BadInput(f"--format {fmt}: expected one of {', '.join(FORMATS)}")
    from ..log.target import check_output

    out = Path(out)
    check_output(out, {"the log": Path(log)}, "-o", "an export")
    frames = read_frames(Path(log))
    writer: can.Listener
    if fmt == "asc":
        writer = can.ASCWriter(out)
    elif fmt == "blf":
        writer = can.BLFWriter(out)
    elif fmt == "candump":
        writer = can.CanutilsLogWriter(out)
    else:
        writer = can.CSVWriter(out)
    n = 0
    try:
        for msg in _messages(frames, numbered=fmt in ("asc", "blf")):
            writer.on_message_received(msg)
            n += 1
    finally:
        writer.stop()
    return n
