"""The FMU component: any FMI 2.0 or 3.0 co-simulation FMU, loaded and stepped through FMPy.

FMPy does the lifecycle (extract, load, instantiate, initialize, terminate).  The hot path calls
the FMI C functions directly (fresh ctypes function pointers without argtype conversion) on
value-reference arrays resolved once and on the master's own buffers, so a step costs three
foreign calls and no allocation.  An FMI status worse than warning becomes ``FMUError`` naming
the instance and the call, in one place (``_check``).

Ports: real (FMI 2 ``Real``, FMI 3 ``Float64``) inputs and outputs, grouped by name:
``q[1] .. q[n]`` form the port ``q`` of size n; a plain ``x`` is a port of size 1; an FMI 3 array
variable with fixed dimensions is one port of the product of its dimensions.
"""
from __future__ import annotations

import ctypes
import hashlib
import re
import shutil
import zipfile
from collections import deque
from ctypes import POINTER, byref, c_double, c_int, c_size_t, c_uint, c_void_p
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import fmuarchive
from ..errors import BadInput, RunFailed
from ..speedups import speedups
from . import Component, Port

_ELEMENT = re.compile(r"^(?P<base>.+)\[(?P<index>\d+)\]$")


class FMUError(RunFailed):
    """An FMI call returned a status worse than warning (exit 1)."""

    def __init__(self, instance: str, call: str, status: int, messages: list[str]):
        self.instance, self.call, self.status, self.messages = instance, call, status, messages
        names = {2: "discard", 3: "error", 4: "fatal", 5: "pending"}
        text = f"FMU {instance}: {call} returned {names.get(status, status)}"
        if messages:
            text += f" ({messages[-1]})"
        super().__init__(text)


@dataclass
class _Group:
    """Variables of one port or parameter: value references and element count."""

    name: str
    causality: str
    vrs: list[int] = field(default_factory=list)
    size: int = 0
    unit: str = ""
    indexed: dict[int, int] = field(default_factory=dict)  # element index -> vr (q[1] style)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 16), b""):
            h.update(block)
    return h.hexdigest()


def read_model_description(path: Path):
    """The FMU's model description, or BadInput naming the file and what is wrong."""
    from fmpy import read_model_description as fmpy_read

    if not path.is_file():
        raise BadInput(f"{path}: FMU file not found")
    if not zipfile.is_zipfile(path):
        raise BadInput(f"{path}: not an FMU: not a zip archive")
    with fmuarchive.open_archive(path) as z:  # before FMPy reads a member: it reads it whole
        names = {i.filename for i in fmuarchive.check_entries(path, z)}
    try:
        md = fmpy_read(str(path), validate=False)
    except Exception as e:  # FMPy raises plain exceptions for every kind of broken archive
        raise BadInput(f"{path}: cannot read modelDescription.xml: {e}") from None
    if md.fmiVersion not in ("2.0", "3.0"):
        raise BadInput(f"{path}: FMI version {md.fmiVersion} is not supported (2.0 and 3.0 are)")
    if md.coSimulation is None:
        if getattr(md, "scheduledExecution", None) is not None:
            raise BadInput(f"{path}: a scheduled-execution FMU (FMI 3 clocked partitions) without co-simulation; "
                           "the testbench steps co-simulation FMUs (clocks are not supported)")
        raise BadInput(f"{path}: model-exchange-only FMU; the testbench steps co-simulation FMUs")
    fmuarchive.check_binary(path, names, 2 if md.fmiVersion == "2.0" else 3, md.coSimulation.modelIdentifier)
    return md


