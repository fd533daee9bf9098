"""A scenario file read whole: its bases merged, ``--set`` applied, the schema validated, the time
grid and the system cross-checked, and the shorthand (plant: + controller:) turned into the
components: system it stands for.  Every error names the file and line (or the --set) and the key.

(Named loading, not load: ``testbench.scenario.load`` is the function users call.)"""

from __future__ import annotations

import difflib
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ..errors import BadInput, shown_value
from ..expectations import ExpectationError, validate_expectations
from .overrides import apply_override, key_path, shown
from .schema import (
    MODEL_NAMES,
    UNION_TAGS,
    ComponentSpec,
    ControllerSpec,
    Scenario,
    drop_unset,
    fields_at,
    seconds_to_ns,
)
from .yamlio import KeyPath, Lines, json_quote, parse_yaml, read_text


@dataclass
class LoadedScenario:
    """A validated scenario with where it came from: the file, its text, line numbers."""

    path: Path
    text: str
    spec: Scenario
    lines: Lines = field(repr=False, default_factory=dict)
    overrides: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)  # what the user should know (printed on stderr)
    # The bench as one system, whichever way it was written: the components: list, or the
    # shorthand's two entries (controller, then plant: the order the shorthand always stepped in).
    # The one builder (testbench.build.build_system) builds from this; spec keeps what the user
    # wrote, and so does the log's resolved scenario.
    components: list[ComponentSpec] = field(default_factory=list)
    shorthand: bool = False  # written as plant: + controller:

    def component_loc(self, i: int, *rest: str | int) -> KeyPath:
        """The key path of components[i] (and of its key rest) as the user wrote it: a
        shorthand entry is its own top-level key, plant: or controller: (its name)."""
        if self.shorthand:
            return (self.components[i].name, *rest)
        return ("components", i, *rest)

    def where(self, *loc: str | int) -> str:
        """'file:line' for the deepest known part of a key path (the file that set it: the
        scenario, or a base it extends), or '--set KEY=VALUE' where an override set it."""
        for a in reversed(self.overrides):
            key = _key_of(a)
            if tuple(loc[: len(key)]) == key or (key[: len(loc)] == tuple(loc) and tuple(loc) not in self.lines):
                return f"--set {shown(a)}"
        for n in range(1, len(loc)):  # a mapping no file wrote, made by a --set of a key in it
            if tuple(loc[:n]) not in self.lines:
                made = [a for a in self.overrides if _key_of(a)[:n] == tuple(loc[:n])]
                if made:
                    return f"--set {shown(made[-1])}"
                break
        for n in range(len(loc), -1, -1):
            found = self.lines.get(tuple(loc[:n]))
            if found is not None:
                return f"{found[0]}:{found[1]}"
        return str(self.path)

    def error(self, loc: KeyPath, message: str) -> BadInput:
        """The problem at loc, said where it was written; a key of the file that fails because a
        --set changed a key beside it (--set plant.model=puma560 under the file's plant.params)
        names that --set first."""
        return BadInput(self.said(loc, message))

    def said(self, loc: KeyPath, message: str) -> str:
        """'where: key: message'; where the file's key fails after a --set changed another (the
        wiring after --set components.0.name=x), led by that --set: the one beside it, or the last."""
        where = self.where(*loc)
        return ("" if where.startswith("--set ") else self.sets_lead(loc)) + f"{where}: {_loc_str(loc)}: {message}"

    def sets_lead(self, loc: KeyPath = ()) -> str:
        """'--set A: ': the --set options a problem said at the file's line may come from, first
        (what the user typed is what the message starts with)."""
        n = 2 if loc[:1] == ("components",) else 1
        beside = [a for a in self.overrides if loc and _key_of(a)[:n] == tuple(loc[:n])]
        sets = beside[-1:] or self.overrides[-2:]
        return f"{', '.join(f'--set {shown(a)}' for a in sets)}: " if sets else ""

    @property
    def dt_ns(self) -> int:
        return seconds_to_ns(self.spec.dt)

    @property
    def n_steps(self) -> int:
        return seconds_to_ns(self.spec.duration) // self.dt_ns

    def time_ns(self, loc: KeyPath, seconds: float, allow_zero: bool = True) -> int:
        """A time of the scenario in ns, checked against the step grid."""
        try:
            ns = seconds_to_ns(seconds)
        except ValueError as e:
            raise self.error(loc, str(e)) from None
        dt = self.dt_ns
        if ns % dt:
            raise self.error(loc, f"{seconds} s is not a multiple of dt = {self.spec.dt} s")
        if ns < 0 or (ns == 0 and not allow_zero):
            raise self.error(loc, f"must be {'>= 0' if allow_zero else '> 0'} s, got {seconds}")
        end = seconds_to_ns(self.spec.duration)
        if ns > end:
            raise self.error(loc, f"{seconds} s is after the end of the run (duration {self.spec.duration} s)")
        return ns


