"""The FMU component: any FMI 2.0 or 3.0 co-simulation FMU, loaded and stepped through FMPy.

FMPy does the lifecycle (extract, load, instantiate, initialize, terminate).  The hot path calls
the FMI C functions directly (fresh ctypes function pointers without argtype conversion) on
value-reference arrays resolved once and on the master's own buffers, so a step costs three
foreign calls and no allocation.  An FMI status worse than warning becomes ``FMUError`` naming
the instance and the call, in one place (``_check``).

Ports: inputs and outputs of every numeric type (FMI 2 Real, Integer, Boolean, Enumeration;
FMI 3 Float32/64, Int8 .. UInt64, Boolean, Enumeration), grouped by name: ``q[1] .. q[n]`` form
the port ``q`` of size n; a plain ``x`` is a port of size 1; an FMI 3 array variable is one port
of the product of its dimensions, fixed or set by structural parameters (given in ``params``,
set in configuration mode).  The master carries every port as float64: Float64 ports come first
(the three hot-path calls take them, in C), the others after them, grouped by type, each type
converted and set or got with one typed FMI call a step (an integer input is rounded to the
nearest integer and must fit its type; a Boolean is true where non-zero).  String and Binary
variables are parameters only, but for clocked Binary inputs and outputs: an FMI 3 FMU with clocks
(``hasEventMode``) is stepped with event mode (events.py), its clocked Binary variables exchanged at
their clocks' ticks with the clocks' host (an FMI-LS-BUS node: testbench/can/lsbus_node.py).
"""

from __future__ import annotations

import itertools
import shutil
import weakref
from collections import deque
from collections.abc import Callable
from ctypes import byref, c_void_p
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import BadInput, RunFailed
from .. import Component, Port
from .archive import extract, model_identifier, read_model_description, sha256_of
from .events import EventMode, declared_reads, read_clocks
from .params import resolve_params
from .ports import ELEMENT, VariableGroup, group_variables, port_layout, start_value, structural_max, type_of
from .stepper import FmiHotPath

# FMI 2 log messages.  FMPy's C proxy (fmpy.logging.addLoggerProxy), which formats the printf-style
# messages the standard allows, forwards every FMI 2 instance's messages to one global logger:
# the last one given to it.  A logger per component would be taken by every other FMU while its
# component lives, and left dangling (a crash at the next message) once the collector frees it.
# So there is one logger for the process, never freed, and the componentEnvironment pointer each
# instance is given says whose message it is (a key of _FMI2_LOGGERS: a weak reference to that
# component's _log); a message of anyone else (FMPy's own default callbacks) goes to FMPy's printer.
_FMI2_KEYS = itertools.count(1)
_FMI2_LOGGERS: dict[int, weakref.WeakMethod] = {}
_fmi2_thunk = None


def _fmi2_logger(logger_type):
    """The process's one FMI 2 logger callback (see _FMI2_LOGGERS)."""
    global _fmi2_thunk  # noqa: PLW0603 (one ctypes callback for the process, made on first use)
    if _fmi2_thunk is None:

        def dispatch(env, instance, status, category, message):
            ref = _FMI2_LOGGERS.get(env or 0)
            log = ref() if ref is not None else None
            if log is None:
                from fmpy.fmi2 import printLogMessage

                printLogMessage(env, instance, status, category, message)
                return
            log(status, (category or b"").decode(errors="replace"), (message or b"").decode(errors="replace"))

        _fmi2_thunk = logger_type(dispatch)
    return _fmi2_thunk


class FMUError(RunFailed):
    """An FMI call returned a status worse than warning (exit 1)."""

    def __init__(self, instance: str, call: str, status: int, messages: list[str]):
        self.instance, self.call, self.status, self.messages = instance, call, status, messages
        names = {2: "discard", 3: "error", 4: "fatal", 5: "pending"}
        text = f"FMU {instance}: {call} returned {names.get(status, status)}"
        if messages:
            text += f" ({messages[-1]})"
        super().__init__(text)