class FMUComponent(Component):
    """A co-simulation FMU as a component; ``params`` maps parameter names to values."""

    def __init__(self, name: str, path: str | Path, params: dict | None = None, logging_on: bool = False) -> None:
        super().__init__(name)
        self.path = Path(path)
        self.md = read_model_description(self.path)
        self.fmi_version = 2 if self.md.fmiVersion == "2.0" else 3
        self.sha256 = _sha256(self.path)
        self.logging_on = logging_on
        self.messages: deque[str] = deque(maxlen=50)
        self.on_message = None  # callable(status:int, category:str, message:str), set by the runner
        groups = self._group_variables()
        self._inputs = [g for g in groups.values() if g.causality == "input"]
        self._outputs = [g for g in groups.values() if g.causality == "output"]
        self._params = {g.name: g for g in groups.values() if g.causality == "parameter"}
        self.inputs = tuple(Port(g.name, g.size, g.unit) for g in self._inputs)
        self.outputs = tuple(Port(g.name, g.size, g.unit) for g in self._outputs)
        self._param_values = []
        self.set_params(params or {})
        self._fmu = None
        self._unzip: str | None = None
        self._owns_unzip = True
        self._instantiated = False

    # -- variables -------------------------------------------------------------------------
    def _group_variables(self) -> dict[str, _Group]:
        real = "Real" if self.fmi_version == 2 else "Float64"
        groups: dict[str, _Group] = {}
        for v in self.md.modelVariables:
            if v.causality not in ("input", "output", "parameter"):
                continue
            if v.type != real:
                continue  # only real signals are wired or set; others keep their start values
            unit = v.unit or ""
            dims = getattr(v, "dimensions", None) or []
            if dims:
                size = 1
                for d in dims:
                    if d.start is None:
                        raise BadInput(
                            f"{self.path}: variable {v.name!r} has a dimension set by a structural "
                            "parameter; only arrays of fixed size are supported"
                        )
                    size *= int(d.start)
                g = groups.setdefault(v.name, _Group(v.name, v.causality, unit=unit))
                g.vrs.append(v.valueReference)
                g.size += size
                continue
            m = _ELEMENT.match(v.name)
            base, index = (m["base"], int(m["index"])) if m else (v.name, None)
            g = groups.get(base)
            if g is None:
                g = groups[base] = _Group(base, v.causality, unit=unit)
            elif g.causality != v.causality:
                raise BadInput(f"{self.path}: {v.name!r} is {v.causality} but other elements of {base!r} are {g.causality}")
            if index is None:
                g.vrs.append(v.valueReference)
                g.size += 1
            else:
                g.indexed[index] = v.valueReference
        for g in groups.values():
            if g.indexed:
                if g.vrs:
                    raise BadInput(f"{self.path}: {g.name!r} is both a scalar and an indexed variable")
                idx = sorted(g.indexed)
                if idx != list(range(1, len(idx) + 1)):
                    raise BadInput(f"{self.path}: elements of {g.name!r} must be numbered 1..n, found {idx}")
                g.vrs = [g.indexed[i] for i in idx]
                g.size = len(idx)
        return groups

    def _resolve_params(self, params: dict) -> list[tuple[list[int], np.ndarray, str]]:
        out = []
        for key, value in params.items():
            g = self._params.get(key)
            if g is None:
                known = ", ".join(sorted(self._params)) or "none"
                raise BadInput(f"{self.path}: no real parameter named {key!r} (parameters: {known})")
            arr = np.atleast_1d(np.asarray(value, dtype=float))
            if arr.size == 1 and g.size > 1:
                arr = np.full(g.size, float(arr[0]))
            if arr.size != g.size:
                raise BadInput(f"{self.path}: parameter {key!r} takes {g.size} values, got {arr.size}")
            out.append((g.vrs, arr, key))
        return out

    def set_params(self, params: dict) -> None:
        """Parameter values to set before initialization (BadInput for unknown names or sizes)."""
        self._param_values = self._resolve_params(params)
        self.params = dict(params)

    def parameter_names(self) -> list[str]:
        return sorted(self._params)

    # -- FMI calls -------------------------------------------------------------------------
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
        """Extract the archive (checked, testbench/fmuarchive.py) and load its binary; BadInput if
        either fails, with nothing left behind.  Runs call it before the log is opened; initialize
        calls it if nobody did.  unzip_dir: an extraction someone else made and removes (the
        parent of an isolated FMU's process)."""
        if self._fmu is not None:
            return
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave

        self._owns_unzip = unzip_dir is None
        self._unzip = fmuarchive.extract(self.path) if unzip_dir is None else unzip_dir
        cls = FMU2Slave if self.fmi_version == 2 else FMU3Slave
        token = self.md.guid
        try:
            self._fmu = cls(
                guid=token,
                unzipDirectory=self._unzip,
                modelIdentifier=self.md.coSimulation.modelIdentifier,
                instanceName=self.name,
            )
        except Exception as e:  # not a shared library, missing symbols, another architecture, ...
            if self._owns_unzip:
                shutil.rmtree(self._unzip, ignore_errors=True)
            self._unzip = None
            raise BadInput(f"{self.path}: cannot load the FMU's binary: {e}") from None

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

            def logger(env, instance, status, category, message):
                self._log(status, (category or b"").decode(errors="replace"), (message or b"").decode(errors="replace"))

            cb = fmi2CallbackFunctions()
            cb.logger = fmi2CallbackLoggerTYPE(logger)
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            cb.stepFinished = fmi2StepFinishedTYPE()
            try:  # FMPy's C proxy formats the printf-style messages of third-party FMUs
                from fmpy.logging import addLoggerProxy

                addLoggerProxy(byref(cb))
            except Exception:
                pass
            self._callbacks = cb
            try:
                fmu.instantiate(callbacks=cb, loggingOn=self.logging_on)
            except Exception as e:
                raise FMUError(self.name, "fmi2Instantiate", 3, list(self.messages) or [str(e)]) from None
        else:

            def log_message(env, status, category, message):
                self._log(status, (category or b"").decode(errors="replace"), (message or b"").decode(errors="replace"))

            try:
                fmu.instantiate(loggingOn=self.logging_on, logMessage=log_message)
            except Exception as e:
                raise FMUError(self.name, "fmi3InstantiateCoSimulation", 3, list(self.messages) or [str(e)]) from None
        self._instantiated = True

    def _prepare_hot_path(self) -> None:
        """Raw FMI function pointers and value-reference arrays, resolved once."""
        dll = self._fmu.dll
        v = self.fmi_version
        names = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal") if v == 2 else ("fmi3SetFloat64", "fmi3DoStep", "fmi3GetFloat64")
        self._fn_set, self._fn_step, self._fn_get = (dll[n] for n in names)  # dll[...] gives fresh pointers
        for f in (self._fn_set, self._fn_step, self._fn_get):
            f.restype = c_int
            f.argtypes = None
        self._c_instance = c_void_p(self._fmu.component)
        in_vrs = [vr for g in self._inputs for vr in g.vrs]
        out_vrs = [vr for g in self._outputs for vr in g.vrs]
        self._in_vr = (c_uint * max(1, len(in_vrs)))(*in_vrs)
        self._out_vr = (c_uint * max(1, len(out_vrs)))(*out_vrs)
        self._n_in_vr, self._n_out_vr = c_size_t(len(in_vrs)), c_size_t(len(out_vrs))
        self._n_in_val = c_size_t(self.input_buffer.size)
        self._n_out_val = c_size_t(self.output_buffer.size)
        self._in_ptr = self.input_buffer.ctypes.data_as(POINTER(c_double))
        self._out_ptr = self.output_buffer.ctypes.data_as(POINTER(c_double))
        self._t = c_double(0.0)
        self._h = c_double(0.0)
        self._true = c_int(1)
        self._flags = [ctypes.c_bool(False) for _ in range(3)]
        self._last_time = c_double(0.0)
        self._flag_refs = [byref(f) for f in self._flags] + [byref(self._last_time)]

        # The three hot-path calls with every argument bound once (functools.partial runs in C).
        from functools import partial

        c = self._c_instance
        if v == 2:
            self._set_inputs = partial(self._fn_set, c, self._in_vr, self._n_in_vr, self._in_ptr)
            self._get_outputs = partial(self._fn_get, c, self._out_vr, self._n_out_vr, self._out_ptr)
        else:
            self._set_inputs = partial(self._fn_set, c, self._in_vr, self._n_in_vr, self._in_ptr, self._n_in_val)
            self._get_outputs = partial(self._fn_get, c, self._out_vr, self._n_out_vr, self._out_ptr, self._n_out_val)
        # _t and _h are passed by object: the call reads their current .value.
        if v == 2:
            self._do_step = partial(self._fn_step, c, self._t, self._h, self._true)
        else:
            self._do_step = partial(self._fn_step, c, self._t, self._h, self._true, *self._flag_refs)
        self._has_inputs = bool(in_vrs)
        self._has_outputs = bool(out_vrs)
        self._set_name = "fmi2SetReal" if v == 2 else "fmi3SetFloat64"
        self._get_name = "fmi2GetReal" if v == 2 else "fmi3GetFloat64"
        # The same three calls in one call from C (testbench/_speedups.c FmiStepper).
        self._stepper = None
        if speedups is not None:
            def addr(obj) -> int:
                return ctypes.cast(obj, c_void_p).value or 0

            self._stepper = speedups.FmiStepper(
                v, addr(self._fn_set), addr(self._fn_step), addr(self._fn_get), c.value or 0,
                addr(self._in_vr), len(in_vrs), self.input_buffer.ctypes.data, self.input_buffer.size,
                addr(self._out_vr), len(out_vrs), self.output_buffer.ctypes.data, self.output_buffer.size,
                (self._in_vr, self._out_vr, self.input_buffer, self.output_buffer, self._fmu))

    # -- lifecycle -------------------------------------------------------------------------
    def bind(self, inputs: np.ndarray, outputs: np.ndarray) -> None:
        if not (inputs.flags.c_contiguous and outputs.flags.c_contiguous):
            raise ValueError("FMU buffers must be contiguous")
        super().bind(inputs, outputs)
        # Start values, so that unwired inputs keep what the FMU declares (scalars; arrays start at 0).
        starts = {v.valueReference: v.start for v in self.md.modelVariables}
        offset = 0
        for g in self._inputs:
            if g.size == len(g.vrs):
                for k, vr in enumerate(g.vrs):
                    if starts.get(vr) is not None:
                        inputs[offset + k] = float(starts[vr])
            offset += g.size

    def initialize(self, t0_ns: int) -> None:
        self.load()
        self._instantiate()
        fmu = self._fmu
        t0 = t0_ns * 1e-9
        self._prepare_hot_path()
        if self.fmi_version == 2:
            self._lifecycle("fmi2SetupExperiment", fmu.setupExperiment, None, t0)
        for vrs, values, key in self._param_values:
            setter = fmu.setReal if self.fmi_version == 2 else fmu.setFloat64
            self._lifecycle(f"set parameter {key}", setter, vrs, list(values))
        if self.fmi_version == 2:
            self._lifecycle("fmi2EnterInitializationMode", fmu.enterInitializationMode)
        else:
            self._lifecycle("fmi3EnterInitializationMode", fmu.enterInitializationMode, None, t0)
        if self._has_inputs:
            self._check(self._set_name, self._set_inputs())
        if self.fmi_version == 2:
            self._lifecycle("fmi2ExitInitializationMode", fmu.exitInitializationMode)
        else:
            self._lifecycle("fmi3ExitInitializationMode", fmu.exitInitializationMode)
        if self._has_outputs:
            self._check(self._get_name, self._get_outputs())

    def step(self, t_ns: int, h_ns: int) -> None:
        stepper = self._stepper
        if stepper is not None:
            s = stepper(t_ns * 1e-9, h_ns * 1e-9)
            if s:
                stage, status = divmod(s, 16)
                call = (self._set_name, f"fmi{self.fmi_version}DoStep at t={t_ns * 1e-9:.9g} s", self._get_name)[stage - 1]
                self._check(call, status)
            return
        t = self._t
        t.value = t_ns * 1e-9
        self._h.value = h_ns * 1e-9
        if self._has_inputs:
            s = self._set_inputs()
            if s > 1:
                self._check(self._set_name, s)
        s = self._do_step()
        if s > 1:
            self._check(f"fmi{self.fmi_version}DoStep at t={t.value:.9g} s", s)
        if self._has_outputs:
            s = self._get_outputs()
            if s > 1:
                self._check(self._get_name, s)

    def terminate(self) -> None:
        fmu, self._fmu = self._fmu, None
        try:
            if fmu is not None and self._instantiated:
                try:
                    fmu.terminate()
                except Exception:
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
            "modelIdentifier": md.coSimulation.modelIdentifier,
            "token": md.guid,
            "generationTool": md.generationTool,
            "version": getattr(md, "version", None),
        }
