"""Hardware-in-the-loop rehearsal on this machine (issue: HIL rehearsal, Results).

Table I of seed 000 seven times over (59.5 s) at 500 Hz: the analytic PD as a ``testbench node``
process, the plant as a ``hil`` run paced to the wall clock, the ``udp`` bus (or with --transport
remote, python-can-remote) on 127.0.0.1 between them (``testbench rehearse``).  Reports period jitter
p50/p99/max, lateness, deadline
misses, command frames lost and late, and the target errors beside the same scenario in
lockstep simulation.  With --live, the rehearsal runs twice, side by side: without a live view,
then serving it over the Foxglove WebSocket protocol to a client subscribed to every topic, and
reports both jitters and their ratio (the Foxglove issue's target: p99 within 2x).  With
--runs N, the rehearsal runs N times over (the HIL deadlines issue's protocol: 10 runs of 60 s)
and min / median / max of each figure is reported: deadline misses, misses later than 1 ms, p99
jitter, commands late (a share of those received); --dt 0.001 runs it at 1 kHz.  With --floor,
each run comes after the machine's floor, side by side: benchmarks/floor/cyclic.c, a C loop in
the manner of rt-tests' cyclictest that only sleeps to each deadline (what it misses, no loop on
this machine can hold).  With --scenario YAML (a system's), that scenario instead: each of --runs
runs after as many concurrent floor loops as the rehearsal has processes, then offline, with the
CPU a step of all the rehearsal's processes (benchmarks/hil_floor.py).  Run:
    python benchmarks/bench_hil.py [--repeats-of-table 7] [--dt 0.002] [--runs 1] [--spin-us 300]
                                   [--transport udp|remote] [--floor] [--realtime] [--live] [--json]
    python benchmarks/bench_hil.py --scenario scenarios/systems/puma560_drives.yaml --runs 5 [--realtime]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import yaml

from testbench import scenario
from testbench.execution import run
from testbench.hil.rehearse import rehearse

TABLE1 = ROOT / "scenarios" / "allen2011" / "table1.yaml"


def repeated_table1(path: Path, times: int, dt: float | None = None, duration: float | None = None) -> Path:
    """table1 with its targets repeated ``times`` times, each block shifted by 8.5 s (at dt);
    duration (s): cut there, with the targets it reaches (a quick run of the same protocol)."""
    base = yaml.safe_load(TABLE1.read_text())
    span = 8.5
    end = span * times if duration is None else duration
    targets = []
    for r in range(times):
        for t in base["targets"]:
            if t["t"] + r * span <= end:
                targets.append({**t, "t": round(t["t"] + r * span, 6)})
    out = path / "table1_repeated.yaml"
    doc = {"base": str(TABLE1), "name": f"table1-x{times}", "duration": end, "targets": targets}
    if dt is not None:
        doc["dt"] = dt
    out.write_text(yaml.safe_dump(doc))
    return out


def _spread(values: list[float]) -> dict:
    import statistics

    return {"min": min(values), "median": statistics.median(values), "max": max(values)}


FIGURES = {
    "p99_us": "us",
    "max_us": "us",
    "misses": "",
    "misses_over_1ms": "",
    "late_commands_pct": "%",
    "writer_gil_max_us": "us",
    "floor_p99_us": "us",
    "floor_max_us": "us",
    "floor_misses_over_1ms": "",
}


def build_floor(tmp: Path) -> Path:
    """benchmarks/floor/cyclic.c, compiled: the machine's own floor for a periodic loop."""
    import shutil
    import subprocess

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise SystemExit("bench_hil.py --floor: no C compiler (cc or gcc) on PATH")
    exe = tmp / "cyclic"
    subprocess.run([cc, "-O2", "-o", str(exe), str(ROOT / "benchmarks" / "floor" / "cyclic.c")], check=True)
    return exe


def floor_run(exe: Path, period_s: float, seconds: float) -> dict:
    """One run of the floor: a C loop that only sleeps to each deadline, SCHED_FIFO, as long as a
    rehearsal, at its period."""
    import subprocess

    r = subprocess.run(
        [str(exe), str(round(period_s * 1e6)), repr(seconds)], capture_output=True, text=True, check=True
    )
    return json.loads(r.stdout)


