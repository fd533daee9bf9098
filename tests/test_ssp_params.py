"""SSP parameter bindings (testbench/ssp_params.py, testbench/ssp.py): bindings of a system by
qualified name, the higher level winning; a system connector's value flowing to the component
variables it is connected to; OMSimulator's own test systems with system-level bindings importing
to the values OMSimulator's test scripts print; what is still refused, by name."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from conftest import ROOT
from test_ssp import SSD, _line_of, _ssp

from testbench import scenario, ssp
from testbench.errors import BadInput
from testbench.execution import run
from testbench.log.recorded import RecordedRun

OMS = ROOT / "tests" / "data" / "omsimulator"  # (its README: source, commit and licence)
# The values asserted below are those OMSimulator's own test scripts of these systems print:
# testsuite/simulation/<name>.lua at OMSimulator commit 1d0cce91c0fea244d97134277b74e590d4026131
# (the parent of 3420839f, which replaced the Lua tests and dropped these), cited by <name>.lua.


def oms_ssp(tmp_path: Path, name: str, extra: dict[str, float] | None = None) -> Path:
    """OMSimulator's test system ``name`` as its testsuite zips it (testsuite/tests/resources/
    CMakeLists.txt: the folder's files, SystemStructure.ssd at the root); extra: values bound after
    the top system's own bindings (a later binding wins), as the script's oms_setReal calls on the
    system's names before it instantiates (OMSimulator's snapshot writes them into its SSV so)."""
    ssd = (OMS / name / "SystemStructure.ssd").read_text()
    if extra:
        params = "".join(
            f'<ssv:Parameter name="{k}"><ssv:Real value="{v!r}"/></ssv:Parameter>' for k, v in extra.items()
        )
        binding = (
            '<ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet version="1.0" name="set">'
            f"<ssv:Parameters>{params}</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding>"
        )
        ssd = ssd.replace("</ssd:ParameterBindings>", binding + "</ssd:ParameterBindings>", 1)  # (the top system's)
    path = tmp_path / f"{name}.ssp"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        for f in sorted((OMS / name / "resources").glob("*.ssv")):
            z.write(f, f"resources/{f.name}")
        for f in sorted((OMS / "fmus").glob("*.fmu")):
            z.write(f, f"resources/{f.name}")
    return path


def io(log: Path, component: str) -> dict:
    """A component's last /<name>/io message (its inputs u, outputs y)."""
    return list(RecordedRun(log)._messages(f"/{component}/io"))[-1][1]


def run_ok(path: Path, tmp_path: Path, overrides: list[str] | None = None, yaml: str = "") -> Path:
    if yaml:
        (tmp_path / "on_top.yaml").write_text(f"system: {path.name}\nbus: none\n{yaml}")
        path = tmp_path / "on_top.yaml"
    loaded = scenario.load(path, ["duration=0.01", "dt=0.001", *(overrides or [])])
    log = tmp_path / f"{path.stem}.mcap"
    assert run(loaded, log).status.ok
    return log


# -- OMSimulator's test systems ------------------------------------------------------------------
# toplevelparameter1.lua and toplevelparameter2.lua print, after simulating:
#   model.root.addP.k1 : -200.0, model.root.addP.k2 : -300.0 (2: -400.0), model.root.Input_cref : -20.0
# (root.ssv or the inline set binds addP.k1, addP.k2 and the input connector Input_cref at the
# system; addP's own binding says k1 = 10, k2 = 20: the system's win)
@pytest.mark.parametrize("name, k2", [("toplevelparameter1", -300.0), ("toplevelparameter2", -400.0)])
def test_toplevelparameter_binds_as_omsimulator_prints(tmp_path, name, k2):
    system = ssp.read(oms_ssp(tmp_path, name))
    (addp,) = system.components
    assert addp.params == {"k1": -200.0, "k2": k2}
    assert system.connector_values == {"Input_cref": -20.0}
    # in the FMU: with both inputs at 1, y = k1 + k2
    log = run_ok(oms_ssp(tmp_path, name), tmp_path, yaml="components:\n  - {name: addP, params: {u1: 1.0, u2: 1.0}}\n")
    assert io(log, "addP")["y"] == pytest.approx([-200.0 + k2], abs=1e-9)


