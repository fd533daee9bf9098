"""The command line: one argparse parser, every command's options and help."""

from __future__ import annotations

import argparse

from .common import Parser, isolation_options, live_option, seconds
from .compare import cmd_compare
from .examples import cmd_examples
from .export import cmd_export, cmd_ssp
from .fmus import cmd_fmus
from .foxglove import cmd_foxglove_layout
from .hil import cmd_hil, cmd_node, cmd_rehearse
from .new import cmd_new
from .replay import cmd_replay
from .report import cmd_report
from .run import cmd_run
from .sweep import cmd_sweep
from .verify import cmd_keygen, cmd_verify

# Each command's one-line help (testbench --help) and its description (testbench COMMAND --help),
# by name (hil and rehearse, which share most of theirs, are made together in make_parser).
ABOUT: dict[str, tuple[str, str]] = {
    "run": (
        "run a scenario, print its errors and its verdict",
        "Run a scenario: plant and controller FMU (or a components: system of any "
        "number of plants and FMUs, each at its own rate), targets, trajectory, impulses and "
        "faults from the YAML file, or an SSP system (.ssp or .ssd) as it stands; write the "
        "MCAP log; print each target's position and velocity "
        "error and their means, the tracking errors per joint, the events, the CAN buses' "
        "load and losses, and the verdict: the checks of the scenario's expect: block and "
        "of unplanned safety reactions (testbench verify's, on the log).  Exit 0 the verdict "
        "passed, 1 it failed (the log is written and marked), 2 bad input, 130 interrupted.",
    ),
    "compare": (
        "run scenarios with several controllers and print their errors side by side",
        "Run every scenario with each controller and print the mean target errors beside "
        "seed 000's, the tracking errors and each run's verdict with its reason (the first "
        "failed check).  Every pairing is judged as testbench run of that scenario with "
        "that FMU judges it: by the scenario's expectations, all of them (accuracy bounds "
        "and planned events).  The scenario's own controller keeps its parameters; "
        "another one runs with its defaults.  A pairing that cannot run is reported in "
        "its row.  Exit 0 every verdict passed, 1 otherwise, 2 bad input in a scenario "
        "or a --swap.",
    ),
    "sweep": (
        "run scenarios and their sweep: blocks on a pool of workers; CSV, JSON, JUnit",
        "Run every run of every scenario (a folder: every *.yaml below it): the grid x zip x "
        "random runs of its sweep: block, or the scenario once.  Writes DIR/runs/<id>.mcap, "
        "DIR/summary.csv (one row a run: id, the varied values, verdict, metrics), "
        "DIR/summary.json and with --junit a JUnit XML report (one testcase a run).  A run "
        "whose complete log of the same resolved scenario and the same FMUs (sha256) is in "
        "DIR/runs is not run again.  "
        "A failing, crashing or timed-out run is recorded and the sweep goes on.  Exit 0 "
        "every run passed its verdict, 1 some did not, 2 bad input (a bad sweep block).",
    ),
    "verify": (
        "check a recorded log and the run's expectations",
        "Check a log (testbench log of this contract version, CRCs, the judged figures "
        "against the joint states, complete flag, the run "
        "ended as expected, no unplanned safety reaction; with --key its signature) and "
        "the expectations of the "
        "scenario's expect: block or of --expect FILE. "
        "Exit 0 all pass, 1 a check failed, 2 unreadable or not a testbench log.",
    ),
    "replay": (
        "feed a log's recorded controller inputs to an FMU and compare its commands",
        "Open loop, step by step: the recorded inputs of an FMU component (/controller/io, "
        "or /NAME/io with --component NAME) into the "
        "recorded FMU or --fmu OTHER.fmu; its commands against the recorded ones, within "
        "tol + rtol * (the signal's largest recorded magnitude). "
        "Exit 0 within it, 1 diverged (first divergence reported), 2 bad input.",
    ),
    "node": (
        "run a controller FMU (or a system's FMU components) as a CAN node on the wall clock",
        "Open the bus, map the FMU's inputs and outputs onto the DBC by signal name, and step "
        "the FMU on every SYNC frame (the end of the plant side's cycle), sending its command "
        "frames with end-to-end protection.  A system's components (SCENARIO --component "
        "NAME[+NAME...]) run as their scenario routes them (its wiring, DBC and can.signals; "
        "physical links as the rig's I/O frames), from the scenario's start to its end.  "
        "A controller node serves run after run: a run ends when the bus is silent for 1 s (said on "
        "stderr), the FMU starts afresh on the next run's SYNC.  SIGINT/SIGTERM stop it cleanly.  Prints a JSON "
        "summary; exit 0 ok, 1 the FMU failed, 2 bad input (e.g. a bus that cannot be opened).",
    ),
    "foxglove-layout": (
        "write a Foxglove layout for a scenario's runs",
        "Write a Foxglove layout (JSON; Foxglove: Layouts > Import from file): per joint q "
        "and v against the controller's reference, torque commanded and applied, CAN load per "
        "bus, the 3D arm (/robot on /tf) and the Log panel (/log).  SOURCE: a scenario, a run "
        "log (.mcap), or nothing (a one-joint arm).  Exit 0 written, 2 bad input.",
    ),
    "export": (
        "write a log's CAN frames as ASC, BLF, candump or CSV",
        "Write the frames of a run log's /can/frames topic with python-can's writers: asc and "
        "blf (Vector CANoe/CANalyzer), candump (can-utils candump -l format), csv (SavvyCAN, "
        "spreadsheets).  Each frame keeps its kind: extended id, CAN FD, bit-rate switch and error "
        "state indicator (ASC CANFD lines, BLF CAN FD objects, candump ID##<flags><data>; CSV has no "
        "form for CAN FD and refuses a log with FD frames).  Timestamps: the run's wall-clock start "
        "plus the simulated time (--relative: the simulated time from 0).  Exit 0 written, 2 bad "
        "input (nothing written).",
    ),
    "ssp": (
        "write a scenario's system as an SSP archive (libcosim, OMSimulator)",
        "Write the scenario's system of FMUs as an SSP 1.0 archive: each FMU component with its FMU, "
        "connectors (type, unit) and parameter values (.ssv), every wired element as a connection (a linear "
        "transformation where the input reads factor * source + offset), the FMUs' units, the step (OSP's "
        "FixedStepAlgorithm) and the duration; and beside it FILE.yaml, the scenario that runs the export "
        "as the original runs (its targets, impulses, bus, expectations, component periods).  A Pinocchio "
        "plant is no FMU and is refused (the 1-DOF arm as an FMU: fmu: arm1dof_plant).  Exit 0 written, "
        "2 bad input.",
    ),
    "report": (
        "plot run logs or a sweep's folder (PNG, SVG, PDF)",
        "Write one figure per log like seed 000's Figs. 7-8 and more: position with the "
        "targets as circles in their joint's colour (the desired trajectory dashed), velocity, "
        "applied torque, the error at each target or the tracking error; impulses with their "
        "size, watchdog windows, faults and safety stops marked; a title naming scenario, "
        "controller and bus.  Several logs: an overlay of one joint and each run's error.  "
        "--family: the trajectory family of Fig. 1.  A folder written by testbench sweep is drawn as a "
        "sweep: an overlay of the varied runs, every metric against each numeric varied "
        "value, and for a Monte-Carlo sweep the distribution of the errors (CDF, per target) and, "
        "where the runs report a stiffness, the controllers' stiffness against their errors.",
    ),
    "fmus": (
        "list the built-in FMUs, or build them or model folders of your own",
        "The built-in controllers are built from fmus/ on first use, and a model folder "
        "(model.toml + model.c, as fmus/pd) that a scenario names the same way; "
        "build builds what it is given now (every built-in without arguments), at "
        "every joint count and FMI version the model lists; path prints where the FMU of each "
        "built-in or model folder given is, at --joints and --fmi, built if need be (e.g. for "
        "testbench node or another tool).  Exit 0 built, 1 a build "
        "failed, 2 bad input.",
    ),
    "new": (
        "write a controller to edit and a scenario that runs it",
        "testbench new controller DIR: a minimal PD model folder (DIR/<name>/model.toml, "
        "model.c; <name> is DIR's name) and DIR/<name>.yaml, a scenario named <name> that runs it on the "
        "1-DOF arm over CAN (testbench run DIR/<name>.yaml builds it on first use and writes "
        "runs/<name>.mcap).  "
        "Exit 0 written, 2 bad input (a file already there).",
    ),
    "examples": (
        "write the shipped scenarios (and their DBCs) into DIR/scenarios/",
        "Write the scenarios the package ships (the seeds' experiments and the examples, "
        "with the DBCs they name) into DIR/scenarios/, as a checkout has them, so that the docs' "
        "commands (testbench run scenarios/allen2011/table1.yaml, ...) run from DIR with the "
        "package installed from a wheel.  A file there that differs from the shipped one is kept "
        "(exit 2) unless --force.  Exit 0 written, 2 bad input.",
    ),
    "keygen": (
        "make an Ed25519 key pair to sign logs with",
        "testbench keygen KEY: KEY (the private key, PEM, readable by you only) and "
        "KEY.pub (the public key, to give to who checks your logs: testbench verify "
        "--key KEY.pub).  A signature proves who wrote a log and that it has not "
        "changed since; not that the run was run right (docs/VERIFICATION.md).  Exit 0 "
        "written, 2 bad input (a key already there, no cryptography library).",
    ),
}


