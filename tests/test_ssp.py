"""SSP import: a System Structure Description (.ssp archive or bare .ssd) run as a system, the
same run as the components: scenario it describes; libcosim reads the same file; what a system
here cannot be is refused by name."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from conftest import libcosim_final_q

from testbench import fmubuild, scenario, ssp
from testbench.errors import BadInput
from testbench.execution import run
from testbench.log.recorded import RecordedRun

SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
    xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations" version="1.0" name="loop">
  <ssd:System name="loop">
    <ssd:Elements>
      <ssd:Component name="pd" source="resources/pd_1.fmu" type="application/x-fmu-sharedlibrary">
        <ssd:Connectors>
          <ssd:Connector name="q[1]" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="v[1]" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="tau[1]" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding>
            <ssd:ParameterValues>
              <ssv:ParameterSet version="1.0" name="gains">
                <ssv:Parameters>
                  <ssv:Parameter name="kp[1]"><ssv:Real value="250"/></ssv:Parameter>
                </ssv:Parameters>
              </ssv:ParameterSet>
            </ssd:ParameterValues>
          </ssd:ParameterBinding>
        </ssd:ParameterBindings>
      </ssd:Component>
      <ssd:Component name="arm" source="resources/arm1dof_plant_1.fmu" type="application/x-fmu-sharedlibrary">
        <ssd:Connectors>
          <ssd:Connector name="tau[1]" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="q[1]" kind="output"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="v[1]" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding source="resources/arm.ssv"/>
        </ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="arm" startConnector="q[1]" endElement="pd" endConnector="q[1]"/>
      <ssd:Connection startElement="arm" startConnector="v[1]" endElement="pd" endConnector="v[1]"/>
      <ssd:Connection startElement="pd" startConnector="tau[1]" endElement="arm" endConnector="tau[1]"/>
    </ssd:Connections>
    <ssd:Annotations>
      <ssc:Annotation type="com.opensimulationplatform">
        <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="0.001"/></osp:Algorithm>
      </ssc:Annotation>
    </ssd:Annotations>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="2"/>
</ssd:SystemStructureDescription>
"""

SSV = """<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" name="arm">
  <ssv:Parameters>
    <ssv:Parameter name="q0[1]"><ssv:Real value="1.0"/></ssv:Parameter>
    <ssv:Parameter name="mass"><ssv:Real value="5.0"/></ssv:Parameter>
  </ssv:Parameters>
</ssv:ParameterSet>
"""


def _ssp(tmp_path: Path, ssd: str = SSD, name: str = "loop.ssp") -> Path:
    path = tmp_path / name
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        z.writestr("resources/arm.ssv", SSV)
        for model in ("pd", "arm1dof_plant"):
            z.write(fmubuild.build(model, 1, 2), f"resources/{model}_1.fmu")
    return path


@pytest.fixture
def loop_ssp(tmp_path, built_fmus):
    return _ssp(tmp_path)


def test_read_gives_components_parameters_wiring_and_times(loop_ssp):
    system = ssp.read(loop_ssp)
    assert [c.name for c in system.components] == ["pd", "arm"]
    assert system.components[0].params == {"kp[1]": 250.0}
    assert system.components[1].params == {"q0[1]": 1.0, "mass": 5.0}
    assert system.wiring == {"pd.q[1]": "arm.q[1]", "pd.v[1]": "arm.v[1]", "arm.tau[1]": "pd.tau[1]"}
    assert (system.start_time, system.stop_time, system.step_size) == (0.0, 2.0, 0.001)


