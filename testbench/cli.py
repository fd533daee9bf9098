"""The ``testbench`` command line (DESIGN.md, command line contract).

Exit codes: 0 ok (a run: its verdict passed); 1 the run or a check failed (the log is still
written and marked); 2 bad input (a line per problem naming the file, field or line, or the
``--set`` option, and what was expected; no traceback); 130 interrupted (SIGINT, SIGTERM, SIGHUP:
the log finished and marked).  With ``--json`` an error is also one JSON object on stdout.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import signal
import sys
from pathlib import Path

from .errors import BadInput, RunFailed

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


@contextlib.contextmanager
def _interruptible():
    """SIGTERM and SIGHUP end a run as Ctrl-C does: the master stops, the log is finished and
    marked interrupted, and the command exits 130 (DESIGN.md, command line contract).  The
    running master stops after the step it is in (master.interrupt); a second signal, or one
    outside the loop, raises KeyboardInterrupt where it lands."""
    from .master import interrupt

    def stop(signum, frame):
        why = "" if signum == signal.SIGINT else f"stopped by {signal.Signals(signum).name}"
        if not interrupt(why or "interrupted by the user"):
            raise KeyboardInterrupt(why)

    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own usage errors are bad input too: exit 2
        self.print_usage(sys.stderr)
        self.exit(EXIT_BAD_INPUT, f"testbench: error: {message}\n")


def _fmt(x: float, width: int = 10, prec: int = 5) -> str:
    return f"{x:{width}.{prec}f}" if isinstance(x, float) and math.isfinite(x) else f"{'-':>{width}}"


def print_table(result, out=None) -> None:
    out = sys.stdout if out is None else out  # (the stdout of the call, not of the import)
    errs = result.errors
    single = bool(errs.rows) and len(errs.rows[0].q) == 1
    if not errs.rows:
        print("no targets reached", file=out)
    else:
        head = f"{'target':>6} {'t [s]':>8}"
        if single:
            head += f" {'q_target':>10} {'q':>10} {'v_target':>10} {'v':>10}"
        head += f" {'|dq| [rad]':>11} {'|dv| [rad/s]':>13}"
        print(head, file=out)
        for r, qe, ve, scored in zip(errs.rows, errs.q_err, errs.v_err, errs.scored):
            line = f"{r.index:>6} {r.t_ns * 1e-9:8.3f}"
            if single:
                line += f" {_fmt(r.q_target[0])} {_fmt(r.q[0])} {_fmt(r.v_target[0])} {_fmt(r.v[0])}"
            line += f" {_fmt(qe, 11)} {_fmt(ve, 13)}" + ("" if scored else "   (initial state: not in the mean)")
            print(line, file=out)
        n = sum(errs.scored)
        pad = 6 + 1 + 8 + (44 if single else 0)
        print(f"{'mean over ' + str(n) + ' targets':<{pad}} {_fmt(errs.mean_q, 11)} {_fmt(errs.mean_v, 13)}", file=out)
        if not single:
            print("(errors per target: the largest over the joints)", file=out)
    print_tracking(result.tracking, out)
    print_events(result.event_counts, result.events, out)
    print_can(result.can, out)
    s = result.status
    rtf = result.real_time_factor
    print(
        f"{result.steps} steps, {result.sim_s:.3f} s simulated in {s.wall_s:.3f} s wall ({rtf:.0f}x real time)"
        + (f"; log {result.log_path}" if result.log_path else ""),
        file=out,
    )
    if not s.ok:
        print(f"run {s.status}: {s.reason}", file=out)
    print_verdict(result.checks, out)


def print_tracking(tracking: dict | None, out=None) -> None:
    """Per joint, the tracking metrics against the trajectory (rad, s)."""
    out = sys.stdout if out is None else out  # (the stdout of the call, not of the import)
    if not tracking:
        return
    print(f"tracking  {'joint':>5} {'max |e| [rad]':>14} {'RMS e [rad]':>12} {'final e [rad]':>14} {'settled [s]':>12}"
          f"  (band)", file=out)
    for j in range(len(tracking["max_tracking_error"])):
        settle = tracking["settling_time"][j]
        print(f"{'':8}  {j + 1:>5} {tracking['max_tracking_error'][j]:14.6f} {tracking['rms_tracking_error'][j]:12.6f} "
              f"{tracking['final_tracking_error'][j]:14.6f} {'never' if settle is None else f'{settle:.3f}':>12}"
              f"  ({tracking['band'][j]:.4g} rad)", file=out)


# the safety reactions and faults a run reports with their times
_SAFETY = ("watchdog", "watchdog_cleared", "bus_overload", "instability", "tracking_limit", "nonfinite", "failure",
           "fault", "deadline_miss")


def print_events(counts: dict, events: list, out=None) -> None:
    """Events by kind, then the safety reactions and faults with their times."""
    out = sys.stdout if out is None else out  # (the stdout of the call, not of the import)
    shown = {k: n for k, n in sorted(counts.items()) if k != "can_summary"}
    print("events: " + (", ".join(f"{k} {n}" for k, n in shown.items()) or "none"), file=out)
    timed = [e for e in events if e["kind"] in _SAFETY]
    for e in timed[:12]:
        d = e["detail"]
        what = d.get("reason") or d.get("node") or d.get("bus") or ", ".join(d.get("signals", [])) or ""
        extra = f" ({d['kind']}{' on' if d.get('active') else ' off'})" if e["kind"] == "fault" and "kind" in d else ""
        print(f"  {e['t']:9.3f} s  {e['kind']}{extra}" + (f": {what}" if what else ""), file=out)
    if len(timed) > 12:
        print(f"  ... {len(timed) - 12} more (the log has them all)", file=out)


def print_can(can: dict | None, out=None) -> None:
    """Per bus: frames sent, lost, corrupted, rejected; measured load; the analysis' worst case."""
    out = sys.stdout if out is None else out  # (the stdout of the call, not of the import)
    if not can or not can.get("summary"):
        return
    summary = can["summary"]
    rejected = sum(n for k, n in summary.get("errors", {}).items() if not k.startswith("bus/"))
    schedule = {b["bus"]: b for b in can.get("schedule", [])}
    for name, b in summary["buses"].items():
        sched = schedule.get(name)
        worst = sched["worst"] if sched else None
        analysis = ""
        if sched:
            analysis = f"; analysis: needs {100 * sched['load']:.0f} %"
            if worst and worst.get("response_s") is not None:
                analysis += f", slowest frame {worst['frame']} {1e3 * worst['response_s']:.3f} of {1e3 * worst['period_s']:.3f} ms"
        print(f"CAN {name}: {b['frames']} frames sent, {b['overflow']} lost to overload, {b['deferred']} deferred; "
              f"load mean {100 * b['mean_load']:.0f} %, peak {100 * b['max_load']:.0f} %{analysis}", file=out)
    print(f"CAN links: {summary['dropped']} dropped, {summary['corrupted']} corrupted, {rejected} rejected by receivers, "
          f"{summary['watchdog_trips']} watchdog trips", file=out)


