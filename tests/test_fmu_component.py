"""The FMU component's FMI 2 log: each instance's messages reach its own component, formatted
(printf-style arguments filled in by FMPy's C proxy), and a component freed by the collector
leaves no dangling logger behind: FMPy's proxy forwards to one global logger, which once pointed
at a freed component's callback and crashed the next FMU that logged."""

from __future__ import annotations

import gc
import weakref

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from testbench.components import total_size
from testbench.components.fmu import FMUComponent, FMUError

H = 1_000_000  # ns


def _failing(name, path) -> FMUComponent:
    """The hostile FMU in mode 7: its doStep logs an error with a formatted time and fails."""
    c = FMUComponent(name, path, {"mode": 7, "at": 0.0})
    c.bind(np.zeros(total_size(c.inputs)), np.zeros(total_size(c.outputs)))
    c.initialize(0)
    return c


def test_fmi2_messages_reach_their_own_component_and_survive_a_freed_one(hostile_fmus):
    a, b = _failing("a", hostile_fmus[2]), _failing("b", hostile_fmus[2])
    with pytest.raises(FMUError):
        a.step(0, H)
    said = [m for m in a.messages if "failing on purpose" in m]
    assert said == ["hostile: failing on purpose at t=0"]  # formatted, and a's own
    assert not any("failing on purpose" in m for m in b.messages)

    # b freed by the collector (it is in a cycle with its logger's owner), then more messages
    b.terminate()
    gone = weakref.ref(b)
    del b
    gc.collect()
    assert gone() is None
    before = len(a.messages)
    with pytest.raises(FMUError):
        a.step(H, H)  # (refused in the error state: said in a message, to a)
    assert len(a.messages) > before

    # an FMU on FMPy's own default callbacks logs through the same proxy, after a is gone too
    path = str(hostile_fmus[2])
    a.terminate()
    del a
    gc.collect()
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier)
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    with pytest.raises(FMICallException):
        fmu.setReal([vr["tau[1]"]], [5.0])  # an output: the glue logs why it refuses
    fmu.terminate()
    fmu.freeInstance()