def _key_of(assignment: str) -> KeyPath:
    """The key path of a --set KEY=VALUE."""
    return key_path(assignment.partition("=")[0])


def _loc_str(loc: KeyPath) -> str:
    out = ""
    for p in loc:
        if not isinstance(p, int):
            p = str(p)
            if not p or not p.isprintable() or len(p) > 100:  # an empty or odd key, quoted: one line a problem
                p = repr(p) if len(p) <= 100 else repr(p[:97]) + "..."
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out or "scenario"


def _check_times(s: LoadedScenario) -> None:
    spec = s.spec
    try:
        dt_ns = seconds_to_ns(spec.dt)
    except ValueError as e:
        raise s.error(("dt",), str(e)) from None
    if dt_ns <= 0:
        raise s.error(("dt",), f"must be at least 1 ns, got {spec.dt}")
    try:
        end = seconds_to_ns(spec.duration)
    except ValueError as e:
        raise s.error(("duration",), str(e)) from None
    if end % dt_ns:
        raise s.error(("duration",), f"{spec.duration} s is not a multiple of dt = {spec.dt} s")
    if end // dt_ns > spec.max_steps:
        raise s.error(
            ("duration",),
            f"{spec.duration} s at dt = {spec.dt} s is {end // dt_ns:,} steps, more than "
            f"max_steps = {spec.max_steps:,} (hours of wall time and a log to match); set "
            f"max_steps if that is meant",
        )
    previous = None
    for i, t in enumerate(spec.targets):
        ns = s.time_ns(("targets", i, "t"), t.t, allow_zero=False)
        if previous is not None and ns <= previous:
            raise s.error(("targets", i, "t"), f"target times must increase: {t.t} s follows {spec.targets[i - 1].t} s")
        previous = ns
    for i, f in enumerate(spec.can.faults):
        t0 = s.time_ns(("can", "faults", i, "t"), f.t)
        if f.until is not None and s.time_ns(("can", "faults", i, "until"), f.until) <= t0:
            raise s.error(("can", "faults", i, "until"), f"must be after t = {f.t} s, got {f.until}")
        if f.kind == "silence" and not f.node:
            raise s.error(("can", "faults", i, "node"), "a silence fault names the node (component) that goes silent")
    for i, imp in enumerate(spec.impulses):
        ns = s.time_ns(("impulses", i, "t"), imp.t)
        if ns >= end:
            raise s.error(("impulses", i, "t"), f"{imp.t} s is not before the end of the run ({spec.duration} s)")
        if not math.isfinite(imp.torque):
            raise s.error(("impulses", i, "torque"), f"must be finite, got {imp.torque}")


RESERVED_NAMES = ("targets", "trajectory", "gravity")  # the components a scenario's own keys add