def protocol(args) -> int:
    """--runs N: the rehearsal N times over, each figure's min / median / max (with --floor, each
    run after the machine's floor, side by side)."""
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        path = repeated_table1(Path(tmp), args.repeats_of_table, args.dt, args.duration)
        loaded = scenario.load(path)
        floor_exe = build_floor(Path(tmp)) if args.floor else None
        for i in range(args.runs):
            floor = floor_run(floor_exe, loaded.spec.dt, loaded.spec.duration) if floor_exe else None
            result, misses, _ = _rehearse(loaded, Path(tmp), args.realtime, live=args.live, transport=args.transport)
            d = result.as_dict()
            received = max(1, d["frames"].get("commands_received", d["steps"]))
            runs.append(
                {
                    "status": d["status"],
                    "steps": d["steps"],
                    "commands_lost": d["frames"]["lost"],
                    "p99_us": d["jitter_us"]["p99"],
                    "max_us": d["jitter_us"]["max"],
                    "misses": d["deadline_misses"],
                    "misses_over_1ms": sum(1 for m in misses if m.get("late_us", 0) > 1000),
                    "late_commands_pct": 100.0 * d["frames"]["late"] / received,
                    "causes": d.get("miss_causes"),
                    "writer_gil_max_us": result.gil_spans_us["max"],
                }
            )
            if floor is not None:
                runs[-1] |= {
                    "floor_p99_us": floor["p99_us"],
                    "floor_max_us": floor["max_us"],
                    "floor_misses_over_1ms": floor["misses_over_1ms"],
                    "floor_fifo": floor["fifo"],
                }
            if not args.json:
                r = runs[-1]
                print(
                    f"  run {i + 1}/{args.runs}: p99 {r['p99_us']:.1f} us, max {r['max_us']:.0f} us, misses "
                    f"{r['misses']} ({r['misses_over_1ms']} over 1 ms), commands late {r['late_commands_pct']:.3f} %, "
                    f"causes {r['causes']}",
                    flush=True,
                )
                if floor is not None:
                    print(
                        f"    the floor before it: p99 {floor['p99_us']} us, max {floor['max_us']:.0f} us, "
                        f"{floor['misses_over_1ms']} over 1 ms",
                        flush=True,
                    )
    rate = round(1 / loaded.spec.dt)
    out = {
        "runs": runs,
        "rate_hz": rate,
        "duration_s": loaded.spec.duration,
        "realtime": args.realtime,
        "live": args.live,
        "transport": args.transport,
        "summary": {k: _spread([r[k] for r in runs]) for k in FIGURES if k in runs[0]},
        "runs_without_miss_over_1ms": sum(1 for r in runs if r["misses_over_1ms"] == 0),
    }
    if args.floor:
        out["floor_runs_without_miss_over_1ms"] = sum(1 for r in runs if r["floor_misses_over_1ms"] == 0)
    if args.json:
        print(json.dumps(out, default=lambda x: None))
        return 0
    s = out["summary"]
    print(
        f"{args.runs} runs of {out['duration_s']:.1f} s at {rate} Hz over {args.transport}"
        f"{' --realtime' if args.realtime else ''}{' --live' if args.live else ''}: min / median / max"
    )
    for k, unit in FIGURES.items():
        if k in s:
            print(f"  {k:<22} {s[k]['min']:10.3f} {s[k]['median']:10.3f} {s[k]['max']:10.3f} {unit}")
    print(f"  runs with no miss over 1 ms: {out['runs_without_miss_over_1ms']} of {args.runs}")
    if args.floor:
        print(f"  floor runs with no miss over 1 ms: {out['floor_runs_without_miss_over_1ms']} of {args.runs}")
    return 0


class _Viewer:
    """A Foxglove WebSocket client subscribed to every channel, counting messages: its own process
    (``bench_hil.py --viewer URL``), as Foxglove would be, so that it takes nothing from the loop's
    process (a client thread there would hold the GIL the loop needs)."""

    def __init__(self, url: str) -> None:
        import subprocess

        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--viewer", url], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        self.messages = None

    def close(self) -> int:
        out, _ = self.proc.communicate(input="", timeout=30)  # its stdin closed: it says its count and ends
        self.messages = int(out.strip() or 0)
        return self.messages


