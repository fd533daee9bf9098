"""Where a scenario's components and its bus come from: an FMU entry's file (a built-in or a
model folder built on first use, a controller's ECU variant, a .fmu path beside the scenario), a
plant model (Pinocchio by name, or a URDF), the CAN network's settings with its DBC and SecOC key;
and the files a run reads besides them (``input_files``).

The files a campaign's runs share are found once (testbench/shipped.py's memo), and
each failure is a BadInput at the key the user wrote.  testbench/build.py builds the bench from
what these give.
"""

from __future__ import annotations

from pathlib import Path

from . import ecubuild, fmubuild, shipped
from .can.network import CanConfig, Fault
from .can.secoc import SecocConfig, load_key
from .errors import BadInput, shown_value
from .scenario import LoadedScenario, arm_name, seconds_to_ns


def is_path(fmu: str) -> bool:
    """Whether an fmu: value is a path (a .fmu, a folder), not a built-in's name."""
    return fmu.endswith(".fmu") or "/" in fmu or "\\" in fmu or fmu.startswith(".")


def _beside(loaded: LoadedScenario, fmu: str) -> Path:
    """A path the scenario names: relative to the scenario file (else, for a --set from the
    shell, to the working directory)."""
    p = Path(fmu).expanduser()
    if p.is_absolute():
        return p
    beside = loaded.path.parent / p
    return beside if beside.exists() or not p.exists() else p


def model_folder(loaded: LoadedScenario, fmu: str) -> Path | None:
    """The model source folder an fmu: names (model.toml + model.c, as fmus/pd), or None: a path
    to a folder, or a name that is no built-in but a folder beside the scenario."""
    if fmu.endswith(".fmu"):
        return None
    if is_path(fmu):
        p = _beside(loaded, fmu)
        return p if p.is_dir() else None
    if (fmubuild.SOURCE_DIR / fmu / "model.toml").is_file():
        return None
    p = loaded.path.parent / fmu
    return p if (p / "model.toml").is_file() else None


def check_fmu_named(loaded: LoadedScenario, fmu: str) -> None:
    """BadInput where fmu: names nothing: no built-in, no model folder, no file where a path is
    looked for (fmu_path's places), without building anything."""
    if model_folder(loaded, fmu) is not None:
        return
    if is_path(fmu):
        if not _beside(loaded, fmu).exists():
            raise BadInput(_not_found(loaded, fmu))
        return
    fmubuild.model_spec(fmu)


def _not_found(loaded: LoadedScenario, fmu: str) -> str:
    """A relative FMU path that is in neither place _beside looks, said with both."""
    return (
        f"{fmu}: FMU file not found (neither beside the scenario, {loaded.path.parent / fmu}, "
        f"nor in the working folder, {Path.cwd() / fmu})"
    )


def fmu_path(loaded: LoadedScenario, loc: tuple, fmu: str, joints: int, fmi: int) -> Path:
    """An FMU of the scenario: a built-in one, or a model folder anywhere (each built into the
    build cache on first use, and again when its sources change), or a .fmu path as it is;
    paths are relative to the scenario file (else, for a --set from the shell, to the working
    directory)."""
    try:
        folder = model_folder(loaded, fmu)
        if folder is not None:
            return fmubuild.build_folder(folder, joints, fmi)
        if is_path(fmu):
            path = _beside(loaded, fmu)
            if not path.exists() and not Path(fmu).expanduser().is_absolute():  # (absolute: said where read)
                raise BadInput(_not_found(loaded, fmu))
            return path
        return fmubuild.build(fmu, joints, fmi)
    except BadInput as e:
        raise loaded.error(loc, str(e)) from None


def default_joints(loaded: LoadedScenario, fmu: str, arm_joints: int) -> int:
    """A built-in FMU's (or model folder's) joint count: the arm's, unless the model is built for
    one count only (a drive, a plant FMU: one joint each)."""
    if fmu.endswith(".fmu"):
        return arm_joints
    try:
        folder = model_folder(loaded, fmu)
        if folder is not None:
            counts = fmubuild.folder_spec(folder).joints
        elif is_path(fmu):
            return arm_joints
        else:
            counts = fmubuild.model_spec(fmu).joints
    except BadInput:
        return arm_joints  # (said by fmu_path, where the entry is)
    return counts[0] if len(counts) == 1 else arm_joints


