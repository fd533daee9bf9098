"""The run's SecOC trip counter on a real bus (docs/CAN.md, Secured frames; decision 0043): who
takes it and how the processes of one run agree it.

In ``testbench run`` one process takes the trip from the key's state file.  On a real bus the
plant side (``hil``, ``rehearse``) and each ``testbench node`` are processes, perhaps machines, of
their own, each with a copy of the key and a state file beside it.  The rule:

- The plant side takes the run's trip from its state file ``KEY.trip``: the next one, or the one
  ``can.secoc.trip`` gives if it is above every trip recorded there; either way written back.
- A node takes the trip from its command line (``--set can.secoc.trip=T``; ``rehearse`` hands the
  plant side's to the nodes it starts) and only if it is above every trip that node ran before
  (its own record, ``KEY.trip.<components>``).  A node with no trip given is refused: it cannot
  tell the run's trip from any other, and taking one of its own would not match the plant side's.

So neither side ever runs a trip twice, whoever typed it: frames recorded in an earlier run carry
an earlier trip, which no later run of either side takes again, and they fail ``freshness`` (or,
from 2**trip_bits trips back, ``mac``).  A trip announced on the bus instead would be the
attacker's to replay (an earlier run's announcement, genuinely authenticated, would set the node
back to that run's trip) unless the node also kept a record and answered with a challenge: the
command line needs neither."""

from __future__ import annotations

import sys
from dataclasses import replace

from ..can.secoc import SecocConfig, claim_trip
from ..errors import BadInput


def plant_trip(secoc: SecocConfig, said: bool = True) -> SecocConfig:
    """can.secoc with the plant side's trip for this run taken (claim_trip on KEY.trip); said
    on stderr with the option that hands it to a separately started node."""
    trip = claim_trip(secoc.state_path, secoc.trip, " (the plant side)")
    if said:
        print(
            f"testbench: SecOC trip {trip} for this run (from {secoc.state_path.name}); "
            f"a node started by hand takes it with --set can.secoc.trip={trip}",
            file=sys.stderr,
            flush=True,
        )
    return replace(secoc, trip=trip)


def node_trip(secoc: SecocConfig, node: str) -> SecocConfig:
    """can.secoc with the node's trip: the one given (the plant side's), new to this node."""
    if secoc.trip is None:
        raise BadInput(
            "can.secoc.trip: a node on a real bus takes the run's trip from the plant side: give it the "
            "trip testbench hil prints (--set can.secoc.trip=T), or the same new trip to both"
        )
    claim_trip(secoc.node_state_path(node), secoc.trip, f" (node {node})")
    return secoc