def test_an_ssp_runs_as_the_components_scenario_it_describes(loop_ssp, tmp_path):
    a = run(scenario.load(loop_ssp), tmp_path / "ssp.mcap")  # (unconnected inputs keep their start values)
    assert a.status.ok, a.status.reason
    text = f"""
dt: 0.001
duration: 2.0
bus: none
components:
  - {{name: pd, fmu: {fmubuild.build("pd", 1, 2)}, params: {{kp: [250.0]}}}}
  - {{name: arm, fmu: {fmubuild.build("arm1dof_plant", 1, 2)}, params: {{q0: [1.0], mass: 5.0}}}}
wiring: {{"pd.q[1]": "arm.q[1]", "pd.v[1]": "arm.v[1]", "arm.tau[1]": "pd.tau[1]",
         pd.q_target: null, pd.v_target: null}}
"""
    (tmp_path / "same.yaml").write_text(text)
    b = run(scenario.load(tmp_path / "same.yaml"), tmp_path / "same.mcap")
    assert b.status.ok
    ra, rb = RecordedRun(tmp_path / "ssp.mcap"), RecordedRun(tmp_path / "same.mcap")
    ya = [m["y"] for _, m in ra._messages("/arm/io")]
    assert len(ya) == 2000 and ya == [m["y"] for _, m in rb._messages("/arm/io")]
    assert abs(ya[0][0] - 1.0) < 1e-3 and abs(ya[-1][0]) < 0.1  # released from q0 = 1 rad, held by the PD
    assert json.loads(ra.meta["scenario_resolved"])["system"] == "loop.ssp"


def test_libcosim_reads_the_same_file_to_the_same_motion(loop_ssp):
    pytest.importorskip("libcosimpy", reason="libcosimpy is in the test extra; installed with pip install -e '.[test]'")
    q_libcosim = libcosim_final_q(loop_ssp)
    loaded = scenario.load(loop_ssp, ["duration=0.5"])
    assert run(loaded, None).status.ok
    # the same parameters and connections: the arm is where libcosim has it, within the step of
    # delay its Jacobi algorithm adds to this master's Gauss-Seidel
    ours = _final_q(loaded)
    assert abs(ours - q_libcosim) < 0.02 and 0.0 < ours < 1.0


def _final_q(loaded) -> float:
    from testbench.build import build_master

    master, _, _ = build_master(loaded)
    for c in master.components:
        if hasattr(c, "load"):
            c.load()
    assert master.run(loaded.n_steps).ok
    return float(master.by_name["arm"].view("q")[0])


def test_a_bare_ssd_reads_fmus_beside_it_and_the_scenario_refines_components(tmp_path, built_fmus):
    (tmp_path / "resources").mkdir()
    for model in ("pd", "arm1dof_plant"):
        (tmp_path / "resources" / f"{model}_1.fmu").write_bytes(fmubuild.build(model, 1, 2).read_bytes())
    (tmp_path / "resources" / "arm.ssv").write_text(SSV)
    (tmp_path / "loop.ssd").write_text(SSD)
    (tmp_path / "on_top.yaml").write_text("""
system: loop.ssd
dt: 0.0005
duration: 0.1
bus: none
components:
  - {name: pd, period: 0.002, params: {kd: 30.0}}
expect: {}
""")
    loaded = scenario.load(tmp_path / "on_top.yaml")
    pd = next(c for c in loaded.spec.components if c.name == "pd")
    assert pd.period == 0.002 and pd.params == {"kp": [250.0], "kd": 30.0}
    result = run(loaded, tmp_path / "x.mcap")
    assert result.status.ok
    assert len(list(RecordedRun(tmp_path / "x.mcap")._messages("/pd/io"))) == 50


BAD = [
    (
        lambda s: s.replace('startElement="arm" startConnector="q[1]"', 'startConnector="q[1]"'),
        "system's own connectors",
    ),
    (
        lambda s: s.replace(
            'type="application/x-fmu-sharedlibrary">\n        <ssd:Connectors>\n          <ssd:Connector name="q[1]"',
            'type="application/x-ssp-definition">\n        <ssd:Connectors>\n          <ssd:Connector name="q[1]"',
        ),
        "only FMUs",
    ),
    (lambda s: s.replace("<ssd:Elements>", '<ssd:Elements><ssd:SignalDictionaryReference name="d"/>'), "dictionar"),
    (
        lambda s: s.replace('endElement="pd" endConnector="v[1]"', 'endElement="pdx" endConnector="v[1]"'),
        "no component 'pdx'",
    ),
    (lambda s: s.replace('version="1.0" name="loop"', 'version="3.0" name="loop"'), "SSP version '3.0'"),
    (
        lambda s: s.replace(
            '<?xml version="1.0" encoding="UTF-8"?>', '<?xml version="1.0"?><!DOCTYPE x [<!ENTITY a "b">]>'
        ),
        "entity",
    ),
    (lambda s: s.replace("<ssd:Connections>", "<ssd:Connections"), "not well-formed XML"),
    (lambda s: s.replace('<ssv:Real value="250"/>', '<ssv:Real value="lots"/>'), "'lots' is not a Real"),
    (lambda s: s.replace('<ssv:Real value="250"/>', "<ssv:Real/>"), "expected one typed value"),
    (lambda s: s.replace('stopTime="2"', 'stopTime="soon"'), "DefaultExperiment stopTime='soon': not a number"),
    (lambda s: s.replace('baseStepSize="0.001"', 'baseStepSize="0"'), "baseStepSize must be > 0"),
    (lambda s: s.replace(' endConnector="v[1]"', ""), "names its startConnector and its endConnector"),
]