def component_fmu(loaded: LoadedScenario, i: int, arm_joints: int, found: dict[str, Path] | None = None) -> Path:
    """The FMU of entry i of the bench (``loaded.components[i]``): its joints: or the built-in's
    default for an arm of arm_joints, built if it is a built-in or a model folder; BadInput at the
    key the user wrote.  found: the FMUs a build has found so far, by what finds them (below):
    an entry found like an earlier one is handed its file, not found (and its build checked) again."""
    c = loaded.components[i]
    assert c.fmu is not None  # (an FMU entry: the schema makes an entry a model or an FMU)

    def find() -> Path:
        assert c.fmu is not None
        joints = c.joints or default_joints(loaded, c.fmu, arm_joints)
        if getattr(c, "can", None):
            ecu = ecu_fmu(loaded, i, joints)
            if ecu is not None:
                return ecu
        return fmu_path(loaded, loaded.component_loc(i, "fmu"), c.fmu, joints, c.fmi)

    # (what finds it: the entry's fmu, joints, fmi and can, the arm, the scenario's folder, and for
    # an ECU variant the DBC and buses; not its parameters, which a campaign's runs vary)
    can = loaded.spec.can
    ecu = getattr(c, "can", None)
    key = shipped.key("FMU", c.fmu, c.joints, c.fmi, repr(ecu), arm_joints, loaded.path.parent, can.dbc, can.buses)
    if found is None:
        return shipped.resolved(key, find)
    if key not in found:
        found[key] = shipped.resolved(key, find)
    return found[key]


def ecu_fmu(loaded: LoadedScenario, i: int, joints: int) -> Path | None:
    """A controller built from source whose entry puts it on a bus (``can:``) without terminals of
    its own: its ECU variant, with the scenario's DBC (testbench/ecubuild.py); None for an FMU
    that is on the bus by its own FMI-LS-BUS terminals."""
    c = loaded.components[i]
    loc = loaded.component_loc(i, "fmu")
    assert c.fmu is not None  # (an FMU entry)
    try:
        folder = model_folder(loaded, c.fmu)
        if folder is None and is_path(c.fmu):
            return None  # a .fmu file: its terminals are its own
        spec = fmubuild.folder_spec(folder) if folder is not None else fmubuild.model_spec(c.fmu)
        if spec.terminals:
            return None
        if c.fmi != 3:
            raise BadInput("the ECU variant of a controller (on the bus through can:) is an FMI 3 FMU: drop fmi: 2")
        buses = {k: list(v) for k, v in loaded.spec.can.buses.items()}
        can_fd = loaded.spec.can.data_bitrate is not None
        return ecubuild.build_ecu(spec, joints, dbc_path(loaded), buses, secoc=secoc_config(loaded), can_fd=can_fd)
    except BadInput as e:
        raise loaded.error(loc, str(e)) from None


def urdf_file(loaded: LoadedScenario, name: str) -> Path | None:
    """The URDF file a plant model name stands for (relative to the scenario first); None for a
    model built into the project."""
    if not name.endswith(".urdf"):
        return None

    def find() -> Path:
        if Path(name).is_absolute():
            return Path(name)
        beside = loaded.path.parent / name
        return beside if beside.exists() or not Path(name).exists() else Path(name)

    return shipped.resolved(shipped.key("URDF", name, loaded.path.parent), find)


def input_files(loaded: LoadedScenario, dbc: Path | None = None) -> dict[str, Path]:
    """The files a run reads besides its scenario and its FMUs (which the log's components name
    with their sha256): the DBC and every URDF plant model, by the key that names them.  A
    campaign's resume compares their digests (the built-in models and DBC are the testbench's
    version).  dbc: the run's, already resolved (its CAN settings'), else found here."""
    out = {"can.dbc": dbc if dbc is not None else dbc_path(loaded)}
    for c in loaded.components:
        urdf = urdf_file(loaded, c.model) if c.model is not None else None
        if urdf is not None:
            out[f"{c.name}.model"] = urdf
    return out


def load_model(loaded: LoadedScenario, loc: tuple, name: str, params: dict):
    """A Pinocchio model by name or URDF path (relative to the scenario), or BadInput at loc."""
    import plant as plants  # (here: a node process of FMUs never loads Pinocchio, 0.1 CPU-s)

    urdf = urdf_file(loaded, name)
    if urdf is not None:
        name = str(urdf)
    for key, value in params.items():  # (a components: entry's params are any YAML)
        if not isinstance(value, bool | int | float):
            raise loaded.error((*loc, "params", key), f"takes a number (or true/false), got {shown_value(value)}")
    try:
        return plants.load(name, **params)
    except plants.UnknownParameter as e:
        raise loaded.error((*loc, "params", e.param), did_you_mean_in(str(e), e.param, e.known)) from None
    except ValueError as e:
        if "unknown plant" in str(e):
            raise loaded.error((*loc, "model"), did_you_mean_in(str(e), name, plants.names())) from None
        raise loaded.error((*loc, "params"), str(e)) from None


