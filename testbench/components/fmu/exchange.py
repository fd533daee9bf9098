"""A Model Exchange FMU (FMI 2 or 3) as a component: the bench integrates it between its
communication points with CVode (cvode.py), and handles its events as FMI asks of an importer.

``ModelExchangeFMU`` shares ``FMUComponent``'s ports, parameters and lifecycle; its step [t, t + h]:

1. the inputs are set (when one changed since the last step, the solver restarts at t: a
   piecewise-constant input jumps there, and CVode's history is of the old one);
2. CVode integrates towards the step's end, stopping at the FMU's next time event
   (``nextEventTime``) and at a root of an event indicator (a state event, located by CVode's
   root finding); wherever it stops, the FMU gets that time and state, then
   ``fmi*CompletedIntegratorStep`` (its ``enterEventMode``: a step event);
3. on a time, state or step event: event mode, ``fmi2NewDiscreteStates`` / ``fmi3UpdateDiscreteStates``
   until no new discrete states are needed (at most ``MAX_ITERATIONS``), continuous-time mode, the
   states read again if the FMU changed them, and the solver restarted there;
4. at the step's end the outputs are read.

Initialization ends with the same event iteration.  An FMU that asks to terminate fails the run
(exit 1), as a co-simulation FMU's does.  Python-only (no C twin): docs/SYSTEMS.md.
"""

from __future__ import annotations

from ctypes import c_double, c_int, c_size_t, c_void_p
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...errors import BadInput, RunFailed
from .component import FMUComponent
from .cvode import Cvode, SolverError

MAX_ITERATIONS = 100  # discrete-state updates at one event, or events at one time, before it is an FMU fault
MAX_STATES = 5000  # continuous states: the dense Newton solver holds their square (200 MB here)
_EPS = 1e-12  # s: a time event this close to where the solver stands is due now


@dataclass(frozen=True)
class SolverSettings:
    """The scenario's ``solver:`` of a Model Exchange component."""

    rtol: float = 1e-6
    atol: float = 1e-8


