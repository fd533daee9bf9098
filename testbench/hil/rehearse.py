"""``testbench rehearse``: the common case in one command.

Starts the scenario's controller as a ``testbench node`` process and the ``hil`` run against
it, over a transport on 127.0.0.1 (nothing listens beyond loopback); then stops the node (and the
transport's server) and returns the rehearsal report.  Transports:

- ``udp`` (the default): testbench's python-can interface ``udp`` (testbench/can/udp.py), a
  step's frames one datagram straight to each other process, received in the loop's own thread.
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
from typing import IO

from ..errors import BadInput, RunFailed
from ..scenario import LoadedScenario
from .busspec import LOOPBACK
from .forked import ForkedProcess, can_fork


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


TRANSPORTS = ("udp", "remote")


class UdpMesh:
    """The ``udp`` bus between the plant side and n nodes: a loopback port each, every one sending
    to all the others (testbench/can/udp.py), as every node of a CAN bus hears every frame; no
    server process."""

    def __init__(self, nodes: int = 1, reads_every: list[int] | None = None) -> None:
        """reads_every: each node's steps (groups.reads_every): what goes to it waits for them."""
        self.ports = [free_port(socket.SOCK_DGRAM) for _ in range(nodes + 1)]
        self.every = [1] + (list(reads_every) if reads_every is not None else [1] * nodes)
        self.proc = None  # no process of its own

    def _spec(self, i: int) -> str:
        others = [k for k in range(len(self.ports)) if k != i]
        peers = "+".join(f"{LOOPBACK}:{self.ports[k]}" for k in others)
        every = "+".join(str(self.every[k]) for k in others)
        held = any(self.every[k] > 1 for k in others)
        return f"udp:{LOOPBACK}:{self.ports[i]},peers={peers}" + (f",every={every}" if held else "")

    @property
    def spec(self) -> str:  # the plant's side
        return self._spec(0)

    def node_spec(self, i: int = 0) -> str:
        return self._spec(i + 1)

    def __enter__(self) -> UdpMesh:
        return self

    def __exit__(self, *exc) -> None:
        pass


class RemoteServer:
    """A python-can-remote server on loopback, over python-can's virtual bus, as a child process."""

    def __init__(self, port: int | None = None) -> None:
        self.port = port or free_port()
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def spec(self) -> str:
        return f"remote:{LOOPBACK}:{self.port}"

    def node_spec(self, i: int = 0) -> str:  # (the server relays every frame to every client)
        return self.spec

    def __enter__(self) -> RemoteServer:
        self.proc = proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "can_remote",
                "--interface=virtual",
                "--channel=0",
                "--host",
                LOOPBACK,
                "--port",
                str(self.port),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                why = proc.stderr.read().decode().strip()[-300:] if proc.stderr is not None else ""
                raise RunFailed(f"python-can-remote server exited: {why}")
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


def node_command(
    loaded: LoadedScenario,
    bus: str,
    log: Path | None = None,
    realtime: bool = False,
    components: tuple[str, ...] = ("controller",),
    secoc_trip: int | None = None,
) -> list[str]:
    """The ``testbench node`` command line for components of the scenario (the shorthand's
    controller by default): the scenario itself and its overrides, so the node takes the FMUs,
    parameters and periods the scenario gives them, and the run's SecOC trip (the plant side's:
    trip.py)."""
    cmd = [
        sys.executable,
        "-m",
        "testbench",
        "node",
        str(Path(loaded.path).resolve()),
        "--component",
        "+".join(components),
        "--bus",
        bus,
    ]
    if loaded.shorthand:
        cmd += ["--period", repr(loaded.spec.dt)]
    for override in loaded.overrides:
        cmd += ["--set", override]
    if secoc_trip is not None:  # (after the overrides: the run's trip is the one taken)
        cmd += ["--set", f"can.secoc.trip={secoc_trip}"]
    if log is not None:
        cmd += ["--log", str(log)]
    if realtime:
        cmd.append("--realtime")
    return cmd