# import_export_parameters1.lua (2 and 3 alike) sets, before instantiating:
#   co_sim.Input_cref = -3.7, co_sim.addP.k1 = -60, co_sim.addI.k2 = -150, co_sim.foo.F_cref = -55
#   (not in 3), co_sim.Input1 = -1000, co_sim.addP.u1 = 300
# and prints after initialization and after simulating:
#   addP.k1 : 30.0, addP.k2 : -1.0, addP.u1 : -3.7, addP.y : -111.0, addI.k2 : 20.0, addI.k3 : 1.0,
#   Input_cref : -3.7, Input1 : -1000.0, T_cref : 20.0, k_cref : 30.0, Output_cref : -111.0,
#   foo.F_cref : -55.0 (3: 40.0)
# (k_cref -> addP.k1, T_cref -> addI.k2 and Input_cref -> addP.u1 are connections: the connected
# variable takes its connector's value, over what is bound to it by name)
SET = {
    "Input_cref": -3.7,
    "addP.k1": -60.0,
    "addI.k2": -150.0,
    "foo.F_cref": -55.0,
    "Input1": -1000.0,
    "addP.u1": 300.0,
}


@pytest.mark.parametrize(
    "name, f_cref",
    [("import_export_parameters1", -55.0), ("import_export_parameters2", -55.0), ("import_export_parameters3", 40.0)],
)
def test_import_export_parameters_land_where_omsimulator_prints_them(tmp_path, name, f_cref):
    extra = {k: v for k, v in SET.items() if name != "import_export_parameters3" or k != "foo.F_cref"}
    path = oms_ssp(tmp_path, name, extra)
    system = ssp.read(path)
    params = {c.name: c.params for c in system.components}
    assert params["addP"] == {"k1": 30.0, "k2": -1.0, "u1": -3.7}
    assert params["addI"] == {"k2": 20.0} and params["P"] == {}
    assert system.connector_values == {
        "Input_cref": -3.7,
        "Input1": -1000.0,
        "T_cref": 20.0,
        "k_cref": 30.0,
        "foo.F_cref": f_cref,
    }
    assert system.outputs == {"Output_cref": "addP.y"} and system.wiring == {}
    # the run: addP.y (Output_cref) = k1 u1 + k2 u2 = 30 * -3.7; addI.k2 in the FMU: u2 = 1 reads 20,
    # and k3 is the FMU's own 1.0 (u3 = 1 adds it)
    log = run_ok(path, tmp_path, yaml="components:\n  - {name: addI, params: {u2: 1.0, u3: 1.0}}\n")
    addp = io(log, "addP")
    assert addp["u"] == pytest.approx([-3.7, 0.0], abs=1e-12) and addp["y"] == pytest.approx([-111.0], abs=1e-9)
    assert io(log, "addI")["y"] == pytest.approx([20.0 + 1.0], abs=1e-9)


def test_a_bare_omsimulator_ssd_as_it_stands(tmp_path):
    """import_export_parameters1 without the script's changes: its SSV's own values (k_cref 30,
    Input_cref -20); read beside a bare .ssd, FMUs in its resources/."""
    shutil.copytree(OMS / "import_export_parameters1", tmp_path / "sys")
    for f in (OMS / "fmus").glob("*.fmu"):
        shutil.copy(f, tmp_path / "sys" / "resources" / f.name)
    path = tmp_path / "sys" / "SystemStructure.ssd"
    system = ssp.read(path)
    assert {c.name: c.params for c in system.components}["addP"] == {"k1": 30.0, "k2": -1.0, "u1": -20.0}
    assert io(run_ok(path, tmp_path), "addP")["y"] == pytest.approx([-600.0], abs=1e-9)


# -- the rules, on the project's own FMUs (test_ssp's loop of pd and arm) -------------------------
def _system_binding(values: dict[str, str], prefix: str = "") -> str:
    """A system-level ssd:ParameterBindings of inline values (name -> its ssv:Real value)."""
    params = "".join(f'<ssv:Parameter name="{k}"><ssv:Real value="{v}"/></ssv:Parameter>' for k, v in values.items())
    attr = f' prefix="{prefix}"' if prefix else ""
    return (
        f'    <ssd:ParameterBindings><ssd:ParameterBinding{attr}><ssd:ParameterValues><ssv:ParameterSet version="1.0" '
        f'name="s"><ssv:Parameters>{params}</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues>'
        "</ssd:ParameterBinding></ssd:ParameterBindings>\n"
    )


def _bound(values: dict[str, str], prefix: str = "", ssd: str = SSD) -> str:
    return ssd.replace("    <ssd:Elements>\n", _system_binding(values, prefix) + "    <ssd:Elements>\n", 1)


