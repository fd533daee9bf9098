"""CVode (SUNDIALS 7, the build FMPy ships in ``fmpy.sundials``) as the integrator of a Model
Exchange FMU: BDF with a dense Newton solver, scalar relative and absolute tolerances, and its
root finding on the event indicators.

``Cvode`` owns the solver's memory; the right-hand side and the root function are callbacks
(``rhs(t, x, dx)``, ``roots(t, x, z)`` on ctypes double pointers, returning 0 or, on a failed FMI
call, -1, which stops the solver).  ``advance(t_stop)`` integrates to at most t_stop (a stop time:
the solver never evaluates the model beyond it, so an input or a time event there is met) and says
where it stopped and whether on a root; ``restart(t)`` starts afresh from the state in ``x``
after an event or an input that jumped.  decision: docs/decisions/0047-model-exchange-integrated-by-cvode.md.
"""

from __future__ import annotations

from collections.abc import Callable
from ctypes import POINTER, byref, c_double, c_int, c_long, c_void_p

import numpy as np

Callback = Callable[[float, object, object], int]  # (t, pointer to x, pointer to dx or z) -> 0 | -1


def _sundials():
    """FMPy's SUNDIALS bindings, and the three functions they leave unbound."""
    from fmpy import sundials as s
    from fmpy.sundials import libraries

    extra = {}
    for lib, name, args, res in (
        (libraries.sundials_cvode, "CVodeSetStopTime", [c_void_p, c_double], c_int),
        (libraries.sundials_cvode, "CVodeSStolerances", [c_void_p, c_double, c_double], c_int),
        (libraries.sundials_nvecserial, "N_VDestroy_Serial", [c_void_p], None),
        (libraries.sundials_sunmatrixdense, "SUNMatDestroy_Dense", [c_void_p], None),
        (libraries.sundials_sunlinsoldense, "SUNLinSolFree_Dense", [c_void_p], c_int),
        (libraries.sundials_core, "SUNContext_Free", [POINTER(c_void_p)], c_int),
    ):
        f = getattr(lib, name)
        f.argtypes, f.restype = args, res
        extra[name] = f
    return s, extra


class SolverError(Exception):
    """CVode failed (its own message), or a callback's FMI call did."""


class Cvode:
    """CVode on n states and m root functions (see the module's docstring)."""

    def __init__(
        self,
        n: int,
        m: int,
        rhs: Callback,
        roots: Callback,
        t0: float,
        x0: np.ndarray,
        rtol: float,
        atol: float,
        max_step: float = 0.0,
    ) -> None:
        s, self._x = _sundials()
        self._s = s
        self.n, self.m = n, m
        self.message = ""
        self._ctx = c_void_p()
        self._check(s.SUNContext_Create(s.SUN_COMM_NULL, byref(self._ctx)), "SUNContext_Create")
        self._y = s.N_VNew_Serial(n, self._ctx)
        self.x = np.ctypeslib.as_array(s.NV_DATA_S(self._y), (n,))  # the solver's state, in place
        self.x[:] = x0
        self._mem = c_void_p(s.CVodeCreate(s.CV_BDF, self._ctx))
        # the callbacks kept alive with the solver (CVode holds their addresses only)
        self._rhs = s.CVRhsFn(lambda t, y, dy, _: rhs(t, s.NV_DATA_S(y), s.NV_DATA_S(dy)))
        self._roots = s.CVRootFn(lambda t, y, g, _: roots(t, s.NV_DATA_S(y), g))
        self._errors = s.SUNErrHandlerFn(self._said)
        self._check(s.CVodeInit(self._mem, self._rhs, t0, self._y), "CVodeInit")
        self._check(self._x["CVodeSStolerances"](self._mem, rtol, atol), "CVodeSStolerances")
        if m:
            self._check(s.CVodeRootInit(self._mem, m, self._roots), "CVodeRootInit")
            self._check(s.CVodeSetNoInactiveRootWarn(self._mem), "CVodeSetNoInactiveRootWarn")
        self._a = s.SUNDenseMatrix(n, n, self._ctx)
        self._ls = s.SUNLinSol_Dense(self._y, self._a, self._ctx)
        self._check(s.CVodeSetLinearSolver(self._mem, self._ls, self._a), "CVodeSetLinearSolver")
        if max_step > 0:
            self._check(s.CVodeSetMaxStep(self._mem, max_step), "CVodeSetMaxStep")
        self._check(s.CVodeSetMaxNumSteps(self._mem, c_long(100_000)), "CVodeSetMaxNumSteps")
        self._check(s.SUNContext_PushErrHandler(self._ctx, self._errors, None), "SUNContext_PushErrHandler")
        self._t = c_double(t0)
        self._found = (c_int * max(1, m))()

    def _said(self, line, func, file, msg, code, data, ctx) -> None:
        self.message = f"{(func or b'').decode(errors='replace')}: {(msg or b'').decode(errors='replace')}"

    def _check(self, flag: int, call: str) -> None:
        if flag < 0:
            raise SolverError(f"{call} failed ({flag}{': ' + self.message if self.message else ''})")

    def advance(self, t_stop: float) -> tuple[float, list[int] | None]:
        """Integrate towards t_stop, stopping there: (the time reached, with x its state; the
        directions of the roots found there, +1 rising, -1 falling, 0 none, or None: no root)."""
        self._check(self._x["CVodeSetStopTime"](self._mem, t_stop), "CVodeSetStopTime")
        flag = self._s.CVode(self._mem, t_stop, self._y, byref(self._t), self._s.CV_NORMAL)
        self._check(flag, "CVode")
        if flag == self._s.CV_ROOT_RETURN:
            self._check(self._s.CVodeGetRootInfo(self._mem, self._found), "CVodeGetRootInfo")
            return self._t.value, list(self._found[: self.m])
        return self._t.value, None

    def restart(self, t: float) -> None:
        """Start again at t from the state now in x (after an event, or an input that jumped)."""
        self._check(self._s.CVodeReInit(self._mem, t, self._y), "CVodeReInit")

    def free(self) -> None:
        if self._mem:
            self._s.CVodeFree(byref(self._mem))
            self._x["SUNLinSolFree_Dense"](self._ls)
            self._x["SUNMatDestroy_Dense"](self._a)
            self._x["N_VDestroy_Serial"](self._y)
            self._x["SUNContext_Free"](byref(self._ctx))
            self._mem = c_void_p()

    def __del__(self) -> None:
        self.free()
