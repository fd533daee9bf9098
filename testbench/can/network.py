"""The CAN network between components: the master's transport when a scenario has a bus.

``CanNetwork`` turns every wired connection into a route through DBC frames: the sending
component's node encodes its outputs into frames (codec.py) and sends them on a python-can bus;
each receiving node drains its bus before its component steps and decodes the frames into the
component's input buffer.  The master passes no value between components itself.  Between the
nodes sits the link model (latency in steps, drop and corruption probabilities, the bus's bit
budget per step, faults: a silenced node, a babbling node); receivers check the end-to-end
protection and hold the last good value; the watchdog node (the plant) applies safe torque off
when its command frames stay silent.

Time: a frame sent after a step over [t, t+h) carries timestamp t+h (seconds, as python-can
wants), after initialization t0: the end of the bus cycle it was exchanged in.  Every frame put
on a bus is kept in ``frames`` until the logger takes it (``take_frames``).

Events (through the master, so they reach the log): ``can_error`` (detail ``error``: dlc,
checksum, counter, repeated, range, mac, freshness (secured frames: secoc.py), unknown_id,
saturated, nonfinite; the first 20 of each node/frame/error are logged, all are counted),
``watchdog`` / ``watchdog_cleared``, ``bus_overload`` and, at the end, ``can_summary`` with every
count and the bus load.

The rooms: config.py (the settings), budget.py (a bus's bits per step), routes.py (the wiring
routed through frames: which node sends and receives what, the schedules), node.py (a
component's frames, receive and transmit, the watchdog), shared.py (the pump of a bus shared
with other processes); this module runs the network: the buses opened, the link model, the
faults, the counts.
"""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import can

from ..errors import BadInput
from ..speedups import speedups
from .budget import BitBudget, budget_fits, close_budgets

# (the network's settings, imported from here as before)
from .config import CanConfig, Fault, load_dbc
from .dbcgen import BENCH_DBC
from .lockstep import LockstepBus
from .lsbus_node import LsBusNode
from .node import CanNode
from .routes import NetworkRoutes
from .schedule import frame_bits
from .shared import SharedBus, drainer

__all__ = ["CanConfig", "CanNetwork", "Fault", "frame_bits", "load_dbc"]

EVENTS_PER_KEY = 20  # events logged per (node, frame, error); the rest are counted


