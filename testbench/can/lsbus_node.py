"""An FMI-LS-BUS FMU on a bench bus: the bench is its bus simulation.

An FMU whose CAN terminal (testbench/components/fmu/events.py ``BusTerminal``) a scenario puts on a
bench bus (``can: {CanChannel: can0}`` on the component) gets an ``LsBusNode``.  It is the clock
host of the FMU's event mode (``ClockHost``) and a node of the network like a ``CanNode``:

- **Transmit.**  The CAN and CAN FD Transmit operations the FMU puts in its ``Tx_Data`` at a tick
  of its ``Tx_Clock`` are kept with the tick's time; after the step (``transmit``) each becomes a
  frame with that timestamp and enters the bus as every frame does: the link model (drop,
  corruption, latency), the bit budget of the step and its arbitration (lowest ID first when
  frames wait), the silence and babble faults.  It is in ``/can/frames`` with the component as its
  sender, decoded by the DBC into ``/can/signals`` when the DBC knows its ID, and counts in the load.
- **Receive.**  Every frame another node put on the bus reaches it as a CAN (FD) Transmit in its
  ``Rx_Data`` with its ``Rx_Clock``, at the start of its next step, with what the bus says of its
  own frames: **Confirm** once a frame was sent; **Arbitration Lost** when a frame found the bus
  full and the FMU asked to discard and be told (arbitration-lost behaviour DISCARD_AND_NOTIFY;
  with BUFFER_AND_RETRANSMIT, the default, the bus retransmits it and confirms it when sent);
  **Bus Error** for a frame of its the link model corrupts (a CRC error: the frame reaches nobody;
  buffered frames are sent again) or drops (an ACK error), and the other LS-BUS nodes of the bus
  get the CRC error too; **Status** when its transmit error counter passes 127 (error passive) or
  255 (bus off: it sends no more; ISO 11898-1's counting, +8 per error as sender, -1 per frame
  sent).
- **Configuration.**  A baud rate equal to its bus's (``can.bitrate``, ``can.data_bitrate``) is
  honoured; another is refused by name, as is CAN XL, which the bench's buses do not carry.  The
  arbitration-lost behaviour is honoured.
- **Malformed operations** (a short length, an unknown OP code, an oversized frame) and
  operations an FMU does not send (Confirm, Bus Error, ...) fail the run (exit 1) with a reason
  naming the FMU, its terminal and the operation; the bench does not crash.

Times are integer nanoseconds.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import can

from ..errors import RunFailed
from . import lsbus
from .budget import BitBudget, budget_fits
from .node import release_due
from .schedule import frame_bits

if TYPE_CHECKING:
    from ..components.fmu.events import BusTerminal, Clock

ERROR_PASSIVE_TEC, BUS_OFF_TEC = 128, 256  # transmit error counts (ISO 11898-1)


class Attachment:
    """One terminal of the FMU on one bench bus."""

    def __init__(self, terminal: BusTerminal, bus: BitBudget) -> None:
        self.terminal = terminal
        self.bus = bus
        self.rx_ops: list[lsbus.Operation] = []  # for the FMU's next Rx_Data
        # (tick time, Transmit) to put on the bus after the step
        self.tx: list[tuple[int, lsbus.CanTransmit | lsbus.CanFdTransmit]] = []
        self.discard_on_loss = False
        self.tec = 0  # transmit error counter
        self.status = lsbus.ERROR_ACTIVE
        self.handle: Any = None
        self.drain: Any = None
        self.confirming: Any = None  # its _Confirming handle (LsBusNode makes it)
        self.counts = {"sent": 0, "received": 0, "confirmed": 0, "arbitration_lost": 0, "bus_errors": 0}


class _Confirming:
    """A handle's send that tells the FMU once its frame is on the bus (a frame that waited for a
    later step's budget is sent through it then)."""

    def __init__(self, node: LsBusNode, a: Attachment) -> None:
        self.node, self.a = node, a

    def send(self, msg: can.Message) -> None:
        self.a.handle.send(msg)
        self.node._sent(self.a, msg)


