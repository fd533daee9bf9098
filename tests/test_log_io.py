"""A log that cannot be written whole (a full disk, a file size limit): the kernel refuses the
write, the run ends failed in one line, exit 1, and what reached the disk is readable."""

from __future__ import annotations

import resource
import signal
import subprocess

import pytest
from conftest import TABLE1, run_cli

LONG = ["--set", "controller.fmu=pd", "--set", "duration=60", "--set", "targets=[{t: 60, q: [0.5]}]"]


def _check_failed_run(r, log):
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout
    said = [ln for ln in r.stderr.splitlines() if "write failed" in ln]
    assert len(said) == 1 and said[0].startswith("testbench: run failed: log "), r.stderr
    v = run_cli("verify", "--partial", log)
    assert v.returncode == 1, v.stdout + v.stderr  # readable (2 would be: not a log at all)
    assert "no final record" in v.stdout


@pytest.fixture()
def small_tmpfs(tmp_path):
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"mounting a tmpfs is not permitted here ({r.stderr.strip()}); test_a_file_size_limit covers it")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


def test_a_full_disk_ends_the_run_in_one_line_and_the_part_written_is_readable(small_tmpfs):
    log = small_tmpfs / "full.mcap"
    r = run_cli("run", TABLE1, *LONG, "-o", log, timeout=120)
    _check_failed_run(r, log)
    assert "No space left on device" in r.stderr


def test_a_file_size_limit_ends_the_run_in_one_line(tmp_path):
    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # the write then fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (1 << 20, 1 << 20))

    log = tmp_path / "big.mcap"
    r = run_cli("run", TABLE1, *LONG, "-o", log, timeout=120, preexec_fn=limit)
    _check_failed_run(r, log)
    assert "File too large" in r.stderr
