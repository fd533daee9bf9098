"""A closed loop of two FMI 2 FMUs, stepped by this master and by its peers, side by side (issue: systems).

The loop: the 1-DOF arm as a plant FMU (fmus/arm1dof_plant, C) and the PD controller FMU
(fmus/pd), pd.q <- arm.q, pd.v <- arm.v, arm.tau <- pd.tau, h = 1 ms, the arm released from
q0 = 1 rad toward the PD's target 0.  Stepped by:

  master        testbench's Master (two FMUComponents, direct wiring, no log, no bus); its clock
                (an observer) asks for the last step only (next_step), so the steps between run
                in one C call (StepPlan.run: docs/decisions/0054)
  master_sampled  the same with the clock sampled after every step, as an observer without
                next_step is (a Python call a step: one C call a step then)
  libcosim      libcosim through libcosimpy (PyPI), its fixed-step algorithm; integer ns steps;
                once as the OS schedules it (default) and once pinned with ``taskset -c 0``
  fmpy          FMPy's high-level FMU2Slave.setReal / doStep / getReal, as a user writes it by hand
  ctypes        the same calls through raw ctypes function pointers (argtypes unset, arrays built once)
  c_floor       a C program that dlopens both FMUs' binaries and loops (compiled here with gcc -O2)

Every case runs in its own process (``--case NAME``), each repeat interleaving the cases, and the
median microseconds per step of the stepping alone is reported (loading and instantiation
excluded); the final q of each case is printed beside it (libcosim's algorithm is Jacobi-like,
the master's Gauss-Seidel: they differ by a step of delay).  libcosim is optional: without
libcosimpy its rows say "not installed".  Run:
    python benchmarks/bench_peers.py [--steps N] [--repeats N] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

H_NS = 1_000_000
Q0 = 1.0
CASES = ("master", "master_sampled", "libcosim", "libcosim_pinned", "fmpy", "ctypes", "c_floor")


def _fmus() -> tuple[Path, Path]:
    from testbench import fmubuild

    return fmubuild.build("arm1dof_plant", 1, 2), fmubuild.build("pd", 1, 2)


def _vr(path: Path) -> dict[str, int]:
    from fmpy import read_model_description

    return {v.name: v.valueReference for v in read_model_description(str(path)).modelVariables}


def case_master(steps: int, every_step: bool = False) -> tuple[float, float]:
    from testbench.components.fmu import FMUComponent
    from testbench.master import Master

    arm_path, pd_path = _fmus()
    arm = FMUComponent("arm", arm_path, {"q0": Q0})
    pd = FMUComponent("pd", pd_path)
    m = Master([pd, arm], h_ns=H_NS, wiring={"pd.q_target": None, "pd.v_target": None})
    m.setup()
    for c in (arm, pd):
        c.load()
    timing = {}

    class Clock:  # the stepping alone: from the first sample (after initialization) to the last
        def start(self, master):
            pass

        def sample(self, t_ns):
            if t_ns == 0:
                timing["t0"] = time.perf_counter()
            elif t_ns == steps * H_NS:
                timing["t1"] = time.perf_counter()

        def event(self, *a):
            pass

        def finish(self, status):
            pass

    class LastStep(Clock):  # sampled at t0 (as every observer) and after the last step only
        def next_step(self, k):
            return steps - 1 if k < steps else 1 << 62

    m.observers.append(Clock() if every_step else LastStep())
    status = m.run(steps)
    assert status.ok, status.reason
    return (timing["t1"] - timing["t0"]) / steps, float(arm.view("q")[0])


def case_master_sampled(steps: int) -> tuple[float, float]:
    return case_master(steps, every_step=True)


def case_libcosim(steps: int) -> tuple[float, float]:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)  # (its debug lines would go to stdout)
    arm_path, pd_path = _fmus()
    va, vp = _vr(arm_path), _vr(pd_path)
    ex = CosimExecution.from_step_size(step_size=H_NS)  # integer ns
    pd = ex.add_local_slave(CosimLocalSlave(fmu_path=str(pd_path), instance_name="pd"))
    arm = ex.add_local_slave(CosimLocalSlave(fmu_path=str(arm_path), instance_name="arm"))
    ex.real_initial_value(arm, va["q0[1]"], Q0)
    ex.connect_real_variables(arm, va["q[1]"], pd, vp["q[1]"])
    ex.connect_real_variables(arm, va["v[1]"], pd, vp["v[1]"])
    ex.connect_real_variables(pd, vp["tau[1]"], arm, va["tau[1]"])
    ex.step(1)  # initialization and the first step outside the timing
    t0 = time.perf_counter()
    ok = ex.step(steps)
    t1 = time.perf_counter()
    assert ok
    q = _libcosim_real(ex, arm, va["q[1]"])
    return (t1 - t0) / steps, q


def _libcosim_real(ex, slave: int, vr: int) -> float:
    from libcosimpy.CosimObserver import CosimObserver

    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    ex.step(1)
    return float(obs.last_real_values(slave, [vr])[0])


def _slaves():
    from fmpy.fmi2 import FMU2Slave

    from testbench.components.fmu import archive as fmuarchive

    out = []
    for path, name in zip(_fmus(), ("arm", "pd"), strict=True):
        from fmpy import read_model_description

        md = read_model_description(str(path))
        unzip = fmuarchive.extract(path)
        s = FMU2Slave(
            guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name
        )
        s.instantiate()
        out.append((s, _vr(path), unzip))
    arm, pd = out[0], out[1]
    arm[0].setReal([arm[1]["q0[1]"]], [Q0])
    for s, _, _ in out:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
    return arm, pd


def case_fmpy(steps: int) -> tuple[float, float]:
    (arm, va, ua), (pd, vp, up) = _slaves()
    q_vr, v_vr, tau_vr = [va["q[1]"], va["v[1]"]], [vp["q[1]"], vp["v[1]"]], [vp["tau[1]"]]
    arm_tau = [va["tau[1]"]]
    h = H_NS * 1e-9
    t = 0.0
    t0 = time.perf_counter()
    for k in range(steps):
        pd.setReal(v_vr, arm.getReal(q_vr))
        pd.doStep(t, h)
        arm.setReal(arm_tau, pd.getReal(tau_vr))
        arm.doStep(t, h)
        t = (k + 1) * h
    t1 = time.perf_counter()
    q = arm.getReal([va["q[1]"]])[0]
    for s, u in ((arm, ua), (pd, up)):
        s.terminate()
        s.freeInstance()
        shutil.rmtree(u, ignore_errors=True)
    return (t1 - t0) / steps, q


def case_ctypes(steps: int) -> tuple[float, float]:
    import ctypes
    from ctypes import c_double, c_int, c_size_t, c_uint, c_void_p

    (arm, va, ua), (pd, vp, up) = _slaves()

    def fns(s):
        out = []
        for n in ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal"):
            f = s.dll[n]
            f.restype, f.argtypes = c_int, None
            out.append(f)
        return out, c_void_p(s.component)

    (a_set, a_step, a_get), ac = fns(arm)
    (p_set, p_step, p_get), pc = fns(pd)
    qv_vr = (c_uint * 2)(va["q[1]"], va["v[1]"])
    pd_in_vr = (c_uint * 2)(vp["q[1]"], vp["v[1]"])
    tau_vr, arm_tau_vr = (c_uint * 1)(vp["tau[1]"]), (c_uint * 1)(va["tau[1]"])
    qv, tau = (c_double * 2)(), (c_double * 1)()
    two, one, true = c_size_t(2), c_size_t(1), c_int(1)
    h = c_double(H_NS * 1e-9)
    t0 = time.perf_counter()
    for k in range(steps):
        t = c_double(k * H_NS * 1e-9)
        a_get(ac, qv_vr, two, qv)
        p_set(pc, pd_in_vr, two, qv)
        p_step(pc, t, h, true)
        p_get(pc, tau_vr, one, tau)
        a_set(ac, arm_tau_vr, one, tau)
        a_step(ac, t, h, true)
    t1 = time.perf_counter()
    a_get(ac, qv_vr, two, qv)
    q = qv[0]
    for s, u in ((arm, ua), (pd, up)):
        s.terminate()
        s.freeInstance()
        shutil.rmtree(u, ignore_errors=True)
    _ = ctypes
    return (t1 - t0) / steps, q


C_FLOOR = r"""
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...) {
    (void)e; (void)n; (void)s; (void)c; fprintf(stderr, "%s\n", m);
}