def test_a_system_binding_wins_over_the_components_own_and_a_later_one_over_an_earlier(tmp_path, built_fmus):
    ssd = _bound({"pd.kp[1]": "300", "arm.mass": "7"})
    system = ssp.read(_ssp(tmp_path, ssd))
    assert {c.name: c.params for c in system.components} == {
        "pd": {"kp[1]": 300.0},  # (its own binding: 250)
        "arm": {"q0[1]": 1.0, "mass": 7.0},  # (arm.ssv: 5)
    }
    later = _bound({"pd.kp[1]": "300"}).replace(
        "</ssd:ParameterBinding></ssd:ParameterBindings>",
        '</ssd:ParameterBinding><ssd:ParameterBinding prefix="pd."><ssd:ParameterValues><ssv:ParameterSet '
        'version="1.0" name="t"><ssv:Parameters><ssv:Parameter name="kp[1]"><ssv:Real value="400"/>'
        "</ssv:Parameter></ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding>"
        "</ssd:ParameterBindings>",
        1,
    )
    assert ssp.read(_ssp(tmp_path, later, "later.ssp")).components[0].params == {"kp[1]": 400.0}


def test_two_binding_blocks_as_omsimulator_writes_them_are_read_in_order(tmp_path, built_fmus):
    """(OMSimulator's importStartValues1 has two ssd:ParameterBindings in one system: the schema
    allows one, OMSimulator reads both; so does this, the second after the first)"""
    ssd = _bound({"pd.kp[1]": "300", "arm.mass": "7"}, ssd=_bound({"pd.kp[1]": "350"}))  # (350's block first)
    assert ssd.count("<ssd:ParameterBindings>") == 4  # (two of the system, pd's, arm's)
    params = {c.name: c.params for c in ssp.read(_ssp(tmp_path, ssd)).components}
    assert params["pd"] == {"kp[1]": 300.0} and params["arm"]["mass"] == 7.0


def test_a_system_without_components_is_said_so(tmp_path, built_fmus):
    empty = (
        SSD[: SSD.index("    <ssd:Elements>")]
        + "    <ssd:Elements/>\n  </ssd:System>\n</ssd:SystemStructureDescription>\n"
    )
    path = _ssp(tmp_path, empty)
    assert ssp.read(path).components == []
    with pytest.raises(BadInput, match=r"system: system 'loop' has no component \(no FMU\): nothing for the bench"):
        scenario.load(path, ["duration=1"])


def test_a_prefix_at_the_system_is_put_before_each_name(tmp_path, built_fmus):
    system = ssp.read(_ssp(tmp_path, _bound({"kp[1]": "275", "kd[1]": "12"}, prefix="pd.")))
    assert system.components[0].params == {"kp[1]": 275.0, "kd[1]": 12.0}


def test_a_qualified_name_reaches_through_a_subsystem(tmp_path, built_fmus):
    from test_ssp import NESTED

    ssd = _bound({"ctrl.pd.kp[1]": "320"}, ssd=NESTED)
    assert ssp.read(_ssp(tmp_path, ssd)).components[0].params == {"kp[1]": 320.0}
    # the subsystem's own binding by the name inside it, under the top system's: the top wins
    inner = NESTED.replace(
        "        <ssd:Elements>\n",
        _system_binding({"pd.kp[1]": "310", "angle": "0.25"}) + "        <ssd:Elements>\n",
        1,
    )
    system = ssp.read(_ssp(tmp_path, inner, "inner.ssp"))
    assert system.components[0].params == {"kp[1]": 310.0}
    assert system.connector_values == {"ctrl.angle": 0.25}  # (fed by arm.q[1] from outside: it feeds nothing)
    both = _bound({"ctrl.pd.kp[1]": "320"}, ssd=inner)
    assert ssp.read(_ssp(tmp_path, both, "both.ssp")).components[0].params == {"kp[1]": 320.0}


# the loop with pd's q[1] fed by the system's input connector "angle" (deg), not by the arm
ANGLE = SSD.replace(
    '  <ssd:System name="loop">\n',
    '  <ssd:System name="loop">\n    <ssd:Connectors><ssd:Connector name="angle" kind="input">'
    '<ssc:Real unit="deg"/></ssd:Connector></ssd:Connectors>\n',
    1,
).replace(
    '<ssd:Connection startElement="arm" startConnector="q[1]" endElement="pd" endConnector="q[1]"/>',
    '<ssd:Connection startConnector="angle" endElement="pd" endConnector="q[1]"/>',
)


