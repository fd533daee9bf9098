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
variables are parameters only; an FMU with Clock variables is refused (clocks come with FMI-LS-BUS).
"""
from __future__ import annotations

import ctypes
import hashlib
import itertools
import math
import re
import shutil
import weakref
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
    global _fmi2_thunk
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


_ELEMENT = re.compile(r"^(?P<base>.+)\[(?P<index>\d+)\]$")

# Types as this module names them (FMI 3's), in the order their ports are laid out.
PORT_TYPES = ("Float64", "Float32", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64",
              "Boolean", "Enumeration")
_FMI2_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "Enumeration": "Enumeration",
               "String": "String"}
_INT_RANGES = {"Int8": (-2**7, 2**7 - 1), "UInt8": (0, 2**8 - 1), "Int16": (-2**15, 2**15 - 1),
               "UInt16": (0, 2**16 - 1), "Int32": (-2**31, 2**31 - 1), "UInt32": (0, 2**32 - 1),
               "Int64": (-2**63, 2**63 - 1), "UInt64": (0, 2**64 - 1)}


# the type codes of _speedups.c's typed calls (TYPED_*), by port type
_FMI3_TYPED = {"Float32": 0, "Int8": 1, "UInt8": 2, "Int16": 3, "UInt16": 4, "Int32": 5, "UInt32": 6, "Int64": 7,
               "UInt64": 8, "Enumeration": 7, "Boolean": 9}
_FMI2_TYPED = {"Int32": 10, "Enumeration": 10, "Boolean": 11}


def _c_type(fmi_version: int, t: str) -> tuple[str, type]:
    """(the FMI function's type suffix, the ctypes type of its values) of a port type."""
    if fmi_version == 2:
        return {"Float64": ("Real", ctypes.c_double), "Int32": ("Integer", ctypes.c_int),
                "Enumeration": ("Integer", ctypes.c_int), "Boolean": ("Boolean", ctypes.c_int)}[t]
    if t == "Enumeration":
        return "Int64", ctypes.c_int64
    if t == "Boolean":
        return "Boolean", ctypes.c_bool  # C99 bool: one byte
    return t, {"Float32": ctypes.c_float, "Int8": ctypes.c_int8, "UInt8": ctypes.c_uint8, "Int16": ctypes.c_int16,
               "UInt16": ctypes.c_uint16, "Int32": ctypes.c_int32, "UInt32": ctypes.c_uint32,
               "Int64": ctypes.c_int64, "UInt64": ctypes.c_uint64}[t]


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
    type: str = "Float64"  # PORT_TYPES, String or Binary
    items: dict[str, int] = field(default_factory=dict)  # an Enumeration's item names and values
    structural: bool = False  # an FMI 3 structural parameter (set in configuration mode)
    max: float | None = None  # its max attribute, if it has one


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 16), b""):
            h.update(block)
    return h.hexdigest()


