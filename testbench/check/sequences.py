"""The FMI calling sequences a co-simulation FMU must take, driven call by call through FMPy.

FMPy's validation reads an FMU's modelDescription.xml; the bench's master calls one sequence
(instantiate, initialize, step, terminate, free).  This checker calls the others the standard's
state machine allows, and the calls it does not, on a fresh instance each:

- ``lifecycle``: instantiate and free at once; then instantiate, (setup,) enter and exit
  initialization, step with changing inputs, every variable read in each state that allows it,
  terminate, free.
- ``reset``: reset in step mode and after terminate; the run after either is the fresh one.
- ``state`` (``canGetAndSetFMUstate``): a state taken mid-run and set back replays the same
  outputs; a state taken into an existing one is overwritten; (``canSerializeFMUstate``) the
  serialized state, deserialized, replays them too.
- ``instances``: two instances stepped in turn give what one alone gives (no shared globals).
- ``events`` (FMI 3, ``hasEventMode``): instantiated with event mode, initialization ends in
  event mode (a step refused there), discrete states updated, step mode; each step's event
  handled (output clocks read, discrete states updated); clocks refused in step mode; event mode
  refused to an instance made without it.
- ``refusals``: calls outside the state machine (step before initialization, leave
  initialization before entering it, set a fixed parameter after it, an unknown value
  reference, step after terminate, a wrong instantiation token) return Error, not OK and not
  Fatal, and the instance is still freed cleanly.

Outputs are compared for exact equality: the same binary in one process, so any difference is
state the FMU kept somewhere it should not.  Run under the sanitizers (checks/sanitize.py), a
call that reads or frees memory it should not ends the check with the sanitizer's report.

``python -m testbench.check.sequences FMU...``: one line a sequence; exit 0 when every FMU takes
every sequence, 1 otherwise, 2 for a file that is not an FMU.
"""

from __future__ import annotations

import argparse
import ctypes
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}
STEPS = 6  # steps in each sequence: enough for a state to matter, few enough to run in milliseconds


@dataclass
class Finding:
    """One sequence an FMU did not take as the standard says."""

    fmu: str
    sequence: str
    what: str

    def __str__(self) -> str:
        return f"{self.fmu}: {self.sequence}: {self.what}"


@dataclass
class Report:
    fmu: str
    passed: list[str] = field(default_factory=list)
    findings: list[Finding] = field(default_factory=list)


class _Refused(Exception):
    """A call returned a status worse than Warning where the sequence expects OK."""


# FMI 2 wants its logger as a C callback in the callbacks struct.  One callback for the process,
# never freed (FMPy keeps a pointer to the last one given), whose messages go to whichever check
# is running: there is one at a time.
_messages: list[str] = []
_fmi2_callbacks: Any = None


def _fmi2_cb() -> Any:
    global _fmi2_callbacks  # noqa: PLW0603 (one C callback struct for the process, made on first use)
    if _fmi2_callbacks is None:
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
            fmi2StepFinishedTYPE,
        )

        def log(env, instance, status, category, message):
            _messages.append((message or b"").decode(errors="replace"))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(log)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        cb.stepFinished = fmi2StepFinishedTYPE()
        cb.componentEnvironment = None
        _fmi2_callbacks = cb
    return _fmi2_callbacks


def _fmi3_log(env, status, category, message) -> None:
    _messages.append((message or b"").decode(errors="replace"))


