"""The habit checks of checks/: the refcount loop finds a reference or an object that leaks each
round (through the C API, as a missing Py_DECREF would), and is quiet on a loop that leaks
nothing.  (checks/sanitize.py runs in .ci/run: it builds everything twice over, too long for the
suite.)"""

import ctypes
import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def refcount_loop():
    spec = importlib.util.spec_from_file_location("refcount_loop", ROOT / "checks" / "refcount_loop.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["refcount_loop"] = module
    spec.loader.exec_module(module)
    return module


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
