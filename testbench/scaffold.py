"""``testbench new controller DIR``: a model folder a user edits into their own controller, and a
scenario that runs it on the 1-DOF arm, written outside this checkout.

The folder is what ``fmus/pd`` is (model.toml with the variables, model.c with the law), under
the folder's own name, which is the FMU's model identifier.  The scenario names the folder as its
controller, so that the first ``testbench run`` builds it into the build cache, and a changed
model.c is built again.
"""

from __future__ import annotations

import re
from pathlib import Path

from .errors import BadInput

MODEL_TOML = """\
# {name}: a joint-space PD controller to edit into your own.  testbench reads this file to
# generate the FMU's variables (variables.h, VR_<name> value references) and modelDescription.xml
# for FMI 2.0 and 3.0, once for every joint count below.  Variables of size "joints" are q[1] ..
# q[NJ]; units are SI (rad, rad/s, N.m, ...).
name = "{name}"
description = "PD controller, tau = kp*(q_target - q) + kd*(v_target - v) (testbench new controller)"
version = "0.1.0"
joints = [1, 3, 6]

[[variables]]
name = "q"
causality = "input"
size = "joints"
unit = "rad"
start = 0.0
description = "measured joint position"

[[variables]]
name = "v"
causality = "input"
size = "joints"
unit = "rad/s"
start = 0.0
description = "measured joint velocity"

[[variables]]
name = "q_target"
causality = "input"
size = "joints"
unit = "rad"
start = 0.0
description = "target joint position (the scenario's active target)"

[[variables]]
name = "v_target"
causality = "input"
size = "joints"
unit = "rad/s"
start = 0.0
description = "target joint velocity"

[[variables]]
name = "kp"
causality = "parameter"
size = "joints"
unit = "N.m/rad"
start = 400.0
description = "stiffness"

[[variables]]
name = "kd"
causality = "parameter"
size = "joints"
unit = "N.m.s/rad"
start = 60.0
description = "damping"

[[variables]]
name = "tau"
causality = "output"
size = "joints"
unit = "N.m"
start = 0.0
description = "commanded joint torque"
depends_on = ["q", "v", "q_target", "v_target"]
"""

MODEL_C = """\
/* {name}: tau = kp*(q_target - q) + kd*(v_target - v), per joint (NJ joints).
 * m->r[VR_x + i] is element i of variable x (variables.h, generated from model.toml); a model
 * with state of its own declares it in a config.h beside this file (typedef ... ModelState). */
#include <math.h>
#include "model.h"

void model_reset(ModelInstance *m) {{ (void)m; }}

ModelStatus model_initialize(ModelInstance *m) {{
    for (int i = 0; i < NJ; i++) {{
        if (!isfinite(m->r[VR_kp + i]) || !isfinite(m->r[VR_kd + i])) {{
            model_error(m, "kp[%d] and kd[%d] must be finite", i + 1, i + 1);
            return MODEL_ERROR;
        }}
    }}
    return model_calculate(m);
}}

/* the outputs from the inputs: called whenever an output is read */
ModelStatus model_calculate(ModelInstance *m) {{
    const double *q = &m->r[VR_q], *v = &m->r[VR_v];
    const double *q_target = &m->r[VR_q_target], *v_target = &m->r[VR_v_target];
    for (int i = 0; i < NJ; i++)
        m->r[VR_tau + i] = m->r[VR_kp + i] * (q_target[i] - q[i]) + m->r[VR_kd + i] * (v_target[i] - v[i]);
    return MODEL_OK;
}}

/* one communication step [t, t + h) */
ModelStatus model_do_step(ModelInstance *m, double t, double h) {{
    (void)t; (void)h;
    return model_calculate(m);
}}
"""

SCENARIO = """\
# {name} on the 1-DOF 10 kg arm (the seed 000 arm: a uniform rod, 1 m, no gravity), over the
# bench's CAN bus, from rest to three targets.
#
#   testbench run {name}.yaml            # builds ./{name} on first use, again when it changes; runs/{name}.mcap
#   testbench run {name}.yaml --set controller.params.kp=900
name: {name}       # the log's name: runs/{name}.mcap
description: {name} moving the 1-DOF arm through three targets
dt: 0.002          # s
duration: 6.0      # s

plant:
  model: arm1dof
  params: {{mass: 10.0, length: 1.0, gravity: 0.0}}

controller:
  fmu: {name}      # the model folder beside this file
  params: {{kp: [400.0], kd: [60.0]}}

targets:           # t [s], q [rad], v [rad/s]
  - {{t: 2.0, q: [0.5], v: [0.0]}}
  - {{t: 4.0, q: [-0.5], v: [0.0]}}
  - {{t: 6.0, q: [0.0], v: [0.0]}}

expect:            # what this controller reaches with these gains (tighten as you improve it)
  mean_q_error: {{max: 0.005}}  # rad
"""

_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def new_controller(folder: Path) -> list[Path]:
    """Write DIR/<name>/ (model.toml, model.c) and DIR/<name>.yaml, name being DIR's own name (the
    scenario named after its controller, so that two new controllers' logs are runs/<name>.mcap
    each); the files written.  BadInput for a name that is no identifier or a folder already used."""
    folder = Path(folder)
    name = folder.resolve().name
    if not _IDENTIFIER.match(name):
        raise BadInput(
            f"{folder}: the folder's name becomes the controller's (the FMU's model identifier): "
            f"letters, digits and _, not starting with a digit"
        )
    model = folder / name
    files = {model / "model.toml": MODEL_TOML, model / "model.c": MODEL_C, folder / f"{name}.yaml": SCENARIO}
    there = [p for p in files if p.exists()]
    if there:
        raise BadInput(f"{there[0]}: already there; testbench new controller writes into a new or empty folder")
    if folder.exists() and not folder.is_dir():
        raise BadInput(f"{folder}: not a folder")
    model.mkdir(parents=True, exist_ok=True)
    for path, text in files.items():
        path.write_text(text.format(name=name))
    return list(files)