def _check_system(s: LoadedScenario, data: dict[str, Any]) -> None:
    """The shorthand (plant + controller) or a components: list, not both; a list's names unique,
    each entry a plant or an FMU, its period and offset on the step grid, the arm named."""
    spec = s.spec
    if spec.components is None:
        if spec.controller is None:
            raise s.error(
                ("controller",),
                "required key is missing (a controller, or a components: list that names every component)",
            )
        if spec.arm is not None:
            raise s.error(("arm",), "only a components: list names its arm (the shorthand's plant is the arm)")
        for i, imp in enumerate(spec.impulses):
            if imp.component not in (None, "plant"):
                raise s.error(
                    ("impulses", i, "component"), f"no plant {imp.component!r}: the shorthand's plant is named plant"
                )
        return
    for key in ("plant", "controller"):
        if key in data:
            raise s.error(
                (key,),
                f"{key}: and components: both given; a components: list names the plant and the "
                f"controller among its entries",
            )
    seen: dict[str, int] = {}
    dt = s.dt_ns
    for i, c in enumerate(spec.components):
        if c.name in seen:
            raise s.error(("components", i, "name"), f"{c.name!r} is also the name of components[{seen[c.name]}]")
        if c.name in RESERVED_NAMES:
            raise s.error(
                ("components", i, "name"),
                f"{c.name!r} is the name of a component the scenario adds "
                f"itself ({', '.join(RESERVED_NAMES)}): choose another",
            )
        seen[c.name] = i
        if (c.model is None) == (c.fmu is None):
            raise s.error(("components", i), "give exactly one of model: (a Pinocchio plant) and fmu: (an FMU)")
        if c.model is not None:
            for key in ("fmi", "joints", "logging", "isolate", "step_timeout"):
                if key in c.model_fields_set:
                    raise s.error(("components", i, key), f"{key} is for an FMU; {c.name} is a plant (model:)")
        elif c.q0 is not None or c.v0 is not None:
            raise s.error(
                ("components", i, "q0" if c.q0 is not None else "v0"),
                "an FMU's start state is set by its params; q0 and v0 are for a plant (model:)",
            )
        period = dt
        if c.period is not None:
            period = s.time_ns(("components", i, "period"), c.period, allow_zero=False)
        offset = s.time_ns(("components", i, "offset"), c.offset)
        if offset >= period:
            raise s.error(("components", i, "offset"), f"{c.offset} s must be below the period ({period * 1e-9:g} s)")
    plants = [c.name for c in spec.components if c.model is not None]
    if spec.arm is not None:
        if spec.arm not in seen:
            raise s.error(("arm",), f"no component {spec.arm!r} (components: {', '.join(seen)})")
    elif len(plants) != 1 and (spec.targets or spec.trajectory or spec.impulses or spec.gravity_compensation):
        raise s.error(
            ("arm",),
            f"name the arm the targets, trajectory, impulses and gravity address: the system has "
            f"{len(plants)} Pinocchio plants ({', '.join(plants) or 'none'})",
        )
    arm = arm_name(spec)
    for i, imp in enumerate(spec.impulses):
        if imp.component is not None and imp.component not in plants:
            raise s.error(
                ("impulses", i, "component"), f"no plant {imp.component!r} (the plants: {', '.join(plants) or 'none'})"
            )
        if imp.component is None and arm not in plants:
            raise s.error(
                ("impulses", i),
                f"impulses act on a Pinocchio plant (a joint torque for one of its "
                f"steps); the arm {arm} is an FMU: name a plant under component:",
            )