typedef struct {
    fmi2InstantiateTYPE *instantiate; fmi2SetupExperimentTYPE *setup; fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit_; fmi2SetRealTYPE *set; fmi2GetRealTYPE *get; fmi2DoStepTYPE *step;
    fmi2Component c;
} Fmu;

static void load(Fmu *f, const char *lib, const char *name, const char *guid, const char *dir) {
    static fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    void *h = dlopen(lib, RTLD_NOW | RTLD_LOCAL);
    if (!h) { fprintf(stderr, "%s\n", dlerror()); exit(2); }
    f->instantiate = (fmi2InstantiateTYPE *)dlsym(h, "fmi2Instantiate");
    f->setup = (fmi2SetupExperimentTYPE *)dlsym(h, "fmi2SetupExperiment");
    f->enter = (fmi2EnterInitializationModeTYPE *)dlsym(h, "fmi2EnterInitializationMode");
    f->exit_ = (fmi2ExitInitializationModeTYPE *)dlsym(h, "fmi2ExitInitializationMode");
    f->set = (fmi2SetRealTYPE *)dlsym(h, "fmi2SetReal");
    f->get = (fmi2GetRealTYPE *)dlsym(h, "fmi2GetReal");
    f->step = (fmi2DoStepTYPE *)dlsym(h, "fmi2DoStep");
    f->c = f->instantiate(name, fmi2CoSimulation, guid, dir, &cb, fmi2False, fmi2False);
    if (!f->c) { fprintf(stderr, "instantiate %s failed\n", name); exit(2); }
}

