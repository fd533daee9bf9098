"""A scenario's CAN network settings: the DBC, buses, bit rates, link model, faults (CanConfig)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..errors import BadInput
from .dbcgen import BENCH_DBC
from .secoc import SecocConfig

# Databases read before, by (path, mtime, size): the bench only reads a database, and a campaign
# worker would parse the same file for every run (15 ms and some 3,000 objects each time).
_DBC_CACHE: dict[tuple[str, int, int], object] = {}
_DBC_CACHE_MAX = 16


def load_dbc(path: str | Path):
    """A cantools database (shared: do not change it); BadInput naming the file and what is wrong."""
    import os

    path = Path(path)
    if not path.is_file():
        raise BadInput(f"{path}: DBC file not found")
    st = os.stat(path)
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    db = _DBC_CACHE.get(key)
    if db is None:
        db = _read_dbc(path)
        if len(_DBC_CACHE) >= _DBC_CACHE_MAX:
            _DBC_CACHE.pop(next(iter(_DBC_CACHE)))
        _DBC_CACHE[key] = db
    return db


def _read_dbc(path: Path):
    import cantools

    try:
        return cantools.database.load_file(str(path), database_format="dbc", strict=True)
    except Exception as e:  # cantools raises several types; all mean "this is not a DBC we can use"  # noqa: BLE001
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise BadInput(f"{path}: not a valid DBC file: {first}") from None


@dataclass
class Fault:
    """A network fault over [t0_ns, t1_ns): ``silence`` a node, or ``babble`` (frames of ``frame_id``
    flooding a bus, ``frames_per_step`` each step; 0 = enough to fill the bus)."""

    kind: str
    t0_ns: int
    t1_ns: int
    node: str | None = None
    frame_id: int = 0
    frames_per_step: int = 0
    bus: str | None = None
    extended: bool = False  # babble: frame_id is a 29-bit id


@dataclass
class CanConfig:
    interface: str = "lockstep"  # any python-can interface that runs in process: lockstep, virtual
    dbc: Path = BENCH_DBC
    signals: dict[str, str] = field(default_factory=dict)  # "comp.port[k]" (k from 1) -> "FRAME.SIGNAL" | "SIGNAL"
    buses: dict[str, list[str]] = field(default_factory=lambda: {"can0": ["*"]})  # bus -> frame-name globs
    bitrate: int = 1_000_000  # bit/s (CAN FD: the nominal, arbitration-phase rate)
    data_bitrate: int | None = None  # bit/s of a CAN FD frame's data phase; None: classic CAN only
    direct: list[str] = field(default_factory=list)  # "comp.input" globs wired directly, not over the bus
    nodes: dict[str, str] = field(default_factory=dict)  # DBC transmitter node -> the component it is
    latency_steps: int = 0
    drop: float = 0.0  # probability a frame is lost
    corrupt: float = 0.0  # probability a frame's payload has one bit flipped
    seed: int = 0
    watchdog_node: str | None = "plant"
    watchdog_periods: int = 5
    watchdog_action: str = "continue"  # continue | stop
    tx_queue: int = 64  # frames a bus holds back when its bit budget is spent; beyond, they are lost
    faults: list[Fault] = field(default_factory=list)
    secoc: SecocConfig | None = None  # secured frames (secoc.py): the key, the frames, the bit lengths
    channel_prefix: str = ""  # default: a fresh unique name per run, so runs never share a channel
    # Hardware in the loop (testbench/hil): the components on the other side of a real bus
    remote_inputs: list[str] = field(default_factory=list)  # "comp.port": fed from the bus by signal name
    publish: list[str] = field(default_factory=list)  # "comp.port": sent whether or not a local component reads it
    shared_handle: object = None  # one python-can bus for every node of the process (not closed here)