def print_verdict(checks: list, out=None) -> None:
    out = sys.stdout if out is None else out  # (the stdout of the call, not of the import)
    from .verify import print_checks

    failed = [c for c in checks if not c.ok]
    print(f"verdict: {'PASS' if not failed else 'FAIL'}", file=out)
    print_checks(checks, out)


def _progress_printer():
    """A progress bar on a terminal (tqdm, on stderr); None when stderr is not one."""
    if not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    bar = None

    def progress(k: int, n: int) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=n, unit="step", unit_scale=True, file=sys.stderr, leave=False, dynamic_ncols=True)
        bar.update(k - bar.n)
        if k >= n:
            bar.close()

    return progress


def _load(path, overrides):
    """A scenario, its warnings on stderr."""
    from . import scenario

    loaded = scenario.load(path, overrides or [])
    for w in loaded.warnings:
        print(f"testbench: warning: {w}", file=sys.stderr)
    return loaded


def _isolation_options(p) -> None:
    p.add_argument("--isolate", action="store_true",
                   help="step the controller FMU (every FMU of a components: system) in a child process, so that "
                        "its crash (segfault, abort, exit) or hang is a failed run with the reason, and the log "
                        "complete (= --set controller.isolate=true; costs a few us a step, docs/ROBUSTNESS.md)")
    p.add_argument("--step-timeout", type=float, metavar="S",
                   help="with --isolate: a doStep longer than S wall-clock seconds is a hang (default 10; "
                        "= --set controller.step_timeout=S)")


def _isolation_overrides(args, path) -> list[str]:
    """--isolate and --step-timeout as --set overrides: of the controller, or of every FMU of a
    components: system."""
    if args.step_timeout is not None and not args.isolate:
        raise BadInput("--step-timeout: only with --isolate (an FMU in this process cannot be stopped mid-step)")
    if not args.isolate:
        return []
    from . import scenario

    spec = scenario.load(path, args.set or []).spec
    prefixes = ["controller"] if spec.components is None else \
        [f"components.{i}" for i, c in enumerate(spec.components) if c.fmu is not None]
    extra = []
    for prefix in prefixes:
        extra.append(f"{prefix}.isolate=true")
        if args.step_timeout is not None:
            extra.append(f"{prefix}.step_timeout={args.step_timeout!r}")
    return extra


def _say_crash(log: Path) -> None:
    """A fatal signal (an FMU's segfault in this process) is said in one line, not in silence."""
    from .speedups import speedups

    text = (f" (an FMU crashed in this process?); {log} holds what was written before: testbench verify --partial "
            f"{log}; --isolate makes a crashing FMU a failed run\n")
    if speedups is not None:
        speedups.install_crash_message(text)
    else:
        import faulthandler

        faulthandler.enable()


def _live_option(p) -> None:
    p.add_argument("--live", nargs="?", const="", metavar="HOST:PORT",
                   help="serve the run over the Foxglove WebSocket protocol while it runs, the same topics as the "
                        "log (default 127.0.0.1:8765; port 0: any free one); open it in Foxglove with "
                        "Open connection > Foxglove WebSocket")


@contextlib.contextmanager
def _live_server(args):
    """The --live server, said on stderr, stopped at the end (None without --live)."""
    if getattr(args, "live", None) is None:
        yield None
        return
    from .viz.live import LiveServer, parse_address

    host, port = parse_address(args.live)
    server = LiveServer(host, port)
    print(f"testbench: live on ws://{server.host}:{server.port} (Foxglove: Open connection > Foxglove WebSocket)",
          file=sys.stderr, flush=True)
    try:
        yield server
    finally:
        server.stop()


def cmd_foxglove_layout(args) -> int:
    """A Foxglove layout for a scenario's runs (or a log's run, or a one-joint run)."""
    from .viz import layout

    if args.source is None:
        shape = layout.RunShape(["joint1"])
    elif args.source.endswith(".mcap"):
        from .recorded import RecordedRun

        from .recorded import meta_json

        rec = RecordedRun(args.source)
        shape = layout.shape_of_resolved(rec.scenario, Path(args.source).stem,
                                         meta_json(rec.meta, "components", rec.path, "[]"))
    else:
        shape = layout.shape_of(_load(args.source, args.set))
    text = layout.build(shape).to_json()
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text + "\n")
    print(f"testbench: wrote {out} ({len(shape.joints)} joint(s): {', '.join(shape.joints)}; "
          f"buses: {', '.join(shape.buses) or 'none'}); in Foxglove: Layouts > Import from file", file=sys.stderr)
    return EXIT_OK