class FMUComponent(FmiHotPath, Component):
    """A co-simulation FMU as a component; ``params`` maps parameter names to values.  The other
    interfaces are subclasses (exchange.py, scheduled.py) that share its ports, parameters and
    lifecycle and step otherwise."""

    INTERFACE = "co-simulation"  # archive.INTERFACES

    def __init__(
        self, name: str, path: str | Path, params: dict | None = None, logging_on: bool = False, md=None
    ) -> None:
        """md: the FMU's model description as read for this interface, when the caller has it
        (the builder reads each FMU file's once: open_fmu), else read here."""
        super().__init__(name)
        self.path = Path(path)
        self.md = md if md is not None else read_model_description(self.path, self.INTERFACE)
        self.fmi_version = 2 if self.md.fmiVersion == "2.0" else 3
        self.sha256 = sha256_of(self.path)
        self.logging_on = logging_on
        self.messages: deque[str] = deque(maxlen=50)
        self.on_message: Callable[[int, str, str], None] | None = None  # set by the runner
        clocks = [v.name for v in self.md.modelVariables if v.type == "Clock"]
        self.events: EventMode | None = None
        # an FMI-LS-BUS FMU's terminals on the bench's buses, terminal name -> (BusTerminal, bus
        # name): set by the builder from the scenario's can: (testbench/can/lsbus_node.py)
        self.bus_terminals: dict[str, tuple[Any, str]] = {}
        if clocks and self.INTERFACE == "co-simulation":  # (scheduled.py handles its own)
            if self.fmi_version != 3 or not self.md.coSimulation.hasEventMode:
                raise BadInput(
                    f"{self.path}: Clock variables ({', '.join(clocks[:3])}) in a co-simulation FMU without "
                    "event mode (hasEventMode): its clocks could never tick"
                )
            self.events = EventMode(self, read_clocks(self.path, self.md))
        # the DBC frames it says it reads (a controller's ECU variant), None if it does not say
        self.bus_reads = declared_reads(self.path) if self.events is not None else None
        self._param_values: list[tuple[Any, ...]] = []
        self._layout({})
        self.set_params(params or {})
        self._fmu = None
        self._unzip: str | None = None
        self._owns_unzip = True
        self._instantiated = False

    def _layout(self, structural: dict[int, int]) -> None:
        """Ports and parameters from the model description; structural: vr -> the value of a
        structural parameter the scenario sets (the others keep their start values)."""
        if getattr(self, "_maxima", None) is None:
            self._maxima = structural_max(self.md, self.path)
        groups = group_variables(self.md, self.path, self.fmi_version, structural, self._maxima)
        self._inputs, self._outputs, self._params = port_layout(groups)
        self.inputs = tuple(Port(g.name, g.size, g.unit, g.type) for g in self._inputs)
        self.outputs = tuple(Port(g.name, g.size, g.unit, g.type) for g in self._outputs)
        self.other_ports = {
            ELEMENT.sub(r"\g<base>", v.name): f"{type_of(v, self.fmi_version)} {v.causality}"
            for v in self.md.modelVariables
            if v.causality in ("input", "output") and type_of(v, self.fmi_version) in ("String", "Binary")
        }

    def set_params(self, params: dict) -> None:
        """Parameter values to set before initialization (BadInput for unknown names, sizes or
        types).  Structural parameters (FMI 3) may change the sizes of array ports: the ports are
        laid out again from their values."""
        self._layout({})
        first = resolve_params(
            self.path,
            self._params,
            {k: v for k, v in params.items() if k in self._params and self._params[k].structural},
        )
        structural = {vr: v for vrs, values, _, g in first for vr, v in zip(vrs, values, strict=True)}
        if structural:
            self._layout(structural)  # the array ports and parameters sized by them
        inputs = {g.name: g for g in self._inputs}
        starts = {k: v for k, v in params.items() if k in inputs and k not in self._params}
        self._param_values = resolve_params(
            self.path, self._params, {k: v for k, v in params.items() if k not in starts}
        )
        # an input's start value: what the master's buffer holds until the input is wired (an SSP
        # binding's or a system connector's value, SSP's "start values of other variables")
        self._input_starts = {key: values for _, values, key, _ in resolve_params(self.path, inputs, starts)}
        self.params = dict(params)

    def parameter_names(self) -> list[str]:
        """The names params: takes: the FMU's parameters, and its inputs (their start values)."""
        return sorted({*self._params, *(g.name for g in self._inputs)})

    def parameter_unit(self, name: str) -> str:
        """A parameter's unit as its model description gives it ("" if none; KeyError if no such one)."""
        return self._params[name].unit

    def _log(self, status: int, category: str, message: str) -> None:
        self.messages.append(message)
        if self.on_message is not None:
            self.on_message(status, category, message)

    def _check(self, call: str, status: int) -> None:
        if status > 1:
            raise FMUError(self.name, call, status, list(self.messages))

    def _lifecycle(self, call: str, fn, *args):
        from fmpy.fmi1 import FMICallException

        try:
            return fn(*args)
        except FMICallException as e:
            raise FMUError(self.name, call, e.status, list(self.messages)) from None

    def load(self, unzip_dir: str | None = None) -> None:
        """Extract the archive (checked, testbench/components/fmu/archive.py) and load its binary; BadInput if
        either fails, with nothing left behind.  Runs call it before the log is opened; initialize
        calls it if nobody did.  unzip_dir: an extraction someone else made and removes (the
        parent of an isolated FMU's process)."""
        if self._fmu is not None:
            return
        self._owns_unzip = unzip_dir is None
        self._unzip = extract(self.path) if unzip_dir is None else unzip_dir
        cls = self._fmpy_class()
        token = self.md.guid
        try:
            self._fmu = cls(
                guid=token,
                unzipDirectory=self._unzip,
                modelIdentifier=model_identifier(self.md, self.INTERFACE),
                instanceName=self.name,
            )
        except Exception as e:  # not a shared library, missing symbols, another architecture, ...  # noqa: BLE001
            if self._owns_unzip:
                shutil.rmtree(self._unzip, ignore_errors=True)
            self._unzip = None
            raise BadInput(f"{self.path}: cannot load the FMU's binary: {e}") from None

    def _fmpy_class(self):
        """FMPy's class of this interface and FMI version."""
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave

        return FMU2Slave if self.fmi_version == 2 else FMU3Slave

    def _fmi3_instantiate_args(self) -> dict:
        """FMPy's instantiate arguments of this interface beyond logging (FMI 3)."""
        events = self.events is not None  # event mode and early return: the FMU's events at their times
        return {"eventModeUsed": events, "earlyReturnAllowed": events}

    def _instantiate(self) -> None:
        fmu = self._fmu
        if self.fmi_version == 2:
            from fmpy import calloc, free
            from fmpy.fmi2 import (
                fmi2CallbackAllocateMemoryTYPE,
                fmi2CallbackFreeMemoryTYPE,
                fmi2CallbackFunctions,
                fmi2CallbackLoggerTYPE,
                fmi2StepFinishedTYPE,
            )

            cb = fmi2CallbackFunctions()
            cb.logger = _fmi2_logger(fmi2CallbackLoggerTYPE)
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            cb.stepFinished = fmi2StepFinishedTYPE()
            self._log_key = next(_FMI2_KEYS)
            _FMI2_LOGGERS[self._log_key] = weakref.WeakMethod(self._log)
            cb.componentEnvironment = c_void_p(self._log_key)  # whose messages they are
            try:  # FMPy's C proxy formats the printf-style messages of third-party FMUs
                from fmpy.logging import addLoggerProxy

                addLoggerProxy(byref(cb))
            except Exception:  # noqa: BLE001 (FMPy's logger proxy is a convenience: without it the messages still come by the callback)
                pass
            self._callbacks = cb
            try:
                fmu.instantiate(callbacks=cb, loggingOn=self.logging_on)
            except Exception as e:  # noqa: BLE001 (FMPy raises its own and ctypes errors; the FMU messages say why)
                raise FMUError(self.name, "fmi2Instantiate", 3, list(self.messages) or [str(e)]) from None
        else:

            def log_message(env, status, category, message):
                self._log(status, (category or b"").decode(errors="replace"), (message or b"").decode(errors="replace"))

            call = "fmi3Instantiate" + self.INTERFACE.title().replace("-", "")
            try:
                fmu.instantiate(loggingOn=self.logging_on, logMessage=log_message, **self._fmi3_instantiate_args())
            except Exception as e:  # noqa: BLE001 (FMPy raises its own and ctypes errors; the FMU messages say why)
                raise FMUError(self.name, call, 3, list(self.messages) or [str(e)]) from None
        self._instantiated = True

    def bind(self, inputs: np.ndarray, outputs: np.ndarray) -> None:
        if not (inputs.flags.c_contiguous and outputs.flags.c_contiguous):
            raise ValueError("FMU buffers must be contiguous")
        super().bind(inputs, outputs)
        # Start values, so that unwired inputs keep what the FMU declares (scalars; arrays start at 0).
        starts = {v.valueReference: v.start for v in self.md.modelVariables}
        offset = 0
        for g in self._inputs:
            # (an array's start lists its elements; one sized for another structural value is skipped)
            values: list[Any] | None = None
            if all(starts.get(vr) is not None for vr in g.vrs):
                values = []
                for vr in g.vrs:
                    values += str(starts[vr]).split() if g.type != "String" else [starts[vr]]
            if values is not None and len(values) == g.size:
                inputs[offset : offset + g.size] = [start_value(x, g) for x in values]
            if g.name in self._input_starts:  # (params: given, checked against its type)
                inputs[offset : offset + g.size] = [float(x) for x in self._input_starts[g.name]]
            offset += g.size

    def initialize(self, t0_ns: int) -> None:
        self.load()
        self._instantiate()
        fmu = self._fmu
        t0 = t0_ns * 1e-9
        self._prepare_hot_path()
        structural = [p for p in self._param_values if p[3].structural]
        if structural:  # FMI 3: array sizes are set in configuration mode, before initialization
            self._lifecycle("fmi3EnterConfigurationMode", fmu.enterConfigurationMode)
            for vrs, values, key, g in structural:
                self._lifecycle(f"set structural parameter {key}", self._setter(g), vrs, values)
            self._lifecycle("fmi3ExitConfigurationMode", fmu.exitConfigurationMode)
        if self.fmi_version == 2:
            self._lifecycle("fmi2SetupExperiment", fmu.setupExperiment, self._tolerance(), t0)
        for vrs, values, key, g in self._param_values:
            if not g.structural:
                self._lifecycle(f"set parameter {key}", self._setter(g), vrs, values)
        if self.fmi_version == 2:
            self._lifecycle("fmi2EnterInitializationMode", fmu.enterInitializationMode)
        else:
            self._lifecycle("fmi3EnterInitializationMode", fmu.enterInitializationMode, self._tolerance(), t0)
        if self._has_inputs:
            self._check(self._set_name, self._set_inputs())
        if self._typed_in:
            self._set_typed(t0_ns)
        if self.fmi_version == 2:
            self._lifecycle("fmi2ExitInitializationMode", fmu.exitInitializationMode)
        else:
            self._lifecycle("fmi3ExitInitializationMode", fmu.exitInitializationMode)
        if self.events is not None:  # (initialization ended in event mode)
            self._stepper = None  # the steps split at events: through the Python calls
            self.events.start(t0_ns)
        self._initialized(t0_ns)
        if self._has_outputs:
            self._check(self._get_name, self._get_outputs())
        if self._typed_out:
            self._get_typed()

    def _tolerance(self) -> float | None:
        """The tolerance given to fmi2SetupExperiment and fmi3EnterInitializationMode (None: none)."""
        return None

    def _initialized(self, t0_ns: int) -> None:
        """After fmi*ExitInitializationMode, before the first outputs are read (the other
        interfaces' event iteration and solver)."""

    def _setter(self, g: VariableGroup):
        """FMPy's setter of a parameter's type (fmu.setReal, fmu.setInt32, fmu.setString, ...)."""
        fmu = self._fmu
        if self.fmi_version == 2:
            return {
                "Float64": fmu.setReal,
                "Int32": fmu.setInteger,
                "Enumeration": fmu.setInteger,
                "Boolean": fmu.setBoolean,
                "String": fmu.setString,
            }[g.type]
        return getattr(fmu, "setInt64" if g.type == "Enumeration" else f"set{g.type}")

    def step(self, t_ns: int, h_ns: int) -> None:
        stepper = self._stepper
        if stepper is not None:  # (the typed ports too)
            s = stepper(t_ns * 1e-9, h_ns * 1e-9)
            if s:
                self._stepper_stopped(s, t_ns, h_ns)
            return
        if self._typed_in:
            self._set_typed(t_ns)
        if self.events is not None:
            if self._has_inputs:
                self._check(self._set_name, self._set_inputs())
            self.events.step(t_ns, h_ns)
            if self._has_outputs:
                self._check(self._get_name, self._get_outputs())
            if self._typed_out:
                self._get_typed()
            return
        self._step_python(t_ns, h_ns)

    def c_step(self):
        """(FmiStepper, on_stopped(code, t_ns, h_ns)) when a step is exactly the C stepper's call,
        for the master's C step plan to call directly (from initialize on), else None."""
        if self._stepper is None or type(self).step is not FMUComponent.step or "step" in vars(self):
            return None  # (a subclass's step, or one wrapped on the instance, is called as it is)
        return self._stepper, self._stepper_stopped

    def terminate(self) -> None:
        fmu, self._fmu = self._fmu, None
        _FMI2_LOGGERS.pop(getattr(self, "_log_key", 0), None)
        try:
            if fmu is not None and self._instantiated:
                try:
                    fmu.terminate()
                except Exception:  # noqa: BLE001 (terminating after an error may itself fail; freeing still must happen)
                    pass  # terminating after an error may itself fail; freeing still must happen
                fmu.freeInstance()
            elif fmu is not None:
                fmu.freeLibrary()
        finally:
            if self._unzip and self._owns_unzip:
                shutil.rmtree(self._unzip, ignore_errors=True)
            self._unzip = None

    def info(self) -> dict:
        md = self.md
        return {
            **super().info(),
            "path": str(self.path.resolve()),  # absolute: replay finds it from any directory (sha256 checked)
            "path_given": str(self.path),
            "sha256": self.sha256,
            "fmiVersion": md.fmiVersion,
            "modelName": md.modelName,
            "modelIdentifier": model_identifier(md, self.INTERFACE),
            "interface": self.INTERFACE,
            "token": md.guid,
            "generationTool": md.generationTool,
            "version": getattr(md, "version", None),
        }
