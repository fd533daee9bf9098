# The C accelerator (testbench/_speedups/*.c), as the type checker sees it.  Each name's Python twin
# is listed in testbench/speedups.py (REGISTRY); the tuples the C parses are described in the C
# beside their PyArg_ParseTuple formats, and are typed loosely here (tuple[Any, ...]) on purpose:
# their layout is the C's, checked by the equality tests, not by the type checker.
from collections.abc import Callable, Sequence
from typing import Any

import can
import numpy as np
import numpy.typing as npt

_F64 = npt.NDArray[np.float64]

# -- module.c --------------------------------------------------------------------------------------
def configure(crc8_table: Sequence[int], message_type: type[can.Message], /) -> None: ...
def all_finite(values: _F64, /) -> bool: ...
def install_crash_message(text: str, /) -> None: ...
def make_message(
    timestamp: float,
    arbitration_id: int,
    is_extended_id: bool,
    data: bytes | bytearray,
    dlc: int,
    channel: str | None,
    is_fd: bool = ...,
    /,
) -> can.Message: ...

# -- can.c: codecs, nodes, bit budgets -------------------------------------------------------------
class BusBudget:
    bits_per_step: float
    bits_left: float
    bits_total: float
    bits_max: float
    steps: int
    frames: int

def close_budgets(buses: Sequence[BusBudget], /) -> None: ...

class TxFrame:
    counter: int
    fv: int
    @property
    def period(self) -> int: ...
    @property
    def bits(self) -> float: ...
    def __init__(
        self,
        dlc: int,
        signals: Sequence[tuple[Any, ...]],
        counter: tuple[int, int, bool] | None,
        checksum_byte: int,
        crc_seed: int,
        frame_id: int,
        extended: bool,
        period: int,
        on_change: bool,
        bits: float,
        bus: Any,
        bus_name: str,
        fd: bool = ...,
        secoc: tuple[bytes, int, int, int, int, int, int] | None = ...,
        /,
    ) -> None: ...
    def encode(self, values: Any, counter: int, /) -> tuple[bytearray, int]: ...
    def protect(self, payload: bytes | bytearray, counter: int, /) -> bytearray: ...
    def bind(self, values: Any, routes: Any, handle: Any, send: Callable[..., Any], /) -> None: ...

class TxNode:
    silenced: int
    def __init__(
        self,
        frames: tuple[TxFrame, ...],
        sent: list[Any],
        sender: Any,
        t0_ns: int,
        h_ns: int,
        on_anomaly: Callable[..., Any] | None,
        every: int = ...,
        phase: int = ...,
        /,
    ) -> None: ...
    def __call__(self, t_ns: int, /) -> Any: ...
    def emit(self, e: int, /) -> Any: ...

class RxFrame:
    last_counter: int
    lost: int
    last_valid: int
    received: int
    fv_last: int
    def __init__(
        self,
        dlc: int,
        signals: Sequence[tuple[Any, ...]],
        counter: Any,
        checksum_byte: int,
        crc_seed: int,
        inputs: Any,
        secoc: tuple[bytes, int, int, int, int, int, int] | None = ...,
        /,
    ) -> None: ...
    def accept(self, data: bytes | bytearray, /) -> int: ...
    def decode_row(self, msg: can.Message, block: Any, row: int, /) -> int: ...

class RxNode:
    deadline: int
    tripped: int
    def __init__(
        self,
        sources: tuple[Any, ...],
        rx: dict[int, Any],
        t0_ns: int,
        h_ns: int,
        on_anomaly: Callable[..., Any] | None,
        watchdog: bool,
        on_watchdog: Callable[..., Any] | None,
        /,
    ) -> None: ...
    def __call__(self, t_ns: int, /) -> Any: ...

# -- rows.c: log rows and MCAP records -------------------------------------------------------------
def format_frames(frames: list[Any], cache: dict[Any, Any], quote: Callable[[str], bytes], /) -> Any: ...
def pack_frames(frames: list[Any], /) -> tuple[bytes, tuple[str, ...]]: ...
def unpack_frames(data: bytes, names: tuple[str, ...], /) -> list[Any]: ...
def pack_messages(
    buf: bytearray, index: bytearray, channel_id: int, messages: Any, start: int, limit: int, /
) -> Any: ...
def snapshot(block: Any, row: int, t_ns: int, h_ns: int, k: int, sources: tuple[Any, ...], /) -> Any: ...
def decode_frames(frames: list[Any], decoders: dict[Any, Any], templates: dict[Any, Any], block: Any, /) -> Any: ...
def parse_rows(messages: list[tuple[int, bytes]], layout: tuple[tuple[bytes, int], ...], out: _F64, /) -> bool: ...

class RowCells:
    def __init__(self, text: bytes, width: int, /) -> None: ...

class RowTemplate:
    def __init__(self, pieces: tuple[bytes | tuple[int, int, int], ...], /) -> None: ...

class RowBatch:
    def __init__(self, cells: RowCells, template: RowTemplate, rows: Any, log_times: list[int], /) -> None: ...
    def __iter__(self) -> Any: ...
    def __len__(self) -> int: ...

# -- fmi.c: the FMI stepper ------------------------------------------------------------------------
class FmiStepper:
    def __init__(self, version: int, *pointers_and_sizes: Any) -> None: ...
    def __call__(self, t: float, h: float, /) -> int: ...
    def typed(self, inputs: Any, outputs: Any, keep: Any = ..., /) -> None: ...

