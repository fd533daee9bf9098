"""How a campaign stops: the first SIGINT, SIGTERM or SIGHUP stops dispatching and lets the
running runs finish; a second one cuts them short (each log finished and marked interrupted).
The executors wait on ``Stop`` beside their workers (a pipe the handler writes to), so a signal
wakes them at once."""

from __future__ import annotations

import contextlib
import os
import signal


class Stop:
    """``level``: 0 running, 1 no new runs, 2 cut the running ones; ``reason``: the first signal's."""

    def __init__(self) -> None:
        self.level = 0
        self.reason = ""
        self._r, self._w = os.pipe()
        os.set_blocking(self._r, False)
        os.set_blocking(self._w, False)

    def fileno(self) -> int:
        return self._r

    def request(self, reason: str) -> None:
        self.level += 1
        self.reason = self.reason or reason
        try:
            os.write(self._w, b"s")
        except OSError:  # (a full pipe: it is awake already)
            pass

    def drain(self) -> None:
        try:
            while os.read(self._r, 64):
                pass
        except OSError:
            pass

    def close(self) -> None:
        for fd in (self._r, self._w):
            try:
                os.close(fd)
            except OSError:
                pass

    @contextlib.contextmanager
    def on_signals(self):
        """SIGINT, SIGTERM and SIGHUP ask this campaign to stop (instead of ending the process)."""

        def handler(signum, frame):
            name = signal.Signals(signum).name
            self.request("interrupted by the user" if signum == signal.SIGINT else f"stopped by {name}")

        old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
        try:
            yield self
        finally:
            for s, h in old.items():
                signal.signal(s, h)
