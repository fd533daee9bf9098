"""What the commands print: the Table I table, tracking, events, CAN, the verdict, a rehearsal.
Each printer takes the stream of the call (``out``), never the one of the import."""

from __future__ import annotations

import json
import math
import sys


def fmt(x: float, width: int = 10, prec: int = 5) -> str:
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
        for r, qe, ve, scored in zip(errs.rows, errs.q_err, errs.v_err, errs.scored, strict=True):
            line = f"{r.index:>6} {r.t_ns * 1e-9:8.3f}"
            if single:
                line += f" {fmt(r.q_target[0])} {fmt(r.q[0])} {fmt(r.v_target[0])} {fmt(r.v[0])}"
            line += f" {fmt(qe, 11)} {fmt(ve, 13)}" + ("" if scored else "   (initial state: not in the mean)")
            print(line, file=out)
        n = sum(errs.scored)
        pad = 6 + 1 + 8 + (44 if single else 0)
        print(f"{'mean over ' + str(n) + ' targets':<{pad}} {fmt(errs.mean_q, 11)} {fmt(errs.mean_v, 13)}", file=out)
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
    print(
        f"tracking  {'joint':>5} {'max |e| [rad]':>14} {'RMS e [rad]':>12} {'final e [rad]':>14} {'settled [s]':>12}"
        f"  (band)",
        file=out,
    )
    for j in range(len(tracking["max_tracking_error"])):
        settle = tracking["settling_time"][j]
        print(
            f"{'':8}  {j + 1:>5} {tracking['max_tracking_error'][j]:14.6f} {tracking['rms_tracking_error'][j]:12.6f} "
            f"{tracking['final_tracking_error'][j]:14.6f} {'never' if settle is None else f'{settle:.3f}':>12}"
            f"  ({tracking['band'][j]:.4g} rad)",
            file=out,
        )


# the safety reactions and faults a run reports with their times
SAFETY_KINDS = (
    "watchdog",
    "watchdog_cleared",
    "bus_overload",
    "instability",
    "tracking_limit",
    "nonfinite",
    "failure",
    "fault",
    "deadline_miss",
    "foreign_datagram",
)


def print_events(counts: dict, events: list, out=None) -> None:
    """Events by kind, then the safety reactions and faults with their times."""
    out = sys.stdout if out is None else out  # (the stdout of the call, not of the import)
    shown = {k: n for k, n in sorted(counts.items()) if k != "can_summary"}
    print("events: " + (", ".join(f"{k} {n}" for k, n in shown.items()) or "none"), file=out)
    timed = [e for e in events if e["kind"] in SAFETY_KINDS]
    for e in timed[:12]:
        d = e["detail"]
        what = d.get("reason") or d.get("node") or d.get("bus") or ", ".join(d.get("signals", [])) or ""
        if e["kind"] == "foreign_datagram":
            what = ", ".join(f"{n} from {a}" for a, n in d.get("from", {}).items())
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
                response, period = 1e3 * worst["response_s"], 1e3 * worst["period_s"]
                analysis += f", slowest frame {worst['frame']} {response:.3f} of {period:.3f} ms"
        print(
            f"CAN {name}: {b['frames']} frames sent, {b['overflow']} lost to overload, {b['deferred']} deferred; "
            f"load mean {100 * b['mean_load']:.0f} %, peak {100 * b['max_load']:.0f} %{analysis}",
            file=out,
        )
    print(
        f"CAN links: {summary['dropped']} dropped, {summary['corrupted']} corrupted, {rejected} rejected by receivers, "
        f"{summary['watchdog_trips']} watchdog trips",
        file=out,
    )


def print_verdict(checks: list, out=None) -> None:
    out = sys.stdout if out is None else out  # (the stdout of the call, not of the import)
    from ..check.verify import print_checks

    failed = [c for c in checks if not c.ok]
    print(f"verdict: {'PASS' if not failed else 'FAIL'}", file=out)
    print_checks(checks, out)


def print_rehearsal(result, as_json: bool, extra: dict | None = None) -> None:
    from ..log.rows import json_value

    d = json_value({**result.as_dict(), **(extra or {})})  # NaN (no target reached yet) as null
    if as_json:
        print(json.dumps(d, allow_nan=False, default=lambda x: None))
        return
    j, late = d["jitter_us"], d["late_us"]

    def us(x) -> str:  # the percentiles come from 1 us bins: below the first bin's edge is "< 1 us"
        return "< 1 us" if x < 1 else f"{x:.0f} us"

    print(
        f"{d['steps']} steps paced at {d.get('period_us', 0):.0f} us: period jitter p50 {us(j['p50'])}, "
        f"p99 {us(j['p99'])}, max {j['max']:.0f} us; lateness max {late['max']:.0f} us; "
        f"{d['deadline_misses']} deadline misses"
    )
    rt = d.get("realtime") or {}
    if "priority" in rt or "memory" in rt or "cpu" in rt:  # what --realtime (and --cpu) obtained
        obtained = ("priority", "memory", "cpu", "gc", "timer_slack")
        print("realtime: " + "; ".join(f"{k} {rt[k]}" for k in obtained if k in rt))
    if d.get("miss_causes"):
        print(
            "deadline misses by measured cause: "
            + "; ".join(f"{n} {cause}" for cause, n in sorted(d["miss_causes"].items(), key=lambda x: -x[1]))
        )
    f = d["frames"]
    print(
        f"commands: {f['commands_received']} received, {f['lost']} lost, {f['late']} late; "
        f"{f['watchdog_trips']} watchdog trips; {f['overloaded_steps']} overloaded steps"
    )
    if f.get("foreign_datagrams"):
        from ..hil.foreign import said

        print(said(f["foreign_datagrams"]))
    if d.get("mean_q_error") is None or (isinstance(d["mean_q_error"], float) and math.isnan(d["mean_q_error"])):
        print("targets: none reached in the time run")
    else:
        print(f"targets: mean |dq| {d['mean_q_error']:.5f} rad, mean |dv| {d['mean_v_error']:.5f} rad/s")
    if d.get("nodes"):
        started = {"forked": "; forked from this process", "spawned": "; each started afresh"}.get(
            d.get("nodes_started", ""), ""
        )
        print("nodes: " + ", ".join(f"{name} (exit {code})" for name, code in d["nodes"].items()) + started)
    print(f"status {d['status']}{': ' + d['reason'] if d['reason'] else ''}; bus {d['bus']}; log {d['log']}")