class LsBusNode:
    """An FMI-LS-BUS FMU's node: its terminals on the bench's buses (see the module docstring)."""

    watchdog = False
    tripped = False
    # (ClockHost: what its FMU is due, the operations for Rx_Data, comes only from outside the
    # FMU's step: the frames received before it, what the bus said of its frames after it)
    due_once_a_step = True

    def __init__(self, host, component, attachments: list[Attachment]) -> None:
        self.host = host  # the network (NodeHost, with put, link, the buses' bit rates)
        self.component = component
        self.name = component.name
        self.attachments = attachments
        self.by_clock = {a.terminal.tx_clock: a for a in attachments}
        self.buses = [a.bus for a in attachments]
        self.tx: list = []  # (a CanNode's DBC frames: none; the network's bookkeeping reads these)
        self.rx: dict = {}
        self.rx_list: list = []
        self.handles: dict[str, Any] = {}
        self.rx_handles: list = []
        self._drains: list = []
        self.delayed: list = []  # (release emission index, bus, msg) under link latency
        self._delayed_from: dict[int, Attachment] = {}
        self.silenced = False  # (a silence fault: the network sets it)
        for a in attachments:
            a.confirming = _Confirming(self, a)  # (the handle its frames are put through, made once)
        component.events.host = self

    def _fail(self, a: Attachment, t_ns: int, what: str) -> RunFailed:
        return RunFailed(f"FMU {self.name}: terminal {a.terminal.name} at t={t_ns * 1e-9:.9g} s: {what}")

    # -- the clock host --------------------------------------------------------------------------
    def clocks_due(self, t_ns: int) -> list[tuple[int, dict[int, bytes]]]:
        due = []
        for a in self.attachments:
            if a.rx_ops:
                ops, a.rx_ops = a.rx_ops, []
                due.append((a.terminal.rx_clock, {a.terminal.rx_data: lsbus.encode(ops)}))
        return due

    def clock_ticked(self, t_ns: int, clock: Clock, values: dict[int, bytes]) -> None:
        a = self.by_clock.get(clock.vr)
        if a is None:
            return  # another output clock of the FMU: nothing of the bus
        data = values.get(a.terminal.tx_data, b"")
        try:
            ops = lsbus.decode(data)
        except lsbus.OperationError as e:
            raise self._fail(a, t_ns, f"Tx_Data: {e}") from None
        for op in ops:
            self._operation(a, t_ns, op)

    def _operation(self, a: Attachment, t_ns: int, op: lsbus.Operation) -> None:
        net = self.host
        if isinstance(op, lsbus.CanTransmit | lsbus.CanFdTransmit):
            if isinstance(op, lsbus.CanFdTransmit) and net.config.data_bitrate is None:
                raise self._fail(
                    a, t_ns, f"a CAN FD Transmit (id 0x{op.id:X}) on classic CAN bus {a.bus.name}: set can.data_bitrate"
                )
            a.tx.append((t_ns, op))
        elif isinstance(op, lsbus.Configuration):
            self._configure(a, t_ns, op)
        elif isinstance(op, lsbus.CanXlTransmit):
            raise self._fail(a, t_ns, f"a CAN XL Transmit (id 0x{op.id:X}): the bench's buses carry CAN and CAN FD")
        elif isinstance(op, lsbus.Wakeup):
            return  # (a bench bus is always awake)
        else:
            raise self._fail(a, t_ns, f"{op.name} in Tx_Data: an operation the bus simulation sends, not an FMU")

    def _configure(self, a: Attachment, t_ns: int, op: lsbus.Configuration) -> None:
        cfg = self.host.config
        if op.parameter == lsbus.ARBITRATION_LOST_BEHAVIOR:
            a.discard_on_loss = op.value == lsbus.DISCARD_AND_NOTIFY
            return
        if op.parameter == lsbus.CANXL_BAUDRATE:
            raise self._fail(a, t_ns, "Configuration of a CAN XL baud rate: the bench's buses carry CAN and CAN FD")
        name, have = (
            ("can.bitrate", cfg.bitrate)
            if op.parameter == lsbus.CAN_BAUDRATE
            else ("can.data_bitrate", cfg.data_bitrate)
        )
        if op.value != have:
            raise self._fail(
                a,
                t_ns,
                f"Configuration asks for a {'CAN FD data' if op.parameter == lsbus.CANFD_BAUDRATE else 'CAN'} baud "
                f"rate of {op.value} bit/s, but bus {a.bus.name} runs at {have} bit/s ({name}): the bench honours "
                "its bus's rate only",
            )

    # -- the node --------------------------------------------------------------------------------
    def receive(self, t_ns: int) -> None:
        """The frames the other nodes put on the bus since the last step, for the FMU's Rx_Data."""
        for a in self.attachments:
            if a.drain is None:
                continue
            for msg in a.drain():
                op: lsbus.Operation
                data = bytes(msg.data)
                if msg.is_fd:
                    op = lsbus.CanFdTransmit(msg.arbitration_id, data, msg.is_extended_id, msg.bitrate_switch)
                else:
                    op = lsbus.CanTransmit(msg.arbitration_id, data, msg.is_extended_id, msg.is_remote_frame)
                a.rx_ops.append(op)
                a.counts["received"] += 1

    def transmit_initial(self) -> None:
        self._send(0)

    def transmit(self, t_ns: int) -> None:
        """The FMU's Transmit operations of the step that started at t_ns, onto the bus."""
        net = self.host
        self._send((t_ns - net.t0_ns) // net.h_ns + 1)

    def _send(self, e: int) -> None:
        if self.delayed:
            self._release(e)
        for a in self.attachments:
            queued, a.tx = a.tx, []
            if self.silenced or a.status == lsbus.BUS_OFF:
                continue  # (a silenced or bus-off node's frames never reach the wire)
            for i, (t_ns, op) in enumerate(queued):
                if a.status == lsbus.BUS_OFF:
                    break  # (off the bus from that error on)
                if not self._put(a, e, t_ns, op):
                    # an error on the bus: that frame again first, next step, and the rest behind it
                    a.tx = [*(queued[i:] if not a.discard_on_loss else queued[i + 1 :]), *a.tx]
                    break

    def _put(self, a: Attachment, e: int, t_ns: int, op: lsbus.CanTransmit | lsbus.CanFdTransmit) -> bool:
        """The frame onto the bus; False when a bus error stopped it (dropped or corrupted by the
        link model)."""
        net = self.host
        fd = isinstance(op, lsbus.CanFdTransmit)
        msg = can.Message(
            timestamp=t_ns * 1e-9,
            arbitration_id=op.id,
            is_extended_id=op.ide,
            data=op.data,
            is_fd=fd,
            bitrate_switch=isinstance(op, lsbus.CanFdTransmit) and op.brs,
            is_remote_frame=isinstance(op, lsbus.CanTransmit) and op.rtr,
            channel=a.bus.name,
            is_rx=False,
        )
        bits = frame_bits(len(op.data), op.ide, fd, net.data_ratio)
        if net.link_active:
            before, n_delayed = bytes(msg.data), len(self.delayed)
            sent = net.link(msg, self, a.bus, e)
            if sent is None and len(self.delayed) > n_delayed:
                self._delayed_from[id(self.delayed[-1][2])] = a
                return True  # held by the link's latency (put on the bus by _release)
            if sent is None or bytes(sent.data) != before:
                # dropped: no acknowledgement; corrupted: the receivers' CRC check fails.  The
                # frame reaches nobody, its sender is told, and a buffering sender sends it again.
                self._bus_error(a, op, lsbus.ERROR_CODES_BY_NAME["ACK error" if sent is None else "CRC error"])
                return False
        bus = a.bus
        # it loses arbitration to a frame of a lower ID still waiting for the bus (and waits behind
        # one of its own ID, sent first), or when the step's bits are spent
        lost = not budget_fits(bus, bits) or any(w[0].arbitration_id <= op.id for w in bus.deferred)
        if not lost:
            net.put(bus, msg, a.confirming, self.name, bits)
        elif a.discard_on_loss or not net.defer(bus, msg, a.confirming, self.name):
            # discarded as it asked, or lost with the bus's transmit queue full: it is told
            a.rx_ops.append(lsbus.ArbitrationLost(op.id))
            a.counts["arbitration_lost"] += 1
        return True

    def _sent(self, a: Attachment, msg: can.Message) -> None:
        a.rx_ops.append(lsbus.Confirm(msg.arbitration_id))
        a.counts["sent"] += 1
        a.counts["confirmed"] += 1
        if a.tec:
            a.tec -= 1
            self._status(a)

    def _bus_error(self, a: Attachment, op, code: int) -> None:
        a.rx_ops.append(lsbus.BusError(op.id, code, lsbus.PRIMARY_ERROR_FLAG, True))
        a.counts["bus_errors"] += 1
        a.tec += 8
        self._status(a)
        if code == lsbus.ERROR_CODES_BY_NAME["CRC error"]:
            for other in self.host.ls_bus_nodes:
                for b in other.attachments:
                    if b.bus is a.bus and b is not a:
                        b.rx_ops.append(lsbus.BusError(op.id, code, lsbus.SECONDARY_ERROR_FLAG, False))
                        b.counts["bus_errors"] += 1

    def _status(self, a: Attachment) -> None:
        status = (
            lsbus.BUS_OFF
            if a.tec >= BUS_OFF_TEC
            else lsbus.ERROR_PASSIVE
            if a.tec >= ERROR_PASSIVE_TEC
            else lsbus.ERROR_ACTIVE
        )
        if status != a.status and a.status != lsbus.BUS_OFF:  # (bus off lasts: no recovery sequence here)
            a.status = status
            a.rx_ops.append(lsbus.Status(status))
            self.host.master.emit(
                "can_status", {"node": self.name, "terminal": a.terminal.name, "status": lsbus.STATUS_KINDS[status]}
            )

    def _release(self, e: int) -> None:
        net = self.host
        due, held = release_due(self.delayed, e, net)
        for bus, msg in due:
            a = self._delayed_from.pop(id(msg), self.attachments[0])
            bits = frame_bits(len(msg.data), msg.is_extended_id, msg.is_fd, net.data_ratio)
            net.put(bus, msg, a.confirming, self.name, bits)
        self.delayed = held

    def summary(self) -> dict:
        return {
            a.terminal.name: {"bus": a.bus.name, "status": lsbus.STATUS_KINDS[a.status], **a.counts}
            for a in self.attachments
        }
