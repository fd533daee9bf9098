"""``testbench rehearse``: the common case in one command.

Starts the scenario's controller as a ``testbench node`` process and the ``hil`` run against
it, over a transport on 127.0.0.1 (nothing listens beyond loopback); then stops the node (and the
transport's server) and returns the rehearsal report.  Transports:

- ``udp`` (the default): testbench's python-can interface ``udp`` (testbench/can/udp.py), each
  frame one datagram straight to the other process, received in the loop's own thread.
- ``remote``: python-can-remote, a python-can interface plugin installed with pip; a WebSocket
  server process (started here, a free port) relays every frame, two hops a frame.  Measured here
  10,000 frames at 500 Hz each way with none lost or reordered, 0.34 ms round trip p50.

Side by side (docs/HIL.md, ``benchmarks/bench_hil.py --transport``), udp is what the deadlines
call for.  can-cannelloni and python-can-hub need C daemons and vcan that this machine lacks;
python-can's udp_multicast uses multicast, which must not be used here.
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from pathlib import Path

from ..errors import BadInput, RunFailed
from ..scenario import LoadedScenario
from .busspec import LOOPBACK


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


TRANSPORTS = ("udp", "remote")


class UdpPair:
    """The ``udp`` bus between the plant and the node: two loopback ports, each side sending to
    the other's (testbench/can/udp.py); no server process."""

    def __init__(self) -> None:
        self.plant_port, self.node_port = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM)
        self.proc = None  # no process of its own

    @property
    def spec(self) -> str:  # the plant's side
        return f"udp:{LOOPBACK}:{self.plant_port},peers={LOOPBACK}:{self.node_port}"

    @property
    def node_spec(self) -> str:
        return f"udp:{LOOPBACK}:{self.node_port},peers={LOOPBACK}:{self.plant_port}"

    def __enter__(self) -> "UdpPair":
        return self

    def __exit__(self, *exc) -> None:
        pass


