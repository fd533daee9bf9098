"""``testbench compare``: controllers on one scenario, side by side, each judged as run judges it:
the scenario's expectations, all of them, whichever FMU runs; the first failed check is the reason."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from ..errors import BadInput, RunFailed
from .common import EXIT_FAILED, EXIT_OK, load_scenario
from .output import fmt

# Seed 000's published figures (mean absolute error over the Table I targets after the first).
SEED_000 = {
    ("allen2011-table1", "analytic_pd"): (0.0037, 0.0195),
    ("allen2011-impulses", "analytic_pd"): (0.0029, 0.0335),
    ("allen2011-table1", "hermite_pd"): (0.0493, 1.0448),
    ("allen2011-impulses", "hermite_pd"): (0.0493, 1.0448),
}


def worst(values) -> float | None:
    vals = [abs(v) for v in values or [] if v is not None]
    return max(vals) if vals else None


def compare_plan(path, own, args) -> list[tuple[str, str, str]]:
    """The pairings of one scenario, as (row label, component, FMU): --controllers swap the
    shorthand's controller (the scenario's own by default); each --swap NAME=FMU swaps one FMU
    component of any system, after a row of the scenario as it is.  A --swap is checked before
    any run: NAME an FMU component, the new FMU's ports fitting the wiring (BadInput naming it)."""
    fmu_names = [c.name for c in own.components if c.fmu is not None]
    if not args.swap:
        if not own.shorthand:
            raise BadInput(
                f"{path}: --controllers swaps the controller of a plant: + controller: scenario; this one is "
                f"a components: system: --swap NAME=FMU swaps one of its FMUs ({', '.join(fmu_names)})"
            )
        from ..resolve import check_fmu_named

        for c in args.controllers or []:  # (a name that names nothing is a typo: said before any run; a
            try:  # controller that exists but does not fit the arm is a row of its own)
                check_fmu_named(own, c)
            except BadInput as e:
                raise BadInput(f"--controllers {c}: {e}") from None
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
            raise BadInput(
                f"--swap {swap}: {path} has no FMU component {name!r} (its FMU components: {', '.join(fmu_names)})"
            )
        check_swap(path, own, name, fmu, swap, args.set or [])
        plan.append((f"{name}={Path(fmu).stem if fmu.endswith('.fmu') else fmu}", name, fmu))
    return plan


def check_swap(path, own, name: str, fmu: str, swap: str, sets: list) -> None:
    """The swapped bench built, not run: the new FMU found and its ports wired, or BadInput."""
    from .. import scenario
    from ..build import build_master

    i = next(k for k, c in enumerate(own.components) if c.name == name)
    key = ".".join(map(str, own.component_loc(i)))
    try:
        loaded = scenario.load(path, [f"{key}.fmu={fmu}", f"{key}.params={{}}", "expect={}", *sets])
        build_master(loaded)
    except BadInput as e:
        raise BadInput(f"--swap {swap}: {e}") from None


def compare_log(out_dir: Path, path, component: str, fmu: str) -> Path:
    """The log of one pairing: <scenario file's stem>-[<component>-]<FMU's stem>.mcap."""
    stem = Path(fmu).stem if component == "controller" else f"{component}-{Path(fmu).stem}"
    return out_dir / f"{Path(path).stem}-{stem}.mcap"