def cmd_run(args) -> int:
    from .execution import run

    loaded = _load(args.scenario, (args.set or []) + _isolation_overrides(args, args.scenario))
    log = Path(args.output) if args.output else Path("runs") / f"{Path(args.scenario).stem}.mcap"
    if args.realtime_factor is not None and not args.realtime_factor > 0:
        raise BadInput(f"--realtime-factor: expected a number > 0, got {args.realtime_factor}")
    _say_crash(log)
    with _interruptible(), _live_server(args) as live:
        result = run(loaded, log, progress=None if args.json else _progress_printer(), live=live,
                     realtime_factor=args.realtime_factor)
    if args.json:
        from .log import json_value

        print(json.dumps(json_value(result.as_dict()), allow_nan=False, default=str))
    else:
        print_table(result)
    if result.status.status == "interrupted":
        if not args.json:
            print(f"testbench: interrupted ({result.status.reason}); the log is finished and marked", file=sys.stderr)
        return EXIT_INTERRUPTED
    if not result.passed:
        if not args.json:
            if not result.status.ok:
                print(f"testbench: run {result.status.status}: {result.status.reason}", file=sys.stderr)
            failed = ", ".join(c.name for c in result.checks if not c.ok)
            print(f"testbench: verdict FAIL ({failed})", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


# Seed 000's published figures (mean absolute error over the Table I targets after the first).
SEED_000 = {
    ("allen2011-table1", "analytic_pd"): (0.0037, 0.0195),
    ("allen2011-impulses", "analytic_pd"): (0.0029, 0.0335),
    ("allen2011-table1", "hermite_pd"): (0.0493, 1.0448),
    ("allen2011-impulses", "hermite_pd"): (0.0493, 1.0448),
}


def _worst(values) -> float | None:
    vals = [abs(v) for v in values or [] if v is not None]
    return max(vals) if vals else None


def _compare_plan(path, own, args) -> list[tuple[str, str, str]]:
    """The pairings of one scenario, as (row label, component, FMU): --controllers swap the
    shorthand's controller (the scenario's own by default); each --swap NAME=FMU swaps one FMU
    component of any system, after a row of the scenario as it is.  A --swap is checked before
    any run: NAME an FMU component, the new FMU's ports fitting the wiring (BadInput naming it)."""
    fmu_names = [c.name for c in own.components if c.fmu is not None]
    if not args.swap:
        if not own.shorthand:
            raise BadInput(f"{path}: --controllers swaps the controller of a plant: + controller: scenario; this one is "
                           f"a components: system: --swap NAME=FMU swaps one of its FMUs ({', '.join(fmu_names)})")
        return [(c, "controller", c) for c in (args.controllers or [own.spec.controller.fmu])]
    plan = [("own", fmu_names[0] if fmu_names else "", next((c.fmu for c in own.components if c.fmu), ""))]
    if not fmu_names:
        raise BadInput(f"{path}: --swap: the scenario has no FMU component to swap")
    for swap in args.swap:
        name, eq, fmu = swap.partition("=")
        name, fmu = name.strip(), fmu.strip()
        if not eq or not name or not fmu:
            raise BadInput(f"--swap {swap}: expected NAME=FMU (an FMU component's name, a built-in or a path)")
        if name not in fmu_names:
            raise BadInput(f"--swap {swap}: {path} has no FMU component {name!r} (its FMU components: "
                           f"{', '.join(fmu_names)})")
        _check_swap(path, own, name, fmu, swap, args.set or [])
        plan.append((f"{name}={Path(fmu).stem if fmu.endswith('.fmu') else fmu}", name, fmu))
    return plan


def _check_swap(path, own, name: str, fmu: str, swap: str, sets: list) -> None:
    """The swapped bench built, not run: the new FMU found and its ports wired, or BadInput."""
    from . import scenario
    from .execution import build_master

    i = next(k for k, c in enumerate(own.components) if c.name == name)
    key = ".".join(map(str, own.component_loc(i)))
    try:
        loaded = scenario.load(path, [f"{key}.fmu={fmu}", f"{key}.params={{}}", "expect={}"] + sets)
        build_master(loaded)
    except BadInput as e:
        raise BadInput(f"--swap {swap}: {e}") from None


def cmd_compare(args) -> int:
    """Every scenario with every controller; a pairing that cannot run is a row of its own."""
    from . import scenario
    from .execution import run

    rows = []
    out_dir = Path(args.output)
    if args.swap and args.controllers:
        raise BadInput("--swap and --controllers: give one (--controllers A is --swap controller=A)")
    owns = {path: _load(path, args.set) for path in args.scenarios}  # bad input in a scenario: exit 2 at once
    plans = {path: _compare_plan(path, own, args) for path, own in owns.items()}  # and in a --swap, before any run
    for path, own in owns.items():
        for label, component, fmu in plans[path]:
            name = own.spec.name or Path(path).stem
            row = {"scenario": name, "controller": label, "status": "error", "verdict": "fail",
                   "mean_q_error": None, "mean_v_error": None, "max_tracking_error": None,
                   "final_tracking_error": None}
            seed = SEED_000.get((name, Path(fmu).stem)) if component == "controller" else None
            row["seed_mean_q_error"], row["seed_mean_v_error"] = seed if seed else (None, None)
            # the scenario's own FMU keeps its parameters and expectations; another one runs with
            # its defaults, judged by how the run ends and its safety reactions only
            key = own.component_loc(next(i for i, c in enumerate(own.components) if c.name == component))
            key = ".".join(map(str, key))
            foreign = fmu != next(c.fmu for c in own.components if c.name == component)
            overrides = [f"{key}.fmu={fmu}"] + ([f"{key}.params={{}}", "expect={}"] if foreign else [])
            stem = Path(fmu).stem if component == "controller" else f"{component}-{Path(fmu).stem}"
            log = out_dir / f"{Path(path).stem}-{stem}.mcap"
            try:
                result = run(scenario.load(path, overrides + (args.set or [])), log)
            except (BadInput, RunFailed) as e:
                row["reason"] = str(e)
                rows.append(row)
                continue
            t = result.tracking or {}
            row.update({"status": result.status.status, "verdict": "pass" if result.passed else "fail",
                        "mean_q_error": result.errors.mean_q, "mean_v_error": result.errors.mean_v,
                        "max_tracking_error": _worst(t.get("max_tracking_error")),
                        "final_tracking_error": _worst(t.get("final_tracking_error")),
                        "expectations": "own" if not foreign else "none (another controller)", "log": str(log)})
            rows.append(row)
    if args.json:
        from .log import json_value

        print(json.dumps(json_value(rows), allow_nan=False, default=lambda x: None))
    else:
        tracking = any(r["max_tracking_error"] is not None for r in rows)
        head = f"{'scenario':<26} {'controller':<12} {'|dq| [rad]':>11} {'|dv| [rad/s]':>13} {'seed |dq|':>10} {'seed |dv|':>10}"
        if tracking:
            head += f" {'max |e| [rad]':>14} {'final |e|':>10}"
        print(head + "  verdict", file=sys.stdout)
        for r in rows:
            seed_q = f"{r['seed_mean_q_error']:10.4f}" if r["seed_mean_q_error"] is not None else f"{'':>10}"
            seed_v = f"{r['seed_mean_v_error']:10.4f}" if r["seed_mean_v_error"] is not None else f"{'':>10}"
            line = (f"{r['scenario']:<26} {r['controller']:<12} {_fmt(r['mean_q_error'], 11)} {_fmt(r['mean_v_error'], 13)} "
                    f"{seed_q} {seed_v}")
            if tracking:
                line += f" {_fmt(r['max_tracking_error'], 14, 6)} {_fmt(r['final_tracking_error'], 10, 6)}"
            verdict = r["verdict"].upper() + ("" if r["status"] in ("ok", "error") else f" (run {r['status']})")
            if r["status"] == "error":
                verdict = f"ERROR: {r['reason']}"
            print(f"{line}  {verdict}")
        print(f"(means over the targets after the first; tracking: the worst joint; logs in {out_dir}/)")
    return EXIT_OK if all(r["verdict"] == "pass" for r in rows) else EXIT_FAILED


def cmd_sweep(args) -> int:
    """Every run of every scenario (its sweep: block, or the scenario once) on a pool of workers."""
    import os

    from .campaign import expand, run_sweep, scenario_files

    runs = []
    for path in scenario_files(args.scenarios):
        runs += expand(path, (args.set or []) + _isolation_overrides(args, path))
    ids = [r.id for r in runs]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise BadInput(f"two scenarios give runs of the same id ({', '.join(dup[:3])}): their files share a name; "
                       f"sweep them into separate -o folders")
    if args.run_timeout is not None and not args.run_timeout > 0:
        raise BadInput(f"--run-timeout: expected seconds > 0, got {args.run_timeout}")
    if args.run_timeout is not None and args.dask:
        raise BadInput("--run-timeout is the local pool's (a Dask worker cannot stop a run in its thread); "
                       "leave it out with --dask")
    workers = args.workers or os.cpu_count() or 1
    if workers < 1:
        raise BadInput(f"--workers: expected at least 1, got {workers}")
    out_dir = Path(args.output)
    bar = None
    if not args.json and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=len(runs), unit="run", file=sys.stderr, dynamic_ncols=True)
    failed = 0

    def on_row(row: dict) -> None:
        nonlocal failed
        failed += row["verdict"] != "pass"
        if bar is not None:
            bar.set_postfix_str(f"{failed} failed", refresh=False)
            bar.update(1)

    try:
        with _interruptible():
            result = run_sweep(runs, out_dir, workers=workers, run_timeout=args.run_timeout,
                               junit=Path(args.junit) if args.junit else None, resume=not args.no_resume,
                               on_row=on_row, executor="dask" if args.dask else "local", dask_address=args.dask)
    finally:
        if bar is not None:
            bar.close()
    rows = result.rows
    n_pass = sum(r["verdict"] == "pass" for r in rows)
    if args.json:
        from .log import json_value

        print(json.dumps(json_value({"runs": len(rows), "passed": n_pass, "failed": len(rows) - n_pass,
                                      "resumed": result.resumed, "files": {k: str(v) for k, v in result.files.items()},
                                      "rows": rows}), allow_nan=False, default=lambda x: None))
    else:
        for r in rows:
            if r["verdict"] != "pass":
                print(f"FAIL  {r['id']}  {'; '.join(r['failures'])[:300]}")
        print(f"{len(rows)} runs: {n_pass} passed, {len(rows) - n_pass} failed"
              + (f" ({result.resumed} resumed from their logs)" if result.resumed else ""))
        print(f"summary: {result.files['summary_csv']}, {result.files['summary_json']}"
              + (f"; JUnit: {result.files['junit']}" if "junit" in result.files else "") + f"; logs in {out_dir / 'runs'}/")
    return EXIT_OK if result.passed else EXIT_FAILED