class NodeProcess:
    """A ``testbench node`` child process; started, it has opened the bus ("ready" on stderr).
    Its stderr is drained by a thread into ``last_lines`` (a full pipe would block the node).
    A command of this interpreter's testbench is forked from this process where that is safe
    (forked.py: the imports are not done again, 0.7 CPU-s a node), else started afresh; fork:
    False starts it afresh always."""

    def __init__(self, cmd: list[str], fork: bool = True) -> None:
        self.cmd = cmd
        self.fork = fork
        self.proc: subprocess.Popen[str] | ForkedProcess | None = None
        self.last_lines: deque[str] = deque(maxlen=20)
        self.stopping = False

    @property
    def forked(self) -> bool:
        return isinstance(self.proc, ForkedProcess)

    @property
    def running(self) -> subprocess.Popen[str] | ForkedProcess:
        """The process, launched (a RuntimeError before launch())."""
        if self.proc is None:
            raise RuntimeError(f"{self.cmd[:3]}: not launched")
        return self.proc

    @property
    def _stderr(self) -> IO[str]:
        stderr = self.running.stderr
        assert stderr is not None  # (launched with stderr=PIPE)
        return stderr

    def _drain(self) -> None:
        for line in self._stderr:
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

    def start(self, timeout: float = 30.0) -> NodeProcess:
        return self.launch().wait_ready(timeout)

    def launch(self) -> NodeProcess:
        """Start the process (wait_ready waits for it: several nodes start side by side)."""
        if self.fork and self.cmd[:2] == [sys.executable, "-m"] and len(self.cmd) > 2 and can_fork():
            try:
                self.proc = ForkedProcess(self.cmd[2], self.cmd[3:])
                return self
            except OSError:  # (no fork to be had now: the process started afresh, as where fork is unsafe)
                pass
        self.proc = subprocess.Popen(
            self.cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        return self

    def wait_ready(self, timeout: float = 30.0) -> NodeProcess:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            line = self._stderr.readline()
            if "ready" in line:
                threading.Thread(target=self._drain, name="node-stderr", daemon=True).start()
                return self
            if line.strip():  # (its error line is read here: kept for the message)
                self.last_lines.append(line.rstrip())
            if not line and self.running.poll() is not None:
                raise RunFailed(
                    f"testbench node exited with {self.running.returncode} before it was ready: "
                    f"{' | '.join(self.last_lines)[-400:]}"
                )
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


def default_loop_cpu() -> int | None:
    """With --realtime and no --cpu, the CPU the plant loop is pinned to: the last one this process
    may run on, the nodes kept off it (_keep_off); None on a single CPU.  Under SCHED_FIFO a node
    at the loop's priority that runs on the loop's CPU when its deadline comes holds that CPU
    until it blocks: measured on 2 vCPUs, the PUMA drives rehearsal missed 776-1,109 deadlines of
    10,000 unpinned and 182-413 with the loop on a CPU of its own."""
    try:
        cpus = sorted(os.sched_getaffinity(0))
    except (OSError, AttributeError):
        return None
    return cpus[-1] if len(cpus) > 1 else None


def _keep_off(cpu: int | None, realtime: bool, nodes: list[int], servers: list[int]) -> None:
    """The nodes and the transport server off the plant loop's CPU (with --cpu), and with
    --realtime the server at a real-time priority below the loop's, where permitted (the nodes
    set their own): they must not compete with it."""
    if cpu is not None:
        others = set(os.sched_getaffinity(0)) - {cpu}
        for pid in nodes + servers:
            if others:
                try:
                    os.sched_setaffinity(pid, others)
                except OSError:
                    pass
    if realtime:
        for pid in servers:
            try:
                os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(5))
            except (OSError, AttributeError):
                pass