def test_a_system_input_value_is_the_start_value_of_the_inputs_it_feeds(tmp_path, built_fmus):
    system = ssp.read(_ssp(tmp_path, _bound({"angle": "0.5"}, ssd=ANGLE)))
    assert system.components[0].params == {"kp[1]": 250.0, "q[1]": 0.5}
    assert "pd.q[1]" not in system.wiring and system.connector_values == {"angle": 0.5}
    log = run_ok(_ssp(tmp_path, _bound({"angle": "0.5"}, ssd=ANGLE), "angle.ssp"), tmp_path)
    assert io(log, "pd")["u"][0] == 0.5  # (q[1]: it keeps that value, nothing else feeds it)
    # a LinearTransformation on the way maps it; declared units convert where there is none
    mapped = _bound({"angle": "0.5"}, ssd=ANGLE).replace(
        'endConnector="q[1]"/>',
        'endConnector="q[1]"><ssc:LinearTransformation factor="2" offset="0.1"/></ssd:Connection>',
        1,
    )
    assert ssp.read(_ssp(tmp_path, mapped, "mapped.ssp")).components[0].params["q[1]"] == pytest.approx(1.1)
    units = (
        _bound({"angle": "90"}, ssd=ANGLE)
        .replace(
            '<ssd:Connector name="q[1]" kind="input"><ssc:Real/>',
            '<ssd:Connector name="q[1]" kind="input"><ssc:Real unit="rad"/>',
            1,
        )
        .replace(
            "  <ssd:System ",
            '  <ssd:Units><ssc:Unit name="rad"><ssc:BaseUnit rad="1"/></ssc:Unit><ssc:Unit name="deg">'
            f'<ssc:BaseUnit rad="1" factor="{math.pi / 180!r}"/></ssc:Unit></ssd:Units>\n  <ssd:System ',
            1,
        )
    )
    assert ssp.read(_ssp(tmp_path, units, "units.ssp")).components[0].params["q[1]"] == pytest.approx(math.pi / 2)
    # without a value, the input keeps the FMU's start value (and a scenario may wire it)
    assert ssp.read(_ssp(tmp_path, ANGLE, "none.ssp")).components[0].params == {"kp[1]": 250.0}


def test_a_subsystem_connectors_value_feeds_unless_a_value_from_around_it_does(tmp_path, built_fmus):
    """The subsystem ctrl's connector angle feeds pd.q[1] inside it; the top system's connector
    theta feeds angle: theta's value wins over angle's (the higher level), angle's stands where
    theta has none, and a top-level binding of ctrl.angle is angle's value."""
    from test_ssp import NESTED

    ssd = NESTED.replace(
        '  <ssd:System name="loop">\n',
        '  <ssd:System name="loop">\n    <ssd:Connectors><ssd:Connector name="theta" kind="input"><ssc:Real/>'
        "</ssd:Connector></ssd:Connectors>\n",
        1,
    ).replace('startElement="arm" startConnector="q[1]" endElement="ctrl"', 'startConnector="theta" endElement="ctrl"')
    inner = ssd.replace("        <ssd:Elements>\n", _system_binding({"angle": "0.25"}) + "        <ssd:Elements>\n", 1)

    def q1(text: str, name: str) -> object:
        return ssp.read(_ssp(tmp_path, text, name)).components[0].params.get("q[1]")

    assert q1(ssd, "none.ssp") is None  # (no value anywhere: pd's own start value)
    assert q1(inner, "inner.ssp") == 0.25
    assert q1(_bound({"theta": "0.75"}, ssd=inner), "theta.ssp") == 0.75
    assert q1(_bound({"ctrl.angle": "0.5"}, ssd=inner), "above.ssp") == 0.5


def _refused(tmp_path, ssd: str, pattern: str) -> None:
    with pytest.raises(BadInput, match=pattern):
        ssp.read(_ssp(tmp_path, ssd, "refused.ssp"))


def test_a_name_that_selects_nothing_is_said_at_its_line(tmp_path, built_fmus):
    ssd = _bound({"pdx.kp[1]": "300"})
    line = _line_of(ssd, '<ssv:Parameter name="pdx.kp[1]">')
    _refused(
        tmp_path,
        ssd,
        rf"SystemStructure.ssd:{line}: system 'loop': parameter 'pdx.kp\[1\]' names no connector of system 'loop' "
        r"\(connectors: none\) and no element.name in it \(elements: pd, arm\)",
    )