@pytest.mark.parametrize("edit, message", BAD)
def test_unsupported_or_broken_ssp_is_refused_by_name(tmp_path, built_fmus, edit, message):
    path = _ssp(tmp_path, edit(SSD))
    with pytest.raises(BadInput, match=message.replace("[", r"\[").replace("(", r"\(")):
        scenario.load(path)


def test_cli_runs_an_ssp_and_says_a_bad_one_in_one_line(loop_ssp, tmp_path):
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "testbench",
            "run",
            str(loop_ssp),
            "--set",
            "duration=0.2",
            "-o",
            str(tmp_path / "c.mcap"),
        ],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stderr
    bad = _ssp(
        tmp_path, SSD.replace('endElement="pd" endConnector="v[1]"', 'endElement="pdx" endConnector="v[1]"'), "bad.ssp"
    )
    p = subprocess.run([sys.executable, "-m", "testbench", "run", str(bad)], capture_output=True, text=True)
    assert p.returncode == 2 and "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "no component 'pdx'" in p.stderr


# -- fuzzing: an SSP is untrusted input ---------------------------------------------------------
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

XML_TOKENS = [
    "<",
    ">",
    "/>",
    '"',
    "'",
    "=",
    " ",
    "\n",
    "&amp;",
    "&",
    "<!--",
    "-->",
    "ssd:",
    "ssv:",
    "ssc:",
    "Component",
    "Connection",
    "Connector",
    "System",
    "Elements",
    "ParameterBinding",
    "Parameter",
    'name="',
    'source="',
    'startElement="',
    'endConnector="',
    'value="',
    "q[1]",
    "tau[1]",
    "pd",
    "arm",
    "resources/pd_1.fmu",
    "../../etc/passwd",
    "/dev/zero",
    "nan",
    "1e999",
    "-1",
    "",
    "\x00",
    "é",
    'version="9"',
    'stopTime="x"',
    'startTime="-5"',
    'baseStepSize="0"',
    'type="text/plain"',
]


@st.composite
def mutated_ssd(draw):
    text = SSD
    for _ in range(draw(st.integers(1, 5))):
        i = draw(st.integers(0, len(text)))
        j = min(len(text), i + draw(st.integers(0, 40)))
        text = text[:i] + draw(st.sampled_from(XML_TOKENS)) + text[j:]
    return text


@pytest.fixture(scope="module")
def ssd_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz-ssd")
    (d / "resources").mkdir()
    for model in ("pd", "arm1dof_plant"):
        (d / "resources" / f"{model}_1.fmu").write_bytes(fmubuild.build(model, 1, 2).read_bytes())
    (d / "resources" / "arm.ssv").write_text(SSV)
    return d


