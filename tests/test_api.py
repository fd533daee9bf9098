"""The documented Python API (testbench/api.py): every Python block of docs/API.md runs as
written, in order, in a folder that sees the checkout's scenarios/ (as a user's working directory
in the checkout), and the calls behave as their commands do on bad input."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest
from conftest import ROOT, TABLE1

import testbench

API = ROOT / "docs" / "API.md"


def test_every_python_block_of_the_api_page_runs(tmp_path, built_fmus):
    blocks = re.findall(r"^```python\n(.*?)^```", API.read_text(), re.S | re.M)
    assert len(blocks) == 3
    (tmp_path / "scenarios").symlink_to(ROOT / "scenarios")
    (tmp_path / "build").symlink_to(ROOT / "build")
    (tmp_path / "runs").mkdir()
    script = tmp_path / "api_page.py"
    script.write_text("\n\n".join(blocks))
    # a process of its own, as a script would be (no pytest around it; the package as installed here)
    r = subprocess.run(
        [sys.executable, str(script)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=900,
        env={**os.environ, "TESTBENCH_BUILD_DIR": str(ROOT / "build" / "fmus")},
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "mean_q_error" in r.stdout and (tmp_path / "runs" / "api-mc" / "summary.json").is_file()


def test_the_api_says_bad_input_as_the_commands_do(tmp_path, built_fmus):
    with pytest.raises(testbench.BadInput, match="has no parameter 'nope'"):
        testbench.run(TABLE1, set=["controller.params.nope=1"])
    with pytest.raises(testbench.BadInput, match="a list of 'key=value' strings"):
        testbench.run(TABLE1, set="dt=0.001")
    with pytest.raises(testbench.BadInput, match="log file not found"):
        testbench.open_log(tmp_path / "missing.mcap")
    result = testbench.run(TABLE1, set=["can.drop=0.05"])  # a run that went wrong is a verdict, not an exception
    assert result.verdict == "fail" and not result.passed
    assert isinstance(result, testbench.Result)
