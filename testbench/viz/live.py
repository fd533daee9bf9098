"""The live view: a run served over the Foxglove WebSocket protocol while it runs.

``LiveServer(host, port)`` starts the Foxglove SDK's server (``foxglove.start_server``, its own
``foxglove.Context``, bound to 127.0.0.1 unless told otherwise); ``tee(writer)`` wraps the run's
MCAP writer so that every schema, channel and message the log gets is also advertised and sent
on the server: the same topics, the same bytes, ``log_time`` the simulated time in ns.  A channel
nobody subscribed to costs one ``has_sinks()`` call a batch.  The per-step topics reach the server
in the logger's batches (50 steps: 0.1 s at 2 ms), which a viewer does not notice.

``WallClockPacer(factor)``: a manipulator holding a lockstep run to ``factor`` times real time, so
that a live view can be watched (a lockstep run otherwise goes as fast as it can).
"""

from __future__ import annotations

import logging
import re
import threading
import time
from typing import Any

from ..errors import BadInput
from ..hil.busspec import LOOPBACK

DEFAULT_PORT = 8765


def parse_address(text: str | None) -> tuple[str, int]:
    """'HOST:PORT', ':PORT', 'PORT' or None (127.0.0.1:8765) -> (host, port); BadInput otherwise."""
    if text is None or text == "":
        return LOOPBACK, DEFAULT_PORT
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = "", text
    try:
        number = int(port)
    except ValueError:
        raise BadInput(f"--live {text}: expected HOST:PORT or PORT, e.g. 127.0.0.1:8765") from None
    if not 0 <= number <= 65535:
        raise BadInput(f"--live {text}: port must be 0..65535 (0: any free port)")
    return host or LOOPBACK, number


class _Tee:
    """An MCAP writer's interface: each call goes to the writer, and the records to the server."""

    def __init__(self, writer, server: LiveServer) -> None:
        self.writer, self.server = writer, server
        self.schemas: dict[int, tuple[str, str, bytes]] = {}
        self.channels: dict = {}

    def start(self, profile: str = "", library: str = "") -> None:
        self.writer.start(profile=profile, library=library)

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = self.writer.register_schema(name=name, encoding=encoding, data=data)
        self.schemas[sid] = (name, encoding, data)
        return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict | None = None) -> int:
        import foxglove

        cid = self.writer.register_channel(
            topic=topic, message_encoding=message_encoding, schema_id=schema_id, metadata=metadata
        )
        name, encoding, data = self.schemas[schema_id]
        self.channels[cid] = foxglove.Channel(
            topic,
            schema=foxglove.Schema(name=name, encoding=encoding, data=data),
            message_encoding=message_encoding,
            context=self.server.context,
            metadata=metadata,
        )
        return cid

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        self.writer.add_message(channel_id, log_time, data, publish_time, sequence)
        ch = self.channels[channel_id]
        if ch.has_sinks():
            ch.log(bytes(data), log_time=log_time)

    def add_messages(self, channel_id: int, messages: list) -> None:
        self.writer.add_messages(channel_id, messages)
        ch = self.channels[channel_id]
        if ch.has_sinks():
            log = ch.log
            for log_time, data in messages:
                log(data, log_time=log_time)

    def add_metadata(self, name: str, data: dict) -> None:
        self.writer.add_metadata(name, data)

    def tick(self, behind_only: bool = False) -> None:
        self.writer.tick(behind_only)

    def flush(self) -> None:
        self.writer.flush()

    def finish(self, signer=None) -> None:
        self.writer.finish(signer)