class NodeWatch:
    """Observer: every WATCH_S of simulated time, whether the node processes still run.  A node
    that died (crashed FMU, killed) ends the run as failed, with a ``node_died`` event that says
    which, how (signal or exit code) and its last lines; without it the plant's watchdog would
    only have made safe torque off and the run could still look fine."""

    WATCH_S = 0.05

    def __init__(
        self, nodes: NodeProcess | list[NodeProcess], names: list[str] | None = None, end_ns: int | None = None
    ) -> None:
        self.nodes = nodes if isinstance(nodes, list) else [nodes]
        self.names = names or ["controller"] * len(self.nodes)
        self.end_ns = end_ns  # a system's node ends by itself (exit 0) after the scenario's last step

    def start(self, master) -> None:
        self.master = master
        self.every = max(1, round(self.WATCH_S * 1e9 / master.h_ns))

    def next_step(self, k: int) -> int:
        """The first master step from k on after which it looks (every ``every``-th)."""
        return k + (-(k + 1)) % self.every

    def sample(self, t_ns: int) -> None:
        if ((t_ns - self.master.t0_ns) // self.master.h_ns) % self.every:
            return
        for node, name in zip(self.nodes, self.names, strict=True):
            how = node.died()
            if how is None:
                continue
            if how == "exited with code 0" and self.end_ns is not None and t_ns >= self.end_ns - 2 * self.master.h_ns:
                continue  # its last step done: it ended as it should
            time.sleep(0.05)  # its last words through the stderr thread
            last = list(node.last_lines)[-3:]
            self.master.emit("node_died", {"node": name, "how": how, "last_lines": last})
            reason = f"the {name} node {how} at t={t_ns * 1e-9:.6g} s"
            if last:
                reason += "; its last lines: " + " | ".join(s.strip()[:200] for s in last)
            self.master.request_stop(reason)
            node.stopping = True  # said once
            return

    def startup_check(self) -> None:
        """Before the first step: a node that died starting ends the run now, saying how."""
        for node, name in zip(self.nodes, self.names, strict=True):
            how = node.died()
            if how is not None:
                time.sleep(0.05)
                last = " | ".join(s.strip()[:200] for s in list(node.last_lines)[-3:])
                node.stopping = True
                raise RunFailed(
                    f"the {name} node {how} before the run started" + (f"; its last lines: {last}" if last else "")
                )

    def event(self, t_ns: int, kind: str, detail: dict) -> None:
        pass

    def finish(self, status) -> None:
        pass


def rehearse(
    loaded: LoadedScenario,
    duration_s: float | None,
    log: Path,
    node_log: Path | None = None,
    realtime: bool = False,
    cpu: int | None = None,
    live=None,
    transport: str = "udp",
    remote: list[str] | None = None,
    startup_s: float = 15.0,
):
    """remote: the --remote items (remote_groups: node processes and their components; default the
    scenario's); realtime: SCHED_FIFO for the hil loop and the nodes, where permitted; cpu: pin the
    hil loop (with realtime, default: default_loop_cpu()), the nodes off it; transport: ``udp``
    (a step's frames a datagram, straight to every other process) or ``remote``
    (python-can-remote: a WebSocket server process relaying every frame); startup_s: run_hil's
    wait for the nodes' first valid frames once their processes are ready."""
    from .groups import reads_every, remote_groups
    from .hil import plant_can_config, run_hil

    if loaded.spec.bus == "none":
        raise BadInput(f"{loaded.path}: bus: none: a rehearsal needs the CAN bus (remove bus: none)")
    if transport not in TRANSPORTS:
        raise BadInput(f"--transport {transport}: expected one of {', '.join(TRANSPORTS)}")
    groups = remote_groups(loaded, remote)
    if realtime and cpu is None:
        cpu = default_loop_cpu()
    # the plant side's CAN settings, made once before any node process starts: its SecOC trip
    # handed to the nodes, the settings to the hil run
    can = plant_can_config(loaded)
    trip = can.secoc.trip if can.secoc is not None else None
    names = ["controller" if g == ("controller",) else "+".join(g) for g in groups]
    mesh = UdpMesh(len(groups), [reads_every(loaded, g) for g in groups]) if transport == "udp" else None
    with mesh or RemoteServer() as server:
        nodes = []
        try:
            for i, g in enumerate(groups):
                own_log = (
                    None
                    if node_log is None
                    else node_log
                    if len(groups) == 1
                    else node_log.with_name(f"{node_log.stem}-{names[i].replace('+', '-')}{node_log.suffix}")
                )
                cmd = node_command(loaded, server.node_spec(i), own_log, realtime, g, trip)
                nodes.append(NodeProcess(cmd).launch())
            for node in nodes:
                node.wait_ready()
            server_pids = [server.proc.pid] if server.proc is not None else []
            _keep_off(cpu, realtime, [n.running.pid for n in nodes], server_pids)
            result = run_hil(
                loaded,
                server.spec,
                duration_s,
                log,
                cpu=cpu,
                priority=realtime,
                observers=[NodeWatch(nodes, names, None if loaded.shorthand else loaded.n_steps * loaded.dt_ns)],
                live=live,
                remote=tuple(n for g in groups for n in g),
                can=can,
                startup_s=startup_s,
            )
            if not loaded.shorthand and result.status.status == "ok" and result.status.steps == loaded.n_steps:
                for node in nodes:  # a system's nodes end with the scenario's last step: let them
                    try:
                        node.running.wait(5)
                    except subprocess.TimeoutExpired:
                        pass
        finally:
            codes = [node.stop() for node in nodes]
    result.node_exit = next((c for c in codes if c), codes[0] if codes else None)
    result.nodes = dict(zip(names, codes, strict=True))
    result.nodes_started = "forked" if nodes and all(n.forked for n in nodes) else "spawned"
    return result
