"""The rehearsal's path through the code: how often one rehearsal loads, resolves and builds its
scenario, in each of its processes, and which modules the loaded scenario passes through.

    python checks/rehearsal_path.py [SCENARIO] [--duration S] [--json] [-- MORE REHEARSE OPTIONS]

Runs ``testbench rehearse SCENARIO --duration S --json`` (default: the PUMA drives system, 0.05 s)
with every process of the rehearsal traced (``sys.setprofile``): the plant side in this process,
each node process as a child started through this file (``--child``, in place of ``python -m
testbench``).  The master's steps are not traced (``Master.run``, ``ControllerNode.run``: the
profiler is off while they run), so the per-step loop keeps its pace; everything before and after
is.  For each process it reports:

- ``calls``: the calls of each function (and method) of the scenario loader,
  testbench/resolve.py, testbench/build.py and testbench/hil/groups.py, and of the readers those
  call (the DBC, the SecOC key, an FMU's build check and model description, a Pinocchio model):
  how many times the scenario is loaded, resolved and built;
- ``repeats``: of those calls, the ones with arguments the function had already been called with
  in the process (a value by its value, an object by its identity): the same thing found again
  (``repeated``: their sum, the scenario's own accessors aside);
- ``loaded``: how many LoadedScenario objects the process made (one: loaded once);
- ``modules``: the modules whose functions are handed the LoadedScenario (as an argument; the
  scenario's own methods, called on it, aside);
- ``entries``: by module, the calls that hand it in from another module; ``re-entries`` are
  those after a module's first: each one the scenario climbing back up to a layer above and
  being handed down again.

Nothing here asserts: tests/test_checks.py holds a rehearsal to its figures.  Exit 0 when the
rehearsal ran and every process left its record, 1 when not.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import functools
import io
import json
import os
import runpy
import sys
import tempfile
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DRIVES = ROOT / "scenarios" / "systems" / "puma560_drives.yaml"

# the functions counted: every function of these modules ...
COUNTED_MODULES = ("testbench.scenario.loading", "testbench.resolve", "testbench.build", "testbench.hil.groups")
# ... and the readers beneath them (module:qualified name)
COUNTED_FUNCTIONS = (
    "testbench.can.config:load_dbc",
    "testbench.can.secoc:load_key",
    "testbench.can.network:CanNetwork.__init__",
    "testbench.fmubuild:build",
    "testbench.fmubuild:build_folder",
    "testbench.ecubuild:build_ecu",
    "testbench.components.fmu.archive:read_model_description",
    "testbench.execution:run_info",
    "testbench.execution:run_inputs",
    "plant:load",
)
# the scenario's own accessors: its methods, and its arm's name
ACCESSORS = ("testbench.scenario.loading:LoadedScenario.", "testbench.scenario.loading:arm_name")
# the calls during which nothing is traced: the master's steps (and a shorthand controller node's)
QUIET = (("testbench.master", "Master", "run"), ("testbench.hil.node", "ControllerNode", "run"))
_VARARGS, _VARKEYWORDS = 0x04, 0x08  # (CPython's code flags)


class Tracer:
    """The profile function: counts, per process, what the module docstring lists."""

    def __init__(self) -> None:
        self.calls: Counter[str] = Counter()
        self.seen: set[tuple] = set()  # (function, its arguments' keys) of the counted calls
        self.repeats: Counter[str] = Counter()  # function -> calls with arguments it had before
        self.entries: Counter[str] = Counter()  # module -> calls handing the scenario in from another
        self.handed: Counter[str] = Counter()  # "caller -> callee" module pairs, calls
        self.loaded: set[int] = set()  # ids of the LoadedScenario objects seen
        self.counted = set(COUNTED_FUNCTIONS)
        self.kept: list[list] = []

    def __call__(self, frame, event, arg) -> None:
        if event != "call":
            return
        module = frame.f_globals.get("__name__", "")
        if not module.startswith(("testbench", "plant")):
            return
        code = frame.f_code
        if "<" in code.co_qualname:  # (a comprehension, a lambda, a function's own helper)
            return
        n = code.co_argcount + code.co_kwonlyargcount
        n += bool(code.co_flags & _VARARGS) + bool(code.co_flags & _VARKEYWORDS)
        local = frame.f_locals if n else {}
        args = [local.get(var) for var in code.co_varnames[:n]]
        name = f"{module}:{code.co_qualname}"
        if module in COUNTED_MODULES or name in self.counted:
            self.calls[name] += 1
            key = (name, *map(_key, args))
            self.kept.append(args)  # (alive until the record: an identity is not taken again)
            if key in self.seen:
                self.repeats[name] += 1
            self.seen.add(key)
        for var, value in zip(code.co_varnames[:n], args, strict=True):
            if type(value).__name__ != "LoadedScenario":
                continue
            self.loaded.add(id(value))
            if var == "self":  # (the scenario's own methods: where it is, not where it goes)
                continue
            caller = _caller(frame)
            if caller != module:
                self.entries[module] += 1
                self.handed[f"{caller} -> {module}"] += 1
            else:
                self.entries.setdefault(module, 0)
            return

    def record(self, argv: list[str]) -> dict:
        entries = dict(sorted(self.entries.items()))
        return {
            "argv": argv,
            "loaded": len(self.loaded),
            "calls": dict(sorted(self.calls.items())),
            "repeats": dict(sorted(self.repeats.items())),
            "modules": sorted(entries),
            "entries": entries,
            "re-entries": sum(max(0, e - 1) for e in entries.values()),
            "handed": dict(sorted(self.handed.items())),
        }


def _caller(frame) -> str:
    """The module that called frame's function, this file's stand-ins aside (traced_node)."""
    back = frame.f_back
    while back is not None and back.f_globals.get("__name__") == __name__:
        back = back.f_back
    return back.f_globals.get("__name__", "") if back is not None else ""


def _key(value) -> object:
    """An argument as a repeat is told by: a value by its value, any other object by its identity
    (the same LoadedScenario, the same component)."""
    if value is None or isinstance(value, str | int | float | Path):
        return value
    if isinstance(value, tuple):
        return tuple(map(_key, value))
    return (type(value).__name__, id(value))


@contextlib.contextmanager
def quiet_while_stepping(tracer: Tracer) -> Iterator[None]:
    """Inside the block, the profiler is off while QUIET's methods run and on again after; the
    methods are given back after it."""
    import importlib

    given_back = []
    for module, cls, method in QUIET:
        owner = getattr(importlib.import_module(module), cls)
        original = getattr(owner, method)

        @functools.wraps(original)
        def quiet(*args, _original=original, **kwargs):
            sys.setprofile(None)
            try:
                return _original(*args, **kwargs)
            finally:
                sys.setprofile(tracer)

        setattr(owner, method, quiet)
        given_back.append((owner, method, original))
    try:
        yield
    finally:
        for owner, method, original in given_back:
            setattr(owner, method, original)


def child(out: Path, argv: list[str]) -> None:
    """A node process of the rehearsal, traced: ``python -m testbench ARGV``, its record written
    to out when it exits."""
    tracer = Tracer()
    atexit.register(lambda: out.write_text(json.dumps(tracer.record(argv))))
    sys.argv = ["testbench", *argv]
    with quiet_while_stepping(tracer):
        sys.setprofile(tracer)
        runpy.run_module("testbench", run_name="__main__", alter_sys=True)


def measure(scenario: Path = DRIVES, duration_s: float = 0.05, more: tuple[str, ...] = ()) -> dict:
    """The rehearsal of scenario for duration_s, traced: {"exit": its exit code, "report": its
    JSON report, "plant": the plant side's record, "nodes": each node process's record}."""
    from testbench import cli
    from testbench.hil import rehearse

    with tempfile.TemporaryDirectory(prefix="rehearsal-path-") as tmp:
        folder = Path(tmp)
        made = rehearse.node_command

        def traced_node(*args, **kwargs) -> list[str]:
            cmd = made(*args, **kwargs)
            assert cmd[1:3] == ["-m", "testbench"], cmd  # (what --child stands in for)
            out = folder / f"node-{len(list(folder.glob('node-*')))}.json"
            out.touch()
            return [cmd[0], __file__, "--child", str(out), "--", *cmd[3:]]

        argv = ["rehearse", str(scenario), "--duration", repr(duration_s), "-o", str(folder / "run.mcap")]
        argv += ["--json", *more]
        tracer = Tracer()
        rehearse.node_command = traced_node
        stdout = io.StringIO()
        try:
            with quiet_while_stepping(tracer), contextlib.redirect_stdout(stdout):
                sys.setprofile(tracer)
                code = cli.main(argv)
        finally:
            sys.setprofile(None)
            rehearse.node_command = made
        nodes = []
        for path in sorted(folder.glob("node-*.json")):
            text = path.read_text()
            nodes.append(json.loads(text) if text else {"argv": None, "missing": str(path.name)})
        try:
            report = json.loads(stdout.getvalue())
        except ValueError:
            report = {"output": stdout.getvalue()[-2000:]}
        return {"exit": code, "report": report, "plant": tracer.record(argv), "nodes": nodes}


def said(result: dict) -> str:
    """The figures as a reader takes them in: per process, its counts, then the modules."""
    lines = [f"rehearsal: exit {result['exit']}, status {result['report'].get('status')}"]
    for name, rec in [("plant side", result["plant"])] + [(_node_name(n), n) for n in result["nodes"]]:
        if "missing" in rec:
            lines.append(f"\n{name}: no record (the process did not exit by itself)")
            continue
        lines.append(
            f"\n{name}: {rec['loaded']} LoadedScenario, through {len(rec['modules'])} modules, "
            f"{sum(rec['entries'].values())} entries, {rec['re-entries']} re-entries; "
            f"{repeated(rec)} calls repeated"
        )
        lines.append("  calls (repeated)  function")
        lines += [f"  {calls:5d} ({rec['repeats'].get(fn, 0):3d})    {fn}" for fn, calls in rec["calls"].items()]
        entries = ", ".join(f"{m.removeprefix('testbench.')} {e}" for m, e in rec["entries"].items())
        lines.append(f"  entries: {entries}")
    return "\n".join(lines)


def repeated(rec: dict) -> int:
    """A record's repeated calls, the scenario's own accessors aside (``loaded.dt_ns``,
    ``arm_name(spec)`` are asked for again and again: they are the scenario, not something found
    from it)."""
    return sum(n for fn, n in rec["repeats"].items() if not fn.startswith(ACCESSORS))


def _node_name(rec: dict) -> str:
    argv = rec.get("argv") or []
    return f"node {argv[argv.index('--component') + 1]}" if "--component" in argv else "node"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--child"]:
        child(Path(argv[1]), argv[3:])  # (--child OUT -- ARGS...)
        return 0
    more: list[str] = []
    if "--" in argv:
        more, argv = argv[argv.index("--") + 1 :], argv[: argv.index("--")]
    p = argparse.ArgumentParser(description="how often one rehearsal loads, resolves and builds its scenario")
    p.add_argument("scenario", nargs="?", default=str(DRIVES))
    p.add_argument("--duration", type=float, default=0.05, help="s of the rehearsal (default 0.05)")
    p.add_argument("--json", action="store_true", help="the records as JSON")
    args = p.parse_args(argv)
    result = measure(Path(args.scenario), args.duration, tuple(more))
    print(json.dumps(result, indent=1) if args.json else said(result))
    whole = result["report"].get("status") is not None and all("missing" not in n for n in result["nodes"])
    return 0 if whole else 1


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
