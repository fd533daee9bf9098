"""The plant side's end of a rehearsal's step: the bus load over the last steps, the steps no new
command arrived in, and ``SYNC`` with the step's frames (``SyncSender``; in C, _speedups.SyncFrame,
sync.c, run as a stretch's tap: docs/decisions/0056).  Each node steps on the SYNC it gets."""

from __future__ import annotations

from collections import deque

import can
import numpy as np

from ..can.network import CanNetwork
from ..speedups import speedups


class SyncSender:
    """Observer: after every step (and after initialization) sends SYNC with the simulated time
    of the sensor frames just sent, and counts the steps no new command arrived in."""

    WINDOW = 10  # steps over which the measured bus load is compared with the bit rate

    def __init__(self, network: CanNetwork, handle, bitrate: int) -> None:
        self.network = network
        self.handle = handle
        self.codec = network.codec_of(network.db.get_message_by_name("SYNC"))  # (secured if can.secoc names it)
        self.encode = self.codec.compile_encoder({"t_sync": 0})
        self.counter = 0
        self.fv = 0  # SecOC's message counter of a secured SYNC
        self._late = 0
        self.bitrate = bitrate
        self._overloads = 0
        self.frame = None  # the C SyncFrame (start()), where the port and the receivers are C's

    @property
    def late(self) -> int:
        return self._late + (self.frame.late if self.frame is not None else 0)

    @property
    def overloads(self) -> int:
        return self._overloads + (self.frame.overloads if self.frame is not None else 0)

    def start(self, master) -> None:
        self.master = master
        self.commands = [r for n in self.network.nodes.values() for r in n.rx_list]
        self.last_received = 0
        self.commanded = False
        shared = self.network.shared
        assert shared is not None  # (a real-time run: the network sits on its shared bus)
        self.seen = shared.bits
        self.windows: dict[str, tuple[deque[float], list[float]]] = {b: (deque(), [0.0]) for b in shared.bits}
        self.frame = self._c_frame(shared)

    def _c_frame(self, shared):
        """The step's end in C (a _speedups.SyncFrame: the same windows, late count and SYNC, its
        counters the TxFrame's), or None: the Python twins, a port of Python's, a receiver or the
        SYNC's layout that C does not take."""
        from ..can.node import c_tx_frame

        port = shared.port
        receivers = tuple(r.state for r in self.commands)
        if speedups is None or not isinstance(port, speedups.UdpPort) or not shared.bus_names:
            return None
        if not all(isinstance(s, speedups.RxFrame) for s in receivers):
            return None
        try:
            frame = c_tx_frame(self.codec, {"t_sync": 0}, next(iter(self.network.buses.values())), "can0", 0.0)
        except ValueError:
            return None
        frame.counter, frame.fv = self.counter, self.fv
        self._bits = shared._bits[: len(shared.bus_names)]
        self._loads = np.zeros(len(self._bits))
        master = self.master
        frames, rate = self.network.frames, float(self.bitrate)
        return speedups.SyncFrame(
            port, frame, frames, "plant", self._bits, receivers, rate, master.t0_ns, master.h_ns, self._loads
        )

    def c_tap(self):
        """In a run of stretches: the step's end in C, handing the step to sample where a bus overloaded."""
        return speedups.StepTap("sync", self.frame) if self.frame is not None else None

    def use_tap(self, tap) -> None:
        self._tapped = True

    def off_the_clock(self) -> None:
        """What the buses carried until now is no step's load: the frames heard while waiting for
        the controller (seconds of them when a node is slow to start, or a third node sends all
        along) would otherwise all count against step 0's one period."""
        shared = self.network.shared
        assert shared is not None  # (a real-time run: the network sits on its shared bus)
        self.seen = shared.bits
        if self.frame is not None:
            self.frame.rebase()

    _tapped = False

    def sample(self, t_ns: int) -> None:
        if self.frame is not None:  # (the tap did the step's end where it fired: the overloads said here)
            if self._tapped or self.frame.step(0, t_ns):
                for i, (bus, steps) in enumerate(zip(self.windows, self.frame.windows(), strict=False)):
                    if self._loads[i] > 0:
                        detail = {"bus": bus, "load": float(self._loads[i]), "steps": steps}
                        self.network.error_key(("bus", bus, "overload"), "bus_overload", detail)
            return
        # what each bus carried (every frame's bits, CAN FD's data phase at its rate) over the
        # last WINDOW steps: a flooding node shows here; frames that a stall of this process (or
        # a node's) let pile up and then arrive in one step do not (a real bus would have carried
        # them over the steps they waited)
        shared = self.network.shared
        assert shared is not None  # (a real-time run: the network sits on its shared bus)
        carried = shared.bits
        # the warm-up step (step 0, off the clock) counts no load either: the nodes' joining frames
        # (sent every 20 ms until each heard what it waits for) that came after the last wait's
        # pump arrive in it, 14 steps' worth, and were 10 "overloaded" steps in every rehearsal
        warm_up = t_ns - self.master.t0_ns <= self.master.h_ns
        for bus, (window, total) in self.windows.items():
            now = carried[bus]
            bits = now - self.seen[bus]
            self.seen[bus] = now
            if warm_up:
                continue
            window.append(bits)
            total[0] += bits - (window.popleft() if len(window) > self.WINDOW else 0)
            # (over the whole window from the start too: a run's first steps judged over one or two
            # steps' capacity called a burst the window carries an overload)
            capacity = self.bitrate * self.master.h_ns * 1e-9 * self.WINDOW
            if total[0] > capacity:
                self._overloads += 1
                self.network.error_key(
                    ("bus", bus, "overload"),
                    "bus_overload",
                    {"bus": bus, "load": total[0] / capacity, "steps": len(window)},
                )
        received = sum(r.state.received for r in self.commands)
        if received == self.last_received:
            if self.commanded and t_ns > self.master.t0_ns:
                self._late += 1
        else:
            self.commanded = True
        self.last_received = received
        self.send(t_ns, (t_ns - self.master.t0_ns) // self.master.h_ns)

    def send(self, t_ns: int, step: int = -1) -> None:
        """SYNC(t_ns) and the step's frames; step: the master step starting at t_ns (a node that
        reads at other steps only gets them with its next one's), -1: to every node now."""
        if self.frame is not None:
            self.frame.send(t_ns, step)
            return
        data, _ = self.encode([t_ns * 1e-9], self.counter)
        self.counter = (self.counter + 1) & 15
        codec = self.codec
        if codec.secured is not None:
            data = codec.secured.protect(data, self.fv)
            self.fv += 1
        msg = can.Message(
            arbitration_id=codec.frame_id,
            data=data,
            is_extended_id=codec.is_extended_id,
            dlc=codec.wire_dlc,
            timestamp=t_ns * 1e-9,
            is_rx=False,
            is_fd=codec.is_fd,
            bitrate_switch=codec.is_fd,
        )
        shared = self.network.shared
        assert shared is not None  # (a real-time run: the network sits on its shared bus)
        shared.send_unaccounted(msg)
        shared.flush(step)  # the step's frames and its SYNC, last, in one datagram a peer
        self.network.frames.append((msg, "can0", "plant"))

    def event(self, t_ns: int, kind: str, detail: dict) -> None:
        pass

    def finish(self, status) -> None:
        # what a node reading at other steps only still waits for (its last SYNC) goes now
        shared = self.network.shared
        if shared is not None:
            shared.flush()
