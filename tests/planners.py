"""The analytic PD planners' C for the tests, the very sources the FMUs are built from: the plans'
structures as ctypes mirrors (CPlan, CRampPlan), the planners as shared libraries (the session
fixtures planner_lib and ramp_lib, which conftest.py makes visible), and one step of a built-in
1-joint FMU through FMPy's own calls (OneStep)."""

from __future__ import annotations

import ctypes
import subprocess
from pathlib import Path

import pytest

from testbench import fmubuild

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(__file__).resolve().parent / "data"


class CPlan(ctypes.Structure):
    """Mirror of Plan in fmus/analytic_pd/planner.c."""

    _fields_ = [
        (n, ctypes.c_double)
        for n in "t0 td theta0 omega0 theta_d omega_d u lam kappa f rs omega_end gamma_eq3_per_m".split()
    ] + [("branch", ctypes.c_int), ("reachable", ctypes.c_int), ("iterations", ctypes.c_int)]


class CRampPlan(ctypes.Structure):
    """Mirror of RampPlan in fmus/analytic_pd_ramp/ramp.h."""

    _fields_ = [(n, ctypes.c_double) for n in "t0 td theta0 omega0 theta_d omega_d lam alpha0 jerk0".split()]


class OneStep:
    """A 1-joint built-in FMU stepped through FMPy's own FMI calls, one fresh instance a call:
    ``OneStep(model, fmi)(params, inputs, h, outputs)`` sets the parameters, initializes, sets
    the inputs, takes one doStep of h s from 0 and returns the outputs' values (names as in the
    model description: "q[1]", "t_target")."""

    def __init__(self, model: str, fmi: int) -> None:
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave

        path = str(fmubuild.build(model, 1, fmi))
        self.md = read_model_description(path)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.unzip = extract(path)
        self.fmi = fmi
        self.cls = FMU2Slave if fmi == 2 else FMU3Slave

    def __call__(self, params: dict, inputs: dict, h: float, outputs: list[str]) -> list[float]:
        md, vr = self.md, self.vr
        fmu = self.cls(guid=md.guid, unzipDirectory=self.unzip, modelIdentifier=md.coSimulation.modelIdentifier)
        set_, get_ = (fmu.setReal, fmu.getReal) if self.fmi == 2 else (fmu.setFloat64, fmu.getFloat64)
        fmu.instantiate()
        if self.fmi == 2:
            fmu.setupExperiment(startTime=0.0)
        if params:
            set_([vr[n] for n in params], list(params.values()))
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        set_([vr[n] for n in inputs], list(inputs.values()))
        fmu.doStep(0.0, h)
        values = get_([vr[n] for n in outputs])
        fmu.terminate()
        fmu.freeInstance()
        return list(values)


def c_library(out_dir: Path, model: str, api: str) -> ctypes.CDLL:
    """tests/data/<api>.c, which includes fmus/<model>'s own sources, as a shared library."""
    out = out_dir / f"{model}.so"
    flags = ["-shared", "-fPIC", "-O2", f"-I{ROOT / 'fmus' / model}"]
    subprocess.run([fmubuild.compiler(), *flags, str(DATA / f"{api}.c"), "-o", str(out), "-lm"], check=True)
    return ctypes.CDLL(str(out))


@pytest.fixture(scope="session")
def ramp_lib(tmp_path_factory):
    """The ramp-setpoint PD's C planner, the very source the FMU is built from, as a library."""
    lib = c_library(tmp_path_factory.mktemp("ramp"), "analytic_pd_ramp", "ramp_api")
    d, p = ctypes.c_double, ctypes.POINTER(CRampPlan)
    lib.api_ramp_plan.restype = ctypes.c_int
    lib.api_ramp_plan.argtypes = [p, d, d, d, d, d, d, d]
    lib.api_ramp_state.restype = None
    lib.api_ramp_state.argtypes = [p, d, ctypes.POINTER(d), ctypes.POINTER(d)]
    lib.api_ramp_accel.restype = d
    lib.api_ramp_accel.argtypes = [p, d]
    lib.api_ramp_setpoint.restype = None
    lib.api_ramp_setpoint.argtypes = [p, d, ctypes.POINTER(d), ctypes.POINTER(d)]
    return lib


@pytest.fixture(scope="session")
def planner_lib(tmp_path_factory):
    """The analytic PD's C planner and Lambert W, the very sources the FMU is built from, as a library."""
    lib = c_library(tmp_path_factory.mktemp("planner"), "analytic_pd", "planner_api")
    lib.api_lambert_w.restype = ctypes.c_double
    lib.api_lambert_w.argtypes = [ctypes.c_int, ctypes.c_double]
    lib.api_plan.restype = ctypes.c_int
    lib.api_plan.argtypes = [ctypes.POINTER(CPlan)] + [ctypes.c_double] * 9
    lib.api_plan_state.argtypes = [
        ctypes.POINTER(CPlan),
        ctypes.c_double,
        ctypes.POINTER(ctypes.c_double),
        ctypes.POINTER(ctypes.c_double),
    ]
    return lib