def cmd_compare(args) -> int:
    """Every scenario with every controller; a pairing that cannot run is a row of its own."""
    from .. import scenario
    from ..execution import run

    rows: list[dict[str, Any]] = []
    out_dir = Path(args.output)
    if args.swap and args.controllers:
        raise BadInput("--swap and --controllers: give one (--controllers A is --swap controller=A)")
    owns = {path: load_scenario(path, args.set) for path in args.scenarios}  # bad input in a scenario: exit 2 at once
    plans = {path: compare_plan(path, own, args) for path, own in owns.items()}  # and in a --swap, before any run
    written: dict[Path, str] = {}  # a log path: the scenario file whose run writes it
    for path, plan in plans.items():
        for _, component, fmu in plan:
            log = compare_log(out_dir, path, component, fmu)
            first = written.setdefault(log, str(path))
            if Path(first).resolve() != Path(path).resolve():  # (one would replace the other's in silence)
                raise BadInput(
                    f"{first} and {path} would both write {log}: their files share a name; "
                    f"compare them into separate -o folders, or rename one"
                )
    for path, own in owns.items():
        for label, component, fmu in plans[path]:
            name = own.spec.name or Path(path).stem
            row = {
                "scenario": name,
                "controller": label,
                "status": "error",
                "verdict": "fail",
                "reason": "",
                "mean_q_error": None,
                "mean_v_error": None,
                "max_tracking_error": None,
                "final_tracking_error": None,
            }
            seed = SEED_000.get((name, Path(fmu).stem)) if component == "controller" else None
            row["seed_mean_q_error"], row["seed_mean_v_error"] = seed if seed else (None, None)
            # every pairing is judged as testbench run of the scenario with that FMU would judge
            # it: the scenario's expectations, all of them; another FMU runs with its own default
            # parameters (the scenario's are its own FMU's)
            key = own.component_loc(next(i for i, c in enumerate(own.components) if c.name == component))
            key = ".".join(map(str, key))
            foreign = fmu != next(c.fmu for c in own.components if c.name == component)
            overrides = [f"{key}.fmu={fmu}"] + ([f"{key}.params={{}}"] if foreign else [])
            if args.only_status_and_safety:
                overrides.append("expect={}")
            log = compare_log(out_dir, path, component, fmu)
            try:
                result = run(scenario.load(path, overrides + (args.set or [])), log)
            except (BadInput, RunFailed) as e:
                row["reason"] = str(e)
                rows.append(row)
                continue
            t = result.tracking or {}
            failed = next((c for c in result.checks if not c.ok), None)
            row.update(
                {
                    "status": result.status.status,
                    "verdict": "pass" if result.passed else "fail",
                    "reason": f"{failed.name}: {failed.value} (expected {failed.expected})" if failed else "",
                    "mean_q_error": result.errors.mean_q,
                    "mean_v_error": result.errors.mean_v,
                    "max_tracking_error": worst(t.get("max_tracking_error")),
                    "final_tracking_error": worst(t.get("final_tracking_error")),
                    "expectations": "status and safety only" if args.only_status_and_safety else "the scenario's",
                    "log": str(log),
                }
            )
            rows.append(row)
    if args.json:
        from ..log.rows import json_value

        print(json.dumps(json_value(rows), allow_nan=False, default=lambda x: None))
    else:
        tracking = any(r["max_tracking_error"] is not None for r in rows)
        # (the columns as wide as their longest entry: a scenario or controller name is not cut)
        sw = max([26, *(len(str(r["scenario"])) for r in rows)])
        cw = max([12, *(len(str(r["controller"])) for r in rows)])
        head = (
            f"{'scenario':<{sw}} {'controller':<{cw}} {'|dq| [rad]':>11} {'|dv| [rad/s]':>13}"
            f" {'seed |dq|':>10} {'seed |dv|':>10}"
        )
        if tracking:
            head += f" {'max |e| [rad]':>14} {'final |e|':>10}"
        print(head + "  verdict", file=sys.stdout)
        for r in rows:
            seed_q = f"{r['seed_mean_q_error']:10.4f}" if r["seed_mean_q_error"] is not None else f"{'':>10}"
            seed_v = f"{r['seed_mean_v_error']:10.4f}" if r["seed_mean_v_error"] is not None else f"{'':>10}"
            line = (
                f"{r['scenario']:<{sw}} {r['controller']:<{cw}} {fmt(r['mean_q_error'], 11)} "
                f"{fmt(r['mean_v_error'], 13)} "
                f"{seed_q} {seed_v}"
            )
            if tracking:
                line += f" {fmt(r['max_tracking_error'], 14, 6)} {fmt(r['final_tracking_error'], 10, 6)}"
            verdict = r["verdict"].upper() + (f"  {r['reason']}" if r["reason"] else "")
            if r["status"] == "error":
                verdict = f"ERROR: {r['reason']}"
            print(f"{line}  {verdict}")
        judged = (
            "how each run ended and its safety reactions only (--only-status-and-safety)"
            if args.only_status_and_safety
            else "each scenario's expectations, as testbench run judges it"
        )
        print(
            f"(means over the targets after the first; tracking: the worst joint; verdicts: {judged}; "
            f"the reason: the first failed check; logs in {out_dir}/)"
        )
    return EXIT_OK if all(r["verdict"] == "pass" for r in rows) else EXIT_FAILED
