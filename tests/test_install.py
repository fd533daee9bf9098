"""The installed package works, not only the checkout: a wheel built from this tree (not editable),
installed into a fresh venv, runs from a folder outside the checkout.  It carries every package
(found by setuptools, not listed by hand) and the controllers' C sources (fmus/, as
testbench/fmu_sources), and builds them into the user's cache.

The fresh venv borrows this venv's dependencies by one path entry (a .pth line naming this venv's
site-packages, appended after the venv's own) and copies of their .pth files, so that the suite
needs no download; this venv's editable finder, which maps ``testbench`` back to the checkout and
once hid a module missing from the wheel, is not copied, so it is not active there.
The wheel itself is installed before that line exists, so pip never sees this checkout's
editable install."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest
from conftest import ROD_URDF, ROOT, SHORT_DRIVES


@pytest.fixture(scope="module")
def wheel_venv(tmp_path_factory):
    """(wheel, venv folder): the wheel of this tree installed into a fresh venv."""
    out = tmp_path_factory.mktemp("wheel")
    # from a copy of the sources alone, as a fresh clone has them: a build/ folder left in the
    # checkout would put a stale copy of every package it once held into the wheel
    tree = out / "tree"
    shutil.copytree(
        ROOT,
        tree,
        ignore=shutil.ignore_patterns(
            ".git", ".venv", "build", "runs", "*.egg-info", "__pycache__", "*.so", ".pytest_cache"
        ),
    )
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out / "dist"), str(tree)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    (wheel,) = (out / "dist").glob("*.whl")
    env_dir = out / "venv"
    venv.create(env_dir, with_pip=False)
    python = env_dir / "bin" / "python"
    site = Path(
        subprocess.run(
            [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    )
    r = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q", str(wheel)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    borrowed = Path(sysconfig.get_paths()["purelib"])
    # (.pth files run in name order: the path first, then the borrowed dependencies' own .pth
    # files, cmeel's among them, which puts Pinocchio on the path; never the editable finder's)
    (site / "00-borrowed-dependencies.pth").write_text(f"{borrowed}\n")
    for pth in borrowed.glob("*.pth"):
        if not pth.name.startswith("__editable__"):
            (site / pth.name).write_text(pth.read_text())
    return wheel, env_dir


def _fresh_env(tmp_path: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "TESTBENCH_BUILD_DIR", "VIRTUAL_ENV")}
    return {**env, "XDG_CACHE_HOME": str(tmp_path / "cache")}


def _testbench(env_dir: Path, *args, cwd: Path, env: dict) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(env_dir / "bin" / "testbench"), *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=600,
    )


def test_the_wheel_carries_every_package_the_fmu_sources_and_the_dbc(wheel_venv):
    wheel, _ = wheel_venv
    names = set(zipfile.ZipFile(wheel).namelist())
    for model in ("analytic_pd", "hermite_pd", "pd", "pid", "drive", "arm1dof_plant"):
        assert {f"testbench/fmu_sources/{model}/model.c", f"testbench/fmu_sources/{model}/model.toml"} <= names
    assert "testbench/fmu_sources/common/fmi3_glue.c" in names and "testbench/can/bench.dbc" in names
    # every shipped scenario and DBC (testbench examples writes them out)
    shipped = {
        f"testbench/shipped_scenarios/{p.relative_to(ROOT / 'scenarios')}" for p in (ROOT / "scenarios").rglob("*.*")
    }
    assert shipped <= names and "testbench/shipped_scenarios/systems/puma560_drives.dbc" in shipped
    # every package of the checkout is in the wheel
    packages = {str(p.parent.relative_to(ROOT)) for p in ROOT.glob("testbench/**/__init__.py")} | {"plant"}
    in_wheel = {n.rsplit("/", 1)[0] for n in names if n.endswith("/__init__.py")}
    assert packages <= in_wheel, f"packages missing from the wheel: {sorted(packages - in_wheel)}"


def test_the_installed_package_is_the_wheel_not_the_checkout(wheel_venv, tmp_path):
    _, env_dir = wheel_venv
    code = (
        "import json, testbench, testbench.viz, testbench.fmubuild as f; "
        "print(json.dumps([testbench.__file__, str(f.SOURCE_DIR), str(f.build_dir())]))"
    )
    r = subprocess.run(
        [str(env_dir / "bin" / "python"), "-c", code],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=_fresh_env(tmp_path),
    )
    assert r.returncode == 0, r.stderr
    package, source, build = json.loads(r.stdout)
    assert package.startswith(str(env_dir)) and source.startswith(str(env_dir)), (package, source)
    assert build == str(tmp_path / "cache" / "testbench" / "fmus")


def test_the_docs_commands_run_from_an_empty_folder_after_testbench_examples(wheel_venv, tmp_path):
    """The wheel is whole: from an empty folder, `testbench examples .` writes the shipped scenarios
    and their DBCs, every scenarios/ path the docs' commands and API.md's blocks name is then
    there, and a sample of them runs as the pages write them: Table I and verify of its log, a
    system on its own DBC (shortened), a layout, API.md's testbench.run, the path of a built FMU."""
    import re

    from test_docs import PAGES, blocks, commands

    _, env_dir = wheel_venv
    env = _fresh_env(tmp_path)
    here = tmp_path / "empty"
    here.mkdir()
    r = _testbench(env_dir, "examples", ".", cwd=here, env=env)
    assert r.returncode == 0, r.stderr
    shipped = sorted(p.relative_to(ROOT) for p in (ROOT / "scenarios").rglob("*") if p.is_file())
    assert sorted(p.relative_to(here) for p in (here / "scenarios").rglob("*") if p.is_file()) == shipped
    named = set()
    for page in [*PAGES, "docs/API.md"]:
        for lang, body in blocks((ROOT / page).read_text()):
            text = " ".join(c for c, _ in commands(body)) if lang == "sh" else body if lang == "python" else ""
            named |= set(re.findall(r"scenarios/[\w/.-]+\.(?:yaml|dbc)", text))
    assert len(named) >= 8 and all((here / n).is_file() for n in named), sorted(
        n for n in named if not (here / n).is_file()
    )

    r = _testbench(env_dir, "run", "scenarios/allen2011/table1.yaml", cwd=here, env=env)  # the README's first command
    assert r.returncode == 0 and "verdict: PASS" in r.stdout, r.stdout + r.stderr
    assert (tmp_path / "cache" / "testbench" / "fmus" / "fmi3" / "analytic_pd_1.fmu").is_file()
    r = _testbench(env_dir, "verify", "runs/allen2011-table1.mcap", cwd=here, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    # a system: six drive FMUs and a PID on a CAN FD bus of its own DBC, shortened (the full run is tested elsewhere)
    r = _testbench(
        env_dir,
        "run",
        "scenarios/systems/puma560_drives.yaml",
        "-o",
        "drives.mcap",
        *SHORT_DRIVES,
        cwd=here,
        env=env,
    )
    assert r.returncode == 0 and "verdict: PASS" in r.stdout, r.stdout + r.stderr
    r = _testbench(
        env_dir,
        "foxglove-layout",
        "scenarios/allen2011/table1.yaml",
        "-o",
        "runs/table1-layout.json",
        cwd=here,
        env=env,
    )
    assert r.returncode == 0, r.stderr
    layout = json.loads((here / "runs" / "table1-layout.json").read_text())
    assert layout["version"] == 1 and "joint1" in json.dumps(layout["content"]), layout
    api = next(body for lang, body in blocks((ROOT / "docs" / "API.md").read_text()) if lang == "python")
    r = subprocess.run([str(env_dir / "bin" / "python"), "-c", api], capture_output=True, text=True, cwd=here, env=env)
    assert r.returncode == 0, r.stderr
    r = _testbench(env_dir, "fmus", "path", "analytic_pd", cwd=here, env=env)
    assert r.returncode == 0 and Path(r.stdout.strip()).is_file(), r.stdout + r.stderr
    assert r.stdout.strip().startswith(str(tmp_path / "cache")), r.stdout


def test_a_users_own_bench_outside_the_checkout_runs_from_the_wheel(wheel_venv, tmp_path):
    """Its own scenario, DBC, URDF and model folder, in a folder of its own, from that folder."""
    _, env_dir = wheel_venv
    env = _fresh_env(tmp_path)
    bench = tmp_path / "my_bench"
    r = _testbench(env_dir, "new", "controller", bench, cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stderr
    (bench / "rod.urdf").write_text(ROD_URDF)  # the 1-DOF arm as a URDF: I = m L^2 / 3 about the joint
    (bench / "my.dbc").write_bytes((ROOT / "testbench" / "can" / "bench.dbc").read_bytes())
    scenario = bench / "my_bench.yaml"
    text = scenario.read_text()
    text = text.replace(
        "  model: arm1dof\n  params: {mass: 10.0, length: 1.0, gravity: 0.0}\n",
        "  model: rod.urdf\n  params: {gravity: 0.0}\n",
    )
    scenario.write_text(text + "can:\n  dbc: my.dbc\n")
    r = _testbench(env_dir, "run", "my_bench.yaml", "-o", "run.mcap", "--json", cwd=bench, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    out = json.loads(r.stdout)
    assert out["verdict"] == "pass" and out["mean_q_error"] < 0.005
    built = list((tmp_path / "cache" / "testbench" / "fmus" / "models").glob("my_bench-*/fmi3/my_bench_1.fmu"))
    assert len(built) == 1, list((tmp_path / "cache").rglob("*.fmu"))
    meta = subprocess.run(
        [
            str(env_dir / "bin" / "python"),
            "-c",
            "import json, sys; from testbench.log.recorded import RecordedRun; "
            "r = RecordedRun(sys.argv[1]); print(json.dumps(r.scenario['can']['dbc']))",
            str(bench / "run.mcap"),
        ],
        capture_output=True,
        text=True,
        cwd=bench,
        env=env,
    )
    assert meta.returncode == 0, meta.stderr
    assert json.loads(meta.stdout) == "my.dbc"
