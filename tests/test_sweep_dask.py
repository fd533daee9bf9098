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
from conftest import ROD_URDF, ROOT, TABLE1, run_cli, run_cli_here, signalled_twice, start_cli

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
def cluster(built_fmus, tmp_path_factory):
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
            # (each in a folder of its own where none of a campaign's files is: they are sent)
            procs.append(
                subprocess.Popen(
                    [DASK, "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard", "--host", "127.0.0.1"],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    cwd=tmp_path_factory.mktemp("worker"),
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


def _idle(address: str) -> None:
    """Returns once no worker has a task (what an earlier test left is done)."""
    from distributed import Client

    with Client(address, timeout="30s") as client:
        deadline = time.monotonic() + 120
        while any(client.processing().values()):
            assert time.monotonic() < deadline, f"the cluster is still busy: {client.processing()}"
            time.sleep(0.1)


def _dask_sweep(sweep: Path, out: Path, address: str) -> subprocess.Popen:
    """testbench sweep of the file sweep into out on the cluster at address, started (--json)."""
    return start_cli(
        "sweep",
        sweep,
        "-o",
        out,
        "--dask",
        address,
        "--json",
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _until_both_workers_run(address: str, sweep: subprocess.Popen) -> None:
    """Returns once each of the two workers has a run of the sweep (the scheduler says so)."""
    from distributed import Client

    with Client(address, timeout="30s") as client:
        deadline = time.monotonic() + 120
        while sum(1 for keys in client.processing().values() if keys) < 2:
            assert time.monotonic() < deadline and sweep.poll() is None, "the two workers never ran at once"
            time.sleep(0.02)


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


def test_two_signals_cut_the_runs_on_the_cluster_short_with_their_logs_finished(cluster, tmp_path):
    """As with the local pool: the first signal dispatches nothing more, the second asks the runs in
    flight to stop after their step; their logs, finished as interrupted, come back; the others are
    not run; exit 130."""

    from testbench.log.recorded import RecordedRun

    address, _ = cluster
    sweep = tmp_path / "long.yaml"  # (3000 s simulated: no run ends before the signals, at any speed)
    sweep.write_text(
        f"base: {TABLE1}\nduration: 3000.0\nsweep: {{grid: {{controller.params.lock_steps: [10, 11, 12, 13]}}}}\n"
    )
    out = tmp_path / "out"
    _idle(address)  # (what an earlier test left running is done)
    p = _dask_sweep(sweep, out, address)
    _until_both_workers_run(address, p)
    time.sleep(1.0)  # (both stepping)
    signalled_twice(p, 0.5, 180)
    rows = json.loads((out / "summary.json").read_text())["rows"]
    verdicts = sorted(r["verdict"] for r in rows)
    assert verdicts == ["interrupted", "interrupted", "not run", "not run"], [(r["verdict"], r["reason"]) for r in rows]
    for r in rows:
        if r["verdict"] == "interrupted":
            rec = RecordedRun(out / "runs" / f"{r['id']}.mcap")  # (fetched back, finished)
            assert rec.complete and rec.status == "interrupted" and "cut short" in rec.meta["reason"]


def test_a_worker_killed_mid_sweep_loses_no_run(cluster, tmp_path):

    address, procs = cluster
    sweep = tmp_path / "k.yaml"  # 4 runs of a second or two each
    sweep.write_text(
        f"base: {WEN / 'base.yaml'}\nduration: 2.0\nsweep: {{grid: {{controller.params.kv: [0.5, 0.6, 0.7, 0.8]}}}}\n"
    )
    _idle(address)  # (what an earlier test left running is done)
    p = _dask_sweep(sweep, tmp_path / "out", address)
    # the kill lands while both workers run a run, whatever the machine's load: the scheduler says when
    _until_both_workers_run(address, p)
    procs[1].kill()  # one of the two workers, while both run
    out, err = p.communicate(timeout=300)
    assert p.returncode == 0, out[-1500:] + err[-1500:]
    rows = json.loads(out)["rows"]
    assert [r["status"] for r in rows] == ["ok"] * 4 and all(r["verdict"] == "pass" for r in rows)


def test_an_unreachable_scheduler_is_bad_input(tmp_path, monkeypatch):
    from testbench.campaign import dask as dask_executor

    monkeypatch.setattr(dask_executor, "CONNECT_TIMEOUT_S", 2)  # (its 20 s, shortened: the same refusal)
    r = run_cli_here("sweep", TABLE1, "-o", tmp_path, "--dask", f"tcp://127.0.0.1:{_free_port()}")
    assert r.returncode == 2 and "cannot reach the scheduler" in r.stderr and "Traceback" not in r.stderr, r.stderr
    r = run_cli_here("sweep", TABLE1, "-o", tmp_path, "--dask", "nonsense")
    assert r.returncode == 2 and "expected a scheduler address" in r.stderr


def _own_bench(folder: Path) -> Path:
    """A campaign whose files are the client's alone: a base, a model folder (built here), a .fmu,
    a URDF plant and a DBC, beside its scenario."""
    import shutil

    folder.mkdir()
    shutil.copytree(ROOT / "fmus" / "analytic_pd", folder / "mine")
    toml = folder / "mine" / "model.toml"
    toml.write_text(toml.read_text().replace('name = "analytic_pd"', 'name = "mine"'))
    (folder / "rod.urdf").write_text(ROD_URDF)
    (folder / "my.dbc").write_bytes((ROOT / "testbench" / "can" / "bench.dbc").read_bytes())
    (folder / "base.yaml").write_text(
        f"base: {TABLE1}\nplant: {{model: rod.urdf, params: {{mass: null, length: null, gravity: 0.0}}}}\n"
        "can: {dbc: my.dbc}\n"
    )
    sweep = folder / "own.yaml"
    sweep.write_text(
        "base: base.yaml\ncontroller: {fmu: ./mine}\n"
        "sweep:\n  grid: {controller.params.lock_steps: [10, 20]}\n"
        "  random: {n: 2, seed: 5, vary: {impulses.0.torque: {choice: [-5000, 5000]}}}\n"
        "impulses: [{t: 1.9, torque: 5000}]\n"
    )
    return sweep


def test_a_worker_with_the_package_only_runs_a_campaign_of_the_clients_files(cluster, tmp_path):
    """The model folder's FMU, the URDF and the DBC travel by content, each once; every log comes
    back into the client's folder; the summary is the local pool's run for run; a second sweep
    resumes every run from the logs that came back."""
    from distributed import Client

    from testbench.campaign import expand, run_sweep
    from testbench.campaign.dask import Shipping, waiting_logs

    address, _ = cluster
    sweep = _own_bench(tmp_path / "bench")
    runs = expand(sweep)
    shipping = Shipping()
    on_dask = run_sweep(runs, tmp_path / "dask", executor="dask", dask_address=address, shipping=shipping)
    local = run_sweep(runs, tmp_path / "local", workers=2)
    keys = ("id", "values", "verdict", "status", "mean_q_error", "mean_v_error", "max_torque", "event_counts")
    assert len(on_dask.rows) == 4 and all(r["verdict"] == "pass" for r in on_dask.rows), on_dask.rows
    assert [{k: r[k] for k in keys} for r in on_dask.rows] == [{k: r[k] for k in keys} for r in local.rows]
    # the files, each sent once: the built model folder, the URDF, the DBC (not once a run)
    sizes = sorted(p.stat().st_size for p in (tmp_path / "bench").glob("*.*") if p.suffix in (".urdf", ".dbc"))
    assert shipping.files > sum(sizes) and shipping.files < sum(sizes) + 2_000_000
    assert shipping.logs == sum((tmp_path / "dask" / "runs" / f"{r['id']}.mcap").stat().st_size for r in on_dask.rows)
    from testbench.log.recorded import RecordedRun

    for r in on_dask.rows:  # each ran with the copies the worker was sent, not with the client's files
        rec = RecordedRun(tmp_path / "dask" / "runs" / f"{r['id']}.mcap")
        components = {c["name"]: c for c in json.loads(rec.meta["components"])}
        assert "testbench-shipped-" in components["controller"]["path"], components["controller"]
        inputs = json.loads(rec.meta["inputs"])
        assert all("testbench-shipped-" in v["path"] for v in inputs.values()), inputs
    ours = tuple(f"-{r['id']}.mcap" for r in on_dask.rows)
    with Client(address, timeout="30s") as client:  # (the logs fetched are removed from the workers)
        deadline = time.monotonic() + 30
        while True:
            left = [n for names in client.run(waiting_logs).values() for n in names if n.endswith(ours)]
            if not left or time.monotonic() > deadline:
                break
            time.sleep(0.2)
    assert left == []
    again = run_sweep(runs, tmp_path / "dask", executor="dask", dask_address=address)
    assert again.resumed == 4 and [r["resume"] for r in again.rows] == ["resumed"] * 4


def test_logs_go_to_an_fsspec_url_and_a_resume_reads_them_there(cluster, tmp_path):
    address, _ = cluster
    sweep = _own_bench(tmp_path / "bench")
    store = tmp_path / "store"
    url = f"file://{store}"
    r = run_cli("sweep", sweep, "-o", tmp_path / "out", "--dask", address, "--logs", url, "--json", timeout=300)
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)["rows"]
    assert sorted(p.name for p in store.iterdir()) == sorted(f"{x['id']}.mcap" for x in rows)
    assert all(x["log"] == f"{url}/{x['id']}.mcap" for x in rows)
    assert not list((tmp_path / "out" / "runs").glob("*.mcap"))  # (nothing came back to the client's folder)
    r = run_cli("sweep", sweep, "-o", tmp_path / "out", "--dask", address, "--logs", url, "--json", timeout=300)
    assert r.returncode == 0 and json.loads(r.stdout)["resumed"] == 4, r.stdout
    bad = run_cli_here("sweep", sweep, "-o", tmp_path / "x", "--logs", url)
    assert bad.returncode == 2 and "give --dask too" in bad.stderr


def test_a_worker_resolves_only_what_it_was_sent():
    from testbench import shipped
    from testbench.errors import BadInput

    key = shipped.key("URDF", "rod.urdf", "/client/bench")
    with shipped.recording() as found:
        assert shipped.resolved(key, lambda: Path("/client/bench/rod.urdf")) == Path("/client/bench/rod.urdf")
    assert found == {key: Path("/client/bench/rod.urdf")}
    with shipped.shipped({key: Path("/worker/copy.urdf")}):
        assert shipped.resolved(key, lambda: Path("/never")) == Path("/worker/copy.urdf")
        with pytest.raises(BadInput, match=r"the DBC file 'my\.dbc' was not sent to this worker"):
            shipped.resolved(shipped.key("DBC", "my.dbc", "/client/bench"), lambda: Path("/client/bench/my.dbc"))


def test_dask_not_installed_is_bad_input_before_anything_is_written(tmp_path):
    """An installed wheel without the [dask] extra: --dask says which extra to install, exit 2,
    no traceback, no folder made (the import of dask made to fail as it fails where it is absent)."""
    out = tmp_path / "sw"
    code = (
        "import sys; sys.modules['dask'] = sys.modules['dask.distributed'] = None\n"
        "from testbench import cli\n"
        f"sys.exit(cli.main(['sweep', {str(TABLE1)!r}, '--dask', 'local', '-o', {str(out)!r}]))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "pip install 'robot-arm-testbench[dask]'" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not out.exists()
