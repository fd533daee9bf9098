"""The FMU's hot path: the FMI C functions called directly on value-reference arrays resolved
once and on the master's own buffers, so that a step costs three foreign calls and no allocation.

``FmiHotPath`` is the part of ``FMUComponent`` that steps.  Its C twin is ``_speedups``'
``FmiStepper`` (testbench/_speedups/fmi.c), which makes the same calls in one call from C and
converts the typed ports as ``_set_typed`` and ``_get_typed`` do (tests/test_fmu_types.py runs both).
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Callable
from ctypes import POINTER, byref, c_double, c_int, c_size_t, c_uint, c_void_p
from typing import Any, NamedTuple

import numpy as np

from ...errors import RunFailed
from ...speedups import speedups
from .ports import INT_RANGES, VariableGroup

# the type codes of _speedups/fmi.c's typed calls (TYPED_*), by port type
FMI3_TYPED = {
    "Float32": 0,
    "Int8": 1,
    "UInt8": 2,
    "Int16": 3,
    "UInt16": 4,
    "Int32": 5,
    "UInt32": 6,
    "Int64": 7,
    "UInt64": 8,
    "Enumeration": 7,
    "Boolean": 9,
}
FMI2_TYPED = {"Int32": 10, "Enumeration": 10, "Boolean": 11}


def c_type(fmi_version: int, t: str) -> tuple[str, Any]:
    """(the FMI function's type suffix, the ctypes type of its values) of a port type."""
    if fmi_version == 2:
        return {
            "Float64": ("Real", ctypes.c_double),
            "Int32": ("Integer", ctypes.c_int),
            "Enumeration": ("Integer", ctypes.c_int),
            "Boolean": ("Boolean", ctypes.c_int),
        }[t]
    if t == "Enumeration":
        return "Int64", ctypes.c_int64
    if t == "Boolean":
        return "Boolean", ctypes.c_bool  # C99 bool: one byte
    return t, {
        "Float32": ctypes.c_float,
        "Int8": ctypes.c_int8,
        "UInt8": ctypes.c_uint8,
        "Int16": ctypes.c_int16,
        "UInt16": ctypes.c_uint16,
        "Int32": ctypes.c_int32,
        "UInt32": ctypes.c_uint32,
        "Int64": ctypes.c_int64,
        "UInt64": ctypes.c_uint64,
    }[t]


class StepperCalls(NamedTuple):
    """What the C FmiStepper is made from (testbench/_speedups/fmi.c FmiStepper_init): the FMI
    version, the addresses of the three functions and the instance, and for the Float64 inputs
    and outputs their value references and the buffers' leading slices.  Addresses are ints."""

    fmi_version: int
    set: int
    step: int
    get: int
    instance: int
    in_vr: int
    n_in_vr: int
    inputs: int  # the input buffer's address
    n_in: int
    out_vr: int
    n_out_vr: int
    outputs: int
    n_out: int
    keep: tuple  # what owns the memory the addresses point into (kept alive by the stepper)


class TypedCall(NamedTuple):
    """A port type's call as FmiStepper.typed takes it (testbench/_speedups/fmi.c parse_typed)."""

    code: int  # FMI3_TYPED or FMI2_TYPED: which function signature and conversion
    function: int  # its address
    vr: int  # the value references' address
    n_vr: int
    values: int  # the ctypes value array's address
    n: int
    start: int  # the ports' start in the float64 buffer


class FmiHotPath:
    """Stepping an instantiated FMU (mixed into FMUComponent, which owns the FMU, its ports and
    ``_check``)."""

    # what FMUComponent (component.py) gives the mixin
    name: str
    INTERFACE: str
    fmi_version: int
    input_buffer: np.ndarray
    output_buffer: np.ndarray
    _fmu: Any  # FMPy's FMU2Slave or FMU3Slave
    _inputs: list[VariableGroup]
    _outputs: list[VariableGroup]
    _check: Callable[[str, int], None]

    def _prepare_hot_path(self) -> None:
        """Raw FMI function pointers and value-reference arrays, resolved once."""
        dll = self._fmu.dll
        v = self.fmi_version
        names = (
            ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")
            if v == 2
            else ("fmi3SetFloat64", "fmi3DoStep", "fmi3GetFloat64")
        )
        steps = self.INTERFACE == "co-simulation"  # (the other interfaces have no fmi*DoStep)
        if not steps:  # (their own step is their own: exchange.py, scheduled.py)
            names = (names[0], names[2], names[2])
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
        if not steps:
            self._do_step = self._no_do_step
        elif v == 2:
            self._do_step = partial(self._fn_step, c, self._t, self._h, self._true)
        else:
            self._do_step = partial(self._fn_step, c, self._t, self._h, self._true, *self._flag_refs)
        self._has_inputs = bool(in_vrs)
        self._has_outputs = bool(out_vrs)
        self._set_name = "fmi2SetReal" if v == 2 else "fmi3SetFloat64"
        self._get_name = "fmi2GetReal" if v == 2 else "fmi3GetFloat64"
        # The same three calls in one call from C (testbench/_speedups/fmi.c FmiStepper).
        self._stepper = None
        if speedups is not None and steps:

            def addr(obj) -> int:
                return ctypes.cast(obj, c_void_p).value or 0

            self._stepper = speedups.FmiStepper(
                *StepperCalls(
                    v,
                    addr(self._fn_set),
                    addr(self._fn_step),
                    addr(self._fn_get),
                    c.value or 0,
                    addr(self._in_vr),
                    len(in_vrs),
                    self.input_buffer.ctypes.data,
                    n_in,
                    addr(self._out_vr),
                    len(out_vrs),
                    self.output_buffer.ctypes.data,
                    n_out,
                    (self._in_vr, self._out_vr, self.input_buffer, self.output_buffer, self._fmu),
                )
            )
            # the other port types' calls too (set when changed, then got), converted in C as
            # _set_typed and _get_typed convert them (tests/test_fmu_types.py runs both)
            self._stepper.typed(
                [self._c_typed(e) for e in self._typed_in],
                [self._c_typed(e) for e in self._typed_out],
                (self._typed_in, self._typed_out),
            )

    def _no_do_step(self) -> int:
        raise RuntimeError(f"FMU {self.name}: a {self.INTERFACE} FMU has no fmi{self.fmi_version}DoStep")

    def _typed_calls(self, groups: list[VariableGroup], kind: str, buffer: np.ndarray) -> list[list[Any]]:
        """Per port type other than Float64: (the bound FMI call, its value array, the buffer's
        slice start and end, the type, the ports' names), one call a type a step."""
        from functools import partial

        calls, offset = [], 0
        by_type: dict[str, list[VariableGroup]] = {}
        starts: dict[str, int] = {}
        for g in groups:
            if g.type != "Float64":
                starts.setdefault(g.type, offset)
                by_type.setdefault(g.type, []).append(g)
            offset += g.size
        for t, gs in by_type.items():
            suffix, ctype = c_type(self.fmi_version, t)
            fn = self._fmu.dll[f"fmi{self.fmi_version}{kind}{suffix}"]
            fn.restype, fn.argtypes = c_int, None
            vrs = [vr for g in gs for vr in g.vrs]
            n = sum(g.size for g in gs)
            vr_arr = (c_uint * len(vrs))(*vrs)
            values = (ctype * n)()
            args = (self._c_instance, vr_arr, c_size_t(len(vrs)), values) + (
                (c_size_t(n),) if self.fmi_version == 3 else ()
            )
            name = f"fmi{self.fmi_version}{kind}{suffix}"
            # [call, values, start, end, type, call name, ports, what was last set (None: nothing)]
            calls.append(
                [partial(fn, *args), values, starts[t], starts[t] + n, t, name, [g.name for g in gs], None, vr_arr]
            )
        return calls

    def _c_typed(self, entry: list) -> TypedCall:
        """A _typed_calls entry as FmiStepper.typed takes it."""
        call, values, a, b, t = entry[:5]
        fn, vr_arr = call.func, entry[8]
        code = (FMI2_TYPED if self.fmi_version == 2 else FMI3_TYPED)[t]
        return TypedCall(
            code,
            ctypes.cast(fn, c_void_p).value or 0,
            ctypes.addressof(vr_arr),
            len(vr_arr),
            ctypes.addressof(values),
            b - a,
            a,
        )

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
                    raise RunFailed(
                        f"FMU {self.name}: {t} input {'/'.join(ports)} is not finite at t={t_ns * 1e-9:.9g} s: {src}"
                    )
                if t == "Boolean":
                    values[:] = [x != 0.0 for x in src]
                else:
                    r = [round(x) for x in src]
                    lo, hi = INT_RANGES.get(t, (-(2**63), 2**63 - 1))  # (an Enumeration: its integer)
                    if min(r) < lo or max(r) > hi:
                        raise RunFailed(
                            f"FMU {self.name}: {t} input {'/'.join(ports)} got {src} at "
                            f"t={t_ns * 1e-9:.9g} s: outside {lo}..{hi}"
                        )
                    values[:] = r
            status = call()
            if status > 1:
                self._check(name, status)
            entry[7] = src

    def _get_typed(self) -> None:
        buf = self.output_buffer
        for call, values, a, b, _t, name, _ports, _, _ in self._typed_out:
            status = call()
            if status > 1:
                self._check(name, status)
            if b - a == 1:
                buf[a] = values[0]
            else:
                buf[a:b] = values[:]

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
        call = (
            self._set_name,
            f"fmi{self.fmi_version}DoStep at t={t_ns * 1e-9:.9g} s",
            self._get_name,
            self._typed_in[index][5] if stage == 4 else "",
            self._typed_out[index][5] if stage == 5 else "",
        )[stage - 1]
        self._check(call, status)

    def _step_python(self, t_ns: int, h_ns: int) -> None:
        """The step after the typed inputs, through the ctypes calls (the C stepper's twin)."""
        t = self._t
        t.value = t_ns * 1e-9
        self._h.value = h_ns * 1e-9
        for name, call, has in (
            (self._set_name, self._set_inputs, self._has_inputs),
            (f"fmi{self.fmi_version}DoStep at t={t.value:.9g} s", self._do_step, True),
            (self._get_name, self._get_outputs, self._has_outputs),
        ):
            if has:
                self._check(name, call())
        if self._typed_out:
            self._get_typed()