def _say_no_effect(s: LoadedScenario, data: dict[str, Any]) -> None:
    """A warning naming a key the user wrote that cannot take effect in this scenario (the others:
    can: with bus: none, controller.fmi of an .fmu file, above; gravity_compensation without an
    input to read it: bad input when the bench is built, testbench/build.py)."""
    spec = s.spec
    if spec.trajectory is None and isinstance(data.get("monitor"), dict) and data["monitor"]:
        s.warnings.append(
            f"{s.where('monitor')}: monitor: ignored: it watches the tracking of a trajectory, and the "
            f"scenario has none"
        )
    entries: list[tuple[KeyPath, ControllerSpec | ComponentSpec]] = (
        [(("controller",), spec.controller)] if spec.controller is not None else []
    )
    entries += [(("components", i), c) for i, c in enumerate(spec.components or [])]
    for loc, entry in entries:
        if "step_timeout" in entry.model_fields_set and not entry.isolate:
            key = _loc_str(loc)
            s.warnings.append(
                f"{s.where(*loc, 'step_timeout')}: {key}.step_timeout: ignored without isolate: true "
                f"(a doStep in this process cannot be stopped)"
            )
    fox = data.get("foxglove")
    if isinstance(fox, dict) and "rate" in fox and not spec.foxglove.topics:
        s.warnings.append(f"{s.where('foxglove', 'rate')}: foxglove.rate: ignored: foxglove.topics is false")


def shorthand_components(spec: Scenario) -> list[ComponentSpec]:
    """The plant: + controller: shorthand as the components: system it stands for: an FMU named
    controller, then a Pinocchio plant named plant (so its topics, /controller/io and
    /plant/joint_state, are the shorthand's)."""
    c, p = spec.controller, spec.plant
    assert c is not None and p is not None  # (the shorthand: validated to have both)
    return [
        ComponentSpec(
            name="controller",
            fmu=c.fmu,
            fmi=c.fmi,
            params=dict(c.params),
            logging=c.logging,
            isolate=c.isolate,
            step_timeout=c.step_timeout,
            can=c.can,
        ),
        ComponentSpec(name="plant", model=p.model, params=dict(p.params), q0=p.q0, v0=p.v0),
    ]


def arm_name(spec: Scenario) -> str | None:
    """The component whose joints the targets, trajectory, impulses and gravity address: the
    shorthand's plant, the scenario's arm:, or a system's one Pinocchio plant."""
    if spec.components is None:
        return "plant"
    if spec.arm is not None:
        return spec.arm
    plants = [c.name for c in spec.components if c.model is not None]
    return plants[0] if len(plants) == 1 else None


