"""A campaign's runs checked before the first one runs: bad input is exit 2 once, naming the run.

Every run's scenario is loaded with its overrides (the schema, the cross-checks, the expectations),
the FMUs it names are found (a built-in or model folder built), their parameters checked against
each FMU's model description, the plant models loaded, and the first run of each scenario file is
built whole (wiring, CAN, schedule), as ``testbench run`` would before its log.  What the checks
learn is what a resume compares with a log: the resolved scenario, each FMU's sha256, the digests
of the DBC and URDF models (``RunKey``).  Caches keep this a few milliseconds a run: a model
description, a plant model and a digest are read once per campaign.
"""

from __future__ import annotations

import json
from pathlib import Path

from .. import scenario
from ..build import build_master, check_params
from ..components.fmu import FMUComponent
from ..errors import BadInput
from ..execution import file_digest, input_digests
from ..resolve import component_fmu, fmu_said, load_model
from .expand import SweepRun
from .resume import RunKey, resolved_json


class RunChecker:
    """check(run) -> RunKey, or BadInput naming the run id and the key; one checker a campaign
    (its caches are the campaign's)."""

    def __init__(self) -> None:
        self._built: set[str] = set()  # scenario files whose first run was built whole
        self._models: dict[str, int] = {}  # (model, params) -> the arm's joint count
        self._fmus: dict[tuple, Path] = {}  # (fmu, joints, fmi, scenario folder) -> the FMU's path
        self._parts: dict[Path, FMUComponent] = {}  # FMU path -> its description (never loaded)
        self.digests: dict = {}  # sha256 by (path, mtime, size)

    def check(self, run: SweepRun) -> RunKey:
        return self.check_loaded(run)[0]

    def check_loaded(self, run: SweepRun):
        """(check(run), the run's loaded scenario)."""
        try:
            loaded = scenario.load(run.scenario, run.overrides)
            return self._check(loaded, run), loaded
        except BadInput as e:
            raise BadInput(f"run {run.id}: {e}") from None

    def _check(self, loaded, run: SweepRun) -> RunKey:
        arm = scenario.arm_name(loaded.spec)
        joints = 1
        for i, c in enumerate(loaded.components):
            if c.model is not None:
                key = json.dumps([c.model, c.params, str(loaded.path.parent)], sort_keys=True, default=str)
                if key not in self._models:
                    self._models[key] = load_model(loaded, loaded.component_loc(i), c.model, c.params).nv
                if c.name == arm:
                    joints = self._models[key]
        fmus = {}
        for i, c in enumerate(loaded.components):
            if c.fmu is None:
                continue
            # (what finds the FMU: an ECU variant's DBC and buses too)
            can = loaded.spec.can
            ecu = (repr(getattr(c, "can", None)), can.dbc, json.dumps(can.buses, sort_keys=True, default=str))
            fmu_key = (c.fmu, c.joints, c.fmi, joints, str(loaded.path.parent), *ecu)
            if fmu_key not in self._fmus:
                self._fmus[fmu_key] = component_fmu(loaded, i, joints)
            path = self._fmus[fmu_key]
            self._check_params(loaded, i, path)
            fmus[c.name] = file_digest(path, self.digests)
        if run.scenario not in self._built:  # the whole bench once a file: what only building finds
            build_master(loaded)
            self._built.add(run.scenario)
        inputs = {k: v["sha256"] for k, v in input_digests(loaded, self.digests).items()}
        return RunKey(resolved_json(loaded.spec), fmus, inputs)

    def _check_params(self, loaded, i: int, path: Path) -> None:
        c = loaded.components[i]
        part = self._parts.get(path)
        if part is None:
            try:
                part = self._parts[path] = FMUComponent(c.name, path, None)
            except BadInput as e:
                raise loaded.error((*loaded.component_loc(i), "fmu"), fmu_said(loaded, path, str(e))) from None
        check_params(loaded, i, part, path)
