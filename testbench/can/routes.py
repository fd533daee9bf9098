"""How a scenario's wiring becomes CAN frames: the routes part of ``CanNetwork`` (network.py).

``NetworkRoutes.bind`` maps every wired connection onto a DBC signal (by signal name, by
``can.signals``, the rig's I/O frames where a physical link crosses a process boundary:
iolink.py), makes each component's node with the frames it sends and receives, checks the
frames' kinds and senders, and ends with the schedulability analysis of every bus
(``_schedules``: schedule.py).  What the network does with those routes as it runs (the buses
opened, frames put and deferred, the faults, the watchdog, the counts) is network.py's.
"""

from __future__ import annotations

import fnmatch
import re
import uuid
from dataclasses import replace
from typing import Any, cast

import cantools

from ..errors import BadInput
from .budget import BitBudget
from .codec import FrameCodec, frame_codec
from .config import CanConfig
from .iolink import IO_BUS, io_messages
from .lsbus_node import Attachment, LsBusNode
from .node import CanNode, NodeHost, ReceivedFrame, SentFrame
from .schedule import FD_LENGTHS, BusSchedule, Stream, analyse, frame_bits
from .secoc import next_trip, secures

_REF = re.compile(r"^(?P<comp>[A-Za-z_][\w-]*)\.(?P<port>\w+)(?:\[(?P<index>\d+)\])?$")