int main(int argc, char **argv) {
    /* argv: steps, arm lib, arm guid, pd lib, pd guid, then the value references:
       arm q, v, tau, q0; pd q, v, tau */
    long steps = atol(argv[1]), k;
    Fmu arm, pd;
    fmi2ValueReference aq[2], atau[1], aq0[1], pin[2], ptau[1];
    double qv[2], tau[1], q0 = 1.0, h = 1e-3;
    struct timespec t0, t1;
    load(&arm, argv[2], "arm", argv[3], "");
    load(&pd, argv[4], "pd", argv[5], "");
    aq[0] = atoi(argv[6]); aq[1] = atoi(argv[7]); atau[0] = atoi(argv[8]); aq0[0] = atoi(argv[9]);
    pin[0] = atoi(argv[10]); pin[1] = atoi(argv[11]); ptau[0] = atoi(argv[12]);
    arm.set(arm.c, aq0, 1, &q0);
    arm.setup(arm.c, fmi2False, 0.0, 0.0, fmi2False, 0.0); pd.setup(pd.c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    arm.enter(arm.c); pd.enter(pd.c); arm.exit_(arm.c); pd.exit_(pd.c);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (k = 0; k < steps; k++) {
        double t = k * h;
        arm.get(arm.c, aq, 2, qv);
        pd.set(pd.c, pin, 2, qv);
        pd.step(pd.c, t, h, fmi2True);
        pd.get(pd.c, ptau, 1, tau);
        arm.set(arm.c, atau, 1, tau);
        arm.step(arm.c, t, h, fmi2True);
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    arm.get(arm.c, aq, 2, qv);
    printf("%.9g %.17g\n", ((t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec)) / steps, qv[0]);
    return 0;
}
"""


def case_c_floor(steps: int) -> tuple[float, float]:
    from fmpy import read_model_description

    from testbench.fmubuild import compiler, fmi_headers

    arm_path, pd_path = _fmus()
    va, vp = _vr(arm_path), _vr(pd_path)
    with tempfile.TemporaryDirectory(prefix="bench-peers-") as tmp:
        tmp = Path(tmp)
        (tmp / "floor.c").write_text(C_FLOOR)
        exe = tmp / "floor"
        subprocess.run(
            [compiler(), "-O2", f"-I{fmi_headers()}", str(tmp / "floor.c"), "-o", str(exe), "-ldl"],
            check=True,
            capture_output=True,
            text=True,
        )
        libs = []
        for p in (arm_path, pd_path):
            md = read_model_description(str(p))
            z = zipfile.ZipFile(p)
            name = next(n for n in z.namelist() if n.startswith("binaries/") and n.endswith(".so"))
            lib = tmp / Path(name).name
            lib.write_bytes(z.read(name))
            libs += [str(lib), md.guid]
        refs = [va["q[1]"], va["v[1]"], va["tau[1]"], va["q0[1]"], vp["q[1]"], vp["v[1]"], vp["tau[1]"]]
        out = subprocess.run([str(exe), str(steps), *libs, *map(str, refs)], check=True, capture_output=True, text=True)
        per_step, q = out.stdout.split()
        return float(per_step), float(q)


def have_libcosim() -> bool:
    try:
        import libcosimpy  # noqa: F401
    except ImportError:
        return False
    return True


def run_case(name: str, steps: int) -> dict:
    """One case in a fresh process (pinned with taskset for libcosim_pinned); its figures."""
    case = "libcosim" if name == "libcosim_pinned" else name
    cmd = [sys.executable, __file__, "--case", case, "--steps", str(steps)]
    if name == "libcosim_pinned":
        if shutil.which("taskset") is None:
            return {"error": "taskset not found"}
        cmd = ["taskset", "-c", "0", *cmd]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        return {"error": (p.stderr.strip().splitlines() or ["failed"])[-1]}
    return json.loads(p.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--case", choices=[c for c in CASES if c != "libcosim_pinned"], help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.case:
        per_step, q = globals()[f"case_{args.case}"](args.steps)
        print(json.dumps({"s_per_step": per_step, "q_final": q}))
        return 0
    _fmus()  # built once, before any timing
    cases = [c for c in CASES if have_libcosim() or not c.startswith("libcosim")]
    samples: dict[str, list[float]] = {c: [] for c in cases}
    finals: dict[str, float] = {}
    errors: dict[str, str] = {}
    for _ in range(args.repeats):
        for c in cases:
            r = run_case(c, args.steps)
            if "error" in r:
                errors[c] = r["error"]
                continue
            samples[c].append(r["s_per_step"] * 1e6)
            finals[c] = r["q_final"]
    med = {c: statistics.median(v) for c, v in samples.items() if v}
    out = {
        "steps": args.steps,
        "repeats": args.repeats,
        "cpus": os.cpu_count(),
        "median_us_per_step": med,
        "q_final": finals,
        "errors": errors,
        "not_installed": [] if have_libcosim() else ["libcosim", "libcosim_pinned"],
    }
    if "master" in med:
        out["ratios"] = {f"{c}/master": med[c] / med["master"] for c in med if c != "master"}
    if "master" in med and "c_floor" in med:
        out["master_per_c_floor"] = med["master"] / med["c_floor"]  # (target, issue 40: <= 3)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"two FMI 2 FMUs (arm1dof_plant + pd), h = 1 ms, {args.steps} steps, median of {args.repeats}:")
    for c in CASES:
        if c in med:
            ratio = f"{med[c] / med['master']:7.2f}x the master" if "master" in med and c != "master" else ""
            print(f"  {c:<16} {med[c]:9.3f} us/step  {ratio:>22}   q_final {finals[c]:+.3e}")
        elif c in errors:
            print(f"  {c:<16} failed: {errors[c]}")
        else:
            print(f"  {c:<16} not installed (pip install libcosimpy)")
    if "master_per_c_floor" in out:
        print(f"  the master per the C floor: {out['master_per_c_floor']:.2f}x  [<= 3x]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