def cmd_verify(args) -> int:
    from .verify import print_checks, verify

    checks = verify(Path(args.log), Path(args.expect) if args.expect else None, partial=args.partial)
    if args.json:
        print(json.dumps({"passed": all(c.ok for c in checks),
                          "checks": [{"name": c.name, "ok": c.ok, "value": c.value, "expected": c.expected} for c in checks]}))
    else:
        print_checks(checks, sys.stdout)
    return EXIT_OK if all(c.ok for c in checks) else EXIT_FAILED


def cmd_export(args) -> int:
    from .can.export import export

    n = export(Path(args.log), args.format, Path(args.output))
    print(f"wrote {n} frames to {args.output} ({args.format})")
    return EXIT_OK


def _print_rehearsal(result, as_json: bool, extra: dict | None = None) -> None:
    from .log import json_value

    d = json_value({**result.as_dict(), **(extra or {})})  # NaN (no target reached yet) as null
    if as_json:
        print(json.dumps(d, allow_nan=False, default=lambda x: None))
        return
    j, late = d["jitter_us"], d["late_us"]

    def us(x) -> str:  # the percentiles come from 1 us bins: below the first bin's edge is "< 1 us"
        return "< 1 us" if x < 1 else f"{x:.0f} us"

    print(f"{d['steps']} steps paced at {d.get('period_us', 0):.0f} us: period jitter p50 {us(j['p50'])}, "
          f"p99 {us(j['p99'])}, max {j['max']:.0f} us; lateness max {late['max']:.0f} us; "
          f"{d['deadline_misses']} deadline misses")
    rt = d.get("realtime") or {}
    if "priority" in rt or "memory" in rt or "cpu" in rt:  # what --realtime (and --cpu) obtained
        print("realtime: " + "; ".join(f"{k} {rt[k]}" for k in ("priority", "memory", "cpu", "gc") if k in rt))
    if d.get("miss_causes"):
        print("deadline misses by measured cause: " + "; ".join(
            f"{n} {cause}" for cause, n in sorted(d["miss_causes"].items(), key=lambda x: -x[1])))
    f = d["frames"]
    print(f"commands: {f['commands_received']} received, {f['lost']} lost, {f['late']} late; "
          f"{f['watchdog_trips']} watchdog trips; {f['overloaded_steps']} overloaded steps")
    if d.get("mean_q_error") is None or (isinstance(d["mean_q_error"], float) and math.isnan(d["mean_q_error"])):
        print("targets: none reached in the time run")
    else:
        print(f"targets: mean |dq| {d['mean_q_error']:.5f} rad, mean |dv| {d['mean_v_error']:.5f} rad/s")
    if d.get("nodes"):
        print("nodes: " + ", ".join(f"{name} (exit {code})" for name, code in d["nodes"].items()))
    print(f"status {d['status']}{': ' + d['reason'] if d['reason'] else ''}; bus {d['bus']}; log {d['log']}")