class NetworkRoutes:
    """The routing half of CanNetwork (its attributes are the network's: network.py sets them)."""

    config: CanConfig
    db: Any
    nodes: dict[str, CanNode]
    master: Any
    direct: set[str]
    remote: Any
    io_frames: set[int]
    ls_bus_nodes: list[LsBusNode]
    buses: dict[str, BitBudget]
    _known_ids: set[int]
    _deadlines: dict[int, int]

    # -- signal map ----------------------------------------------------------------------------
    def _signals_by_name(self) -> dict[str, list]:
        by_name: dict[str, list] = {}
        for m in self.db.messages:
            for s in m.signals:
                by_name.setdefault(s.name, []).append(m)
        return by_name

    def _explicit_map(self, master) -> dict[tuple[str, str, int], tuple[str, str]]:
        out = {}
        by_name = self._signals_by_name()
        # (the components on the other side of the bus are mapped too: their frames are received here)
        components = {**master.by_name, **(self.remote.components if self.remote is not None else {})}
        for key, target in self.config.signals.items():
            m = _REF.match(key)
            where = f"can.signals[{key!r}]"
            if m is None:
                raise BadInput(f"{where}: expected component.port[k] (k from 1: the first element), e.g. plant.q[1]")
            comp = components.get(m["comp"])
            if comp is None:
                raise BadInput(f"{where}: no component {m['comp']!r} (components: {', '.join(components)})")
            try:
                port = comp.port(m["port"])
            except KeyError:
                raise BadInput(f"{where}: {comp.name} has no port {m['port']!r}") from None
            if m["index"] is None and port.size > 1:
                raise BadInput(
                    f"{where}: {comp.name}.{port.name} has {port.size} elements: name one, "
                    f"{comp.name}.{port.name}[1] to [{port.size}]"
                )
            number = int(m["index"] or 1)  # elements count from 1, as joints do everywhere a user writes them
            if not 1 <= number <= port.size:
                raise BadInput(
                    f"{where}: {comp.name}.{port.name} has {port.size} element(s), [1] to [{port.size}]; "
                    f"[{number}] is outside"
                )
            index = number - 1
            frame_name, dot, signal = target.rpartition(".")
            if dot:
                try:
                    msg = self.db.get_message_by_name(frame_name)
                except KeyError:
                    raise BadInput(f"{where}: the DBC {self.config.dbc} has no frame {frame_name!r}") from None
                if signal not in [s.name for s in msg.signals]:
                    raise BadInput(
                        f"{where}: frame {frame_name} of {self.config.dbc} has no signal {signal!r} "
                        f"(signals: {', '.join(s.name for s in msg.signals)})"
                    )
            else:
                frames = by_name.get(signal, [])
                if not frames:
                    raise BadInput(f"{where}: the DBC {self.config.dbc} has no signal {signal!r}")
                if len(frames) > 1:
                    raise BadInput(
                        f"{where}: signal {signal!r} is in several frames "
                        f"({', '.join(f.name for f in frames)}); write FRAME.SIGNAL"
                    )
                frame_name = frames[0].name
            out[(comp.name, port.name, index)] = (frame_name, signal)
        return out

    def frame_bits_by_id(self) -> dict[int, tuple[str, float] | None]:
        """Each DBC frame's bus and bits on it at the nominal rate (its data phase at the data bit
        rate); the rig's I/O frames are not CAN traffic and are left out."""
        out: dict[int, tuple[str, float] | None] = {}
        bus_of = getattr(self, "bus_of", {})
        for m in self.db.messages:
            if m.frame_id in self.io_frames:
                out[m.frame_id] = None
                continue
            c = self.codec_of(m)
            out[m.frame_id] = (
                bus_of.get(m.name) or next(iter(self.config.buses)),
                frame_bits(c.wire_dlc, c.is_extended_id, c.is_fd, self.data_ratio if c.is_fd else 1.0),
            )
        return out

    def _add_io_frames(self) -> dict[tuple[str, str, int], tuple[str, str]]:
        """The rig's I/O frames of the physical links that cross to the other side of the bus
        (iolink.py), added to this network's DBC; (component, port, element) -> (frame, signal)."""
        remote = self.remote
        if remote is None:
            return {}
        ports = {}
        for routes, side in ((remote.feeds, remote.components), (remote.sends, self.master.by_name)):
            for _, _, _, sc, sp, _, direct in routes:
                if direct:
                    ports[(sc, sp)] = side[sc].port(sp, "output").size
        if not ports:
            return {}
        messages, where = io_messages(ports, fd=self.config.data_bitrate is not None)
        taken = {m.frame_id for m in self.db.messages}
        for m in messages:
            if m.frame_id in taken:
                raise BadInput(
                    f"the DBC {self.config.dbc} uses ID 0x{m.frame_id:X}, which the I/O frame of a physical "
                    f"link across processes ({m.name}) needs"
                )
        # (a database of this network's own: the one load_dbc gives is shared by every run of
        # the process, and a second rehearsal found the first one's I/O frames in it)
        db = self.db
        self.db = cantools.database.can.Database(
            messages=[*db.messages, *messages],
            nodes=db.nodes,
            buses=db.buses,
            version=db.version,
            dbc_specifics=db.dbc,
        )
        self._known_ids |= {m.frame_id for m in messages}
        self.io_frames = {m.frame_id for m in messages}
        return where

    def signal_for(self, comp_name: str, port, index: int, explicit, by_name) -> tuple[str, str]:
        """The (frame, signal) carrying output element comp.port[index]: the scenario's map, else
        the signal named port_<index+1> (or port, for a one-element port) in exactly one frame."""
        key = (comp_name, port.name, index)
        if key in explicit:
            return explicit[key]
        names = [f"{port.name}_{index + 1}"] + ([port.name] if port.size == 1 else [])
        for name in names:
            frames = by_name.get(name, [])
            if len(frames) == 1:
                return frames[0].name, name
            if len(frames) > 1:
                raise BadInput(
                    f"{comp_name}.{port.name}[{index + 1}]: signal {name!r} is in several frames of "
                    f"{self.config.dbc} ({', '.join(f.name for f in frames)}); map it under can.signals"
                )
        raise BadInput(
            f"{comp_name}.{port.name}[{index + 1}] is wired but no frame of {self.config.dbc} carries it "
            f"(looked for signal {' or '.join(map(repr, names))}); map it under can.signals as "
            f'"{comp_name}.{port.name}[{index + 1}]": FRAME.SIGNAL'
        )

    @property
    def data_ratio(self) -> float:
        """Nominal over data bit rate: a CAN FD data phase's bit time in nominal bit times."""
        c = self.config
        return c.bitrate / c.data_bitrate if c.data_bitrate else 1.0

    def codec_of(self, message) -> FrameCodec:
        """The codec of a DBC message as this network sends it: secured (SecOC) if can.secoc
        names it.  BadInput naming the frame when its trailer does not fit."""
        if not secures(self.config.secoc, message.name):
            return FrameCodec(message)
        return frame_codec(message, self.secoc_session(), self.config.data_bitrate is not None)

    def secoc_session(self):
        """can.secoc with this run's trip counter: the scenario's, else the key's state file's
        next (read, incremented and written back once a network: secoc.next_trip)."""
        sec = self.config.secoc
        assert sec is not None
        if sec.trip is None:
            self.config.secoc = sec = replace(sec, trip=next_trip(sec.state_path))
        return sec

    def _check_fd(self, codec: FrameCodec) -> None:
        if codec.is_fd:
            if self.config.data_bitrate is None:
                raise BadInput(
                    f"frame {codec.name} is a CAN FD frame ({codec.wire_dlc} bytes): set can.data_bitrate "
                    f"(the data phase's bit rate, e.g. 5000000) to run CAN FD"
                )
            if codec.wire_dlc not in FD_LENGTHS:
                raise BadInput(
                    f"frame {codec.name}: {codec.wire_dlc} bytes is not a CAN FD length "
                    f"({', '.join(map(str, FD_LENGTHS[8:]))})"
                )

    def _check_sender(self, codec: FrameCodec, component: str) -> None:
        """The DBC's transmitter node of a frame is the component that sends it: by can.nodes,
        else by name (case aside).  A transmitter that names no component (another tool's node
        names) is not checked."""
        names = {n.lower(): n for n in self.master.by_name}
        for node in codec.senders:
            comp = self.config.nodes.get(node) or names.get(node.lower())
            if comp is not None and comp != component:
                raise BadInput(
                    f"frame {codec.name} is sent by DBC node {node} (component {comp}) but the wiring has "
                    f"{component} send it; wire {comp}'s output, or map the node under can.nodes: "
                    f"{{{node}: {component}}}"
                )

    def direct_inputs(self, master) -> set[str]:
        """The inputs ("comp.port") of this side that can.direct names and that are wired directly
        here, not carried by frames (an input fed from the other side of a real bus reads the
        rig's I/O frames instead)."""
        if self.remote is None:
            return self.direct_patterns_match(master)
        fed = {f"{dc}.{dp}" for dc, dp, *_ in self.remote.feeds}
        return {
            ref
            for c in master.components
            for p in c.inputs
            if (ref := f"{c.name}.{p.name}") not in fed
            and any(fnmatch.fnmatchcase(ref, pattern) for pattern in self.config.direct)
        }

    def direct_patterns_match(self, master) -> set[str]:
        """Every input ("comp.port") of the master's components that can.direct names; BadInput
        for a pattern that names none."""
        out = set()
        for pattern in self.config.direct:
            matched = [
                f"{c.name}.{p.name}"
                for c in master.components
                for p in c.inputs
                if fnmatch.fnmatchcase(f"{c.name}.{p.name}", pattern)
            ]
            if not matched:
                raise BadInput(f"can.direct: {pattern!r} names no input (inputs are component.port, globs allowed)")
            out.update(matched)
        return out

    def check_signal_type(self, ref: str, port, frame_name: str, signal: str) -> None:
        """An integer, Boolean or Enumeration port needs a signal whose every value is an
        integer (integer scale and offset): else a value would arrive off its type's grid."""
        if getattr(port, "type", "Float64") in ("Float64", "Float32"):
            return
        sig = self.db.get_message_by_name(frame_name).get_signal_by_name(signal)
        scale, offset = float(sig.scale or 1), float(sig.offset or 0)
        if scale != round(scale) or offset != round(offset) or scale == 0:
            raise BadInput(
                f"{ref} is a {port.type} port but {frame_name}.{signal} has scale {scale:g} and offset "
                f"{offset:g}: an integer port needs an integer scale and offset"
            )
        if port.type == "Boolean" and not (sig.length >= 1):
            raise BadInput(f"{ref} is a Boolean port: {frame_name}.{signal} must be at least 1 bit")

    # -- building ----------------------------------------------------------------------------
    def bind(self, master) -> list[tuple]:
        """Nodes for the master's components; returns (receive, transmit) per component."""
        cfg = self.config
        self.master = master
        self.h_ns, self.t0_ns = master.h_ns, master.t0_ns
        explicit = self._explicit_map(master)
        by_name = self._signals_by_name()
        codecs: dict[str, FrameCodec] = {}
        if cfg.secoc is not None:
            for i, pattern in enumerate(cfg.secoc.messages):
                if not any(fnmatch.fnmatchcase(m.name, pattern) for m in self.db.messages):
                    raise BadInput(f"can.secoc.messages[{i}]: {pattern!r} names no frame of the DBC {cfg.dbc}")

        def codec(name: str) -> FrameCodec:
            if name not in codecs:
                codecs[name] = self.codec_of(self.db.get_message_by_name(name))
            return codecs[name]

        io = self._add_io_frames()
        # which bus each frame is on
        bus_of: dict[str, str] = dict.fromkeys({f for f, _ in io.values()}, IO_BUS)
        for m in self.db.messages:
            if m.name in bus_of:
                continue
            for bus_name, patterns in cfg.buses.items():
                if any(fnmatch.fnmatchcase(m.name, p) for p in patterns):
                    bus_of[m.name] = bus_name
                    break
        self.bus_of = bus_of
        prefix = cfg.channel_prefix or f"testbench-{uuid.uuid4().hex[:12]}"
        bits = cfg.bitrate * master.h_ns * 1e-9
        self.buses = {name: BitBudget(name, f"{prefix}-{name}", bits) for name in cfg.buses}
        if io:
            self.buses[IO_BUS] = BitBudget(IO_BUS, f"{prefix}-{IO_BUS}", float("inf"))
        self._bus_tuple = tuple(self.buses.values())

        every = getattr(master, "every", {})

        def period(c: FrameCodec, sender: str | None = None) -> int:
            """Master steps between sends: the DBC cycle time, at least the sender's own period
            (a component of a multi-rate system sends at its steps), and a multiple of it."""
            p = max(1, round(c.cycle_time_ms * 1_000_000 / master.h_ns)) if c.cycle_time_ms else 1
            n = every.get(sender, (1, 0))[0]
            return -(-p // n) * n

        # routes: each wired input element -> the (frame, signal) carrying its source element
        tx_sources: dict[str, dict[str, dict[str, int]]] = {}  # comp -> frame -> signal -> output index
        rx_routes: dict[str, dict[str, list[tuple[str, int]]]] = {}  # comp -> frame -> [(signal, input index)]
        frame_sender: dict[str, str] = {}
        out_offsets = {c.name: _offsets(c.outputs) for c in master.components}
        in_offsets = {c.name: _offsets(c.inputs) for c in master.components}
        self.direct = self.direct_inputs(master)
        # FMI-LS-BUS FMUs (lsbus_node.py) send their frames themselves and read every frame raw
        # (here or, in a rehearsal, in another process: their frames are sent for them too)
        remote_ls = list(self.remote.components.values()) if self.remote is not None else []
        on_terminals = {c.name for c in [*master.components, *remote_ls] if getattr(c, "bus_terminals", None)}
        by_any = {**master.by_name, **{c.name: c for c in remote_ls}}
        for dc_name, dp_name, k, sc_name, sp_name, j in master.element_routes():
            src, dst = f"{sc_name}.{sp_name}", f"{dc_name}.{dp_name}"
            if dst in self.direct:
                continue  # a physical connection (a shaft, a power line): not a frame
            if dc_name in on_terminals:
                raise BadInput(
                    f"{dst}: {dc_name} is on the bus through its FMI-LS-BUS terminals: its inputs are not fed by "
                    f"the bench's codec (wire nothing into it; it reads the frames {sc_name} sends)"
                )
            sp = master.by_name[sc_name].port(sp_name, "output")
            dp = master.by_name[dc_name].port(dp_name, "input")
            frame_name, signal = self.signal_for(sc_name, sp, j, explicit, by_name)
            self.check_signal_type(f"{src}[{j + 1}]", sp, frame_name, signal)
            self.check_signal_type(f"{dst}[{k + 1}]", dp, frame_name, signal)
            _one_sender(frame_name, f"{src}[{j + 1}]", sc_name, bus_of, frame_sender)
            if sc_name not in on_terminals:  # (an LS-BUS FMU's frames are its own Transmit operations)
                tx_sources.setdefault(sc_name, {}).setdefault(frame_name, {})[signal] = (
                    out_offsets[sc_name][sp_name] + j
                )
            rx_routes.setdefault(dc_name, {}).setdefault(frame_name, []).append(
                (signal, in_offsets[dc_name][dp_name] + k)
            )

        publish = (
            # (an LS-BUS FMU reads frames raw: every output a DBC signal carries is sent, but for an
            # FMU that says which frames it reads, a controller's ECU variant: those)
            [f"{c.name}.{p.name}" for c in master.components if c.name not in on_terminals for p in c.outputs]
            if "*" in cfg.publish or on_terminals
            else cfg.publish
        )
        reads: list[set[str] | None] = [getattr(by_any[n], "bus_reads", None) for n in on_terminals]
        wanted: set[str] | None = None
        if "*" not in cfg.publish and reads and all(r is not None for r in reads):
            wanted = set().union(*(r for r in reads if r is not None))
        for ref in publish:  # outputs for nodes elsewhere on the bus: those with a DBC signal
            comp_name, _, port_name = ref.partition(".")
            port = master.by_name[comp_name].port(port_name, "output")
            for k in range(port.size):
                try:
                    frame_name, signal = self.signal_for(comp_name, port, k, explicit, by_name)
                except BadInput:
                    continue  # e.g. plant.tau_applied: nothing on the bus carries it
                if wanted is not None and frame_name not in wanted and ref not in cfg.publish:
                    continue  # (no LS-BUS FMU reads it, and nothing else asked for it)
                if frame_sender.setdefault(frame_name, comp_name) == comp_name:
                    tx_sources.setdefault(comp_name, {}).setdefault(frame_name, {})[signal] = (
                        out_offsets[comp_name][port_name] + k
                    )
        remote = self.remote
        for dc, dp, k, sc, sp, j, direct in remote.feeds if remote is not None else ():
            # an input fed from the other side of the bus: the frame its source sends (a physical
            # link: the source port's I/O frame)
            sport = remote.components[sc].port(sp, "output")
            frame_name, signal = io[(sc, sp, j)] if direct else self.signal_for(sc, sport, j, explicit, by_name)
            if not direct:
                self.check_signal_type(f"{dc}.{dp}[{k + 1}]", master.by_name[dc].port(dp, "input"), frame_name, signal)
            rx_routes.setdefault(dc, {}).setdefault(frame_name, []).append((signal, in_offsets[dc][dp] + k))
        for _dc, _dp, _k, sc, sp, j, direct in remote.sends if remote is not None else ():
            # an output the other side reads: sent whether or not a local component reads it
            port = master.by_name[sc].port(sp, "output")
            frame_name, signal = io[(sc, sp, j)] if direct else self.signal_for(sc, port, j, explicit, by_name)
            _one_sender(frame_name, f"{sc}.{sp}[{j + 1}]", sc, bus_of, frame_sender)
            tx_sources.setdefault(sc, {}).setdefault(frame_name, {})[signal] = out_offsets[sc][sp] + j
        if cfg.shared_handle is not None:  # a real bus arbitrates itself: no bit budget per step
            for b in self.buses.values():
                b.bits_per_step = b.bits_left = float("inf")

        hooks: list[tuple[Any, Any]] = []
        for c in master.components:
            terminals = getattr(c, "bus_terminals", None)
            if terminals:  # an FMI-LS-BUS FMU: its terminals are its node (lsbus_node.py)
                ls = LsBusNode(self, c, [Attachment(t, self.buses[b]) for t, b in terminals.values()])
                self.nodes[c.name] = ls  # type: ignore[assignment]  # (a node of the network as a CanNode is)
                self.ls_bus_nodes.append(ls)
                hooks.append((ls.receive, ls))
                continue
            for f in tx_sources.get(c.name, {}):
                self._check_fd(codec(f))
                self._check_sender(codec(f), c.name)
            tx = [
                SentFrame(codec(f), sources, self.buses[bus_of[f]], period(codec(f), c.name), self.data_ratio)
                for f, sources in sorted(tx_sources.get(c.name, {}).items(), key=lambda kv: codec(kv[0]).frame_id)
            ]
            rx = {}
            for f, routes in rx_routes.get(c.name, {}).items():
                cd = codec(f)
                self._check_fd(cd)
                rx[cd.frame_id] = ReceivedFrame(
                    cd,
                    [s for s, _ in routes],
                    [i for _, i in routes],
                    period(cd, frame_sender.get(f)),
                    self.buses[bus_of[f]],
                )
            if not tx and not rx:
                hooks.append((None, None))
                continue
            used = sorted({f.bus.name for f in tx} | {r.bus.name for r in rx.values()})
            node = CanNode(cast(NodeHost, self), c, tx, rx, [self.buses[b] for b in used])  # (the network hosts it)
            if c.name == cfg.watchdog_node and rx:
                node.watchdog = True
                node._limit = cfg.watchdog_periods
            self.nodes[c.name] = node
            # (a node that only sends still drains its handle on interfaces that queue everything;
            # on a shared bus the nodes that receive drain the one handle for all)
            hooks.append((node.receive if rx or cfg.interface != "lockstep" else None, node))
        if cfg.shared_handle is not None and any(n.rx_list for n in self.nodes.values() if isinstance(n, CanNode)):
            hooks = [(None, n) if isinstance(n, CanNode) and not n.rx_list else (r, n) for r, n in hooks]
        self.schedules = self._schedules(master)
        return hooks

    def _schedules(self, master) -> list[BusSchedule]:
        """The schedulability analysis of every bus (schedule.py): each frame sent here at its
        period, an on-change frame also at the rate its sender's outputs can change; a frame only
        received here (sent by a node elsewhere) at its DBC period, on change every step."""
        h = master.h_ns
        streams: dict[str, list[Stream]] = {b: [] for b in self.buses}
        sent = set()
        for node in self.nodes.values():
            names = {off: p.name for p, off in _port_at(node.component.outputs)}
            for f in node.tx:
                c = f.codec
                sent.add(c.frame_id)
                base: dict[str, Any] = {
                    "name": c.name,
                    "frame_id": c.frame_id,
                    "extended": c.is_extended_id,
                    "dlc": c.wire_dlc,
                    "fd": c.is_fd,
                    "data_ratio": self.data_ratio,
                }
                if not f.on_change:
                    streams[f.bus_name].append(Stream(**base, period_ns=f.period * h))
                    continue
                intervals = [node.component.change_interval_ns(names[i]) for i in f.src]
                if any(i is None for i in intervals):  # at most once a step: the heartbeat is one of them
                    streams[f.bus_name].append(Stream(**base, period_ns=h, kind="on change"))
                    continue
                streams[f.bus_name].append(Stream(**base, period_ns=f.period * h, kind="heartbeat"))
                change = min((i for i in intervals if i > 0), default=0)
                if change:
                    streams[f.bus_name].append(Stream(**base, period_ns=max(h, -(-change // h) * h), kind="on change"))
        for node in self.nodes.values():
            for r in node.rx_list:
                c = r.codec
                if c.frame_id not in sent:
                    sent.add(c.frame_id)
                    streams[r.bus.name].append(
                        Stream(
                            c.name,
                            c.frame_id,
                            c.is_extended_id,
                            c.wire_dlc,
                            h if c.on_change else r.period * h,
                            "remote",
                            c.is_fd,
                            self.data_ratio,
                        )
                    )
        # each frame's deadline, its period (the analysis's): a frame still waiting past it is an overload
        self._deadlines = {}
        for bus_streams in streams.values():
            for st in bus_streams:
                self._deadlines[st.frame_id] = min(st.period_ns, self._deadlines.get(st.frame_id, st.period_ns))
        return [analyse(b, self.config.bitrate, s) for b, s in streams.items() if b != IO_BUS]


def _port_at(ports):
    """(port, offset) of every element of a port list: one pair per element."""
    offset = 0
    for p in ports:
        for _ in range(p.size):
            yield p, offset
            offset += 1


def _offsets(ports) -> dict[str, int]:
    out, k = {}, 0
    for p in ports:
        out[p.name] = k
        k += p.size
    return out


def _one_sender(frame_name: str, carrying: str, sender: str, bus_of: dict, frame_sender: dict[str, str]) -> None:
    """A frame that carries an element is on a bus and has one sender (the first to claim it), or
    BadInput naming the frame, the element and the two senders."""
    if frame_name not in bus_of:
        raise BadInput(f"frame {frame_name} (carrying {carrying}) is on no bus: add it to can.buses")
    first = frame_sender.setdefault(frame_name, sender)
    if first != sender:
        raise BadInput(
            f"frame {frame_name} would be sent by both {first} and {sender}; "
            f"map their signals to different frames under can.signals"
        )
