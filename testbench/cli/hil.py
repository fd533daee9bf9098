"""``testbench node``, ``hil`` and ``rehearse``: the bench in real time, a controller (or any
components) in other processes over a CAN bus."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..errors import BadInput
from .common import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, default_log, live_server, load_scenario
from .output import print_rehearsal, print_verdict


def cmd_node(args) -> int:
    from ..can.dbcgen import BENCH_DBC
    from ..check.replay import parse_params
    from ..hil.node import ControllerNode

    signals = {}
    for a in args.signal or []:
        key, eq, value = a.partition("=")
        if not eq:
            raise BadInput(f"--signal {a}: expected PORT[k]=FRAME.SIGNAL (k from 1), e.g. q[1]=SENSOR_1.q_1")
        signals[key] = value
    ready = lambda: print(f"testbench node: ready on {args.bus}", file=sys.stderr, flush=True)  # noqa: E731
    if args.component is not None or args.fmu.endswith((".yaml", ".yml")):
        # FMU components of a scenario's bench, as the scenario gives them; options add to it
        from ..hil.node import component_node

        if args.component is None:
            raise BadInput(f"{args.fmu}: a scenario: --component NAME says which of its FMU components to run")
        loaded = load_scenario(args.fmu, args.set)
        if not loaded.shorthand:  # a system's components: a master of theirs, stepped on SYNC
            from ..hil.groups import remote_groups
            from ..hil.system_node import run_system_node

            for option in ("param", "signal", "dbc", "period"):
                if getattr(args, option):
                    raise BadInput(f"--{option}: a system's node takes it from the scenario (--set changes it there)")
            (names,) = remote_groups(loaded, args.component.replace(",", "+"), option="--component")
            result = run_system_node(
                loaded,
                names,
                args.bus,
                Path(args.log) if args.log else None,
                ready=ready,
                priority=args.realtime,
                duration_s=args.duration,
            )
            return _node_said(result)
        c = component_node(loaded, args.component)
        params = {**c.params, **parse_params(args.param)}
        node = ControllerNode(
            c.fmu,
            args.bus,
            Path(args.dbc) if args.dbc else c.dbc,
            args.period if args.period is not None else c.period_s,
            params,
            {**c.signals, **signals},
            Path(args.log) if args.log else None,
            name=c.name,
            secoc=c.secoc,
            can_fd=c.can_fd,
        )
    else:
        if args.set:
            raise BadInput("--set: with a scenario (testbench node SCENARIO --component NAME --set KEY=VALUE)")
        fmu = Path(args.fmu).expanduser()
        if not fmu.is_file():
            from .. import fmubuild
            from ..resolve import is_path

            if (fmu / "model.toml").is_file():  # a model folder (testbench new controller's), built as a run builds it
                fmu = fmubuild.build_folder(fmu, args.joints, args.fmi)
            elif is_path(args.fmu) or fmu.exists():
                what = "a folder with no model.toml" if fmu.is_dir() else "FMU file not found"
                raise BadInput(
                    f"{args.fmu}: {what} (expected a .fmu file, a model folder with a model.toml, "
                    f"a built-in controller's name or a scenario)"
                )
            else:
                fmu = fmubuild.build(args.fmu, args.joints, args.fmi)
        node = ControllerNode(
            fmu,
            args.bus,
            Path(args.dbc) if args.dbc else BENCH_DBC,
            args.period if args.period is not None else 0.002,
            parse_params(args.param),
            signals,
            Path(args.log) if args.log else None,
        )
    said = lambda text: print(f"testbench node: {text}", file=sys.stderr, flush=True)  # noqa: E731
    return _node_said(node.run(args.duration, ready=ready, priority=args.realtime, say=said))


def _node_said(result) -> int:
    """A node's last line on stdout, its result as JSON (foreign datagrams: those its bus dropped,
    by source); the exit code."""
    said = {
        "status": result.status,
        "reason": result.reason,
        "runs": result.runs,
        "steps": result.steps,
        "received": result.received,
        "sent": result.sent,
        "lost": result.lost,
        "errors": result.errors,
        "foreign_datagrams": result.foreign,
        "loop": result.loop,  # (how it stepped: a system's node in stretches, the shorthand's a Python loop a frame)
    }
    print(json.dumps(said))
    return EXIT_OK if result.status == "ok" else EXIT_FAILED


def cmd_hil(args) -> int:
    from ..hil.groups import remote_groups
    from ..hil.hil import run_hil

    loaded = load_scenario(args.scenario, args.set)
    remote = tuple(n for g in remote_groups(loaded, args.remote) for n in g)
    log = Path(args.output) if args.output else default_log(loaded, "-hil")
    with live_server(args) as live:
        result = run_hil(
            loaded,
            args.bus,
            args.duration,
            log,
            cpu=args.cpu,
            priority=args.realtime,
            live=live,
            remote=remote,
            startup_s=args.startup_timeout,
        )
    return hil_verdict(result, loaded, args)


def cmd_rehearse(args) -> int:
    from ..hil.rehearse import rehearse

    loaded = load_scenario(args.scenario, args.set)
    log = Path(args.output) if args.output else default_log(loaded, "-rehearsal")
    with live_server(args) as live:
        result = rehearse(
            loaded,
            args.duration,
            log,
            Path(args.node_log) if args.node_log else None,
            realtime=args.realtime,
            cpu=args.cpu,
            live=live,
            transport=args.transport,
            remote=args.remote,
            startup_s=args.startup_timeout,
        )
    return hil_verdict(result, loaded, args)


def hil_verdict(result, loaded, args) -> int:
    """The rehearsal's report and verdict (verify's checks on its log, as testbench run's).  A run cut
    short by --duration is judged by how it ended and its safety reactions only (within the budgets
    the scenario gives them): the scenario's other expectations speak of the whole run.  Exit 0 pass, 1 fail,
    130 stopped by Ctrl-C or SIGTERM."""
    from ..check.verify import SAFETY_EVENTS, verify

    checks, note = [], ""
    if result.log_path is not None and result.log_path.is_file():
        short = args.duration is not None and round(args.duration * 1e9) < loaded.n_steps * loaded.dt_ns
        if short and loaded.spec.expect:
            note = (
                f"expectations not checked: --duration {args.duration:g} s ends the run before the scenario's "
                f"{loaded.spec.duration:g} s"
            )
            # what still holds of a part of the run: the budgets (max) of its safety reactions
            budgets = {
                k: {"max": b["max"]}
                for k, b in (loaded.spec.expect.get("events") or {}).items()
                if k in SAFETY_EVENTS and isinstance(b, dict) and b.get("max") is not None
            }
            checks = verify(result.log_path, expect={"events": budgets} if budgets else {})
        else:
            checks = verify(result.log_path)
    passed = all(c.ok for c in checks)
    if args.json:
        print_rehearsal(
            result,
            True,
            extra={
                "verdict": "pass" if passed else "fail",
                "note": note or None,
                "checks": [{"name": c.name, "ok": c.ok, "value": c.value, "expected": c.expected} for c in checks],
            },
        )
    else:
        print_rehearsal(result, False)
        if note:
            print(note)
        if checks:
            print_verdict(checks)
    if result.status.status == "interrupted":
        return EXIT_INTERRUPTED
    if not passed or result.status.status != "ok":
        if not args.json:
            print(
                f"testbench: verdict FAIL ({', '.join(c.name for c in checks if not c.ok) or result.status.status})",
                file=sys.stderr,
            )
        return EXIT_FAILED
    return EXIT_OK