def _start_value(start: str, g: _Group) -> float:
    """A variable's start attribute as the float64 the master carries."""
    if g.type == "Boolean":
        return 1.0 if str(start).strip().lower() in ("true", "1") else 0.0
    if g.type == "Enumeration" and start in g.items:
        return float(g.items[start])
    return float(start)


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
        self.sha256 = sha256_of(self.path)
        self.logging_on = logging_on
        self.messages: deque[str] = deque(maxlen=50)
        self.on_message = None  # callable(status:int, category:str, message:str), set by the runner
        clocks = [v.name for v in self.md.modelVariables if v.type == "Clock"]
        if clocks:
            raise BadInput(f"{self.path}: a clocked FMU (Clock variables {', '.join(clocks[:3])}): the testbench steps "
                           "co-simulation FMUs without clocks (clocked and bus FMUs come with FMI-LS-BUS)")
        self._param_values = []
        self._layout({})
        self.set_params(params or {})
        self._fmu = None
        self._unzip: str | None = None
        self._owns_unzip = True
        self._instantiated = False

    # -- variables -------------------------------------------------------------------------
    def _layout(self, structural: dict[int, int]) -> None:
        """Ports and parameters from the model description; structural: vr -> the value of a
        structural parameter the scenario sets (the others keep their start values)."""
        groups = self._group_variables(structural)
        order = {t: i for i, t in enumerate(PORT_TYPES)}
        # Float64 first (the C hot path sets and gets that leading slice), then by type
        self._inputs = sorted((g for g in groups.values() if g.causality == "input" and g.type in order),
                              key=lambda g: order[g.type])
        self._outputs = sorted((g for g in groups.values() if g.causality == "output" and g.type in order),
                               key=lambda g: order[g.type])
        self._params = {g.name: g for g in groups.values() if g.causality in ("parameter", "structuralParameter")}
        self.inputs = tuple(Port(g.name, g.size, g.unit, g.type) for g in self._inputs)
        self.outputs = tuple(Port(g.name, g.size, g.unit, g.type) for g in self._outputs)

    def _structural_max(self) -> dict[int, float]:
        """The max attribute of each structural parameter, by value reference, read from the
        archive's modelDescription.xml (FMPy does not keep integer limits)."""
        if getattr(self, "_maxima", None) is None:
            self._maxima = {}
            if any(v.causality == "structuralParameter" for v in self.md.modelVariables):
                import xml.etree.ElementTree as ET

                with fmuarchive.open_archive(self.path) as z:
                    root = ET.fromstring(z.read("modelDescription.xml"))
                for el in root.iter():
                    if el.get("causality") == "structuralParameter" and el.get("max") is not None:
                        try:
                            self._maxima[int(el.get("valueReference"))] = float(el.get("max"))
                        except (TypeError, ValueError):
                            pass
        return self._maxima

    def _type_of(self, v) -> str:
        return _FMI2_TYPES.get(v.type, v.type) if self.fmi_version == 2 else v.type

    def _group_variables(self, structural: dict[int, int] | None = None) -> dict[str, _Group]:
        structural = structural or {}
        by_vr = {v.valueReference: v for v in self.md.modelVariables}
        groups: dict[str, _Group] = {}
        for v in self.md.modelVariables:
            if v.causality not in ("input", "output", "parameter", "structuralParameter"):
                continue
            vtype = self._type_of(v)
            if vtype not in PORT_TYPES and not (vtype in ("String", "Binary") and v.causality != "input"
                                                and v.causality != "output"):
                continue  # a String or Binary input or output: not a signal; it keeps its start value
            unit = v.unit or (v.declaredType.unit if getattr(v, "declaredType", None) is not None else "") or ""
            items = {}
            if vtype == "Enumeration" and getattr(v, "declaredType", None) is not None:
                items = {it.name: int(it.value) for it in v.declaredType.items}
            dims = getattr(v, "dimensions", None) or []
            if dims:
                size = 1
                for d in dims:
                    if d.start is not None:
                        size *= int(d.start)
                        continue
                    ref = by_vr.get(d.valueReference)
                    if ref is None or ref.causality != "structuralParameter":
                        raise BadInput(f"{self.path}: variable {v.name!r} has a dimension that names no structural "
                                       f"parameter (value reference {d.valueReference})")
                    n = structural.get(d.valueReference, ref.start)
                    try:
                        size *= int(n)
                    except (TypeError, ValueError):
                        raise BadInput(f"{self.path}: structural parameter {ref.name!r} (a dimension of {v.name!r}) "
                                       f"has no value: give it under params") from None
                g = groups.setdefault(v.name, _Group(v.name, v.causality, unit=unit, type=vtype, items=items,
                                                     structural=v.causality == "structuralParameter"))
                g.vrs.append(v.valueReference)
                g.size += size
                continue
            m = _ELEMENT.match(v.name)
            base, index = (m["base"], int(m["index"])) if m else (v.name, None)
            g = groups.get(base)
            if g is None:
                g = groups[base] = _Group(base, v.causality, unit=unit, type=vtype, items=items,
                                          structural=v.causality == "structuralParameter",
                                          max=self._structural_max().get(v.valueReference))
            elif g.causality != v.causality:
                raise BadInput(f"{self.path}: {v.name!r} is {v.causality} but other elements of {base!r} are {g.causality}")
            elif g.type != vtype:
                raise BadInput(f"{self.path}: {v.name!r} is a {vtype} but other elements of {base!r} are {g.type}")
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

    def _param_value(self, g: _Group, key: str, value) -> list:
        """One parameter's values in its type (BadInput naming it and what it takes)."""
        where = f"{self.path}: parameter {key!r}"
        flat = value if isinstance(value, list) else [value]
        if g.type == "String":
            if not all(isinstance(x, str) for x in flat):
                raise BadInput(f"{where} is a String: give text")
            return flat
        if g.type == "Binary":
            try:
                return [bytes.fromhex(x) for x in flat]
            except (TypeError, ValueError):
                raise BadInput(f"{where} is Binary: give its bytes as hex text, e.g. \"0a1bff\"") from None
        if g.type == "Boolean":
            if not all(isinstance(x, bool) or x in (0, 1) for x in flat):
                raise BadInput(f"{where} is a Boolean: give true or false")
            return [bool(x) for x in flat]
        if g.type == "Enumeration":
            out = []
            for x in flat:
                if isinstance(x, str):
                    if x not in g.items:
                        raise BadInput(f"{where} is an Enumeration: {x!r} is not one of {', '.join(g.items) or 'its items'}")
                    x = g.items[x]
                if isinstance(x, bool) or not isinstance(x, int):
                    raise BadInput(f"{where} is an Enumeration: give an item name ({', '.join(g.items)}) or its value")
                out.append(x)
            return out
        try:
            arr = np.asarray(flat, dtype=float)
        except (TypeError, ValueError):
            raise BadInput(f"{where} takes numbers, got {value!r}") from None
        if g.type in _INT_RANGES:
            lo, hi = _INT_RANGES[g.type]
            if not (np.isfinite(arr).all() and (arr == np.round(arr)).all() and (arr >= lo).all() and (arr <= hi).all()):
                raise BadInput(f"{where} is an {g.type}: give integers from {lo} to {hi}, got {value!r}")
            if g.structural and g.max is not None and (arr > g.max).any():
                raise BadInput(f"{where} is a structural parameter of at most {g.max:g}, got {value!r}")
            return [int(x) for x in arr]
        return [float(x) for x in arr]

    def _resolve_params(self, params: dict) -> list[tuple[list[int], list, str, _Group]]:
        out = []
        for key, value in params.items():
            g = self._params.get(key)
            if g is None:
                known = ", ".join(sorted(self._params)) or "none"
                raise BadInput(f"{self.path}: no parameter named {key!r} (parameters: {known})")
            values = self._param_value(g, key, value)
            if len(values) == 1 and g.size > 1:
                values = values * g.size
            if len(values) != g.size:
                raise BadInput(f"{self.path}: parameter {key!r} takes {g.size} values, got {len(values)}")
            out.append((g.vrs, values, key, g))
        return out

    def set_params(self, params: dict) -> None:
        """Parameter values to set before initialization (BadInput for unknown names, sizes or
        types).  Structural parameters (FMI 3) may change the sizes of array ports: the ports are
        laid out again from their values."""
        self._layout({})
        first = self._resolve_params({k: v for k, v in params.items() if k in self._params
                                      and self._params[k].structural})
        structural = {vr: v for vrs, values, _, g in first for vr, v in zip(vrs, values)}
        if structural:
            self._layout(structural)  # the array ports and parameters sized by them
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
        # the Float64 ports: the leading slices of the buffers (see _layout)
        in_vrs = [vr for g in self._inputs if g.type == "Float64" for vr in g.vrs]
        out_vrs = [vr for g in self._outputs if g.type == "Float64" for vr in g.vrs]
        n_in = sum(g.size for g in self._inputs if g.type == "Float64")
        n_out = sum(g.size for g in self._outputs if g.type == "Float64")
        self._in_vr = (c_uint * max(1, len(in_vrs)))(*in_vrs)
        self._out_vr = (c_uint * max(1, len(out_vrs)))(*out_vrs)
        self._n_in_vr, self._n_out_vr = c_size_t(len(in_vrs)), c_size_t(len(out_vrs))
        self._n_in_val = c_size_t(n_in)
        self._n_out_val = c_size_t(n_out)
        self._typed_in = self._typed_calls(self._inputs, "Set", self.input_buffer)
        self._typed_out = self._typed_calls(self._outputs, "Get", self.output_buffer)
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
                addr(self._in_vr), len(in_vrs), self.input_buffer.ctypes.data, n_in,
                addr(self._out_vr), len(out_vrs), self.output_buffer.ctypes.data, n_out,
                (self._in_vr, self._out_vr, self.input_buffer, self.output_buffer, self._fmu))
            # the other port types' calls too (set when changed, then got), converted in C as
            # _set_typed and _get_typed convert them (tests/test_fmu_types.py runs both)
            self._stepper.typed([self._c_typed(e) for e in self._typed_in], [self._c_typed(e) for e in self._typed_out],
                                (self._typed_in, self._typed_out))

    def _typed_calls(self, groups: list[_Group], kind: str, buffer: np.ndarray) -> list[tuple]:
        """Per port type other than Float64: (the bound FMI call, its value array, the buffer's
        slice start and end, the type, the ports' names), one call a type a step."""
        from functools import partial

        calls, offset = [], 0
        by_type: dict[str, list[_Group]] = {}
        starts: dict[str, int] = {}
        for g in groups:
            if g.type != "Float64":
                starts.setdefault(g.type, offset)
                by_type.setdefault(g.type, []).append(g)
            offset += g.size
        for t, gs in by_type.items():
            suffix, ctype = _c_type(self.fmi_version, t)
            fn = self._fmu.dll[f"fmi{self.fmi_version}{kind}{suffix}"]
            fn.restype, fn.argtypes = c_int, None
            vrs = [vr for g in gs for vr in g.vrs]
            n = sum(g.size for g in gs)
            vr_arr = (c_uint * len(vrs))(*vrs)
            values = (ctype * n)()
            args = (self._c_instance, vr_arr, c_size_t(len(vrs)), values) + ((c_size_t(n),) if self.fmi_version == 3 else ())
            name = f"fmi{self.fmi_version}{kind}{suffix}"
            # [call, values, start, end, type, call name, ports, what was last set (None: nothing)]
            calls.append([partial(fn, *args), values, starts[t], starts[t] + n, t, name, [g.name for g in gs], None,
                          vr_arr])
        return calls

    def _c_typed(self, entry: list) -> tuple:
        """A _typed_calls entry as FmiStepper.typed takes it: (type code, function, value
        references, their count, values, their count, the ports' start in the buffer)."""
        call, values, a, b, t = entry[:5]
        fn, vr_arr = call.func, entry[8]
        code = (_FMI2_TYPED if self.fmi_version == 2 else _FMI3_TYPED)[t]
        return (code, ctypes.cast(fn, c_void_p).value, ctypes.addressof(vr_arr), len(vr_arr),
                ctypes.addressof(values), b - a, a)

    def _set_typed(self, t_ns: int) -> None:
        """The typed inputs from the float64 buffer: rounded and range-checked integers, Booleans
        true where non-zero; a value that does not fit its type fails the run naming the port.
        An input that has not changed since it was last set is not set again (an FMU keeps what
        was set: FMI 2.0.4 and 3.0, section 2)."""
        buf = self.input_buffer
        for entry in self._typed_in:
            call, values, a, b, t, name, ports, last, _ = entry
            src = buf[a:b].tolist()
            if src == last:
                continue
            if t == "Float32":
                values[:] = src
            else:
                if not all(math.isfinite(x) for x in src):
                    raise RunFailed(f"FMU {self.name}: {t} input {'/'.join(ports)} is not finite at t={t_ns * 1e-9:.9g} s: "
                                    f"{src}")
                if t == "Boolean":
                    values[:] = [x != 0.0 for x in src]
                else:
                    r = [round(x) for x in src]
                    lo, hi = _INT_RANGES.get(t, (-2**63, 2**63 - 1))  # (an Enumeration: its integer)
                    if min(r) < lo or max(r) > hi:
                        raise RunFailed(f"FMU {self.name}: {t} input {'/'.join(ports)} got {src} at "
                                        f"t={t_ns * 1e-9:.9g} s: outside {lo}..{hi}")
                    values[:] = r
            status = call()
            if status > 1:
                self._check(name, status)
            entry[7] = src

    def _get_typed(self) -> None:
        buf = self.output_buffer
        for call, values, a, b, t, name, ports, _, _ in self._typed_out:
            status = call()
            if status > 1:
                self._check(name, status)
            if b - a == 1:
                buf[a] = values[0]
            else:
                buf[a:b] = values[:]

    # -- lifecycle -------------------------------------------------------------------------
    def bind(self, inputs: np.ndarray, outputs: np.ndarray) -> None:
        if not (inputs.flags.c_contiguous and outputs.flags.c_contiguous):
            raise ValueError("FMU buffers must be contiguous")
        super().bind(inputs, outputs)
        # Start values, so that unwired inputs keep what the FMU declares (scalars; arrays start at 0).
        starts = {v.valueReference: v.start for v in self.md.modelVariables}
        offset = 0
        for g in self._inputs:
            # (an array's start lists its elements; one sized for another structural value is skipped)
            values = [] if all(starts.get(vr) is not None for vr in g.vrs) else None
            for vr in g.vrs if values is not None else ():
                values += str(starts[vr]).split() if g.type != "String" else [starts[vr]]
            if values is not None and len(values) == g.size:
                inputs[offset : offset + g.size] = [_start_value(x, g) for x in values]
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
            self._lifecycle("fmi2SetupExperiment", fmu.setupExperiment, None, t0)
        for vrs, values, key, g in self._param_values:
            if not g.structural:
                self._lifecycle(f"set parameter {key}", self._setter(g), vrs, values)
        if self.fmi_version == 2:
            self._lifecycle("fmi2EnterInitializationMode", fmu.enterInitializationMode)
        else:
            self._lifecycle("fmi3EnterInitializationMode", fmu.enterInitializationMode, None, t0)
        if self._has_inputs:
            self._check(self._set_name, self._set_inputs())
        if self._typed_in:
            self._set_typed(t0_ns)
        if self.fmi_version == 2:
            self._lifecycle("fmi2ExitInitializationMode", fmu.exitInitializationMode)
        else:
            self._lifecycle("fmi3ExitInitializationMode", fmu.exitInitializationMode)
        if self._has_outputs:
            self._check(self._get_name, self._get_outputs())
        if self._typed_out:
            self._get_typed()

    def _setter(self, g: _Group):
        """FMPy's setter of a parameter's type (fmu.setReal, fmu.setInt32, fmu.setString, ...)."""
        fmu = self._fmu
        if self.fmi_version == 2:
            return {"Float64": fmu.setReal, "Int32": fmu.setInteger, "Enumeration": fmu.setInteger,
                    "Boolean": fmu.setBoolean, "String": fmu.setString}[g.type]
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
        self._step_python(t_ns, h_ns)

    def c_step(self):
        """(FmiStepper, on_stopped(code, t_ns, h_ns)) when a step is exactly the C stepper's call,
        for the master's C step plan to call directly (from initialize on), else None."""
        if self._stepper is None or type(self).step is not FMUComponent.step or "step" in vars(self):
            return None  # (a subclass's step, or one wrapped on the instance, is called as it is)
        return self._stepper, self._stepper_stopped

    def _stepper_stopped(self, s: int, t_ns: int, h_ns: int) -> None:
        """What the C stepper handed back: a call that failed (raised here), or a typed input
        that does not fit its type, which the Python twin explains (and, should it fit after
        all, sets, finishing the step the Python way)."""
        index, code = divmod(s, 256)
        stage, status = divmod(code, 16)
        if stage == 6:
            self._set_typed(t_ns)  # raises, naming the port and the value
            self._step_python(t_ns, h_ns)
            return
        call = (self._set_name, f"fmi{self.fmi_version}DoStep at t={t_ns * 1e-9:.9g} s", self._get_name,
                self._typed_in[index][5] if stage == 4 else "", self._typed_out[index][5] if stage == 5 else "")[stage - 1]
        self._check(call, status)

    def _step_python(self, t_ns: int, h_ns: int) -> None:
        """The step after the typed inputs, through the ctypes calls (the C stepper's twin)."""
        t = self._t
        t.value = t_ns * 1e-9
        self._h.value = h_ns * 1e-9
        for name, call, has in ((self._set_name, self._set_inputs, self._has_inputs),
                                (f"fmi{self.fmi_version}DoStep at t={t.value:.9g} s", self._do_step, True),
                                (self._get_name, self._get_outputs, self._has_outputs)):
            if has:
                self._check(name, call())
        if self._typed_out:
            self._get_typed()

    def terminate(self) -> None:
        fmu, self._fmu = self._fmu, None
        _FMI2_LOGGERS.pop(getattr(self, "_log_key", None), None)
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