class CanNetwork(NetworkRoutes):
    """The transport: built from the master's resolved connections and the DBC."""

    def __init__(self, config: CanConfig, db=None) -> None:
        self.config = config
        self.db = db if db is not None else load_dbc(config.dbc)
        self.frames: list = []  # (msg, bus name, sender) in bus order, until taken by the logger
        self.counts: dict[tuple, int] = {}
        self.watchdog_trips = 0
        self.nodes: dict[str, CanNode] = {}
        self.link_active = bool(config.latency_steps or config.drop or config.corrupt)
        self._rng = random.Random(config.seed)
        self.dropped = 0
        self.corrupted = 0
        self._overload_steps = 0
        self._deadlines: dict[int, int] = {}  # frame ID -> its deadline, ns (set with the schedules)
        self.master: Any = None  # the Master, from bind() on (typed loosely: master.py imports this module)
        self.shared: SharedBus | None = None  # hardware in the loop: the process's one handle
        self.now_ns = 0
        self._opened = False
        self._known_ids = {m.frame_id for m in self.db.messages}
        self.frames_unchecked = False  # frames holds one whose ID may be unknown (see take_frames)
        self.direct: set[str] = set()  # the inputs wired directly (can.direct), known at bind
        self.remote: Any = None  # system.RemoteSide: the components on the other side of a real bus
        self.io_frames: set[int] = set()  # IDs of the rig's I/O frames (iolink.py): not CAN traffic
        self.ls_bus_nodes: list[LsBusNode] = []  # the FMI-LS-BUS FMUs on the buses (lsbus_node.py)

    def open(self) -> None:
        """Open the python-can handles: one per node and bus it is on, with acceptance filters for
        the frames it receives, and one per bus a babbling fault floods."""
        cfg = self.config
        if cfg.shared_handle is not None:
            shared = self.shared = SharedBus(cfg.shared_handle, self)
            for node in self.nodes.values():
                if isinstance(node, LsBusNode):  # (the frames it reads, or all)
                    reads = getattr(node.component, "bus_reads", None)
                    ids = None if reads is None else {self.db.get_message_by_name(f).frame_id for f in reads}
                    shared.attach_ls_bus(node, ids)
                    continue
                shared.attach(node)
                node.compile()
                node.attach_fast()
            self._opened = True
            return
        try:
            hardware = cfg.interface == "lockstep"
            for node in self.nodes.values():
                if isinstance(node, LsBusNode):  # every frame of its buses: no filters
                    for a in node.attachments:
                        a.handle = node.handles[a.bus.name] = self._open(a.bus.channel, None)
                        a.drain = drainer(a.handle)
                    continue
                for b in node.buses:
                    wanted = sorted((r.codec.frame_id, r.codec.is_extended_id) for r in node.rx_list if r.bus is b)
                    # Only the lockstep bus filters in "hardware".  python-can's software filters
                    # make recv(0) give up at the first frame they reject, so other interfaces get
                    # no filters and the node skips what it does not receive.
                    filters = ([_exact(*w) for w in wanted] if wanted else [_exact(0x7FF, False)]) if hardware else None
                    handle = self._open(b.channel, filters)
                    node.handles[b.name] = handle
                    if wanted:
                        node.rx_handles.append(handle)
                for f in node.tx:
                    f.handle = node.handles[f.bus.name]
                    f.send = f.handle.send
                node.compile()
            for fault in cfg.faults:
                if fault.kind == "babble":
                    b = self.buses[fault.bus or next(iter(self.buses))]
                    if b.babbler is None:
                        b.babbler = self._open(
                            b.channel, [_exact(fault.frame_id, fault.extended)] if hardware else None
                        )
            if cfg.interface != "lockstep":
                # software-filtered interfaces queue every frame for every handle: drain them all
                for node in self.nodes.values():
                    node.rx_handles = list(node.handles.values())
            for node in self.nodes.values():
                if isinstance(node, LsBusNode):
                    continue
                node._drains = [drainer(h) for h in node.rx_handles]
                node.attach_fast()
        except (can.CanError, ValueError, OSError, ImportError) as e:
            self.close()
            raise BadInput(f"bus interface {cfg.interface!r}: cannot open: {e}") from None
        self._opened = True

    def _open(self, channel: str, filters):
        kwargs: dict[str, Any] = {"preserve_timestamps": True} if self.config.interface == "virtual" else {}
        if self.config.data_bitrate is not None:
            kwargs["fd"] = True
        if self.config.interface == "lockstep":  # (can.Bus would look for python-can config files each time)
            return LockstepBus(channel=channel, can_filters=filters, **kwargs)
        return can.Bus(interface=self.config.interface, channel=channel, can_filters=filters, **kwargs)

    def close(self) -> None:
        """Emit the summary (once, while the observers still listen) and shut every handle (but a
        shared one: its owner closes it)."""
        if self.master is not None and self._opened:
            self._opened = False
            self.master.emit("can_summary", self.summary())
        if self.config.shared_handle is not None:
            for node in self.nodes.values():
                node.handles, node.rx_handles, node._drains = {}, [], []
            return
        for node in self.nodes.values():
            for h in node.handles.values():
                h.shutdown()
            node.handles, node.rx_handles = {}, []
        for b in getattr(self, "buses", {}).values():
            if b.babbler is not None:
                b.babbler.shutdown()
                b.babbler = None

    # -- the link and the buses ------------------------------------------------------------------
    def link(self, msg, node: CanNode, bus: BitBudget, e: int):
        """Drop, corrupt or delay a frame per the link model; None when it is gone or held."""
        cfg = self.config
        rng = self._rng
        if cfg.drop and rng.random() < cfg.drop:
            self.dropped += 1
            return None
        if cfg.corrupt and rng.random() < cfg.corrupt:
            bit = rng.randrange(len(msg.data) * 8)
            msg.data[bit // 8] ^= 1 << (bit % 8)
            self.corrupted += 1
        if cfg.latency_steps:
            node.delayed.append((e + cfg.latency_steps, bus, msg))
            return None
        return msg

    def put(self, bus: BitBudget, msg, handle, sender: str, cost: float) -> None:
        """A frame onto a bus (cost: its bits), within this step's bit budget; else it waits for
        the next step."""
        if not budget_fits(bus, cost):
            self.defer(bus, msg, handle, sender)
            return
        bus.bits_left -= cost
        handle.send(msg)
        bus.frames += 1
        self.frames.append((msg, bus.name, sender))
        if msg.arbitration_id not in self._known_ids:
            self.frames_unchecked = True

    def defer(self, bus: BitBudget, msg, handle, sender: str) -> bool:
        """A frame that lost arbitration this step: it waits for the next (lowest ID first), if
        the transmit queue has room (else it is lost: False)."""
        if len(bus.deferred) >= self.config.tx_queue:
            bus.overflow += 1
            self.error_key(("bus", bus.name, "overflow"), "bus_overload", {"bus": bus.name, "lost": msg.arbitration_id})
            return False
        bus.deferred.append((msg, handle, sender))
        bus.deferred_total += 1
        return True

    def c_tap(self):
        """In a run of stretches (testbench/loops.py): begin_step's part without faults in C (the
        time, the budgets closed), handing the step to begin_step where frames wait or a bus
        babbles; None with faults or without the extension."""
        if speedups is None or self.config.faults:
            return None
        return speedups.StepTap("begin", close_budgets, self._bus_tuple, self)

    def begin_step(self, t_ns: int, h_ns: int) -> None:
        """Close the last step's budget, then: babbling frames, held-back frames (lowest ID first)."""
        self.now_ns = t_ns
        if self.shared is not None:
            # (what the last step sent leaves now, one datagram a peer due at this step, if not yet)
            master = self.master
            self.shared.flush((t_ns - master.t0_ns) // h_ns if master is not None and t_ns >= master.t0_ns else -1)
        close_budgets(self._bus_tuple)
        for f in self.config.faults:
            active = f.t0_ns <= t_ns < f.t1_ns
            if f.kind == "silence":
                node = self.nodes.get(f.node or "")
                if node is not None and node.silenced != active:
                    node.silenced = active
                    self.master.emit("fault", {"kind": "silence", "node": f.node, "active": active})
            elif f.kind == "babble" and active:
                bus = self.buses[f.bus or next(iter(self.buses))]
                n = f.frames_per_step or int(bus.bits_per_step // frame_bits(8)) + 1
                stamp = t_ns * 1e-9
                for _ in range(n):
                    bus.deferred.append(
                        (
                            can.Message(
                                timestamp=stamp,
                                arbitration_id=f.frame_id,
                                data=b"\xff" * 8,
                                is_extended_id=f.extended,
                                is_rx=False,
                            ),
                            bus.babbler,
                            "babbler",
                        )
                    )
        for b in self._bus_tuple:
            if b.babbler is not None:
                while b.babbler.recv(0) is not None:  # what others send is not the babbler's business
                    pass
            if b.deferred:
                waiting = sorted(b.deferred, key=lambda x: x[0].arbitration_id)
                b.deferred = []
                for i, (msg, handle, sender) in enumerate(waiting):
                    if b.deferred:  # one waits on: every frame of a higher ID loses arbitration to it
                        b.deferred.extend(waiting[i:])
                        break
                    msg.timestamp = t_ns * 1e-9  # on the wire only now
                    self.put(
                        b, msg, handle, sender, frame_bits(msg.dlc, msg.is_extended_id, msg.is_fd, self.data_ratio)
                    )
                # frames waiting behind others (or behind a frame longer than a step still on the
                # wire) are arbitration; one waiting past its deadline (its period, as the analysis
                # has it; a step for a frame of no known period, a babbler's) is an overload
                deadlines = self._deadlines
                if any(
                    t_ns - round(m.timestamp * 1e9) >= deadlines.get(m.arbitration_id, h_ns) for m, _, _ in b.deferred
                ):
                    self._overload_steps += 1
                    self.error_key(
                        ("bus", b.name, "overload"), "bus_overload", {"bus": b.name, "waiting": len(b.deferred)}
                    )

    # -- bookkeeping ---------------------------------------------------------------------------
    def take_frames(self) -> list:
        """The frames put on the buses since the last call; an ID the DBC does not know is an
        event.  (Only frames that came another way than a node's encoder can have one, and then
        ``frames_unchecked`` is set: the logger, which otherwise takes frames in batches, takes
        them in that step, so that the event has the step's time.  Whatever appends to
        ``frames`` a frame that is not a node's own encoding sets it, and where it is not set
        the IDs are not looked at: a batch of a rehearsal's 240 frames took 9-35 us to check.)"""
        frames = self.frames[:]  # (the list itself stays: the C nodes append to it)
        self.frames.clear()
        if not self.frames_unchecked:  # (every frame came from a node's encoder: a DBC's ID)
            return frames
        self.frames_unchecked = False
        known = self._known_ids
        for msg, _, _ in frames:
            if msg.arbitration_id not in known:
                self.error_key(
                    ("bus", "", "unknown_id", msg.arbitration_id),
                    "can_error",
                    {"error": "unknown_id", "id": msg.arbitration_id},
                )
        return frames

    def foreign(self, msg, node: CanNode) -> None:
        """A frame a node did not ask for (a bus without hardware filters)."""
        if msg.arbitration_id not in self._known_ids:
            self.error(node, "", "unknown_id", {"id": msg.arbitration_id})

    @property
    def watchdog_action(self) -> str:
        return self.config.watchdog_action

    def watchdog_tripped(self, node: CanNode, detail: dict, stop: str | None) -> None:
        self.watchdog_trips += 1
        self.master.emit("watchdog", detail)
        if stop is not None:
            self.master.request_stop(stop)

    def watchdog_cleared(self, node: CanNode) -> None:
        self.master.emit("watchdog_cleared", {"node": node.name})

    def error(self, node: CanNode, frame: str, error: str, detail: dict) -> None:
        self.error_key(
            (node.name, frame, error), "can_error", {"error": error, "node": node.name, "frame": frame, **detail}
        )

    def error_key(self, key: tuple, kind: str, detail: dict) -> None:
        n = self.counts.get(key, 0) + 1
        self.counts[key] = n
        if n <= EVENTS_PER_KEY and self.master is not None:
            if n == EVENTS_PER_KEY:
                detail = {**detail, "note": f"further {kind} events of this kind are counted, not logged"}
            self.master.emit(kind, detail)

    def summary(self) -> dict:
        errors: dict[str, int] = {}
        for key, n in self.counts.items():
            label = "/".join(str(x) for x in key if x != "")
            errors[label] = n
        nodes = {}
        for name, node in self.nodes.items():
            nodes[name] = {r.codec.name: {"received": r.state.received, "lost": r.state.lost} for r in node.rx_list}
        ls_bus = {n.name: n.summary() for n in self.ls_bus_nodes}
        buses = {}
        for name, b in self.buses.items():
            buses[name] = b.load(self.config.bitrate)
        # the built-in DBC by name: a log must not depend on where the package is installed
        dbc = "bench (built in)" if Path(self.config.dbc).resolve() == BENCH_DBC.resolve() else str(self.config.dbc)
        return {
            "interface": self.config.interface,
            "dbc": dbc,
            "buses": buses,
            "dropped": self.dropped,
            "corrupted": self.corrupted,
            "watchdog_trips": self.watchdog_trips,
            "errors": errors,
            "received": nodes,
            **({"ls_bus": ls_bus} if ls_bus else {}),
        }


def _exact(frame_id: int, extended: bool) -> dict:
    """An acceptance filter for one frame, of the id kind its DBC message (or fault) says."""
    return {"can_id": frame_id, "can_mask": 0x1FFFFFFF if extended else 0x7FF, "extended": extended}
