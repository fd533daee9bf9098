"""A Foxglove layout for a scenario's runs (``testbench foxglove-layout``), built with the Foxglove
SDK's ``foxglove.layouts``: per joint, q and v against the controller's reference; the torque
commanded and applied; the CAN load; the 3D arm (/robot on /tf); the Log panel (/log).  Paths
are those of testbench/viz/topics.py and the log contract (``/plant/joint_state.q[0]``)."""

from __future__ import annotations

from dataclasses import dataclass

COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"]


@dataclass
class RunShape:
    """What a layout needs to know of a run: joint names, the controller's name, the buses."""

    joints: list[str]
    controller: str | None = "controller"
    buses: tuple[str, ...] = ("can0",)
    title: str = ""
    arm: str = "plant"  # whose /<arm>/joint_state the plots read
    robot: bool = True  # a Pinocchio arm: /robot and /tf for the 3D panel (an FMU arm has none)


def shape_of(loaded) -> RunShape:
    """The RunShape of a loaded scenario (its plant model is built to name the joints; an FMU
    arm's model description is read for its joint count)."""
    spec = loaded.spec
    resolved = spec.model_dump(mode="json")
    components = None
    entry, _, arm = _system(resolved)
    if entry.get("fmu"):
        from ..components.fmu import FMUComponent
        from ..resolve import component_fmu

        i = next(k for k, c in enumerate(loaded.components) if c.name == arm)
        fmu = FMUComponent(arm, component_fmu(loaded, i, 1), None)
        components = [{"name": arm, "outputs": [[p.name, p.size] for p in fmu.outputs]}]
    return shape_of_resolved(resolved, spec.name or loaded.path.stem, components)


def _system(resolved: dict) -> tuple[dict, str | None, str]:
    """The arm's plant entry, the controller's name and the arm's name of a resolved scenario:
    the shorthand's, or a components: system's (its arm, and its first FMU with a q_target)."""
    if not resolved.get("components"):
        return resolved.get("plant") or {}, "controller", "plant"
    comps = resolved["components"]
    plants_ = [c for c in comps if c.get("model")]
    arm = resolved.get("arm") or (plants_[0]["name"] if len(plants_) == 1 else None)
    entry = next((c for c in comps if c["name"] == arm), None)
    if entry is None:
        from ..errors import BadInput

        raise BadInput(f"a layout shows an arm; this system names none (arm: {arm!r})")
    fmus = [c["name"] for c in comps if c.get("fmu") and c["name"] != arm]
    assert arm is not None  # (an entry was found by its name)
    return entry, (fmus[0] if fmus else None), arm


def shape_of_resolved(resolved: dict, title: str = "", components: list | None = None) -> RunShape:
    """The RunShape of a run from its log's resolved scenario (metadata scenario_resolved); an FMU
    arm's joints are counted from its q output in components (the log's metadata components)."""
    import plant as plants

    p, controller, arm = _system(resolved)
    bus = resolved.get("bus", "lockstep")
    buses = () if bus == "none" else tuple((resolved.get("can") or {}).get("buses") or {}) or ("can0",)
    if p.get("fmu"):
        from ..errors import BadInput

        info = next((c for c in components or [] if c.get("name") == arm), None)
        size = next((n for name, n in (info or {}).get("outputs", []) if name == "q"), None)
        if size is None:
            raise BadInput(f"the arm {arm!r} is an FMU whose q output is not known here (give its log or scenario)")
        # (a run whose arm is an FMU logs the contract's topics only, no Foxglove topics: no
        # /<controller>/signals, /can/load, /log or /robot to plot; its joint state it has)
        return RunShape(
            [f"joint{j + 1}" for j in range(int(size))], None, (), title or resolved.get("name", ""), arm, robot=False
        )
    try:
        model = plants.load(p.get("model", "arm1dof"), **(p.get("params") or {}))
    except (ValueError, TypeError) as e:
        from ..errors import BadInput

        raise BadInput(f"the log's plant {p.get('model')!r} cannot be built here: {e}") from None
    joints = [model.names[j] for j in range(1, model.njoints)]
    return RunShape(joints, controller, buses, title or resolved.get("name", ""), arm)


def _series(path: str, label: str, color: str, dashed: bool = False):
    import foxglove.layouts as fl

    return fl.PlotSeries(
        value=path, label=label, color=color, line_style="dashed" if dashed else None, timestamp_method="receiveTime"
    )


def build(shape: RunShape):
    """The layout (a foxglove.layouts.Layout)."""
    import foxglove.layouts as fl

    ctrl = shape.controller
    tabs = []
    for j, name in enumerate(shape.joints):
        c = COLORS[j % len(COLORS)]
        q = [_series(f"/{shape.arm}/joint_state.q[{j}]", f"{name} q [rad]", c)]
        v = [_series(f"/{shape.arm}/joint_state.v[{j}]", f"{name} v [rad/s]", c)]
        if ctrl:
            q.append(_series(f"/{ctrl}/signals.inputs.q_target[{j}]", f"{name} q target", "#555555", True))
            v.append(_series(f"/{ctrl}/signals.inputs.v_target[{j}]", f"{name} v target", "#555555", True))
        tabs.append(
            fl.TabItem(
                title=name,
                content=fl.SplitContainer(
                    direction="column",
                    items=[
                        fl.SplitItem(
                            content=fl.PlotPanel(
                                title=f"{name}: position", config=fl.PlotConfig(paths=q, show_legend=True)
                            )
                        ),
                        fl.SplitItem(
                            content=fl.PlotPanel(
                                title=f"{name}: velocity", config=fl.PlotConfig(paths=v, show_legend=True)
                            )
                        ),
                    ],
                ),
            )
        )
    torque = []
    for j, name in enumerate(shape.joints):
        c = COLORS[j % len(COLORS)]
        torque.append(_series(f"/{shape.arm}/joint_state.tau[{j}]", f"{name} tau applied [N m]", c))
        if ctrl:
            torque.append(_series(f"/{ctrl}/signals.outputs.tau[{j}]", f"{name} tau commanded", c, True))
    right = [fl.SplitItem(content=fl.PlotPanel(title="torque", config=fl.PlotConfig(paths=torque, show_legend=True)))]
    if shape.buses:
        load = [
            _series(f'/can/load{{bus=="{b}"}}.load', f"{b} load", COLORS[k % len(COLORS)])
            for k, b in enumerate(shape.buses)
        ]
        right.append(
            fl.SplitItem(
                content=fl.PlotPanel(
                    title="CAN load (share of the bit rate)", config=fl.PlotConfig(paths=load, show_legend=True)
                )
            )
        )
    three_d = fl.ThreeDeePanel(
        title="arm",
        config=fl.ThreeDeeConfig(
            fixed_frame="world", topics={"/robot": fl.BaseRendererSceneUpdateTopicSettings(visible=True)}
        ),
    )
    log = fl.LogPanel(title="events", config=fl.LogConfig(topic_to_render="/log", min_log_level=1))
    items = [
        fl.SplitItem(proportion=2, content=fl.TabContainer(tabs=tabs)),
        fl.SplitItem(proportion=2, content=fl.SplitContainer(direction="column", items=right)),
    ]
    if shape.robot:  # the 3D arm and the events: the Foxglove topics of a Pinocchio arm's run
        items.append(
            fl.SplitItem(
                proportion=2,
                content=fl.SplitContainer(
                    direction="column",
                    items=[fl.SplitItem(proportion=3, content=three_d), fl.SplitItem(proportion=2, content=log)],
                ),
            )
        )
    content = fl.SplitContainer(direction="row", items=items)
    return fl.Layout(content=content)