class _ViewerGone(logging.Filter):
    """The SDK logs a viewer that went away without closing (a Foxglove tab killed, a dropped
    network) as an ERROR: not the run's error.  It is logged once a client, at DEBUG."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: set[str] = set()

    def filter(self, record: logging.LogRecord) -> bool:
        text = record.getMessage()
        if "Connection reset by peer" not in text and "Broken pipe" not in text:
            return True
        client = re.search(r"client (\S+?):? ", text)
        key = client.group(1) if client else text
        if key in self.seen:
            return False
        self.seen.add(key)
        record.levelno, record.levelname = logging.DEBUG, "DEBUG"
        return logging.getLogger(record.name).isEnabledFor(logging.DEBUG)


_VIEWER_GONE = _ViewerGone()


def _subscription_listener(event: threading.Event, last: list[float]) -> Any:
    """A server listener that sets event at the first subscription (what ``--wait`` waits for)
    and keeps the time of the latest in last[0]; made on use, so that importing this module does
    not load the SDK."""
    from foxglove.websocket import ServerListener

    class Subscribed(ServerListener):
        def on_subscribe(self, client, channel) -> None:
            last[0] = time.monotonic()
            event.set()

    return Subscribed()


# A viewer subscribes to its panels' topics together, but the server hears them one channel at a
# time: the run starts once none has come for SETTLE_S after the first (at most SETTLE_MAX_S),
# so that the t0 message of every topic subscribed reaches the viewer (it once lost /tf's and
# /joint_states', subscribed a moment after /plant/joint_state)
SETTLE_S = 0.25
SETTLE_MAX_S = 3.0


class LiveServer:
    """The Foxglove SDK's WebSocket server for one run (``port`` is the one bound: 0 picks one).
    wait: ``wait_for_viewer`` holds the run until a viewer has subscribed to one of its topics."""

    def __init__(
        self, host: str = LOOPBACK, port: int = DEFAULT_PORT, name: str = "testbench", wait: bool = False
    ) -> None:
        import foxglove

        poller = logging.getLogger("foxglove.websocket.connected_client.poller")  # (the SDK's, via pyo3-log)
        if _VIEWER_GONE not in poller.filters:
            poller.addFilter(_VIEWER_GONE)
        self.context = foxglove.Context()
        self.wait = wait
        self.gave_up: str | None = None  # why the wait for a viewer ended without one
        self._subscribed = threading.Event()
        self._last_subscription = [0.0]
        try:
            self.server = foxglove.start_server(
                name=name,
                host=host,
                port=port,
                context=self.context,
                server_listener=_subscription_listener(self._subscribed, self._last_subscription),
            )
        except Exception as e:  # the port is taken, the host is not ours  # noqa: BLE001
            raise BadInput(f"--live {host}:{port}: cannot serve there ({e})") from None
        self.host, self.port = host, self.server.port

    def tee(self, writer) -> _Tee:
        return _Tee(writer, self)

    def wait_for_viewer(self) -> None:
        """With wait: return once a viewer has subscribed to its topics (every channel is advertised
        by then: the log's start registered them; its subscriptions settled, SETTLE_S).  A signal
        ends the wait: ``gave_up`` says why, and the logger ends the run as interrupted at its
        first sample, its log finished."""
        if not self.wait:
            return
        try:
            while not self._subscribed.wait(0.1):  # (short waits: a signal handler runs between them)
                pass
            first = time.monotonic()
            while time.monotonic() - self._last_subscription[0] < SETTLE_S and time.monotonic() - first < SETTLE_MAX_S:
                time.sleep(0.02)  # (the rest of the viewer's subscriptions)
        except KeyboardInterrupt as e:
            self.gave_up = str(e) or "interrupted by the user"

    def stop(self) -> None:
        self.server.stop()

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


class WallClockPacer:
    """Manipulator: a step starts no earlier than (its sim time - t0) / factor after the first."""

    def __init__(self, factor: float) -> None:
        if not factor > 0:
            raise BadInput(f"--realtime-factor: expected a number > 0, got {factor}")
        self.factor = factor

    def attach(self, master) -> None:
        self.t0_ns = master.t0_ns
        self.wall0 = time.perf_counter()

    def before_step(self, t_ns: int, h_ns: int) -> None:
        due = self.wall0 + (t_ns - self.t0_ns) * 1e-9 / self.factor
        ahead = due - time.perf_counter()
        if ahead > 0:
            time.sleep(ahead)
