"""Which components of a bench run as node processes in a rehearsal, and in which.

``--remote`` names them: a comma between node processes, ``+`` between the components one process
runs (as axes share a drive unit), each name a component or a glob (``drive*``):
``--remote ctrl,drive*`` is two processes, the controller and the six drives.  Without it, the
scenario says: the components with the same ``ecu:`` share one process; the shorthand's
``controller`` is one; a system that marks none and has an FMU named ``controller`` runs that.
Only FMU components run as nodes: the arm, the targets and the verdict stay on the plant side.
"""

from __future__ import annotations

import fnmatch

from ..errors import BadInput
from ..scenario import LoadedScenario, arm_name


def fmu_components(loaded: LoadedScenario) -> list[str]:
    return [c.name for c in loaded.components if c.fmu is not None]


def remote_groups(
    loaded: LoadedScenario, spec: list[str] | str | None, option: str = "--remote"
) -> list[tuple[str, ...]]:
    """The node processes (each a tuple of component names, in the scenario's order), or BadInput
    naming what is not an FMU component of the bench."""
    fmus = fmu_components(loaded)
    if spec is None or spec == []:
        marked: dict[str, list[str]] = {}
        for i, c in enumerate(loaded.components):
            if c.ecu is not None:
                if c.fmu is None:
                    raise loaded.error(
                        loaded.component_loc(i, "ecu"), f"{c.name} is no FMU: only an FMU component runs as a node"
                    )
                marked.setdefault(c.ecu, []).append(c.name)
        if marked:
            return [tuple(names) for names in marked.values()]
        if "controller" in fmus:
            return [("controller",)]
        raise BadInput(
            f"{loaded.path}: say which components run as nodes: {option} NAME[,NAME...] "
            f"or ecu: in the scenario (its FMU components: {', '.join(fmus) or 'none'})"
        )
    items = [spec] if isinstance(spec, str) else list(spec)
    groups: list[tuple[str, ...]] = []
    taken: dict[str, int] = {}
    arm = arm_name(loaded.spec)
    for text in items:
        for item in text.split(","):
            names: list[str] = []
            for pattern in item.split("+"):
                pattern = pattern.strip()
                if not pattern:
                    raise BadInput(f"{option} {text}: an empty name (NAME[+NAME...][,NAME...])")
                found = [n for n in fmus if fnmatch.fnmatchcase(n, pattern)]
                if not found:
                    why = (
                        "; it is the arm, which stays on the plant side"
                        if pattern == arm
                        else "; it is a plant, which stays on the plant side"
                        if any(c.name == pattern for c in loaded.components)
                        else ""
                    )
                    raise BadInput(
                        f"{option} {pattern}: {loaded.path} has no FMU component {pattern!r} (its FMU "
                        f"components: {', '.join(fmus) or 'none'}){why}"
                    )
                names += [n for n in found if n not in names]
            for n in names:
                if n in taken:
                    raise BadInput(f"{option} {text}: {n} is named twice (each component runs in one process)")
                taken[n] = len(groups)
            groups.append(tuple(n for n in fmus if n in names))
    return groups


def reads_every(loaded: LoadedScenario, group: tuple[str, ...]) -> int:
    """The master steps a node process reads the bus at: every n-th from step 0, n its components'
    period in steps where they share one and start at 0, else 1 (every step).  The udp bus holds
    a step's datagram to it until then (its every=)."""
    spec = {c.name: c for c in loaded.components}
    dt = loaded.dt_ns
    periods = set()
    for name in group:
        c = spec[name]
        if c.offset:
            return 1
        periods.add(dt if c.period is None else round(c.period * 1e9))
    period = periods.pop() if len(periods) == 1 else dt
    return period // dt if period % dt == 0 else 1