def cmd_node(args) -> int:
    from .hil.node import ControllerNode
    from .replay import parse_params
    from .can.dbcgen import BENCH_DBC

    signals = {}
    for a in args.signal or []:
        key, eq, value = a.partition("=")
        if not eq:
            raise BadInput(f"--signal {a}: expected PORT[k]=FRAME.SIGNAL (k from 1), e.g. q[1]=SENSOR_1.q_1")
        signals[key] = value
    ready = lambda: print(f"testbench node: ready on {args.bus}", file=sys.stderr, flush=True)  # noqa: E731
    if args.component is not None or args.fmu.endswith((".yaml", ".yml")):
        # FMU components of a scenario's bench, as the scenario gives them; options add to it
        from .hil.node import component_node

        if args.component is None:
            raise BadInput(f"{args.fmu}: a scenario: --component NAME says which of its FMU components to run")
        loaded = _load(args.fmu, args.set)
        if not loaded.shorthand:  # a system's components: a master of theirs, stepped on SYNC
            from .hil.groups import remote_groups
            from .hil.node import run_system_node

            for option in ("param", "signal", "dbc", "period"):
                if getattr(args, option):
                    raise BadInput(f"--{option}: a system's node takes it from the scenario (--set changes it there)")
            (names,) = remote_groups(loaded, args.component.replace(",", "+"), option="--component")
            result = run_system_node(loaded, names, args.bus, Path(args.log) if args.log else None, ready=ready,
                                     priority=args.realtime, duration_s=args.duration)
            print(json.dumps({"status": result.status, "reason": result.reason, "steps": result.steps,
                              "received": result.received, "sent": result.sent, "lost": result.lost,
                              "errors": result.errors}))
            return EXIT_OK if result.status == "ok" else EXIT_FAILED
        c = component_node(loaded, args.component)
        params = {**c.params, **parse_params(args.param)}
        node = ControllerNode(c.fmu, args.bus, Path(args.dbc) if args.dbc else c.dbc,
                              args.period if args.period is not None else c.period_s, params, {**c.signals, **signals},
                              Path(args.log) if args.log else None, name=c.name)
    else:
        if args.set:
            raise BadInput("--set: with a scenario (testbench node SCENARIO --component NAME --set KEY=VALUE)")
        fmu = Path(args.fmu)
        if not fmu.is_file():
            from . import fmus as builtin

            fmu = builtin.build(args.fmu, args.joints, args.fmi)
        node = ControllerNode(fmu, args.bus, Path(args.dbc) if args.dbc else BENCH_DBC,
                              args.period if args.period is not None else 0.002,
                              parse_params(args.param), signals, Path(args.log) if args.log else None)
    result = node.run(args.duration, ready=ready, priority=args.realtime)
    print(json.dumps({"status": result.status, "reason": result.reason, "steps": result.steps,
                      "received": result.received, "sent": result.sent, "lost": result.lost, "errors": result.errors}))
    return EXIT_OK if result.status == "ok" else EXIT_FAILED


def cmd_hil(args) -> int:
    from .hil.hil import run_hil

    from .hil.groups import remote_groups

    loaded = _load(args.scenario, args.set)
    remote = tuple(n for g in remote_groups(loaded, args.remote) for n in g)
    log = Path(args.output) if args.output else Path("runs") / f"{Path(args.scenario).stem}-hil.mcap"
    with _live_server(args) as live:
        result = run_hil(loaded, args.bus, args.duration, log, cpu=args.cpu, priority=args.realtime, live=live,
                         remote=remote)
    return _hil_verdict(result, loaded, args)


def cmd_rehearse(args) -> int:
    from .hil.rehearse import rehearse

    loaded = _load(args.scenario, args.set)
    log = Path(args.output) if args.output else Path("runs") / f"{Path(args.scenario).stem}-rehearsal.mcap"
    with _live_server(args) as live:
        result = rehearse(loaded, args.duration, log, Path(args.node_log) if args.node_log else None,
                          realtime=args.realtime, cpu=args.cpu, live=live, transport=args.transport, remote=args.remote)
    return _hil_verdict(result, loaded, args)


