"""The habit checks of checks/: the refcount loop finds a reference or an object that leaks each
round (through the C API, as a missing Py_DECREF would), and is quiet on a loop that leaks
nothing; the rehearsal's path holds each process of the drives rehearsal to one load of its
scenario, one resolution and one build.  (checks/sanitize.py runs in .ci/run: it builds
everything twice over, too long for the suite.)"""

import ctypes
import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _check(name: str):
    """checks/NAME.py as a module (checks/ is no package)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "checks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def refcount_loop():
    return _check("refcount_loop")


def test_a_reference_taken_and_never_given_back_is_a_leak(refcount_loop):
    incref = ctypes.pythonapi.Py_IncRef
    incref.argtypes = [ctypes.py_object]
    leaked = []

    def missing_decref():
        incref(None)  # what a C function that returns Py_None without Py_INCREF's twin does
        leaked.append(1)

    verdict = refcount_loop.watch("missing decref", missing_decref, 400, 5.0, refcount_loop.watched())
    assert verdict is not None and "refcount None" in verdict, verdict
    decref = ctypes.pythonapi.Py_DecRef
    decref.argtypes = [ctypes.py_object]
    for _ in leaked:  # (give them back)
        decref(None)


def test_an_object_kept_each_round_is_a_leak(refcount_loop):
    kept = []

    def leaking():
        kept.append(bytearray(64))  # a buffer no one frees: a block that stays

    verdict = refcount_loop.watch("kept", leaking, 400, 5.0, refcount_loop.watched())
    assert verdict is not None and "blocks" in verdict, verdict


def test_a_loop_that_frees_what_it_makes_is_clean(refcount_loop):
    def clean():
        data = [bytearray(64) for _ in range(10)]
        del data

    assert refcount_loop.watch("clean", clean, 400, 5.0, refcount_loop.watched()) is None


def test_the_c_message_maker_leaks_nothing(refcount_loop):
    """One of the equality tests, as the loop runs it (the whole loop: checks/refcount_loop.py)."""
    tests = dict(refcount_loop.equality_tests())
    assert len(tests) >= 20
    assert refcount_loop.watch("message", tests["message fd=True"], 2000, 5.0, refcount_loop.watched()) is None


@pytest.fixture(scope="module")
def rehearsal_path():
    return _check("rehearsal_path")


@pytest.fixture(scope="module")
def drives_rehearsal_path(built_fmus, rehearsal_path):
    """The PUMA drives system rehearsed for 0.05 s, every process traced (checks/rehearsal_path.py)."""
    return rehearsal_path.measure(duration_s=0.05)


# what each process of a rehearsal does once (module:function): load the scenario, work out who
# runs where, resolve its CAN settings (the SecOC key read with them) and read its DBC, build its bench
ONCE = (
    "testbench.scenario.loading:load",
    "testbench.hil.groups:remote_groups",
    "testbench.resolve:can_config",
    "testbench.resolve:dbc_path",
    "testbench.resolve:secoc_config",
    "testbench.can.config:load_dbc",
    "testbench.can.network:CanNetwork.__init__",
    "testbench.build:build_master",
    "testbench.build:build_system",
    "plant:load",  # (the arm's Pinocchio model: described on every side)
)
# the calls repeated with the arguments they had (the scenario's accessors aside): each FMU
# file's folder looked up twice (for its joint count, for its path: model_folder and is_path, 8)
# and the plant side's URDF lookup (the arm's model, the log's inputs); 75 on the plant side and
# 65 in each node before the scenario's parts were handed down (issue 45)
REPEATED = 9


def test_each_process_of_a_rehearsal_loads_resolves_and_builds_its_scenario_once(rehearsal_path, drives_rehearsal_path):
    """The plant side and each node process (the controller; the drive unit's six drives) make one
    LoadedScenario and hand it down: the scenario loaded once, its CAN settings, DBC and bench
    made once, each FMU entry resolved once (its FMU's build checked once a file), whatever layer
    needs them given them rather than finding them again."""
    result = drives_rehearsal_path
    assert result["report"].get("steps") == 100, result["report"]
    nodes = {n["argv"][n["argv"].index("--component") + 1]: n for n in result["nodes"] if n["argv"]}
    processes = {"plant side": result["plant"], **nodes}
    assert len(processes) == 3, result["nodes"]  # (each node process left its record)
    for name, rec in processes.items():
        assert rec["loaded"] == 1, (name, rec)
        calls = rec["calls"]
        assert {fn: calls.get(fn, 0) for fn in ONCE} == dict.fromkeys(ONCE, 1), name
        assert calls["testbench.resolve:component_fmu"] == 7, name  # (the controller and six drives)
        for reader in ("testbench.fmubuild:build", "testbench.components.fmu.archive:read_model_description"):
            assert calls[reader] == 2, (name, reader)  # (once a file: pid and drive)
        assert rehearsal_path.repeated(rec) <= REPEATED, (name, rec["repeats"])
