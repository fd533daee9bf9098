"""The installed package works, not only the checkout: a wheel built from this tree carries the
controllers' C sources (fmus/, as testbench/fmu_sources) and builds them into the user's cache."""
from __future__ import annotations

import os
import subprocess
import sys
import zipfile

import pytest

from conftest import ROOT, TABLE1


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The wheel of this tree, unpacked as pip installs it, without its dependencies (this venv has them)."""
    out = tmp_path_factory.mktemp("wheel")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out / "dist"), str(ROOT)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    (wheel,) = (out / "dist").glob("*.whl")
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(out / "site"), str(wheel)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return wheel, out


def test_the_wheel_carries_the_fmu_sources_and_the_dbc(installed):
    wheel, _ = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    for model in ("analytic_pd", "hermite_pd", "pd", "pid"):
        assert {f"testbench/fmu_sources/{model}/model.c", f"testbench/fmu_sources/{model}/model.toml"} <= names
    assert "testbench/fmu_sources/common/fmi3_glue.c" in names and "testbench/can/bench.dbc" in names


def test_a_scenario_runs_from_the_installed_package(installed, tmp_path):
    _, out = installed
    env = {**os.environ, "PYTHONPATH": str(out / "site"), "XDG_CACHE_HOME": str(tmp_path / "cache")}
    env.pop("TESTBENCH_BUILD_DIR", None)
    where = subprocess.run([sys.executable, "-c", "import testbench.fmus as f; print(f.SOURCE_DIR); print(f.build_dir())"],
                           capture_output=True, text=True, env=env, cwd=tmp_path)
    source, build = where.stdout.split()
    assert source.startswith(str(out / "site")) and build == str(tmp_path / "cache" / "testbench" / "fmus")
    r = subprocess.run([sys.executable, "-m", "testbench", "run", str(TABLE1), "-o", str(tmp_path / "t.mcap")],
                       capture_output=True, text=True, env=env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "verdict: PASS" in r.stdout
    assert (tmp_path / "cache" / "testbench" / "fmus" / "fmi3" / "analytic_pd_1.fmu").is_file()