def command(sub, name: str, func) -> argparse.ArgumentParser:
    """The subcommand name (its texts: ABOUT) that runs func(args)."""
    help_text, description = ABOUT[name]
    c = sub.add_parser(name, help=help_text, description=description)
    c.set_defaults(func=func)
    return c


def make_parser() -> argparse.ArgumentParser:
    from ..version import __version__

    p = Parser(prog="testbench", description="Co-simulation testbench for robot-arm controllers.")
    p.add_argument("--version", action="version", version=f"testbench {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)

    r = command(sub, "run", cmd_run)
    r.add_argument("scenario", help="scenario YAML file, or an SSP file (.ssp, .ssd)")
    r.add_argument(
        "-o",
        "--output",
        metavar="LOG.mcap",
        help="MCAP log to write (default: runs/<scenario name>.mcap, its name: or else its file's stem; "
        "a log there of another scenario file is not replaced: exit 2; a rerun replaces its own)",
    )
    r.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a scenario value, e.g. --set controller.params.lock_steps=10 or --set dt=0.001 "
        "(value parsed as YAML; repeatable)",
    )
    isolation_options(r)
    live_option(r)
    r.add_argument(
        "--realtime-factor",
        type=float,
        metavar="X",
        help="hold the run to X times real time (1: real time), e.g. to watch it with --live",
    )
    r.add_argument(
        "--sign",
        metavar="KEY",
        help="sign the log with this Ed25519 private key (testbench keygen; testbench verify --key "
        "KEY.pub checks it; pip install 'robot-arm-testbench[sign]')",
    )
    r.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object: verdict and checks, per-target errors, means, tracking, event counts, "
        "CAN summary and schedule, steps, wall time, real-time factor (errors too are JSON)",
    )

    c = command(sub, "compare", cmd_compare)
    c.add_argument("scenarios", nargs="+", help="scenario YAML files")
    c.add_argument(
        "--controllers",
        nargs="+",
        metavar="FMU",
        help="built-in names or .fmu paths (default: each scenario's own controller)",
    )
    c.add_argument(
        "--swap",
        action="append",
        metavar="NAME=FMU",
        help="a row with the FMU component NAME of any system swapped for FMU (a built-in, a model folder "
        "or a .fmu path), after the scenario's own row; its ports are checked against the wiring "
        "before any run (repeatable; --controllers A is --swap controller=A)",
    )
    c.add_argument(
        "--only-status-and-safety",
        action="store_true",
        help="judge each run only by how it ended and its unplanned safety reactions, not by the "
        "scenario's accuracy bounds and planned events (= --set expect={})",
    )
    c.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a value in every run (repeatable)")
    c.add_argument("-o", "--output", default="runs", metavar="DIR", help="where the logs go (default: runs)")
    c.add_argument("--json", action="store_true", help="print the rows as one JSON array")

    sw = command(sub, "sweep", cmd_sweep)
    sw.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="scenario YAML files or folders")
    sw.add_argument("-o", "--output", default="runs/sweep", metavar="DIR", help="output folder (default: runs/sweep)")
    sw.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: the CPU count)")
    sw.add_argument(
        "--dask",
        metavar="ADDRESS",
        help="run on a Dask cluster: tcp://HOST:PORT, or local to start a LocalCluster (pip install "
        "'robot-arm-testbench[dask]'); the workers need the package only: each run's files are sent by content, "
        "its log comes back into DIR/runs",
    )
    sw.add_argument(
        "--logs",
        metavar="URL",
        help="with --dask: the workers put each run's log under this fsspec URL (s3://BUCKET/PATH, gs://..., "
        "file:///PATH) instead of sending it back; a resume reads them there",
    )
    sw.add_argument("--junit", metavar="FILE", help="write a JUnit XML report")
    sw.add_argument(
        "--run-timeout", type=seconds, metavar="S", help="a run past S wall-clock seconds is stopped and failed"
    )
    sw.add_argument("--no-resume", action="store_true", help="run every run, even those whose logs are complete")
    sw.add_argument(
        "--set", action="append", metavar="KEY=VALUE", help="override a value in every scenario (repeatable)"
    )
    isolation_options(sw)
    sw.add_argument("--json", action="store_true", help="print the summary as one JSON object")

    v = command(sub, "verify", cmd_verify)
    v.add_argument("log", metavar="LOG.mcap")
    v.add_argument("--expect", metavar="FILE", help="YAML file of expectations (instead of the scenario's expect:)")
    v.add_argument(
        "--partial",
        action="store_true",
        help="verify what a truncated log holds (also what a killed run left beside LOG: LOG.<pid>.partial)",
    )
    v.add_argument(
        "--key",
        metavar="KEY.pub",
        help="the log must carry a valid signature by this Ed25519 public key (testbench run --sign)",
    )
    v.add_argument("--json", action="store_true", help="print the checks as one JSON object")

    rr = command(sub, "replay", cmd_replay)
    rr.add_argument("log", metavar="LOG.mcap")
    rr.add_argument(
        "--component",
        default="controller",
        metavar="NAME",
        help="the FMU component of a system's log to replay, from /NAME/io (default: controller)",
    )
    rr.add_argument("--fmu", metavar="OTHER.fmu", help="another build of the controller, with the same ports")
    rr.add_argument(
        "--rtol",
        type=float,
        metavar="R",
        help="allowed difference relative to each command's largest recorded magnitude (default 1e-9: "
        "another CPU's or compiler's last bits)",
    )
    rr.add_argument(
        "--tol", type=float, default=0.0, metavar="X", help="allowed absolute difference, added (default 0)"
    )
    rr.add_argument("--exact", action="store_true", help="require the recorded bits (rtol and tol 0)")
    rr.add_argument("--param", action="append", metavar="NAME=VALUE", help="override an FMU parameter of the run")
    rr.add_argument("--json", action="store_true")

    nd = command(sub, "node", cmd_node)
    nd.add_argument(
        "fmu",
        metavar="FMU|SCENARIO",
        help="an .fmu file, a model folder (model.toml + model.c) or a built-in controller name (then --joints); "
        "or a scenario with --component NAME",
    )
    nd.add_argument(
        "--component",
        metavar="NAME[+NAME...]",
        help="run the scenario's FMU component NAME as it gives it: its FMU, parameters, period, DBC and "
        "can.signals (--param, --signal, --period and --dbc override, for the shorthand's controller); "
        "a system's components joined by + run in one process",
    )
    nd.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a value of the scenario")
    nd.add_argument(
        "--bus", required=True, metavar="SPEC", help="INTERFACE:CHANNEL, e.g. socketcan:vcan0 or remote:127.0.0.1:54701"
    )
    nd.add_argument("--dbc", metavar="FILE", help="default: the bench DBC")
    nd.add_argument(
        "--period",
        type=seconds,
        metavar="S",
        help="the FMU's step, s (default 0.002, or the component's period in its scenario)",
    )
    nd.add_argument("--param", action="append", metavar="NAME=VALUE", help="an FMU parameter (value read as YAML)")
    nd.add_argument(
        "--signal",
        action="append",
        metavar="PORT[k]=FRAME.SIGNAL",
        help="map an input element (k from 1), e.g. --signal q[1]=SENSOR_1.q_1",
    )
    nd.add_argument(
        "--log",
        metavar="LOG.mcap",
        help="write what the node saw and sent (a log a run: LOG.mcap, then LOG-2.mcap, ...)",
    )
    nd.add_argument(
        "--duration", type=seconds, metavar="S", help="stop after S wall-clock seconds (default: until stopped)"
    )
    nd.add_argument("--joints", type=int, default=1, help="joints of a built-in controller (default 1)")
    nd.add_argument("--fmi", type=int, choices=[2, 3], default=3, help="FMI version of a built-in controller")
    nd.add_argument("--realtime", action="store_true", help="ask for SCHED_FIFO where permitted")

    for name, func, text in (
        ("hil", cmd_hil, "run a scenario's plant, events and log paced to the wall clock against the nodes on a bus"),
        (
            "rehearse",
            cmd_rehearse,
            "start the scenario's remote components as node processes and a hil run against them over loopback",
        ),
    ):
        h = sub.add_parser(
            name,
            help=text,
            description=text + ".  Reports period jitter (p50/p99/max), deadline misses "
            "with their measured causes, command frames lost and late, datagrams dropped from addresses that are "
            "not the bus's peers, the target errors and the verdict (as testbench run's: a deadline miss or a "
            "foreign datagram fails it unless the scenario's expect: events: deadline_miss or foreign_datagram "
            "allows it; a run cut short by --duration by how it ended and its safety reactions only).  Ctrl-C or "
            "SIGTERM ends the "
            "run and finishes the log (complete, status interrupted).  Exit 0 the verdict passed, 1 it failed, "
            "2 bad input, 130 interrupted.",
        )
        h.add_argument("scenario", metavar="SCENARIO.yaml")
        h.add_argument(
            "--remote",
            action="append",
            metavar="NAME[+NAME...][,...]",
            help="the FMU components that run as nodes on the bus: a comma between node processes, + between "
            "the components of one (globs allowed: 'ctrl,drive*'); default: the components with the same "
            "ecu: share one, else the controller",
        )
        if name == "hil":
            h.add_argument(
                "--bus",
                required=True,
                metavar="SPEC",
                help="INTERFACE:CHANNEL, e.g. socketcan:vcan0 or remote:127.0.0.1:54701",
            )
        else:
            h.add_argument("--node-log", metavar="LOG.mcap", help="the node's own log (several nodes: LOG-<node>.mcap)")
            h.add_argument(
                "--transport",
                choices=["udp", "remote"],
                default="udp",
                help="between the plant and the node on 127.0.0.1: udp (a step's frames one datagram a peer, "
                "no server; default) or remote (python-can-remote's WebSocket server)",
            )
        h.add_argument(
            "--cpu",
            type=int,
            metavar="N",
            help="pin the loop to CPU N where permitted (rehearse --realtime: default the last CPU, the nodes off it)",
        )
        h.add_argument(
            "--realtime", action="store_true", help="ask for SCHED_FIFO where permitted (the node too, with rehearse)"
        )
        h.add_argument(
            "--duration", type=seconds, metavar="S", help="wall-clock seconds to run (default: the scenario's duration)"
        )
        h.add_argument(
            "--startup-timeout",
            type=seconds,
            default=15.0,
            metavar="S",
            help="wait up to S wall-clock seconds for the nodes' first valid frames before the first step "
            "(default 15; a run whose nodes do not answer in time fails saying which frames it did not hear)",
        )
        h.add_argument(
            "-o",
            "--output",
            metavar="LOG.mcap",
            help=f"default: runs/<scenario name>-{'hil' if name == 'hil' else 'rehearsal'}.mcap "
            "(not over a log of another scenario file, as run's)",
        )
        h.add_argument("--set", action="append", default=[], metavar="key=value", help="override a scenario value")
        live_option(h)
        h.add_argument("--json", action="store_true")
        h.set_defaults(func=func)

    fl = command(sub, "foxglove-layout", cmd_foxglove_layout)
    fl.add_argument("source", nargs="?", metavar="SCENARIO|LOG.mcap")
    fl.add_argument("-o", "--output", required=True, metavar="layout.json")
    fl.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario value")

    ex = command(sub, "export", cmd_export)
    ex.add_argument("log", metavar="LOG.mcap")
    ex.add_argument("--format", required=True, choices=["asc", "blf", "candump", "csv"])
    ex.add_argument("-o", "--output", required=True, metavar="FILE")
    ex.add_argument(
        "--relative", action="store_true", help="times from the run's start (0), not from its wall-clock start"
    )

    sp = command(sub, "ssp", cmd_ssp)
    sp.add_argument("scenario", metavar="SCENARIO")
    sp.add_argument("-o", "--output", metavar="FILE.ssp", help="the archive (default: runs/<scenario file stem>.ssp)")
    sp.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario value (repeatable)")

    rp = command(sub, "report", cmd_report)
    rp.add_argument("logs", nargs="+", metavar="LOG.mcap|SWEEP_DIR")
    rp.add_argument("-o", "--output", required=True, metavar="DIR", help="directory for the figures")
    rp.add_argument(
        "--joints", metavar="J[,J...]", help="joints to draw, from 1 (default: all; the overlay: the first)"
    )
    rp.add_argument("--format", default="png", metavar="FMT[,FMT...]", help="png, svg, pdf (default png)")
    rp.add_argument("--family", action="store_true", help="also seed 000's Fig. 1, the trajectory family")

    f = command(sub, "fmus", cmd_fmus)
    f.add_argument("action", choices=["list", "build", "path"])
    f.add_argument("models", nargs="*", metavar="NAME|DIR", help="build, path: built-in names or model folders")
    f.add_argument("--joints", type=int, default=1, help="path: the FMU's joint count (default 1)")
    f.add_argument("--fmi", type=int, choices=[2, 3], default=3, help="path: its FMI version (default 3)")
    f.add_argument(
        "-o", "--output", metavar="DIR", help="build into DIR (default: build/fmus, or $TESTBENCH_BUILD_DIR)"
    )
    f.add_argument("--force", action="store_true", help="rebuild even if the sources did not change")

    nw = command(sub, "new", cmd_new)
    nw.add_argument("what", choices=["controller"])
    nw.add_argument("folder", metavar="DIR")

    ex = command(sub, "examples", cmd_examples)
    ex.add_argument("folder", nargs="?", default=".", metavar="DIR", help="default: the working directory")
    ex.add_argument("--force", action="store_true", help="replace files there that differ from the shipped ones")

    kg = command(sub, "keygen", cmd_keygen)
    kg.add_argument("key", metavar="KEY")
    return p