def _hil_verdict(result, loaded, args) -> int:
    """The rehearsal's report and verdict (verify's checks on its log, as testbench run's).  A run cut
    short by --duration is judged by how it ended and its safety reactions only (within the budgets
    the scenario gives them): the scenario's other expectations speak of the whole run.  Exit 0 pass, 1 fail, 130 stopped by Ctrl-C or SIGTERM."""
    from .verify import SAFETY_EVENTS, verify

    checks, note = [], ""
    if result.log_path is not None and result.log_path.is_file():
        short = args.duration is not None and round(args.duration * 1e9) < loaded.n_steps * loaded.dt_ns
        if short and loaded.spec.expect:
            note = (f"expectations not checked: --duration {args.duration:g} s ends the run before the scenario's "
                    f"{loaded.spec.duration:g} s")
            # what still holds of a part of the run: the budgets (max) of its safety reactions
            budgets = {k: {"max": b["max"]} for k, b in (loaded.spec.expect.get("events") or {}).items()
                       if k in SAFETY_EVENTS and isinstance(b, dict) and b.get("max") is not None}
            checks = verify(result.log_path, expect={"events": budgets} if budgets else {})
        else:
            checks = verify(result.log_path)
    passed = all(c.ok for c in checks)
    if args.json:
        _print_rehearsal(result, True, extra={"verdict": "pass" if passed else "fail", "note": note or None,
                                              "checks": [{"name": c.name, "ok": c.ok, "value": c.value,
                                                          "expected": c.expected} for c in checks]})
    else:
        _print_rehearsal(result, False)
        if note:
            print(note)
        if checks:
            print_verdict(checks)
    if result.status.status == "interrupted":
        return EXIT_INTERRUPTED
    if not passed or result.status.status != "ok":
        if not args.json:
            print(f"testbench: verdict FAIL ({', '.join(c.name for c in checks if not c.ok) or result.status.status})",
                  file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def cmd_replay(args) -> int:
    from .replay import parse_params, replay

    from .replay import DEFAULT_RTOL

    rtol = 0.0 if args.exact else (DEFAULT_RTOL if args.rtol is None else args.rtol)
    tol = 0.0 if args.exact else args.tol
    result = replay(Path(args.log), Path(args.fmu) if args.fmu else None, tol, parse_params(args.param), rtol=rtol,
                    component=args.component)
    d = result.divergence
    if args.json:
        print(json.dumps({"steps": result.steps, "fmu": result.fmu, "compared": result.compared, "rtol": rtol, "tol": tol,
                          "max_abs_difference": result.max_abs_difference if d is None else None,
                          "divergence": None if d is None else {"t": d.t, "signal": d.signal, "recorded": d.recorded,
                                                               "replayed": d.replayed}}))
    elif d is None:
        same = ("identical" if result.max_abs_difference == 0 else
                f"within the tolerance (largest difference {result.max_abs_difference:.3g}; rtol {rtol:g}, tol {tol:g})")
        print(f"replayed {result.steps} steps through {result.fmu}: {', '.join(result.compared)} {same}")
    else:
        print(f"diverged at t={d.t:.6f} s on {d.signal}: recorded {d.recorded!r}, replayed {d.replayed!r} "
              f"(after {result.steps} steps; rtol {rtol:g}, tol {tol:g})")
    return EXIT_OK if d is None else EXIT_FAILED


def cmd_report(args) -> int:
    from .report import report

    joints = None
    if args.joints:
        try:
            joints = [int(x) for x in args.joints.split(",")]
        except ValueError:
            raise BadInput(f"--joints {args.joints}: expected joint numbers from 1, e.g. --joints 1,3") from None
    formats = tuple(f.strip() for f in args.format.split(",") if f.strip())
    for p in report([Path(p) for p in args.logs], Path(args.output), joints, formats, args.family):
        print(p)
    return EXIT_OK


def cmd_fmus(args) -> int:
    from . import fmus

    if args.action == "list":
        for spec in fmus.models():
            versions = ", ".join(f"{v}.0" for v in spec.fmi_versions)
            print(f"{spec.name:<14} {spec.kind:<10} joints {','.join(map(str, spec.joints)):<8} FMI {versions:<8}  "
                  f"{spec.description}")
        return EXIT_OK
    out = Path(args.output) if args.output else None
    if not args.models:
        fmus.build_all(out, force=args.force, progress=print)
        return EXIT_OK
    for model in args.models:  # a built-in name, or a model folder anywhere (model.toml + model.c)
        if (fmus.SOURCE_DIR / model / "model.toml").is_file() and not Path(model).is_dir():
            fmus.build_every(fmus.model_spec(model), out, force=args.force, progress=print)
        elif Path(model).is_dir():
            if out is not None:
                raise BadInput(f"-o: a model folder ({model}) is built into its own corner of the build cache; "
                               f"-o is for the built-in controllers")
            fmus.build_every(fmus.folder_spec(Path(model)), force=args.force, progress=print, folder=True)
        else:
            known = ", ".join(m.name for m in fmus.models())
            raise BadInput(f"{model}: neither a built-in model ({known}) nor a model folder (model.toml + model.c)")
    return EXIT_OK


def cmd_new(args) -> int:
    from .scaffold import new_controller

    written = new_controller(Path(args.folder))
    for p in written:
        print(p)
    print(f"testbench: wrote a PD controller to edit ({written[0].parent}) and a scenario that runs it: "
          f"testbench run {written[-1]}", file=sys.stderr)
    return EXIT_OK


def make_parser() -> argparse.ArgumentParser:
    from .version import __version__

    p = _Parser(prog="testbench", description="Co-simulation testbench for robot-arm controllers.")
    p.add_argument("--version", action="version", version=f"testbench {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    r = sub.add_parser("run", help="run a scenario, print its errors and its verdict",
                       description="Run a scenario: plant and controller FMU (or a components: system of any "
                                   "number of plants and FMUs, each at its own rate), targets, trajectory, impulses and "
                                   "faults from the YAML file, or an SSP system (.ssp or .ssd) as it stands; write the "
                                   "MCAP log; print each target's position and velocity "
                                   "error and their means, the tracking errors per joint, the events, the CAN buses' "
                                   "load and losses, and the verdict: the checks of the scenario's expect: block and "
                                   "of unplanned safety reactions (testbench verify's, on the log).  Exit 0 the verdict "
                                   "passed, 1 it failed (the log is written and marked), 2 bad input, 130 interrupted.")
    r.add_argument("scenario", help="scenario YAML file, or an SSP file (.ssp, .ssd)")
    r.add_argument("-o", "--output", metavar="LOG.mcap", help="MCAP log to write (default: runs/<scenario name>.mcap)")
    r.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a scenario value, e.g. --set controller.params.lock_steps=10 or --set dt=0.001 "
                        "(value parsed as YAML; repeatable)")
    _isolation_options(r)
    _live_option(r)
    r.add_argument("--realtime-factor", type=float, metavar="X",
                   help="hold the run to X times real time (1: real time), e.g. to watch it with --live")
    r.add_argument("--json", action="store_true",
                   help="print one JSON object: verdict and checks, per-target errors, means, tracking, event counts, "
                        "CAN summary and schedule, steps, wall time, real-time factor (errors too are JSON)")
    r.set_defaults(func=cmd_run)

    c = sub.add_parser("compare", help="run scenarios with several controllers and print their errors side by side",
                       description="Run every scenario with each controller and print the mean target errors beside "
                                   "seed 000's, the tracking errors and each run's verdict.  The scenario's own "
                                   "controller keeps its parameters and expectations; another controller runs with its "
                                   "defaults and is judged by how its run ends and its safety reactions.  A pairing "
                                   "that cannot run is reported in its row.  Exit 0 every verdict passed, 1 otherwise, "
                                   "2 bad input in a scenario or a --swap.")
    c.add_argument("scenarios", nargs="+", help="scenario YAML files")
    c.add_argument("--controllers", nargs="+", metavar="FMU",
                   help="built-in names or .fmu paths (default: each scenario's own controller)")
    c.add_argument("--swap", action="append", metavar="NAME=FMU",
                   help="a row with the FMU component NAME of any system swapped for FMU (a built-in, a model folder "
                        "or a .fmu path), after the scenario's own row; its ports are checked against the wiring "
                        "before any run (repeatable; --controllers A is --swap controller=A)")
    c.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a value in every run (repeatable)")
    c.add_argument("-o", "--output", default="runs", metavar="DIR", help="where the logs go (default: runs)")
    c.add_argument("--json", action="store_true", help="print the rows as one JSON array")
    c.set_defaults(func=cmd_compare)

    sw = sub.add_parser("sweep", help="run scenarios and their sweep: blocks on a pool of workers; CSV, JSON, JUnit",
                        description="Run every run of every scenario (a folder: every *.yaml below it): the grid x zip x "
                                    "random runs of its sweep: block, or the scenario once.  Writes DIR/runs/<id>.mcap, "
                                    "DIR/summary.csv (one row a run: id, the varied values, verdict, metrics), "
                                    "DIR/summary.json and with --junit a JUnit XML report (one testcase a run).  A run "
                                    "whose complete log of the same resolved scenario is in DIR/runs is not run again.  "
                                    "A failing, crashing or timed-out run is recorded and the sweep goes on.  Exit 0 "
                                    "every run passed its verdict, 1 some did not, 2 bad input (a bad sweep block).")
    sw.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="scenario YAML files or folders")
    sw.add_argument("-o", "--output", default="runs/sweep", metavar="DIR", help="output folder (default: runs/sweep)")
    sw.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: the CPU count)")
    sw.add_argument("--dask", metavar="ADDRESS", help="run on a Dask cluster: tcp://HOST:PORT, or local to start a "
                                                      "LocalCluster (pip install '.[dask]')")
    sw.add_argument("--junit", metavar="FILE", help="write a JUnit XML report")
    sw.add_argument("--run-timeout", type=float, metavar="S", help="a run past S wall-clock seconds is stopped and failed")
    sw.add_argument("--no-resume", action="store_true", help="run every run, even those whose logs are complete")
    sw.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a value in every scenario (repeatable)")
    _isolation_options(sw)
    sw.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    sw.set_defaults(func=cmd_sweep)

    v = sub.add_parser("verify", help="check a recorded log and the run's expectations",
                       description="Check a log (testbench log of this contract version, CRCs, complete flag, the run "
                                   "ended as expected, no unplanned safety reaction) and the expectations of the "
                                   "scenario's expect: block or of --expect FILE. "
                                   "Exit 0 all pass, 1 a check failed, 2 unreadable or not a testbench log.")
    v.add_argument("log", metavar="LOG.mcap")
    v.add_argument("--expect", metavar="FILE", help="YAML file of expectations (instead of the scenario's expect:)")
    v.add_argument("--partial", action="store_true", help="verify what a truncated log holds")
    v.add_argument("--json", action="store_true", help="print the checks as one JSON object")
    v.set_defaults(func=cmd_verify)

    rr = sub.add_parser("replay", help="feed a log's recorded controller inputs to an FMU and compare its commands",
                        description="Open loop, step by step: the recorded inputs of an FMU component (/controller/io, "
                                    "or /NAME/io with --component NAME) into the "
                                    "recorded FMU or --fmu OTHER.fmu; its commands against the recorded ones, within "
                                    "tol + rtol * (the signal's largest recorded magnitude). "
                                    "Exit 0 within it, 1 diverged (first divergence reported), 2 bad input.")
    rr.add_argument("log", metavar="LOG.mcap")
    rr.add_argument("--component", default="controller", metavar="NAME",
                    help="the FMU component of a system's log to replay, from /NAME/io (default: controller)")
    rr.add_argument("--fmu", metavar="OTHER.fmu", help="another build of the controller, with the same ports")
    rr.add_argument("--rtol", type=float, metavar="R",
                    help="allowed difference relative to each command's largest recorded magnitude (default 1e-9: "
                         "another CPU's or compiler's last bits)")
    rr.add_argument("--tol", type=float, default=0.0, metavar="X", help="allowed absolute difference, added (default 0)")
    rr.add_argument("--exact", action="store_true", help="require the recorded bits (rtol and tol 0)")
    rr.add_argument("--param", action="append", metavar="NAME=VALUE", help="override an FMU parameter of the run")
    rr.add_argument("--json", action="store_true")
    rr.set_defaults(func=cmd_replay)

    nd = sub.add_parser("node", help="run a controller FMU (or a system's FMU components) as a CAN node on the wall clock",
                        description="Open the bus, map the FMU's inputs and outputs onto the DBC by signal name, and step "
                                    "the FMU on every SYNC frame (the end of the plant side's cycle), sending its command "
                                    "frames with end-to-end protection.  A system's components (SCENARIO --component "
                                    "NAME[+NAME...]) run as their scenario routes them (its wiring, DBC and can.signals; "
                                    "physical links as the rig's I/O frames), from the scenario's start to its end.  "
                                    "SIGINT/SIGTERM stop it cleanly.  Prints a JSON "
                                    "summary; exit 0 ok, 1 the FMU failed, 2 bad input (e.g. a bus that cannot be opened).")
    nd.add_argument("fmu", metavar="FMU|SCENARIO", help="an .fmu file, or a built-in controller name (then --joints); "
                                                        "or a scenario with --component NAME")
    nd.add_argument("--component", metavar="NAME[+NAME...]",
                    help="run the scenario's FMU component NAME as it gives it: its FMU, parameters, period, DBC and "
                         "can.signals (--param, --signal, --period and --dbc override, for the shorthand's controller); "
                         "a system's components joined by + run in one process")
    nd.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a value of the scenario")
    nd.add_argument("--bus", required=True, metavar="SPEC", help="INTERFACE:CHANNEL, e.g. socketcan:vcan0 or remote:127.0.0.1:54701")
    nd.add_argument("--dbc", metavar="FILE", help="default: the bench DBC")
    nd.add_argument("--period", type=float, metavar="S",
                    help="the FMU's step, s (default 0.002, or the component's period in its scenario)")
    nd.add_argument("--param", action="append", metavar="NAME=VALUE", help="an FMU parameter (value read as YAML)")
    nd.add_argument("--signal", action="append", metavar="PORT[k]=FRAME.SIGNAL",
                    help="map an input element (k from 1), e.g. --signal q[1]=SENSOR_1.q_1")
    nd.add_argument("--log", metavar="LOG.mcap", help="write what the node saw and sent")
    nd.add_argument("--duration", type=float, metavar="S", help="stop after S wall-clock seconds (default: until stopped)")
    nd.add_argument("--joints", type=int, default=1, help="joints of a built-in controller (default 1)")
    nd.add_argument("--fmi", type=int, choices=[2, 3], default=3, help="FMI version of a built-in controller")
    nd.add_argument("--realtime", action="store_true", help="ask for SCHED_FIFO where permitted")
    nd.set_defaults(func=cmd_node)

    for name, func, text in (
        ("hil", cmd_hil, "run a scenario's plant, events and log paced to the wall clock against the nodes on a bus"),
        ("rehearse", cmd_rehearse, "start the scenario's remote components as node processes and a hil run against "
                                   "them over loopback"),
    ):
        h = sub.add_parser(name, help=text, description=text + ".  Reports period jitter (p50/p99/max), deadline misses "
                           "with their measured causes, command frames lost and late, the target errors and the verdict (as "
                           "testbench run's: a deadline miss fails it unless the scenario's expect: events: deadline_miss "
                           "allows it; a run cut short by --duration by how it ended and its safety reactions only).  Ctrl-C or SIGTERM ends the "
                           "run and finishes the log (complete, status interrupted).  Exit 0 the verdict passed, 1 it failed, "
                           "2 bad input, 130 interrupted.")
        h.add_argument("scenario", metavar="SCENARIO.yaml")
        h.add_argument("--remote", action="append", metavar="NAME[+NAME...][,...]",
                       help="the FMU components that run as nodes on the bus: a comma between node processes, + between "
                            "the components of one (globs allowed: 'ctrl,drive*'); default: the components with the same "
                            "ecu: share one, else the controller")
        if name == "hil":
            h.add_argument("--bus", required=True, metavar="SPEC", help="INTERFACE:CHANNEL, e.g. socketcan:vcan0 or remote:127.0.0.1:54701")
        else:
            h.add_argument("--node-log", metavar="LOG.mcap", help="the node's own log (several nodes: LOG-<node>.mcap)")
            h.add_argument("--transport", choices=["udp", "remote"], default="udp",
                           help="between the plant and the node on 127.0.0.1: udp (a datagram a frame, no server; "
                                "default) or remote (python-can-remote's WebSocket server)")
        h.add_argument("--cpu", type=int, metavar="N", help="pin the loop to CPU N where permitted")
        h.add_argument("--realtime", action="store_true", help="ask for SCHED_FIFO where permitted (the node too, with rehearse)")
        h.add_argument("--duration", type=float, metavar="S", help="wall-clock seconds to run (default: the scenario's duration)")
        h.add_argument("-o", "--output", metavar="LOG.mcap", help=f"default: runs/<scenario>-{'hil' if name == 'hil' else 'rehearsal'}.mcap")
        h.add_argument("--set", action="append", default=[], metavar="key=value", help="override a scenario value")
        _live_option(h)
        h.add_argument("--json", action="store_true")
        h.set_defaults(func=func)

    fl = sub.add_parser("foxglove-layout", help="write a Foxglove layout for a scenario's runs",
                        description="Write a Foxglove layout (JSON; Foxglove: Layouts > Import from file): per joint q "
                                    "and v against the controller's reference, torque commanded and applied, CAN load per "
                                    "bus, the 3D arm (/robot on /tf) and the Log panel (/log).  SOURCE: a scenario, a run "
                                    "log (.mcap), or nothing (a one-joint arm).  Exit 0 written, 2 bad input.")
    fl.add_argument("source", nargs="?", metavar="SCENARIO|LOG.mcap")
    fl.add_argument("-o", "--output", required=True, metavar="layout.json")
    fl.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario value")
    fl.set_defaults(func=cmd_foxglove_layout)

    ex = sub.add_parser("export", help="write a log's CAN frames as ASC, BLF, candump or CSV",
                        description="Write the frames of a run log's /can/frames topic with python-can's writers: asc and "
                                    "blf (Vector CANoe/CANalyzer), candump (can-utils candump -l format), csv (SavvyCAN, "
                                    "spreadsheets).  Timestamps: simulated seconds.  Exit 0 written, 2 bad input.")
    ex.add_argument("log", metavar="LOG.mcap")
    ex.add_argument("--format", required=True, choices=["asc", "blf", "candump", "csv"])
    ex.add_argument("-o", "--output", required=True, metavar="FILE")
    ex.set_defaults(func=cmd_export)

    rp = sub.add_parser("report", help="plot run logs or a sweep's folder (PNG, SVG, PDF)",
                        description="Write one figure per log like seed 000's Figs. 7-8 and more: position with the "
                                    "targets as circles in their joint's colour (the desired trajectory dashed), velocity, "
                                    "applied torque, the error at each target or the tracking error; impulses with their "
                                    "size, watchdog windows, faults and safety stops marked; a title naming scenario, "
                                    "controller and bus.  Several logs: an overlay of one joint and each run's error.  "
                                    "--family: the trajectory family of Fig. 1.  A folder written by testbench sweep is drawn as a "
                                    "sweep: an overlay of the varied runs, every metric against each numeric varied "
                                    "value, and for a Monte-Carlo sweep the distribution of the errors (CDF, per target).")
    rp.add_argument("logs", nargs="+", metavar="LOG.mcap|SWEEP_DIR")
    rp.add_argument("-o", "--output", required=True, metavar="DIR", help="directory for the figures")
    rp.add_argument("--joints", metavar="J[,J...]", help="joints to draw, from 1 (default: all; the overlay: the first)")
    rp.add_argument("--format", default="png", metavar="FMT[,FMT...]", help="png, svg, pdf (default png)")
    rp.add_argument("--family", action="store_true", help="also seed 000's Fig. 1, the trajectory family")
    rp.set_defaults(func=cmd_report)

    f = sub.add_parser("fmus", help="list the built-in FMUs, or build them or model folders of your own",
                       description="The built-in controllers are built from fmus/ on first use, and a model folder "
                                   "(model.toml + model.c, as fmus/pd) that a scenario names the same way; "
                                   "build builds what it is given now (every built-in without arguments), at "
                                   "every joint count and FMI version the model lists.  Exit 0 built, 1 a build "
                                   "failed, 2 bad input.")
    f.add_argument("action", choices=["list", "build"])
    f.add_argument("models", nargs="*", metavar="NAME|DIR", help="build: built-in names or model folders")
    f.add_argument("-o", "--output", metavar="DIR", help="build into DIR (default: build/fmus, or $TESTBENCH_BUILD_DIR)")
    f.add_argument("--force", action="store_true", help="rebuild even if the sources did not change")
    f.set_defaults(func=cmd_fmus)

    nw = sub.add_parser("new", help="write a controller to edit and a scenario that runs it",
                        description="testbench new controller DIR: a minimal PD model folder (DIR/<name>/model.toml, "
                                    "model.c; <name> is DIR's name) and DIR/scenario.yaml, which runs it on the "
                                    "1-DOF arm over CAN (testbench run DIR/scenario.yaml builds it on first use).  "
                                    "Exit 0 written, 2 bad input (a file already there).")
    nw.add_argument("what", choices=["controller"])
    nw.add_argument("folder", metavar="DIR")
    nw.set_defaults(func=cmd_new)
    return p


def main(argv: list[str] | None = None) -> int:
    from .fmus import BuildError

    args = make_parser().parse_args(argv)

    def said(kind: str, e, code: int) -> int:
        print(f"testbench: {kind}: {e}", file=sys.stderr)
        if getattr(args, "json", False):  # a --json caller reads stdout: the error as JSON there too
            print(json.dumps({"error": kind, "message": str(e), "exit_code": code}))
        return code

    try:
        return args.func(args)
    except BadInput as e:
        return said("error", e, EXIT_BAD_INPUT)
    except (RunFailed, BuildError) as e:
        return said("failed", e, EXIT_FAILED)
    except KeyboardInterrupt:
        return said("interrupted", "interrupted by the user", EXIT_INTERRUPTED)


if __name__ == "__main__":
    sys.exit(main())