def load(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> LoadedScenario:
    """Read, override, validate.  Raises BadInput naming the file, line and field.  An .ssp or
    .ssd file is a scenario of its own: its system, its default experiment's duration, dt from
    its OSP step annotation (else --set dt=...), no bus."""
    path = Path(path)
    if path.suffix.lower() in (".ssp", ".ssd"):
        text = _ssp_scenario_text(path)
        if "duration:" not in text and not any(o.partition("=")[0].strip() == "duration" for o in overrides):
            raise BadInput(
                f"{path}: no DefaultExperiment stopTime, the run's length: add one, or --set duration=SECONDS"
            )
        loaded = loads(text, path, overrides)
        if "dt:" not in text and not any(o.partition("=")[0].strip() == "dt" for o in overrides):
            loaded.warnings.append(
                f"{path}: dt: the system states no step size (an OSP FixedStepAlgorithm "
                f"annotation); the default {loaded.spec.dt} s is used: --set dt=... to choose"
            )
        return loaded
    try:
        text = read_text(path)
    except BadInput as e:
        raise BadInput(str(e) + _shipped_hint(path)) from None
    return loads(text, path, overrides)


def _shipped_hint(path: Path) -> str:
    """For a missing scenarios/... file the package ships (the docs' commands, run from a folder
    without them): how to write them out."""
    parts = Path(path).parts
    if path.exists() or "scenarios" not in parts:
        return ""
    from ..examples import SOURCE

    rel = Path(*parts[parts.index("scenarios") + 1 :])
    if not (SOURCE / rel).is_file():
        return ""
    folder = Path(*parts[: parts.index("scenarios")]) if parts.index("scenarios") else Path(".")
    return f"; it is a shipped scenario: testbench examples {folder} writes them into {folder / 'scenarios'}/"


def _ssp_scenario_text(path: Path) -> str:
    from .. import ssp

    system = ssp.read(path)
    lines = [
        f"# the scenario of {path.name}: its system as it stands (testbench/ssp.py)",
        f"name: {json_quote(system.name)}",
        f"system: {json_quote(path.name)}",
        "bus: none",
    ]
    if system.step_size is not None:
        lines.append(f"dt: {system.step_size!r}")
    if system.stop_time is not None:
        lines.append(f"duration: {system.stop_time - system.start_time!r}")
    return "\n".join(lines) + "\n"


def _with_system(
    data: dict[str, Any], path: Path, lines: Lines, overrides: list[str] | tuple[str, ...] = ()
) -> dict[str, Any]:
    """The scenario with its SSP system's components and wiring under its own (testbench/ssp.py)."""
    from .. import ssp

    set_by = [a for a in overrides if a.partition("=")[0].strip() == "system"]
    where = (
        f"--set {shown(set_by[-1])}"
        if set_by
        else "{}:{}".format(*lines[("system",)])
        if ("system",) in lines
        else str(path)
    )
    p = Path(data["system"]).expanduser()
    p = p if p.is_absolute() else (path.parent / p if path.suffix.lower() not in (".ssp", ".ssd") else path)
    try:
        system = ssp.read(p)
        if system.start_time != 0.0:
            raise BadInput(f"{p}: the default experiment starts at {system.start_time} s; runs start at 0")
        if "plant" in data or "controller" in data:
            raise BadInput("system: and plant:/controller: both given; a system names its components")
        return ssp.scenario_data(system, data, where)
    except BadInput as e:
        raise BadInput(f"{where}: system: {e}") from None


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """over on top of base: mappings merge key by key, anything else is replaced."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _read_with_bases(text: str, path: Path, seen: tuple[Path, ...] = ()) -> tuple[dict[str, Any], Lines]:
    """The scenario's data with any ``base:`` file it extends merged under it, and the lines."""
    data, lines = parse_yaml(text, str(path))
    if not isinstance(data, dict):
        raise BadInput(
            f"{path}: a scenario is a YAML mapping (keys dt, duration, plant, controller, ...), got "
            f"{type(data).__name__}"
        )
    base = data.pop("base", None)
    if base is None:
        return data, lines
    if not isinstance(base, str):
        raise BadInput(
            f"{lines[('base',)][0]}:{lines[('base',)][1]}: base: expected the path of a scenario file to extend"
        )
    where = f"{lines[('base',)][0]}:{lines[('base',)][1]}"
    if "\0" in base:
        raise BadInput(f"{where}: base: a path with a NUL byte")
    base_path = (path.parent / base).resolve()
    if base_path in seen:
        raise BadInput(f"{path}: base: {base} extends itself")
    if len(seen) >= 16:
        raise BadInput(f"{where}: base: more than 16 scenarios extend each other")
    try:
        base_text = read_text(base_path, "base scenario")
    except BadInput as e:
        raise BadInput(f"{where}: base: {e}") from None
    base_data, base_lines = _read_with_bases(base_text, base_path, (*seen, base_path))
    lines = dict(base_lines.items()) | {k: v for k, v in lines.items() if k != ("base",)}
    return _merge(base_data, data), lines


def loads(text: str, path: str | Path = "<scenario>", overrides: list[str] | tuple[str, ...] = ()) -> LoadedScenario:
    path = Path(path)
    data, lines = _read_with_bases(text, path)
    for a in overrides:
        apply_override(data, a)
    if isinstance(data.get("system"), str):
        data = _with_system(data, path, lines, overrides)
    drop_unset(data, Scenario)
    try:
        spec = Scenario.model_validate(data)
    except ValidationError as e:
        s = LoadedScenario(path, text, None, lines, list(overrides))  # type: ignore[arg-type]
        problems: list[str] = []
        seen: set[tuple[str | int, ...]] = set()
        unsaid = 0
        for err in e.errors(include_url=False):
            # (a union's member tags, "float" or "function-after[...]", are the validator's, not keys)
            loc = tuple(
                p
                for p in err["loc"]
                if not (isinstance(p, str) and (p in UNION_TAGS or p in MODEL_NAMES or _VALIDATOR_TAG.match(p)))
            )
            loc = loc or tuple(err["loc"])
            if loc in seen:  # a union (float or int) fails once per member: say it once
                continue
            seen.add(loc)
            if err["type"] != "extra_forbidden" and len(problems) >= MAX_PROBLEMS:
                unsaid += 1  # (counted, not formed: a 1,000,000-element list fails a million times)
                continue
            msg = err["msg"].removeprefix("Value error, ")  # (a validator's own message says it all)
            if err["type"] == "extra_forbidden":
                close = difflib.get_close_matches(str(loc[-1]), fields_at(loc), n=1)
                msg = "unknown key" + (
                    f" (did you mean {close[0]!r}?)"
                    if close
                    else f" (known here: {', '.join(fields_at(loc))})"
                    if fields_at(loc)
                    else ""
                )
            elif err["type"] == "missing":
                msg = "required key is missing"
            elif err["type"] == "model_type":  # ("a valid dictionary or instance of PlantSpec": the class is ours)
                keys = ", ".join(fields_at((*loc, "")))
                msg = f"expected a mapping (keys: {keys}), got {shown_value(err.get('input'))}"
            elif "input" in err:
                msg += f", got {shown_value(err['input'])}"
            problems.append(s.said(loc, msg))
        if isinstance(data, dict) and not any(k in data for k in ("controller", "components", "system")):
            # (optional in the schema, since a components: list may stand for it: said as before)
            problems.append(
                s.said(
                    ("controller",),
                    "required key is missing (a controller, or a components: list that names every component)",
                )
            )
        # an unknown key first: it is most often the cause of a "missing" one (a typo)
        problems.sort(key=lambda x: "unknown key" not in x)
        shown = problems[:MAX_PROBLEMS]
        if len(problems) + unsaid > MAX_PROBLEMS:
            shown.append(f"{path}: ... and {len(problems) + unsaid - MAX_PROBLEMS:,} more problem(s)")
        raise BadInput("\n".join(shown)) from None
    loaded = LoadedScenario(path, text, spec, lines, list(overrides))
    if spec.bus == "none" and "can" in data:
        loaded.warnings.append(f"{loaded.where('can')}: can: ignored: bus is none (direct wiring, no frames)")
    fmu = spec.controller.fmu if spec.controller is not None else ""
    if (
        fmu.endswith(".fmu")
        and "fmi" in (data.get("controller") or {})
        and not any(o.partition("=")[0].strip() == "controller.fmu" for o in overrides)
    ):
        # (a --set controller.fmu=FILE over a file's built-in and its fmi: the fmi was for the built-in)
        loaded.warnings.append(
            f"{loaded.where('controller', 'fmi')}: controller.fmi is ignored for an .fmu file "
            "(its modelDescription.xml says its FMI version)"
        )
    _check_times(loaded)
    _check_system(loaded, data)
    _say_no_effect(loaded, data)
    loaded.shorthand = spec.components is None
    loaded.components = shorthand_components(spec) if spec.components is None else list(spec.components)
    if spec.expect:
        try:
            validate_expectations(spec.expect, "expect")
        except ExpectationError as e:
            raise BadInput(f"{loaded.where('expect', *e.key)}: {e}") from None
    return loaded


MAX_PROBLEMS = 10  # of a scenario that does not validate, shown at once
_VALIDATOR_TAG = re.compile(r"^[a-z][a-z_-]*\[.*\]$", re.S)  # a union member as pydantic names it: function-after[...]
