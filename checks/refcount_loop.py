"""The C-versus-Python equality tests in a loop, watched for references and memory that grow.

    python checks/refcount_loop.py [--rounds 10000] [--budget-s 3] [-k NAME]

A release CPython has no ``sys.gettotalrefcount`` (a debug build does, and it is used when
present).  Instead, each test of tests/test_speedups.py that compares a C path with its twin
without running a whole scenario is called in a loop, and between windows of rounds this watches:

- ``sys.getallocatedblocks()``: a leaked object is a block that stays (a missing ``Py_DECREF``
  on a new tuple, float or message);
- the reference counts of the objects the C code is given or hands out (None, True, False, the
  empty tuple, small ints, the CRC table and ``can.Message`` it was configured with): a
  ``Py_INCREF`` too many on a borrowed object leaves no block but counts up (on CPython 3.11;
  from 3.12 these singletons are immortal and their counts do not move);
- the collector's object count after a full collection (a cycle the collector cannot see).

Each test runs ``--rounds`` times (10,000), or as many rounds as fit in ``--budget-s`` seconds
when one round takes longer: those tests already make thousands of C calls a round (the codec
tests encode and decode hundreds of values of every signal, the rate watch thousands of samples),
so that a leak of one object a call shows as thousands of blocks a round.  A test leaks when
every window grows by at least half a block (or reference) a round and by 64 at least, the last by
at least half as much as the first, and the windows by one a round in all: a cache that fills grows
less and less, and stops; a leak does not (see FLOOR for what the 64 costs).
Exit 0 clean, 1 a leak.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import itertools
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
WINDOWS = 4  # measured windows after the warm-up (caches filled, lazy imports done)
# Each window must grow by this much at least: a test that takes a second a round runs five rounds
# a window, and numpy's and ctypes' caches still grow a few blocks a round there (26 to 74 blocks
# over 20 rounds of the RateWatch test); a leak in a C call grows by hundreds a round in every test
# (each makes hundreds of C calls a round: the RateWatch test builds 300 watchers), the cheap tests
# run thousands of rounds a window.  The cost: a leak of one block a round in a test that runs
# fewer than 128 rounds a window goes unseen.
FLOOR = 64


def equality_tests() -> list[tuple[str, Callable[[], None]]]:
    sys.path.insert(0, str(ROOT / "tests"))
    import pytest

    t: Any = importlib.import_module("test_speedups")  # (tests/ is not a package)

    if not t.sp.active():
        sys.exit("refcount_loop: the C extension is not built (python setup.py build_ext --inplace)")
    dbs = t.dbs._get_wrapped_function()()
    tests: list[tuple[str, Callable[[], None]]] = []
    for frame in t.FRAMES:
        tests.append((f"encoder {frame}", partial(t.test_the_c_encoder_gives_the_python_encoders_bytes, dbs, frame)))
        receiver = t.test_the_c_receiver_gives_the_python_receivers_codes_values_and_counts
        tests.append((f"receiver {frame}", partial(receiver, dbs, frame)))
    for fd in (False, True):
        tests.append((f"message fd={fd}", partial(t.test_a_c_made_message_is_an_ordinary_python_can_message, fd)))

    rows: Any = importlib.import_module("test_rows")  # (the log's C paths: their tests' own file)

    def packer() -> None:
        with pytest.MonkeyPatch.context() as mp:
            rows.test_the_c_packer_writes_the_python_writers_file_across_chunk_boundaries(mp)

    tests.append(("packer", packer))
    for module, name in (
        (rows, "test_the_c_frame_formatter_writes_the_python_formatters_json"),
        (t, "test_rate_watch_in_c_is_its_python_twin_nan_and_zero_rates_included"),
        (t, "test_the_c_finite_check_is_its_python_twin"),
        (rows, "test_json_rows_write_the_bytes_orjson_writes_a_message_at_a_time"),
        (t, "test_the_c_tracking_errors_and_trajectory_are_their_python_twins"),
        (t, "test_the_c_budget_closing_is_its_python_twin"),
        (rows, "test_the_c_row_reader_reads_what_orjson_reads"),
    ):
        tests.append((name.removeprefix("test_"), getattr(module, name)))
    loops: Any = importlib.import_module("test_loops")
    for name in (
        "test_the_row_tap_writes_the_rows_sample_writes_multi_rate_ends_included",
        "test_each_tap_does_its_hooks_per_step_part",
    ):
        tests.append((name.removeprefix("test_"), getattr(loops, name)))
    tests.append(("stretch bounds", partial(loops.test_a_stretch_is_refused_bad_bounds, None)))
    child: Any = importlib.import_module("test_child")  # (the frames' records for the log's child)
    tests.append(("frames' records", partial(child.test_frames_go_down_as_records_and_come_back_as_they_were, "c")))
    return tests


def watched() -> dict[str, object]:
    import can

    from testbench.can.e2e import CRC8_TABLE

    return {
        "None": None,
        "True": True,
        "False": False,
        "()": (),
        "0": 0,
        "1": 1,
        "CRC8_TABLE": CRC8_TABLE,
        "can.Message": can.Message,
    }


def sample(objects: dict[str, object]) -> dict[str, int]:
    gc.collect()
    out = {"blocks": sys.getallocatedblocks(), "gc objects": len(gc.get_objects())}
    if hasattr(sys, "gettotalrefcount"):  # a debug build
        out["total refcount"] = sys.gettotalrefcount()
    for name, obj in objects.items():
        out[f"refcount {name}"] = sys.getrefcount(obj)
    return out


def watch(name: str, fn: Callable[[], None], rounds: int, budget_s: float, objects: dict[str, object]) -> str | None:
    t0 = time.perf_counter()
    fn()
    per = max(time.perf_counter() - t0, 1e-9)
    n = max(WINDOWS * 5, min(rounds, int(budget_s / per)))
    window = max(1, n // WINDOWS)
    # warm-up, a window and at least 10 rounds: caches, lazy imports, numpy's ctypes types (a
    # RateWatch round made 17, 8, 4, -1, 1, 2 blocks in its first six windows of five), chunk buffers
    for _ in range(max(10, window)):
        fn()
    # what taking a sample itself leaves (the kept sample's dict and its large ints): measured
    # with no round between two samples, and taken off each window's growth
    idle = [sample(objects), sample(objects)]
    cost = {k: idle[1][k] - idle[0][k] for k in idle[0]}
    samples = [sample(objects)]
    for _ in range(WINDOWS):
        for _ in range(window):
            fn()
        samples.append(sample(objects))
    grown = []
    for key in samples[0]:
        steps = [b[key] - a[key] - cost[key] for a, b in itertools.pairwise(samples)]
        total = sum(steps)
        # a leak grows every window by about as much (one block or reference a round at least);
        # what fills a cache grows less and less, and stops
        steady = steps[-1] >= steps[0] / 2
        if all(s >= max(FLOOR, window // 2) for s in steps) and steady and total >= WINDOWS * window:
            grown.append(f"{key} +{total} over {WINDOWS * window} rounds")
    verdict = "LEAK " + "; ".join(grown) if grown else "ok"
    print(f"{name:72s} {WINDOWS * window:6d} rounds  {verdict}", flush=True)
    return verdict if grown else None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python checks/refcount_loop.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=10_000, help="rounds of each test (10000)")
    parser.add_argument("--budget-s", type=float, default=3.0, help="at most this long a test (3 s)")
    parser.add_argument("-k", default="", help="only the tests whose name holds this")
    args = parser.parse_args(argv)
    objects = watched()
    leaks = []
    t0 = time.monotonic()
    for name, fn in equality_tests():
        if args.k in name and watch(name, fn, args.rounds, args.budget_s, objects):
            leaks.append(name)
    print(f"refcount_loop: {'clean' if not leaks else f'{len(leaks)} leaking'} ({time.monotonic() - t0:.0f} s)")
    return 1 if leaks else 0


if __name__ == "__main__":
    sys.exit(main())
