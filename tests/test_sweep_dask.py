"""testbench sweep on a real Dask cluster: a scheduler and two workers started here on 127.0.0.1
(``dask scheduler``, ``dask worker``), stopped by their process ids afterwards.  Run by run the
same metrics as the local pool; a worker killed mid-sweep loses no run."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ROOT, TABLE1, run_cli, run_cli_here

distributed = pytest.importorskip("distributed", reason="pip install '.[dask]'")

DASK = str(Path(sys.executable).parent / "dask")
WEN = ROOT / "scenarios" / "wen1990"


def _free_port() -> int:
    from testbench.hil.rehearse import free_port

    return free_port()


def _stop(procs) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=3)  # (a worker whose peer was killed may wait on it: it need not close cleanly here)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@pytest.fixture(scope="module")
def cluster(built_fmus):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [
        subprocess.Popen(
            [DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        for _ in range(2):  # no nanny: a killed worker stays dead, as a lost machine would
            procs.append(
                subprocess.Popen(
                    [DASK, "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard", "--host", "127.0.0.1"],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    cwd=ROOT,
                )
            )
        from distributed import Client

        client = Client(address, timeout="30s")
        deadline = time.monotonic() + 60
        while len(client.scheduler_info()["workers"]) < 2:
            assert time.monotonic() < deadline, "the Dask workers did not join in 60 s"
            time.sleep(0.2)
        client.close()
        yield address, procs
    finally:
        _stop(procs[::-1])


def test_runs_on_a_dask_cluster_give_the_local_pools_metrics(cluster, tmp_path):
    address, _ = cluster
    sweep = tmp_path / "s.yaml"
    sweep.write_text(
        f"base: {TABLE1}\nsweep:\n  grid: {{controller.params.lock_steps: [10, 20]}}\n"
        "  random: {n: 2, seed: 3, vary: {plant.params.mass: {normal: [10.0, 0.3]}}}\n"
    )
    on_dask = run_cli("sweep", sweep, "-o", tmp_path / "dask", "--dask", address, "--json", timeout=300)
    local = run_cli("sweep", sweep, "-o", tmp_path / "local", "--workers", "2", "--json", timeout=300)
    assert on_dask.returncode == local.returncode == 0, on_dask.stderr + local.stderr
    keys = (
        "id",
        "values",
        "verdict",
        "status",
        "mean_q_error",
        "mean_v_error",
        "target_q_error",
        "target_v_error",
        "event_counts",
    )
    a, b = json.loads(on_dask.stdout)["rows"], json.loads(local.stdout)["rows"]
    assert len(a) == 4 and [{k: r[k] for k in keys} for r in a] == [{k: r[k] for k in keys} for r in b]
    assert all((tmp_path / "dask" / "runs" / f"{r['id']}.mcap").is_file() for r in a)


def test_a_worker_killed_mid_sweep_loses_no_run(cluster, tmp_path):
    from distributed import Client

    address, procs = cluster
    sweep = tmp_path / "k.yaml"  # 4 runs of a second or two each
    sweep.write_text(
        f"base: {WEN / 'base.yaml'}\nduration: 2.0\nsweep: {{grid: {{controller.params.kv: [0.5, 0.6, 0.7, 0.8]}}}}\n"
    )
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "testbench",
            "sweep",
            str(sweep),
            "-o",
            str(tmp_path / "out"),
            "--dask",
            address,
            "--json",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # the kill lands while both workers run a run, whatever the machine's load: the scheduler says when
    with Client(address, timeout="30s") as client:
        deadline = time.monotonic() + 120
        while sum(1 for keys in client.processing().values() if keys) < 2:
            assert time.monotonic() < deadline and p.poll() is None, "the two workers never ran at once"
            time.sleep(0.02)
        procs[1].kill()  # one of the two workers, while both run
    out, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    rows = json.loads(out)["rows"]
    assert [r["status"] for r in rows] == ["ok"] * 4 and all(r["verdict"] == "pass" for r in rows)


def test_an_unreachable_scheduler_is_bad_input(tmp_path, monkeypatch):
    from testbench.campaign import dask as dask_executor

    monkeypatch.setattr(dask_executor, "CONNECT_TIMEOUT_S", 2)  # (its 20 s, shortened: the same refusal)
    r = run_cli_here("sweep", TABLE1, "-o", tmp_path, "--dask", f"tcp://127.0.0.1:{_free_port()}")
    assert r.returncode == 2 and "cannot reach the scheduler" in r.stderr and "Traceback" not in r.stderr, r.stderr
    r = run_cli_here("sweep", TABLE1, "-o", tmp_path, "--dask", "nonsense")
    assert r.returncode == 2 and "expected a scheduler address" in r.stderr