def view(url: str) -> int:
    """The viewer process: subscribe to every channel until stdin closes, then print the count."""
    import threading
    import time

    from websockets.sync.client import connect

    stop, count = threading.Event(), [0]
    threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
    for _ in range(100):
        try:
            ws = connect(url, subprotocols=["foxglove.sdk.v1"])
            break
        except OSError:
            time.sleep(0.05)
    else:
        print(0)
        return 1
    with ws:
        subscribed = set()
        while not stop.is_set():
            try:
                m = ws.recv(timeout=0.5)
            except TimeoutError:
                continue
            except Exception:  # noqa: BLE001 (the viewer closed: websockets and the server end a stream in several ways)
                break
            if isinstance(m, bytes):
                count[0] += 1
                continue
            msg = json.loads(m)
            if msg.get("op") == "advertise":
                new = [c["id"] for c in msg["channels"] if c["id"] not in subscribed]
                subscribed.update(new)
                ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": c, "channelId": c} for c in new]}))
    print(count[0])
    return 0


def _rehearse(loaded, tmp: Path, realtime: bool, live: bool, transport: str = "udp"):
    from mcap.reader import make_reader

    from testbench.hil import pacing

    pacing.GIL_SPANS.clear()
    from testbench.viz.live import LiveServer

    log = tmp / f"rehearsal{'-live' if live else ''}.mcap"
    viewer = None
    if live:
        with LiveServer("127.0.0.1", 0) as server:
            viewer = _Viewer(f"ws://127.0.0.1:{server.port}")
            result = rehearse(loaded, None, log, realtime=realtime, live=server, transport=transport)
            viewer.close()
    else:
        result = rehearse(loaded, None, log, realtime=realtime, transport=transport)
    with open(log, "rb") as f:
        misses = [
            json.loads(m.data)["detail"]
            for _, ch, m in make_reader(f).iter_messages(topics=["/events"])
            if json.loads(m.data)["kind"] == "deadline_miss"
        ]
    spans = sorted((b - a) / 1e3 for a, b in pacing.GIL_SPANS if b > a)
    result.gil_spans_us = {
        "count": len(spans),
        "max": spans[-1] if spans else 0.0,
        "p50": spans[len(spans) // 2] if spans else 0.0,
    }
    return result, misses, (viewer.messages if viewer else None)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats-of-table", type=int, default=7, help="Table I blocks of 8.5 s (default 7: 59.5 s)")
    ap.add_argument("--realtime", action="store_true", help="SCHED_FIFO for the hil loop and the node")
    ap.add_argument(
        "--live",
        action="store_true",
        help="also rehearse with a live Foxglove view and compare (with --runs: every run with the live view)",
    )
    ap.add_argument("--runs", type=int, default=1, help="rehearse this many times and report min / median / max")
    ap.add_argument(
        "--duration",
        type=float,
        default=None,
        help="cut the rehearsal at this many s (default: the Table I blocks' length; a quick check of the protocol)",
    )
    ap.add_argument("--dt", type=float, default=None, help="step in s (default the scenario's 0.002; 0.001: 1 kHz)")
    ap.add_argument(
        "--spin-us",
        type=float,
        default=None,
        help="spin at most this long before each deadline (the pacer spins what its sleeps overshoot and "
        "25 us, up to this; default 300; a period: never sleep)",
    )
    ap.add_argument(
        "--transport",
        choices=["udp", "remote"],
        default="udp",
        help="between the plant and the node (testbench rehearse --transport; default udp)",
    )
    ap.add_argument(
        "--floor",
        action="store_true",
        help="with --runs: before each rehearsal, the machine's floor (benchmarks/floor/cyclic.c: a C loop "
        "that only sleeps to each deadline, SCHED_FIFO) for as long, at the same period",
    )
    ap.add_argument(
        "--scenario",
        type=Path,
        metavar="YAML",
        help="rehearse this scenario (a system's, e.g. scenarios/systems/puma560_drives.yaml) --runs times, each "
        "after as many concurrent floor loops as it has processes, and offline: benchmarks/hil_floor.py",
    )
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--viewer", metavar="URL", help=argparse.SUPPRESS)  # the live viewer's own process
    args = ap.parse_args()
    if args.viewer:
        return view(args.viewer)
    if args.scenario is not None:
        from hil_floor import system_protocol

        with tempfile.TemporaryDirectory() as tmp:
            return system_protocol(args.scenario, args.runs, args.realtime, build_floor(Path(tmp)), args.json)
    if args.spin_us is not None:
        from testbench.hil import pacing

        pacing.SPIN_NS = int(args.spin_us * 1000)
    if args.runs > 1:
        return protocol(args)
    with tempfile.TemporaryDirectory() as tmp:
        path = repeated_table1(Path(tmp), args.repeats_of_table, args.dt, args.duration)
        loaded = scenario.load(path)
        lockstep = run(loaded, None)
        result, misses, _ = _rehearse(loaded, Path(tmp), args.realtime, live=False, transport=args.transport)
        live = None
        if args.live:
            lr, _lmisses, received = _rehearse(loaded, Path(tmp), args.realtime, live=True, transport=args.transport)
            ld = lr.as_dict()
            live = {
                "jitter_us": ld["jitter_us"],
                "late_us": ld["late_us"],
                "deadline_misses": ld["deadline_misses"],
                "miss_causes": ld.get("miss_causes"),
                "messages_received_by_viewer": received,
                "status": ld["status"],
                "writer_gil_spans_us": lr.gil_spans_us,
            }
    d = result.as_dict()
    out = {
        "duration_s": loaded.spec.duration,
        "steps": d["steps"],
        "status": d["status"],
        "jitter_us": d["jitter_us"],
        "late_us": d["late_us"],
        "deadline_misses": d["deadline_misses"],
        "frames": d["frames"],
        "errors": {
            "hil": {"mean_q": d["mean_q_error"], "mean_v": d["mean_v_error"]},
            "lockstep": {"mean_q": lockstep.errors.mean_q, "mean_v": lockstep.errors.mean_v},
        },
        "realtime": d["realtime"],
        "misses": misses,
        "miss_causes": d.get("miss_causes"),
        "writer_gil_spans_us": result.gil_spans_us,
        "live": live,
    }
    if live is not None:
        live["p99_ratio_to_without"] = live["jitter_us"]["p99"] / max(out["jitter_us"]["p99"], 1e-9)
    if args.json:
        print(json.dumps(out, default=lambda x: None))
        return 0
    j, late = out["jitter_us"], out["late_us"]
    print(f"{out['duration_s']:.1f} s at 500 Hz, {out['steps']} steps, status {out['status']}")
    print(f"  period jitter  p50 {j['p50']:.1f} us  p99 {j['p99']:.1f} us  max {j['max']:.1f} us")
    print(f"  lateness       p50 {late['p50']:.1f} us  p99 {late['p99']:.1f} us  max {late['max']:.1f} us")
    print(
        f"  deadline misses {out['deadline_misses']}, by cause {out['miss_causes']}; "
        f"commands lost {out['frames']['lost']}, late {out['frames']['late']}"
    )
    g = out["writer_gil_spans_us"]
    print(f"  log writer's GIL spans: {g['count']}, median {g['p50']:.0f} us, longest {g['max']:.0f} us")
    e = out["errors"]
    print(
        f"  targets: hil |dq| {e['hil']['mean_q']:.5f} rad |dv| {e['hil']['mean_v']:.5f} rad/s; "
        f"lockstep |dq| {e['lockstep']['mean_q']:.5f} |dv| {e['lockstep']['mean_v']:.5f}"
    )
    ok = (
        j["p99"] <= 200
        and late["max"] <= 1000
        and out["frames"]["lost"] == 0
        and e["hil"]["mean_q"] <= 2 * e["lockstep"]["mean_q"]
        and e["hil"]["mean_v"] <= 2 * e["lockstep"]["mean_v"]
    )
    print(
        "  targets (p99 <= 200 us, no miss beyond 1 ms, none lost, errors within 2x lockstep): "
        f"{'met' if ok else 'NOT met'}"
    )
    if live is not None:
        lj = live["jitter_us"]
        print(
            f"  with --live and a viewer ({live['messages_received_by_viewer']} messages received): jitter p50 "
            f"{lj['p50']:.1f} us  p99 {lj['p99']:.1f} us  max {lj['max']:.1f} us; misses {live['deadline_misses']} "
            f"{live['miss_causes']}; "
            f"p99 {live['p99_ratio_to_without']:.2f}x without (target <= 2x: "
            f"{'met' if live['p99_ratio_to_without'] <= 2 else 'NOT met'})"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
