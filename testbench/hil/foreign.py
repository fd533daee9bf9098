"""The datagrams a bus handle dropped because a stranger sent them, as the run's safety events.

The ``udp`` bus (testbench/can/udp.py) takes datagrams only from its peers and counts the rest by
source (``foreign``).  ``ForeignDatagrams`` is the observer that makes them visible: after each
step in which any arrived, one ``foreign_datagram`` event (a safety reaction: the verdict fails
unless ``expect: events: {foreign_datagram: {max: N}}`` budgets it, N counting the steps they
arrived in) with the datagrams of that step by source; ``counts()`` the totals for the report.
A handle of another interface has no such count: nothing is said.
"""

from __future__ import annotations


class ForeignDatagrams:
    samples = True

    def __init__(self, handle, network=None) -> None:
        self.handle = handle
        self.network = network  # (its shared bus's port, once open, counts what it drops into handle.foreign too)
        self._seen: dict[str, int] = {}

    def c_tap(self):
        """In a run of stretches: the port's count of dropped datagrams watched in C, handing the
        step to sample where it changed; None without a C port."""
        from ..speedups import speedups

        port = getattr(getattr(self.network, "shared", None), "port", None)
        if speedups is None or not isinstance(port, speedups.UdpPort):
            return None
        return speedups.StepTap("watch", port, "foreign_total")

    def use_tap(self, tap) -> None:
        pass

    def start(self, master) -> None:
        self.master = master
        self._seen = dict(getattr(self.handle, "foreign", {}))

    def sample(self, t_ns: int) -> None:
        if getattr(self.handle, "foreign_total", 0) == sum(self._seen.values()):
            return
        now = dict(self.handle.foreign)
        new = {k: n - self._seen.get(k, 0) for k, n in now.items() if n != self._seen.get(k, 0)}
        self._seen = now
        self.master.emit("foreign_datagram", {"datagrams": sum(new.values()), "from": new}, t_ns)

    def event(self, t_ns: int, kind: str, detail: dict) -> None:
        pass

    def finish(self, status) -> None:
        self.sample(self.master.t_ns)  # (what came during the last step)

    def counts(self) -> dict[str, int]:
        return dict(getattr(self.handle, "foreign", {}))


def said(foreign: dict[str, int]) -> str:
    """``foreign datagrams: N from ADDR, M from ADDR2`` (the report's line), or ""."""
    if not foreign:
        return ""
    by = sorted(foreign.items(), key=lambda kv: -kv[1])
    return "foreign datagrams: " + ", ".join(f"{n} from {a}" for a, n in by) + " (dropped)"