def did_you_mean_in(message: str, word: str, known) -> str:
    """message with a did-you-mean for word among known put before its last parenthesis."""
    from .expectations import did_you_mean

    hint = did_you_mean(word, known)
    head, paren, tail = message.rpartition(" (")
    return f"{head} ({hint}{tail}" if paren and hint else message


def fmu_said(loaded: LoadedScenario, path: Path, text: str) -> str:
    """An FMU's message as the user reads it: a built FMU (a built-in or a model folder, in the
    build cache) by its file name, not the cache's path; an FMU file as the scenario names it."""
    try:
        built = Path(path).resolve().is_relative_to(fmubuild.build_dir().resolve())
    except OSError:
        built = False
    return text.replace(str(path), Path(path).name) if built else text


def dbc_path(loaded: LoadedScenario) -> Path:
    """The scenario's DBC: can.dbc (relative to the scenario), else the bench DBC."""
    c = loaded.spec.can
    if c.dbc is None:
        return Path(CanConfig.dbc)  # (the package's: every machine with the package has it)
    dbc = c.dbc

    def find() -> Path:
        p = Path(dbc).expanduser()
        if p.is_absolute():
            return p
        return loaded.path.parent / p if (loaded.path.parent / p).exists() or not p.exists() else p

    return shipped.resolved(shipped.key("DBC", dbc, loaded.path.parent), find)


def can_config(loaded: LoadedScenario) -> CanConfig:
    """The scenario's CAN network settings, times in ns and the DBC path resolved."""
    spec = loaded.spec
    c = spec.can
    dbc = dbc_path(loaded)
    end = seconds_to_ns(spec.duration)
    faults = [
        Fault(
            f.kind,
            loaded.time_ns(("can", "faults", i, "t"), f.t),
            end + 1 if f.until is None else loaded.time_ns(("can", "faults", i, "until"), f.until),
            f.node,
            f.id,
            f.frames_per_step,
            f.bus,
            f.extended,
        )
        for i, f in enumerate(c.faults)
    ]
    for i, f in enumerate(c.faults):
        if f.kind == "babble" and not f.extended and f.id > 0x7FF:
            raise loaded.error(
                ("can", "faults", i, "id"), f"0x{f.id:X} does not fit an 11-bit id: say extended: true for a 29-bit one"
            )
        if f.bus is not None and f.bus not in c.buses:
            raise loaded.error(("can", "faults", i, "bus"), f"no bus {f.bus!r} (buses: {', '.join(c.buses)})")
    return CanConfig(
        secoc=secoc_config(loaded),
        interface=spec.bus,
        dbc=Path(dbc),
        signals=dict(c.signals),
        buses={k: list(v) for k, v in c.buses.items()},
        bitrate=c.bitrate,
        data_bitrate=c.data_bitrate,
        direct=list(c.direct),
        nodes=dict(c.nodes),
        latency_steps=c.latency_steps,
        drop=float(c.drop),
        corrupt=float(c.corrupt),
        seed=c.seed,
        watchdog_node=arm_name(spec) if c.watchdog is not None else None,
        watchdog_periods=c.watchdog.periods if c.watchdog is not None else 0,
        watchdog_action=c.watchdog.action if c.watchdog is not None else "continue",
        faults=faults,
    )


def secoc_config(loaded: LoadedScenario) -> SecocConfig | None:
    """can.secoc with its key read (BadInput at can.secoc.key naming the file)."""
    sec = loaded.spec.can.secoc
    if sec is None:
        return None
    p = Path(sec.key).expanduser()
    path = p if p.is_absolute() else loaded.path.parent / p
    counter_bits = sec.freshness_bits - sec.trip_bits
    if not 2 <= counter_bits <= 32:
        raise loaded.error(
            ("can", "secoc", "trip_bits"),
            f"freshness_bits - trip_bits is the message counter's bits: 2 to 32, not {counter_bits}",
        )
    try:
        key = load_key(path)
    except BadInput as e:
        raise loaded.error(("can", "secoc", "key"), str(e)) from None
    return SecocConfig(key, path, tuple(sec.messages), sec.mac_bits, sec.freshness_bits, sec.trip_bits, sec.trip)