class ModelExchangeFMU(FMUComponent):
    """A Model Exchange FMU stepped by the bench's solver (see the module's docstring)."""

    INTERFACE = "model-exchange"

    def __init__(
        self,
        name: str,
        path: str | Path,
        params: dict | None = None,
        logging_on: bool = False,
        solver: SolverSettings | None = None,
        md=None,
    ) -> None:
        super().__init__(name, path, params, logging_on, md)
        clocks = [v.name for v in self.md.modelVariables if v.type == "Clock"]
        if clocks:
            raise BadInput(
                f"{self.path}: Clock variables ({', '.join(clocks[:3])}) in a Model Exchange FMU: the bench "
                "integrates Model Exchange FMUs without clocks"
            )
        self.solver = solver or SolverSettings()
        self.nx = int(self.md.numberOfContinuousStates or 0)
        self.nz = int(self.md.numberOfEventIndicators or 0)
        if self.nx > MAX_STATES or self.nz > 100 * MAX_STATES:
            raise BadInput(
                f"{self.path}: {self.nx} continuous states and {self.nz} event indicators: the bench's dense "
                f"solver takes at most {MAX_STATES} states and {100 * MAX_STATES} indicators"
            )
        self.event_counts = {"time": 0, "state": 0, "step": 0}
        self._cvode: Cvode | None = None
        self._next_event: float | None = None
        self._failed: tuple[str, int] | None = None

    def _fmpy_class(self):
        from fmpy.fmi2 import FMU2Model
        from fmpy.fmi3 import FMU3Model

        return FMU2Model if self.fmi_version == 2 else FMU3Model

    def _fmi3_instantiate_args(self) -> dict:
        return {}

    def _tolerance(self) -> float | None:
        return self.solver.rtol

    # -- the calls the solver makes, straight on the FMU's C functions -------------------------
    def _bind_model(self) -> None:
        dll, v = self._fmu.dll, self.fmi_version

        def fn(name: str):
            f = dll[name]
            f.restype, f.argtypes = c_int, None
            return f

        names = ("SetTime", "SetContinuousStates", "GetDerivatives" if v == 2 else "GetContinuousStateDerivatives")
        self._set_time, self._set_x, self._get_dx = (fn(f"fmi{v}{n}") for n in names)
        self._get_x = fn(f"fmi{v}GetContinuousStates")
        self._get_z = fn(f"fmi{v}GetEventIndicators")
        self._inst = c_void_p(self._fmu.component)
        self._n_x, self._n_z = c_size_t(self.nx), c_size_t(self.nz)

    def _call(self, name: str, status: int) -> bool:
        """Whether an FMI call the solver made succeeded (a failure is raised after CVode returns)."""
        if status > 1:
            self._failed = (f"fmi{self.fmi_version}{name}", status)
            return False
        return True

    def _at(self, t: float, x) -> bool:
        """The FMU at time t and, with states, state x (a pointer)."""
        if not self._call("SetTime", self._set_time(self._inst, c_double(t))):
            return False
        return not self.nx or self._call("SetContinuousStates", self._set_x(self._inst, x, self._n_x))

    def _rhs(self, t: float, x, dx) -> int:
        if not self.nx:  # (no states: CVode runs on one that stays put, so that time advances)
            dx[0] = 0.0
            return 0
        if not self._at(t, x):
            return -1
        return 0 if self._call("GetDerivatives", self._get_dx(self._inst, dx, self._n_x)) else -1

    def _roots(self, t: float, x, z) -> int:
        if not self._at(t, x):
            return -1
        return 0 if self._call("GetEventIndicators", self._get_z(self._inst, z, self._n_z)) else -1

    def _read_states(self, x: np.ndarray) -> None:
        if self.nx:
            pointer = c_void_p(x.ctypes.data)
            self._check(f"fmi{self.fmi_version}GetContinuousStates", self._get_x(self._inst, pointer, self._n_x))

    # -- lifecycle -----------------------------------------------------------------------------
    def _initialized(self, t0_ns: int) -> None:
        """Initialization ends in event mode: the event iteration, then continuous-time mode and
        the solver on the initial state."""
        self._bind_model()
        t0 = t0_ns * 1e-9
        self._iterate_events(t0)
        x0 = np.zeros(max(1, self.nx))
        self._read_states(x0)
        self._cvode = Cvode(
            max(1, self.nx), self.nz, self._rhs, self._roots, t0, x0, self.solver.rtol, self.solver.atol
        )
        self._x_pointer = c_void_p(self._cvode.x.ctypes.data)  # (the solver's vector: it stays where it is)
        self._last_inputs = self.input_buffer.copy()

    def _iterate_events(self, t: float) -> None:
        """In event mode at t: discrete states updated until settled, then continuous-time mode."""
        fmu = self._fmu
        update = fmu.newDiscreteStates if self.fmi_version == 2 else fmu.updateDiscreteStates
        name = "fmi2NewDiscreteStates" if self.fmi_version == 2 else "fmi3UpdateDiscreteStates"
        for _ in range(MAX_ITERATIONS):
            need, terminate, _nominals, _values, defined, next_time = self._lifecycle(f"{name} at t={t:.9g} s", update)
            if terminate:
                raise RunFailed(f"FMU {self.name} asked to terminate the simulation at t={t:.9g} s")
            if not need:
                break
        else:
            raise RunFailed(
                f"FMU {self.name}: {name} at t={t:.9g} s still needed an update after {MAX_ITERATIONS} calls "
                "(an event that never settles)"
            )
        self._next_event = float(next_time) if defined else None
        if self._next_event is not None and self._next_event < t - _EPS:
            raise RunFailed(f"FMU {self.name}: its next time event {self._next_event:.9g} s is before now ({t:.9g} s)")
        self._lifecycle(f"fmi{self.fmi_version}EnterContinuousTimeMode", fmu.enterContinuousTimeMode)

    def _event(self, t: float, kinds: list[str]) -> None:
        """A time, state or step event at t (the FMU already at t and its state)."""
        for k in kinds:
            self.event_counts[k] += 1
        self._lifecycle(f"fmi{self.fmi_version}EnterEventMode at t={t:.9g} s", self._fmu.enterEventMode)
        self._iterate_events(t)
        solver = self._cvode
        assert solver is not None
        self._read_states(solver.x)  # (the FMU may have changed them: a bounce)
        solver.restart(t)

    def step(self, t_ns: int, h_ns: int) -> None:
        solver = self._cvode
        assert solver is not None  # (initialize made it)
        if self._typed_in:
            self._set_typed(t_ns)
        if self._has_inputs:
            self._check(self._set_name, self._set_inputs())
        t, end = t_ns * 1e-9, (t_ns + h_ns) * 1e-9
        if not np.array_equal(self.input_buffer, self._last_inputs):
            self._last_inputs[:] = self.input_buffer
            solver.restart(t)
        fmu = self._fmu
        at, events_at = t, 0  # (events at one time: an FMU whose events never let time advance is stopped)
        while t < end - _EPS:
            stop, due = end, self._next_event
            timed = due is not None and due <= end + _EPS  # (one at the step's end too: its outputs are after it)
            if due is not None and timed:
                stop = max(t, min(due, end))
            if stop > t:
                self._failed = None
                try:
                    t, roots = solver.advance(stop)
                except SolverError as e:
                    if self._failed is not None:
                        self._check(*self._failed)
                    raise RunFailed(f"FMU {self.name}: the solver failed at t={t:.9g} s: {e}") from None
            else:
                roots = None
            if not self._at(t, self._x_pointer) and self._failed is not None:
                self._check(*self._failed)
            step_event, terminate = self._lifecycle(
                f"fmi{self.fmi_version}CompletedIntegratorStep at t={t:.9g} s", fmu.completedIntegratorStep
            )
            if terminate:
                raise RunFailed(f"FMU {self.name} asked to terminate the simulation at t={t:.9g} s")
            kinds = [
                k for k, on in (("time", timed and t >= stop - _EPS), ("state", roots), ("step", step_event)) if on
            ]
            if kinds:
                at, events_at = t, events_at + 1 if t == at else 1
                if events_at > MAX_ITERATIONS:
                    raise RunFailed(
                        f"FMU {self.name}: {MAX_ITERATIONS} events at t={t:.9g} s and time does not advance "
                        f"(its last: {', '.join(kinds)})"
                    )
                self._event(t, kinds)
        if self._has_outputs:
            self._check(self._get_name, self._get_outputs())
        if self._typed_out:
            self._get_typed()

    def terminate(self) -> None:
        if self._cvode is not None:
            self._cvode.free()
            self._cvode = None
        super().terminate()

    def info(self) -> dict:
        return {**super().info(), "solver": {"name": "CVode", "rtol": self.solver.rtol, "atol": self.solver.atol}}