@pytest.mark.parametrize(
    "binding, message",
    [
        (
            '<ssd:ParameterBinding source="resources/arm.ssv"><ssd:ParameterMapping source="m.ssm"/>'
            "</ssd:ParameterBinding>",
            "system 'loop': parameter mappings are not supported",
        ),
        (
            '<ssd:ParameterBinding source="x.cdf" type="application/x-cdf"/>',
            "system 'loop': a parameter binding of type 'application/x-cdf': only",
        ),
        (
            '<ssd:ParameterBinding source="p.ssv" sourceBase="component"/>',
            "system 'loop': sourceBase 'component': parameter sources",
        ),
    ],
)
def test_what_a_system_binding_cannot_be_is_refused_by_name(tmp_path, built_fmus, binding, message):
    ssd = SSD.replace(
        "    <ssd:Elements>\n", f"    <ssd:ParameterBindings>{binding}</ssd:ParameterBindings>\n    <ssd:Elements>\n", 1
    )
    _refused(tmp_path, ssd, rf"SystemStructure.ssd:{_line_of(ssd, binding)}: {message}")


def test_a_value_that_cannot_convert_and_an_input_fed_twice_are_refused(tmp_path, built_fmus):
    text = (
        _bound({"angle": "0.5"}, ssd=ANGLE)
        .replace('<ssv:Real value="0.5"/>', '<ssv:String value="half"/>')
        .replace(
            'endConnector="q[1]"/>', 'endConnector="q[1]"><ssc:LinearTransformation factor="2"/></ssd:Connection>', 1
        )
    )
    _refused(tmp_path, text, r"connection loop.angle -> pd.q\[1\]: the value 'half' .* cannot be converted")
    twice = ANGLE.replace(
        '<ssd:Connection startConnector="angle"',
        '<ssd:Connection startElement="arm" startConnector="q[1]" endElement="pd" endConnector="q[1]"/>\n'
        '      <ssd:Connection startConnector="angle"',
    )
    _refused(tmp_path, _bound({"angle": "0.5"}, ssd=twice), r"pd.q\[1\] already has a source \(arm.q\[1\]\)")
    unknown = ANGLE.replace('startConnector="angle"', 'startConnector="anlge"')
    _refused(tmp_path, unknown, r"'anlge' is not one of the system's own connectors \(angle\)")


def test_the_cli_says_a_bad_binding_in_one_line(tmp_path, built_fmus):
    bad = _ssp(tmp_path, _bound({"pdx.kp[1]": "300"}), "bad.ssp")
    p = subprocess.run([sys.executable, "-m", "testbench", "run", str(bad)], capture_output=True, text=True)
    assert p.returncode == 2 and "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "parameter 'pdx.kp[1]' names no connector of system 'loop'" in p.stderr


# -- implementation="ModelExchange" --------------------------------------------------------------
def _dahlquist(tmp_path: Path, fmu: Path, implementation: str) -> Path:
    ssd = f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" name="decay">
  <ssd:System name="decay">
{_system_binding({"dq.k": "2"})}    <ssd:Elements>
      <ssd:Component name="dq" source="resources/dq.fmu" implementation="{implementation}"/>
    </ssd:Elements>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="1"/>
</ssd:SystemStructureDescription>
"""
    path = tmp_path / f"decay_{fmu.stem}_{implementation}.ssp"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        z.write(fmu, "resources/dq.fmu")
    return path


def test_a_model_exchange_implementation_runs_a_model_exchange_fmu(tmp_path, reference_fmus):
    """Dahlquist (x' = -k x, x(0) = 1) as Model Exchange only, k = 2 bound at the system: x(1) is
    exp(-2) within the solver's tolerance (rtol 1e-6)."""
    path = _dahlquist(tmp_path, reference_fmus["Dahlquist", 2, "me"], "ModelExchange")
    loaded = scenario.load(path, ["dt=0.01"])
    log = tmp_path / "decay.mcap"
    assert run(loaded, log).status.ok
    last = list(RecordedRun(log)._messages("/dq/io"))[-1][1]  # (its last step's, to the stop time)
    assert last["y"][0] == pytest.approx(math.exp(-2.0), rel=1e-4)  # (k = 1 would give exp(-1))
    with pytest.raises(
        BadInput, match=r"element 'dq': implementation 'ModelExchange': its FMU offers co-simulation too"
    ):
        ssp.read(_dahlquist(tmp_path, reference_fmus["Dahlquist", 2, "mecs"], "ModelExchange"))
    with pytest.raises(BadInput, match=r"implementation 'CoSimulation': its FMU has no co-simulation interface"):
        ssp.read(_dahlquist(tmp_path, reference_fmus["Dahlquist", 2, "me"], "CoSimulation"))