@settings(
    max_examples=300,
    deadline=None,
    database=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(mutated_ssd())
def test_a_mutated_ssd_loads_and_builds_or_is_one_line_of_bad_input(ssd_dir, text):
    from testbench.build import build_master

    path = ssd_dir / "fuzz.ssd"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    try:
        loaded = scenario.load(path, ["duration=0.01", "dt=0.001"])
        build_master(loaded)
    except BadInput as e:
        lines = str(e).strip().splitlines()
        assert len(lines) <= scenario.MAX_PROBLEMS + 1 and str(path) in lines[0], lines


# -- as other tools write them (OMSimulator, easySSP, libcosim): shapes reproduced, the project's FMUs
EMPTY_SYSTEM_BINDINGS = """    <ssd:ParameterBindings>
      <ssd:ParameterBinding>
        <ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="parameters"><ssv:Parameters/></ssv:ParameterSet>
        </ssd:ParameterValues>
      </ssd:ParameterBinding>
    </ssd:ParameterBindings>
"""


def _line_of(text: str, fragment: str) -> int:
    return text[: text.index(fragment)].count("\n") + 1


@pytest.mark.parametrize("bindings", [EMPTY_SYSTEM_BINDINGS, "    <ssd:ParameterBindings/>\n"])
def test_an_empty_system_binding_as_other_tools_write_it_is_ignored(tmp_path, built_fmus, bindings):
    ssd = SSD.replace("    <ssd:Elements>\n", bindings + "    <ssd:Elements>\n", 1)
    system = ssp.read(_ssp(tmp_path, ssd))
    assert [c.name for c in system.components] == ["pd", "arm"]


# the PD inside a subsystem "ctrl" whose connectors wire it to the arm: the loop of SSD, nested
NESTED = (
    SSD.replace(
        '      <ssd:Component name="pd" source="resources/pd_1.fmu"',
        """      <ssd:System name="ctrl">
        <ssd:Connectors>
          <ssd:Connector name="angle" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="rate" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="torque" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
        <ssd:Elements>
      <ssd:Component name="pd" source="resources/pd_1.fmu\"""",
        1,
    )
    .replace(
        '      </ssd:Component>\n      <ssd:Component name="arm"',
        """      </ssd:Component>
        </ssd:Elements>
        <ssd:Connections>
          <ssd:Connection startConnector="angle" endElement="pd" endConnector="q[1]"/>
          <ssd:Connection startConnector="rate" endElement="pd" endConnector="v[1]"/>
          <ssd:Connection startElement="pd" startConnector="tau[1]" endConnector="torque"/>
        </ssd:Connections>
      </ssd:System>
      <ssd:Component name="arm\"""",
        1,
    )
    .replace(
        """      <ssd:Connection startElement="arm" startConnector="q[1]" endElement="pd" endConnector="q[1]"/>
      <ssd:Connection startElement="arm" startConnector="v[1]" endElement="pd" endConnector="v[1]"/>
      <ssd:Connection startElement="pd" startConnector="tau[1]" endElement="arm" endConnector="tau[1]"/>""",
        """      <ssd:Connection startElement="arm" startConnector="q[1]" endElement="ctrl" endConnector="angle"/>
      <ssd:Connection startElement="arm" startConnector="v[1]" endElement="ctrl" endConnector="rate"/>
      <ssd:Connection startElement="ctrl" startConnector="torque" endElement="arm" endConnector="tau[1]"/>""",
        1,
    )
)


def test_a_nested_system_is_flattened_with_its_connectors_wired_through(tmp_path, built_fmus, loop_ssp):
    """Its components are named <subsystem>_<name>; a connection to a subsystem's connector reaches
    the component inside; the flattened loop runs as the flat one (the same motion)."""
    assert NESTED.count("<ssd:System ") == 2
    flat, nested = ssp.read(loop_ssp), ssp.read(_ssp(tmp_path, NESTED, "nested.ssp"))
    assert [c.name for c in nested.components] == ["ctrl_pd", "arm"]
    assert nested.components[0].params == flat.components[0].params
    assert nested.wiring == {"ctrl_pd.q[1]": "arm.q[1]", "ctrl_pd.v[1]": "arm.v[1]", "arm.tau[1]": "ctrl_pd.tau[1]"}
    a = run(scenario.load(loop_ssp), tmp_path / "flat.mcap")
    b = run(scenario.load(tmp_path / "nested.ssp"), tmp_path / "nested.mcap")
    assert a.status.ok and b.status.ok
    q_flat = [m["y"] for _, m in RecordedRun(tmp_path / "flat.mcap")._messages("/arm/io")]
    q_nested = [m["y"] for _, m in RecordedRun(tmp_path / "nested.mcap")._messages("/arm/io")]
    assert q_nested == q_flat


def test_a_nested_system_behind_an_empty_binding_loads(tmp_path, built_fmus):
    ssd = NESTED.replace("    <ssd:Elements>\n", EMPTY_SYSTEM_BINDINGS + "    <ssd:Elements>\n", 1)
    assert [c.name for c in ssp.read(_ssp(tmp_path, ssd)).components] == ["ctrl_pd", "arm"]


def test_a_subsystem_output_fed_by_nothing_is_said_at_its_connection(tmp_path, built_fmus):
    ssd = NESTED.replace('<ssd:Connection startElement="pd" startConnector="tau[1]" endConnector="torque"/>', "")
    line = _line_of(ssd, 'startElement="ctrl" startConnector="torque"')
    with pytest.raises(BadInput, match=rf"ssd:{line}: connection ctrl.torque -> arm.tau\[1\]: subsystem ctrl has no"):
        ssp.read(_ssp(tmp_path, ssd))


def test_a_model_exchange_implementation_of_an_fmu_that_offers_co_simulation_is_refused(tmp_path, built_fmus):
    """(one that offers Model Exchange only runs: tests/test_ssp_params.py)"""
    ssd = SSD.replace('<ssd:Component name="pd"', '<ssd:Component name="pd" implementation="ModelExchange"', 1)
    with pytest.raises(BadInput, match=r"element 'pd': implementation 'ModelExchange': its FMU offers co-simulation"):
        ssp.read(_ssp(tmp_path, ssd))
    ok = SSD.replace('<ssd:Component name="pd"', '<ssd:Component name="pd" implementation="CoSimulation"', 1)
    assert len(ssp.read(_ssp(tmp_path, ok, "ok.ssp")).components) == 2


def test_an_error_cites_the_elements_own_line(tmp_path, built_fmus):
    ssd = SSD.replace(' endConnector="v[1]"', "", 1)
    line = _line_of(ssd, 'startConnector="v[1]" endElement="pd"/>')
    with pytest.raises(BadInput, match=rf"SystemStructure.ssd:{line}: connection arm.v\[1\] -> pd.None"):
        ssp.read(_ssp(tmp_path, ssd))
    lots = SSD.replace('<ssv:Real value="250"/>', '<ssv:Real value="lots"/>')
    line = _line_of(lots, '<ssv:Parameter name="kp[1]">')
    with pytest.raises(BadInput, match=rf"SystemStructure.ssd:{line}: element 'pd': parameter 'kp\[1\]': 'lots'"):
        ssp.read(_ssp(tmp_path, lots, "lots.ssp"))
    bad = SSD.replace('stopTime="2"', 'stopTime="soon"')
    line = _line_of(bad, "<ssd:DefaultExperiment")
    with pytest.raises(BadInput, match=rf"SystemStructure.ssd:{line}: DefaultExperiment stopTime='soon'"):
        ssp.read(_ssp(tmp_path, bad, "late.ssp"))


def test_a_missing_default_experiment_is_called_by_its_name(tmp_path, built_fmus):
    path = _ssp(tmp_path, SSD.replace('  <ssd:DefaultExperiment startTime="0" stopTime="2"/>\n', ""))
    with pytest.raises(BadInput, match=r"no DefaultExperiment stopTime, the run's length: add one, or --set duration"):
        scenario.load(path)
    assert scenario.load(path, ["duration=0.5"]).spec.duration == 0.5


def test_an_archives_fmus_are_extracted_under_the_build_folder(tmp_path, built_fmus, monkeypatch):
    path = _ssp(tmp_path)
    build = tmp_path / "cache" / "fmus"
    monkeypatch.setenv("TESTBENCH_BUILD_DIR", str(build))
    system = ssp.read(path)
    assert all(build / "ssp" in Path(c.fmu).parents for c in system.components), [c.fmu for c in system.components]
    assert not (build.parent / "ssp").exists()


UNITS = """  <ssd:Units>
    <ssc:Unit name="rad"><ssc:BaseUnit rad="1"/></ssc:Unit>
    <ssc:Unit name="deg"><ssc:BaseUnit rad="1" factor="0.017453292519943295"/></ssc:Unit>
    <ssc:Unit name="m"><ssc:BaseUnit m="1"/></ssc:Unit>
    <ssc:Unit name="degC"><ssc:BaseUnit K="1" offset="273.15"/></ssc:Unit>
    <ssc:Unit name="degF"><ssc:BaseUnit K="1" factor="0.5555555555555556" offset="255.3722222222222"/></ssc:Unit>
  </ssd:Units>
"""


def _with_units(ssd: str, out_unit: str, in_unit: str, units: str = UNITS) -> str:
    """The loop with the arm's q output declared in out_unit and the PD's q input in in_unit."""
    return (
        ssd.replace(
            '<ssd:Connector name="q[1]" kind="output"><ssc:Real/>',
            f'<ssd:Connector name="q[1]" kind="output"><ssc:Real unit="{out_unit}"/>',
        )
        .replace(
            '<ssd:Connector name="q[1]" kind="input"><ssc:Real/>',
            f'<ssd:Connector name="q[1]" kind="input"><ssc:Real unit="{in_unit}"/>',
        )
        .replace("  <ssd:DefaultExperiment", units + "  <ssd:DefaultExperiment")
    )


def test_unit_conversion_between_differing_connectors_is_applied(tmp_path, built_fmus, monkeypatch):
    """A rad output wired to a deg input reads 180/pi times the value, with the C loop and its
    Python twin alike; the same connection written as a scenario's {source, factor} is the same run."""
    import math

    import testbench.master

    system = ssp.read(_ssp(tmp_path, _with_units(SSD, "rad", "deg"), "units.ssp"))
    assert system.wiring["pd.q[1]"] == {"source": "arm.q[1]", "factor": 180 / math.pi, "offset": 0.0}
    assert system.wiring["pd.v[1]"] == "arm.v[1]"  # (no unit declared: copied)
    runs = {}
    for mode in ("c", "python"):
        if mode == "python":
            monkeypatch.setattr(testbench.master, "speedups", None)
        r = run(scenario.load(tmp_path / "units.ssp"), tmp_path / f"{mode}.mcap")
        assert r.status.ok, r.status.reason
        recorded = RecordedRun(tmp_path / f"{mode}.mcap")
        runs[mode] = [m["u"][0] for _, m in recorded._messages("/pd/io")]
        q = [m["y"][0] for _, m in recorded._messages("/arm/io")]
    assert runs["c"] == runs["python"]
    assert runs["c"][0] == pytest.approx(180 / math.pi)  # q0 = 1 rad, seen in degrees
    # the PD reads the arm's q of the step before (it is listed first): in degrees, every step
    assert [u * math.pi / 180 for u in runs["c"][1:]] == pytest.approx(q[:-1], rel=1e-12, abs=1e-15)
    # and the run differs from the unconverted loop's (a 57x stiffer PD)
    plain = run(scenario.load(_ssp(tmp_path, SSD, "plain.ssp")), tmp_path / "plain.mcap")
    assert plain.status.ok
    assert [m["u"][0] for _, m in RecordedRun(tmp_path / "plain.mcap")._messages("/pd/io")][1:] != runs["c"][1:]


def test_unit_offsets_convert_through_si():
    """degC to degF through kelvin: 100 degC is 212 degF, 0 degC 32 degF."""
    from testbench.ssp import Unit, _conversion

    units = {
        "degC": Unit("degC", (0, 0, 0, 0, 1, 0, 0, 0), 1.0, 273.15),
        "degF": Unit("degF", (0, 0, 0, 0, 1, 0, 0, 0), 5 / 9, 273.15 - 32 * 5 / 9),
    }
    f, o = _conversion("degC", "degF", units, "x")
    assert f * 100 + o == pytest.approx(212.0) and o == pytest.approx(32.0)


@pytest.mark.parametrize(
    "out_unit, in_unit, message",
    [
        ("rad", "m", r"units 'rad' \(rad\) and 'm' \(m\) do not convert: different base units"),
        ("rad", "grad", r"unit 'grad' is not defined in the file's ssd:Units \(units: deg, degC, degF, m, rad\)"),
    ],
)
def test_units_that_do_not_convert_are_refused_naming_both(tmp_path, built_fmus, out_unit, in_unit, message):
    ssd = _with_units(SSD, out_unit, in_unit)
    line = _line_of(ssd, 'startConnector="q[1]" endElement="pd"')
    with pytest.raises(BadInput, match=rf"SystemStructure.ssd:{line}: connection arm.q\[1\] -> pd.q\[1\]: {message}"):
        ssp.read(_ssp(tmp_path, ssd))


def test_a_linear_transformation_is_applied_and_composes_through_a_subsystem(tmp_path, built_fmus):
    """target = factor * source + offset; through a subsystem's connector the two maps compose;
    with one, declared units are not converted on top (the transformation is the connection's map)."""
    lt = SSD.replace(
        '<ssd:Connection startElement="arm" startConnector="q[1]" endElement="pd" endConnector="q[1]"/>',
        '<ssd:Connection startElement="arm" startConnector="q[1]" endElement="pd" endConnector="q[1]">'
        '<ssc:LinearTransformation factor="2" offset="0.5"/></ssd:Connection>',
    )
    system = ssp.read(_ssp(tmp_path, _with_units(lt, "rad", "deg"), "lt.ssp"))
    assert system.wiring["pd.q[1]"] == {"source": "arm.q[1]", "factor": 2.0, "offset": 0.5}
    nested = NESTED.replace(
        '<ssd:Connection startConnector="angle" endElement="pd" endConnector="q[1]"/>',
        '<ssd:Connection startConnector="angle" endElement="pd" endConnector="q[1]">'
        '<ssc:LinearTransformation factor="3"/></ssd:Connection>',
    ).replace(
        '<ssd:Connection startElement="arm" startConnector="q[1]" endElement="ctrl" endConnector="angle"/>',
        '<ssd:Connection startElement="arm" startConnector="q[1]" endElement="ctrl" endConnector="angle">'
        '<ssc:LinearTransformation factor="2" offset="1"/></ssd:Connection>',
    )
    inner = ssp.read(_ssp(tmp_path, nested, "nested_lt.ssp"))
    assert inner.wiring["ctrl_pd.q[1]"] == {"source": "arm.q[1]", "factor": 6.0, "offset": 3.0}
    r = run(scenario.load(tmp_path / "lt.ssp"), tmp_path / "lt.mcap")
    assert r.status.ok
    first = next(RecordedRun(tmp_path / "lt.mcap")._messages("/pd/io"))[1]
    assert first["u"][0] == pytest.approx(2 * 1.0 + 0.5)  # q0 = 1 rad
    mapped = SSD.replace("<ssd:Connections>", "<ssd:Connections>", 1).replace(
        '<ssd:Connection startElement="pd" startConnector="tau[1]" endElement="arm" endConnector="tau[1]"/>',
        '<ssd:Connection startElement="pd" startConnector="tau[1]" endElement="arm" endConnector="tau[1]">'
        "<ssc:MapTransformation/></ssd:Connection>",
    )
    with pytest.raises(BadInput, match="map transformations are not supported"):
        ssp.read(_ssp(tmp_path, mapped, "map.ssp"))


def test_a_converted_connection_is_refused_over_a_bus(tmp_path, built_fmus):
    """A bus carries each value as sent: the scenario's {source, factor} form needs direct wiring."""
    text = f"""
dt: 0.001
duration: 0.01
components:
  - {{name: pd, fmu: {fmubuild.build("pd", 1, 2)}}}
  - {{name: arm, model: arm1dof}}
wiring:
  pd.q: {{source: arm.q, factor: 57.29577951308232}}
  pd.q_target: null
  pd.v_target: null
"""
    (tmp_path / "bus.yaml").write_text(text)
    from testbench.build import build_master

    with pytest.raises(BadInput, match=r"bus.yaml:8: wiring.pd.q: a factor and offset are applied by the master"):
        build_master(scenario.load(tmp_path / "bus.yaml"))
    (tmp_path / "direct.yaml").write_text(text.replace("duration: 0.01", "duration: 0.01\nbus: none"))
    master, _, _ = build_master(scenario.load(tmp_path / "direct.yaml"))
    assert master.transforms == {"pd.q": (57.29577951308232, 0.0)}