class RemoteServer:
    """A python-can-remote server on loopback, over python-can's virtual bus, as a child process."""

    def __init__(self, port: int | None = None) -> None:
        self.port = port or free_port()
        self.proc: subprocess.Popen | None = None

    @property
    def spec(self) -> str:
        return f"remote:{LOOPBACK}:{self.port}"

    node_spec = spec

    def __enter__(self) -> "RemoteServer":
        self.proc = subprocess.Popen([sys.executable, "-m", "can_remote", "--interface=virtual", "--channel=0",
                                      "--host", LOOPBACK, "--port", str(self.port)],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RunFailed(f"python-can-remote server exited: {self.proc.stderr.read().decode().strip()[-300:]}")
            try:
                with socket.create_connection((LOOPBACK, self.port), timeout=0.2):
                    return self
            except OSError:
                time.sleep(0.05)
        self.__exit__(None, None, None)
        raise RunFailed(f"python-can-remote server did not listen on {LOOPBACK}:{self.port} within 15 s")

    def __exit__(self, *exc) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        self.proc = None


def node_command(loaded: LoadedScenario, bus: str, log: Path | None = None, realtime: bool = False) -> list[str]:
    """The ``testbench node`` command line for the scenario's controller: the scenario itself and
    its overrides, so the node takes the FMU, parameters and period the scenario gives it."""
    cmd = [sys.executable, "-m", "testbench", "node", str(Path(loaded.path).resolve()), "--component", "controller",
           "--bus", bus, "--period", repr(loaded.spec.dt)]
    for override in loaded.overrides:
        cmd += ["--set", override]
    if log is not None:
        cmd += ["--log", str(log)]
    if realtime:
        cmd.append("--realtime")
    return cmd


class NodeProcess:
    """A ``testbench node`` child process; started, it has opened the bus ("ready" on stderr).
    Its stderr is drained by a thread into ``last_lines`` (a full pipe would block the node)."""

    def __init__(self, cmd: list[str]) -> None:
        self.cmd = cmd
        self.proc: subprocess.Popen | None = None
        self.last_lines: deque[str] = deque(maxlen=20)
        self.stopping = False

    def _drain(self) -> None:
        for line in self.proc.stderr:
            if line.strip():
                self.last_lines.append(line.rstrip())

    def died(self) -> str | None:
        """How the node ended, if it ended without being asked to (None: it runs, or was stopped)."""
        if self.proc is None or self.stopping:
            return None
        rc = self.proc.poll()
        if rc is None:
            return None
        if rc < 0:
            try:
                how = f"killed by {signal.Signals(-rc).name}"
            except ValueError:
                how = f"killed by signal {-rc}"
        else:
            how = f"exited with code {rc}"
        return how

    def start(self, timeout: float = 30.0) -> "NodeProcess":
        self.proc = subprocess.Popen(self.cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"})
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            line = self.proc.stderr.readline()
            if "ready" in line:
                threading.Thread(target=self._drain, name="node-stderr", daemon=True).start()
                return self
            if not line and self.proc.poll() is not None:
                raise RunFailed(f"testbench node exited with {self.proc.returncode} before it was ready: "
                                f"{self.proc.stderr.read().strip()[-400:]}")
        self.stop()
        raise RunFailed(f"testbench node was not ready within {timeout:.0f} s")

    def kill(self) -> None:
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait()

    def stop(self) -> int | None:
        if self.proc is None:
            return None
        self.stopping = True
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


def _keep_off(cpu: int | None, realtime: bool, *pids: int) -> None:
    """The node and the transport server off the plant loop's CPU (with --cpu), and with --realtime
    a real-time priority below the loop's, where permitted: they must not compete with it."""
    if cpu is not None:
        others = set(os.sched_getaffinity(0)) - {cpu}
        for pid in pids:
            if others:
                try:
                    os.sched_setaffinity(pid, others)
                except OSError:
                    pass
    if realtime:
        for pid in pids[1:]:  # the node sets its own; the server is ours to set
            try:
                os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(5))
            except (OSError, AttributeError):
                pass


class NodeWatch:
    """Observer: every WATCH_S of simulated time, whether the controller node still runs.  A node
    that died (crashed FMU, killed) ends the run as failed, with a ``node_died`` event that says
    how (signal or exit code) and the node's last lines; without it the plant's watchdog would
    only have made safe torque off and the run could still look fine."""

    WATCH_S = 0.05

    def __init__(self, node: NodeProcess) -> None:
        self.node = node

    def start(self, master) -> None:
        self.master = master
        self.every = max(1, round(self.WATCH_S * 1e9 / master.h_ns))
        self.k = 0

    def sample(self, t_ns: int) -> None:
        self.k += 1
        if self.k % self.every:
            return
        how = self.node.died()
        if how is not None:
            time.sleep(0.05)  # its last words through the stderr thread
            last = list(self.node.last_lines)[-3:]
            self.master.emit("node_died", {"node": "controller", "how": how, "last_lines": last})
            reason = f"the controller node {how} at t={t_ns * 1e-9:.6g} s"
            if last:
                reason += "; its last lines: " + " | ".join(s.strip()[:200] for s in last)
            self.master.request_stop(reason)
            self.node.stopping = True  # said once

    def event(self, t_ns: int, kind: str, detail: dict) -> None:
        pass

    def finish(self, status) -> None:
        pass


def rehearse(loaded: LoadedScenario, duration_s: float | None, log: Path, node_log: Path | None = None,
             realtime: bool = False, cpu: int | None = None, live=None, transport: str = "udp"):
    """realtime: SCHED_FIFO for the hil loop and the node, where permitted; cpu: pin the hil loop;
    transport: ``udp`` (a datagram per frame, straight to the other process) or ``remote``
    (python-can-remote: a WebSocket server process relaying every frame)."""
    from .hil import run_hil

    if loaded.spec.bus == "none":
        raise BadInput(f"{loaded.path}: bus: none: a rehearsal needs the CAN bus (remove bus: none)")
    if transport not in TRANSPORTS:
        raise BadInput(f"--transport {transport}: expected one of {', '.join(TRANSPORTS)}")
    with (UdpPair() if transport == "udp" else RemoteServer()) as server:
        node = NodeProcess(node_command(loaded, server.node_spec, node_log, realtime)).start()
        _keep_off(cpu, realtime, node.proc.pid, *([server.proc.pid] if server.proc is not None else []))
        try:
            result = run_hil(loaded, server.spec, duration_s, log, cpu=cpu, priority=realtime,
                             observers=[NodeWatch(node)], live=live)
        finally:
            node_rc = node.stop()
    result.node_exit = node_rc
    return result