# FMI 2 type -> getter, FMI 3 type -> getter (FMPy's names, as the C functions')
_GET2 = {"Real": "getReal", "Integer": "getInteger", "Enumeration": "getInteger", "Boolean": "getBoolean"}
_GET2_STR = {"String": "getString"}
_GET3 = {
    **{t: f"get{t}" for t in ("Float64", "Float32", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32")},
    **{t: f"get{t}" for t in ("Int64", "UInt64", "Boolean", "String", "Binary")},
    "Enumeration": "getInt64",
}
_SET_REAL = {2: "setReal", 3: "setFloat64"}
_REALS = {"Real", "Float64"}


class _Checker:
    """One FMU, unzipped once; every sequence makes its own instances."""

    def __init__(self, path: Path, unzip: Path):
        from fmpy import extract, read_model_description

        from ..components.fmu.archive import check_fmu_archive

        check_fmu_archive(path)  # (the bench's checks of an FMU from anywhere before FMPy reads it)
        self.path = path
        self.name = path.name
        self.md = read_model_description(str(path), validate=False)
        if self.md.coSimulation is None:
            raise ValueError(f"{path}: not a co-simulation FMU")
        self.version = 2 if self.md.fmiVersion.startswith("2") else 3
        self.unzip = extract(str(path), unzipdir=str(unzip))
        self.cs = self.md.coSimulation
        variables = self.md.modelVariables
        # (scalars: an array's start lists its elements, and its size may be a structural parameter's)
        self.inputs = [v for v in variables if v.causality == "input" and v.type in _REALS and not v.dimensions]
        self.fixed = [v for v in variables if v.causality == "parameter" and v.variability == "fixed"]
        getters = _GET2 | _GET2_STR if self.version == 2 else _GET3
        self.readable: dict[str, list[int]] = {}
        for v in variables:
            if v.type in getters and not getattr(v, "dimensions", None):
                self.readable.setdefault(getters[v.type], []).append(v.valueReference)
        de = self.md.defaultExperiment
        self.h = float(de.stepSize) if de is not None and de.stepSize else 1e-3
        self.max_vr = max((v.valueReference for v in variables), default=0)

    # -- instances ------------------------------------------------------------------------------
    def new(self, token: str | None = None, instance: str = "check") -> Any:
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave

        cls = FMU2Slave if self.version == 2 else FMU3Slave
        token = token if token is not None else self.md.guid if self.version == 2 else self.md.instantiationToken
        fmu = cls(guid=token, unzipDirectory=self.unzip, modelIdentifier=self.cs.modelIdentifier, instanceName=instance)
        if self.version == 2:
            fmu.instantiate(callbacks=_fmi2_cb())
        else:
            fmu.instantiate(logMessage=_fmi3_log)
        return fmu

    @contextmanager
    def instance(self, instance: str = "check") -> Iterator[Any]:
        fmu = self.new(instance=instance)
        try:
            yield fmu
        finally:
            fmu.freeInstance()

    def initialize(self, fmu: Any) -> None:
        if self.version == 2:
            fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()

    def set_inputs(self, fmu: Any, k: int) -> None:
        """Inputs that change with the step (so that a state kept wrongly shows)."""
        if self.inputs:
            values = [float(v.start or 0.0) + 0.01 * (k + 1) * (i + 1) for i, v in enumerate(self.inputs)]
            getattr(fmu, _SET_REAL[self.version])([v.valueReference for v in self.inputs], values)

    def read_all(self, fmu: Any) -> tuple:
        out = []
        for getter, vrs in self.readable.items():
            out.append(tuple(getattr(fmu, getter)(vrs)))
        return tuple(out)

    def step(self, fmu: Any, k: int) -> tuple:
        self.set_inputs(fmu, k)
        fmu.doStep(currentCommunicationPoint=k * self.h, communicationStepSize=self.h)
        return self.read_all(fmu)

    def run(self, fmu: Any, start: int, n: int) -> list[tuple]:
        return [self.step(fmu, k) for k in range(start, start + n)]

    def refused(self, call: Callable[[], Any]) -> str | None:
        """None when the call returns Error (what a call outside the state machine must); else what it did."""
        from fmpy.fmi1 import FMICallException

        try:
            call()
        except FMICallException as e:
            return None if e.status == 3 else f"returned {STATUS.get(e.status, e.status)}, not Error"
        return "returned OK"

    # -- the sequences --------------------------------------------------------------------------
    def lifecycle(self) -> None:
        fmu = self.new()
        fmu.freeInstance()  # instantiated, never initialized
        with self.instance() as fmu:
            self.read_all(fmu)  # instantiated: every variable readable
            if self.version == 2:
                fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            self.read_all(fmu)
            fmu.exitInitializationMode()
            self.read_all(fmu)
            self.run(fmu, 0, STEPS)
            fmu.terminate()
            self.read_all(fmu)  # terminated: still readable

    def reset(self) -> None:
        with self.instance() as fresh:
            self.initialize(fresh)
            want = self.run(fresh, 0, STEPS)
            fresh.terminate()
        with self.instance() as fmu:
            self.initialize(fmu)
            self.run(fmu, 0, 2)
            fmu.reset()  # in step mode
            self.initialize(fmu)
            if self.run(fmu, 0, STEPS) != want:
                raise AssertionError("after fmiReset in step mode, the run differs from a fresh instance's")
            fmu.terminate()
            fmu.reset()  # after terminate
            self.initialize(fmu)
            if self.run(fmu, 0, STEPS) != want:
                raise AssertionError("after fmiReset from terminated, the run differs from a fresh instance's")
            fmu.terminate()

    def state(self) -> None:
        get = "getFMUstate" if self.version == 2 else "getFMUState"
        set_ = "setFMUstate" if self.version == 2 else "setFMUState"
        free = "freeFMUstate" if self.version == 2 else "freeFMUState"
        with self.instance() as fmu:
            self.initialize(fmu)
            self.run(fmu, 0, 2)
            saved = getattr(fmu, get)()
            want = self.run(fmu, 2, STEPS)
            getattr(fmu, set_)(saved)
            if self.run(fmu, 2, STEPS) != want:
                raise AssertionError("a state set back does not replay the outputs that followed it")
            # a state given to fmiGetFMUstate is overwritten, in place or by a new one (FMPy's
            # wrapper always passes NULL: the C function is called here)
            other = getattr(fmu, get)()
            getattr(fmu, set_)(saved)
            into = ctypes.c_void_p(other.value)
            getattr(fmu, f"fmi{self.version}{get[0].upper()}{get[1:]}")(fmu.component, ctypes.byref(into))
            other = into
            self.run(fmu, 2, 1)
            getattr(fmu, set_)(other)
            if self.run(fmu, 2, STEPS) != want:
                raise AssertionError("a state taken into an existing one does not replay the outputs")
            if self.cs.canSerializeFMUstate:
                blob = fmu.serializeFMUstate(saved) if self.version == 2 else fmu.serializeFMUState(saved)
                restored = fmu.deSerializeFMUstate(blob) if self.version == 2 else fmu.deserializeFMUState(bytes(blob))
                # (the instance is STEPS steps past it now: the deserialized state brings it back)
                getattr(fmu, set_)(restored)
                if self.run(fmu, 2, STEPS) != want:
                    raise AssertionError("a serialized state, deserialized and set, does not replay the outputs")
                getattr(fmu, free)(restored)
            for s in (saved, other):
                getattr(fmu, free)(s)
            fmu.terminate()

    def instances(self) -> None:
        with self.instance() as alone:
            self.initialize(alone)
            want = self.run(alone, 0, STEPS)
            alone.terminate()
        with self.instance("a") as a, self.instance("b") as b:
            self.initialize(a)
            self.initialize(b)
            got_a, got_b = [], []
            for k in range(STEPS):
                got_a.append(self.step(a, k))
                got_b.append(self.step(b, k))
            if got_a != want or got_b != want:
                raise AssertionError("two instances stepped in turn differ from one alone: state shared between them")
            a.terminate()
            b.terminate()

    def refusals(self) -> list[str]:
        """What each forbidden call did, for the calls that were not refused with Error."""
        from fmpy.fmi1 import FMICallException

        bad = []

        def expect(label: str, call: Callable[[], Any]) -> None:
            what = self.refused(call)
            if what:
                bad.append(f"{label}: {what}")

        with self.instance() as fmu:
            expect("fmiDoStep before initialization", lambda: fmu.doStep(0.0, self.h))
            expect("fmiExitInitializationMode before entering it", fmu.exitInitializationMode)
        with self.instance() as fmu:
            self.initialize(fmu)
            expect("fmiEnterInitializationMode in step mode", fmu.enterInitializationMode)
            if self.fixed:
                v = self.fixed[0]
                if v.type in _REALS:
                    expect(
                        f"setting fixed parameter {v.name} after initialization",
                        lambda: getattr(fmu, _SET_REAL[self.version])([v.valueReference], [1.0]),
                    )
            getter = "getReal" if self.version == 2 else "getFloat64"
            expect("reading an unknown value reference", lambda: getattr(fmu, getter)([self.max_vr + 1000]))
            self.run(fmu, 0, 1)  # the instance still steps after the refusals
            fmu.terminate()
            expect("fmiDoStep after terminate", lambda: fmu.doStep(self.h, self.h))
        try:
            wrong = self.new(token="{not-the-token-of-this-fmu}")
        except (FMICallException, Exception) as e:  # noqa: BLE001 (FMPy raises a plain Exception for a NULL instance)
            del e
        else:
            wrong.freeInstance()
            bad.append("instantiation with a wrong token: an instance was made")
        return bad

    def events(self) -> list[str]:
        """An FMI 3 FMU with event mode: instantiated with it, initialization ends in event mode
        (step refused there), discrete states updated, step mode; each step's event handled in
        event mode (output clocks read, discrete states updated); clocks refused outside event
        mode; event mode refused to an instance made without it.  What went otherwise."""
        from fmpy.fmi3 import FMU3Slave

        bad = []

        def expect(label: str, call: Callable[[], Any]) -> None:
            what = self.refused(call)
            del _messages[:]  # (its message is not the next failure's)
            if what:
                bad.append(f"{label}: {what}")

        clocks = [v for v in self.md.modelVariables if v.type == "Clock"]
        outputs = [v.valueReference for v in clocks if v.causality == "output"]
        inputs = [v.valueReference for v in clocks if v.causality == "input"]
        fmu = FMU3Slave(
            guid=self.md.instantiationToken,
            unzipDirectory=self.unzip,
            modelIdentifier=self.cs.modelIdentifier,
            instanceName="events",
        )
        fmu.instantiate(logMessage=_fmi3_log, eventModeUsed=True, earlyReturnAllowed=True)
        try:
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()  # (in event mode now)
            expect("fmi3DoStep in event mode", lambda: fmu.doStep(0.0, self.h))
            if outputs:
                fmu.getClock(outputs)
            fmu.updateDiscreteStates()
            fmu.enterStepMode()
            t, events = 0.0, 0
            for _ in range(STEPS * 10):
                event, terminate, early, last = fmu.doStep(currentCommunicationPoint=t, communicationStepSize=self.h)
                t = last if early else t + self.h
                if terminate:
                    break
                if event:
                    events += 1
                    fmu.enterEventMode()
                    if outputs:
                        fmu.getClock(outputs)
                    fmu.updateDiscreteStates()
                    fmu.enterStepMode()
            if outputs:
                expect("fmi3GetClock in step mode", lambda: fmu.getClock(outputs))
            if inputs:
                expect("fmi3SetClock in step mode", lambda: fmu.setClock(inputs[:1], [True]))
            fmu.terminate()
        finally:
            fmu.freeInstance()
        with self.instance() as plain:  # (instantiated without event mode)
            self.initialize(plain)
            expect("fmi3EnterEventMode in an instance made without event mode", plain.enterEventMode)
            plain.terminate()
        return bad

    def check(self) -> Report:
        from fmpy.fmi1 import FMICallException

        report = Report(self.name)
        sequences = ["lifecycle", "reset", "instances"]
        if self.cs.canGetAndSetFMUstate:
            sequences.append("state")
        for name in sequences:
            del _messages[:]
            try:
                getattr(self, name)()
            except FMICallException as e:
                last = f" ({_messages[-1]})" if _messages else ""
                report.findings.append(Finding(self.name, name, f"{e}{last}"))
            except AssertionError as e:
                report.findings.append(Finding(self.name, name, str(e)))
            else:
                report.passed.append(name)
        del _messages[:]
        bad = self.refusals()
        if bad:
            report.findings += [Finding(self.name, "refusals", b) for b in bad]
        else:
            report.passed.append("refusals")
        if self.version == 3 and getattr(self.cs, "hasEventMode", False):
            del _messages[:]
            try:
                bad = self.events()
            except FMICallException as e:
                last = f" ({_messages[-1]})" if _messages else ""
                bad = [f"{e}{last}"]
            if bad:
                report.findings += [Finding(self.name, "events", b) for b in bad]
            else:
                report.passed.append("events")
        return report


def check(path: str | Path) -> Report:
    """Every sequence on one FMU (unzipped into a temporary folder, removed after)."""
    path = Path(path)
    unzip = Path(tempfile.mkdtemp(prefix="fmi-sequences-"))
    try:
        return _Checker(path, unzip).check()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m testbench.check.sequences",
        description="Drive each FMU through the FMI calling sequences the standard allows and the calls it forbids.",
    )
    parser.add_argument("fmus", nargs="+", type=Path, metavar="FMU")
    args = parser.parse_args(argv)
    failed = False
    for p in args.fmus:
        try:
            report = check(p)
        except (OSError, ValueError, KeyError) as e:
            print(f"{p}: not a co-simulation FMU this checker can read: {e}", file=sys.stderr)
            return 2
        except Exception as e:  # noqa: BLE001 (FMPy reads a broken archive with plain exceptions)
            print(f"{p}: cannot read it as an FMU: {e}", file=sys.stderr)
            return 2
        for name in report.passed:
            print(f"{report.fmu}: {name}: ok")
        for f in report.findings:
            print(f"FAIL {f}")
        failed |= bool(report.findings)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