# -- step.c: the master's step plan ----------------------------------------------------------------
class StepPlan:
    def __init__(self, values: Any, h_ns: int, entries: tuple[tuple[Any, ...], ...], /) -> None: ...
    def __call__(self, k: int, t_ns: int, /) -> Any: ...
    def run(self, k0: int, n: int, t0_ns: int, first_before: bool = ..., /) -> int: ...
    def taps(self, before: tuple[StepTap, ...], after: tuple[StepTap, ...], /) -> None: ...
    def halt(self) -> None: ...
    @property
    def done(self) -> int: ...
    @property
    def fired(self) -> int: ...
    @property
    def fired_before(self) -> int: ...
    @property
    def now(self) -> int: ...

# -- taps.c: a hook's per-step part in a stretch ---------------------------------------------------
class StepTap:
    rows: int
    count: int
    last_t: int
    mask: int
    next_ns: int
    def __init__(self, kind: str, *args: Any) -> None: ...
    def __call__(self, k: int, t_ns: int, /) -> int: ...

# -- monitors.c ------------------------------------------------------------------------------------
class TrackingErrors:
    def __init__(self, q: _F64, q_ref: _F64, e: _F64, peak: _F64, sq: _F64, band: Any, last_out: Any, /) -> None: ...
    def __call__(self, t_ns: int, /) -> Any: ...

def hmac_sha256(key: bytes, data: bytes, /) -> bytes: ...

# -- udp.c: a shared bus's port on the udp transport; clock.c -------------------------------------
class UdpPort:
    received: int
    sent: int
    malformed: int
    foreign_total: int
    datagrams_in: int
    datagrams_out: int
    def __init__(
        self,
        fd: int,
        peers: Sequence[tuple[str, int]],
        channel: str,
        table: dict[int, tuple[Any, ...]],
        every: list[list[Any]],
        frames: list[Any],
        bits: _F64,
        heard: set[int],
        foreign: dict[str, int],
        accept: frozenset[int] | None,
        on_unknown: Callable[[can.Message], Any],
        /,
    ) -> None: ...
    def pump(self, stamp: float, timeout: float = ..., /) -> int: ...
    def pump_once(self, stamp: float, /) -> None: ...
    def send(self, msg: can.Message, own: list[Any] | None = ..., account: bool = ..., /) -> None: ...
    def flush(self, step: int = ..., /) -> None: ...
    def schedule(self, everies: Sequence[int], /) -> None: ...
    def sender(self, own: list[Any] | None, /) -> PortSender: ...
    def accept_only(self, ids: frozenset[int] | None, /) -> None: ...

class PortSender:
    def __call__(self, msg: can.Message, /) -> None: ...

def sleep_until(deadline_ns: int, /) -> None: ...

# -- pace.c: a paced loop's deadlines; sync.c: the plant side's end of a rehearsal's step ----------
class PaceClock:
    t0_ns: int
    period_ns: int
    miss_ns: int
    steps: int
    overshoot_ns: int
    waited: int
    late: int
    overran: int
    prev_start: int
    entered: int
    now: int
    deadline: int
    cpu_ns: int
    delay_ns: int
    minflt: int
    majflt: int
    steal_ticks: int
    steal_step: int
    jitter_n: int
    late_n: int
    jitter_max: float
    late_max: float
    n_starts: int
    def __init__(
        self, period_ns: int, spin_ns: int, miss_ns: int, jitter_bins: Any, late_bins: Any, starts: Any, /
    ) -> None: ...
    def start(self, first_step: int, /) -> None: ...
    def wait(self, k: int, /) -> int: ...
    def steal(self) -> int: ...

class SyncWait:
    latest: int
    reason: int
    def __init__(self, port: Any, queue: list, rx: Any, value: _F64, timeout_ns: int, end_ns: int, /) -> None: ...
    def step(self, k: int, t_ns: int, /) -> int: ...

class NodeCycle:
    fmu_t: int
    t_ns: int
    steps: int
    received: int
    sent: int
    reason: int
    status: int
    gap_id: int
    gap_lost: int
    def __init__(
        self,
        port: Any,
        inbox: list,
        records: list,
        sync_id: int,
        sync_rx: Any,
        value: _F64,
        rx: dict,
        stepper: Any,
        tx: tuple,
        outputs: _F64,
        period_ns: int,
        /,
    ) -> None: ...
    def run(self, timeout_ns: int, /) -> int: ...

class SyncFrame:
    late: int
    overloads: int
    def __init__(
        self,
        port: Any,
        frame: Any,
        frames: list,
        sender: str,
        bits: _F64,
        receivers: tuple,
        bitrate: float,
        t0_ns: int,
        h_ns: int,
        loads: _F64,
        /,
    ) -> None: ...
    def step(self, k: int, t_ns: int, /) -> int: ...
    def send(self, t_ns: int, step: int = ..., /) -> None: ...
    def rebase(self) -> None: ...
    def windows(self) -> tuple[int, ...]: ...

def exp_square(out: Any, final: Any, span: Any, alpha: float, t: float, /) -> None: ...

class RateWatch:
    def __init__(self, v: int, ref: int, n: int, keep: Any, /) -> None: ...
    def __call__(self) -> int: ...
