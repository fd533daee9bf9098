"""A sweep on a Dask cluster that shares nothing with the client, against the local pool.

A scheduler and two workers are started here as their own processes (``dask scheduler``, ``dask
worker``), each worker in an empty folder; N runs of table1 (Table I, its mass drawn, a model
folder's FMU of the client's own so that a file must travel) go to them, and the same N runs to
the local pool with two workers, interleaved over the repeats.

    python benchmarks/bench_dask.py [--runs 1000] [--repeats 1] [--submit 10000] [--json]

Reported:
- the cluster's overhead a run: (its wall time - the pool's) / runs, and as a share of a run;
- bytes moved: the files sent (once each), the tasks (each carries its loaded scenario,
  compressed) and the logs fetched back, a run;
- the client's RSS sampled as the rows come in: after the first tenth and at the end (flat: the
  logs are streamed to disk, each future let go once its row is in; target <= 1.2x);
- the time to submit ``--submit`` tasks of the same size (the submission is not the bottleneck
  when it takes less than the runs' own time: target < 1 % of the campaign at the cluster's rate).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from testbench.campaign import expand, run_sweep
from testbench.campaign.dask import Shipping, pack_loaded

TABLE1 = ROOT / "scenarios" / "allen2011" / "table1.yaml"


def campaign(folder: Path, n: int) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    mine = folder / "mine"
    if not mine.exists():
        shutil.copytree(ROOT / "fmus" / "analytic_pd", mine)
        toml = mine / "model.toml"
        toml.write_text(toml.read_text().replace('name = "analytic_pd"', 'name = "mine"'))
    p = folder / "bench_dask.yaml"
    p.write_text(
        f"base: {TABLE1}\ncontroller: {{fmu: ./mine}}\nsweep:\n  random:\n    n: {n}\n    seed: 1\n"
        "    vary: {plant.params.mass: {uniform: [9.99, 10.01]}}\n"
    )
    return p


def _rss_mib() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


class Cluster:
    """A scheduler and two single-threaded workers as processes, each worker in an empty folder."""

    def __init__(self, folder: Path) -> None:
        from testbench.hil.rehearse import free_port

        dask = str(Path(sys.executable).parent / "dask")
        port = free_port()
        self.address = f"tcp://127.0.0.1:{port}"
        quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
        self.procs = [
            subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"], **quiet)
        ]
        for k in range(2):
            cwd = folder / f"worker{k}"
            cwd.mkdir()
            self.procs.append(
                subprocess.Popen(
                    [dask, "worker", self.address, "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1"],
                    cwd=cwd,
                    **quiet,
                )
            )
        from distributed import Client

        with Client(self.address, timeout="60s") as client:
            deadline = time.monotonic() + 60
            while len(client.scheduler_info()["workers"]) < 2:
                if time.monotonic() > deadline:
                    raise RuntimeError("the Dask workers did not join in 60 s")
                time.sleep(0.2)

    def close(self) -> None:
        for p in self.procs[::-1]:
            p.terminate()
        for p in self.procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()


def on_dask(runs, out: Path, address: str) -> dict:
    shutil.rmtree(out, ignore_errors=True)
    shipping = Shipping()
    rss: list[float] = []

    def on_row(row: dict) -> None:
        rss.append(_rss_mib())

    t0 = time.perf_counter()
    result = run_sweep(runs, out, executor="dask", dask_address=address, resume=False, shipping=shipping, on_row=on_row)
    wall = time.perf_counter() - t0
    assert result.passed, [r["reason"] for r in result.rows if r["verdict"] != "pass"][:3]
    tenth = max(1, len(rss) // 10)
    return {
        "wall_s": wall,
        "files_bytes": shipping.files,
        "task_bytes": shipping.tasks,
        "log_bytes": shipping.logs,
        "rss_first_tenth_mib": rss[tenth - 1],
        "rss_end_mib": rss[-1],
    }


def local(runs, out: Path) -> float:
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    result = run_sweep(runs, out, workers=2, resume=False)
    assert result.passed
    return time.perf_counter() - t0


def submission(address: str, runs, n: int) -> float:
    """Seconds to submit n tasks carrying a run's loaded scenario each (a no-op on the workers)."""
    from distributed import Client

    from testbench import scenario

    packed = pack_loaded(scenario.load(runs[0].scenario, runs[0].overrides))
    with Client(address, timeout="60s") as client:
        t0 = time.perf_counter()
        futures = client.map(len, [packed] * n, key=[f"bench-submit-{i}" for i in range(n)], pure=False)
        took = time.perf_counter() - t0
        client.gather(futures)
        del futures
    return took


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--submit", type=int, default=10_000, help="tasks of the submission case")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        runs = expand(campaign(tmp / "client", args.runs))
        cluster = Cluster(tmp)
        try:
            dasks, locals_ = [], []
            for _ in range(args.repeats):
                dasks.append(on_dask(runs, tmp / "dask", cluster.address))
                locals_.append(local(runs, tmp / "local"))
            submit_s = submission(cluster.address, runs, args.submit)
        finally:
            cluster.close()
    d_wall = statistics.median(d["wall_s"] for d in dasks)
    l_wall = statistics.median(locals_)
    last = dasks[-1]
    n = args.runs
    out = {
        "machine": f"{os.cpu_count()} cores",
        "runs": n,
        "repeats": args.repeats,
        "dask_s": round(d_wall, 2),
        "local_pool_s": round(l_wall, 2),
        "overhead_ms_per_run": round(1e3 * (d_wall - l_wall) / n, 2),
        "overhead_share_of_a_run": round((d_wall - l_wall) / l_wall, 3),
        "files_bytes": last["files_bytes"],
        "task_bytes_per_run": round(last["task_bytes"] / n),
        "log_bytes_per_run": round(last["log_bytes"] / n),
        "client_rss_first_tenth_mib": round(last["rss_first_tenth_mib"], 1),
        "client_rss_end_mib": round(last["rss_end_mib"], 1),
        "client_rss_growth": round(last["rss_end_mib"] / last["rss_first_tenth_mib"], 3),
        "submit_tasks": args.submit,
        "submit_s": round(submit_s, 2),
        "submit_share_of_campaign": round(submit_s / (d_wall / n * args.submit), 4),
    }
    out["target_rss_growth_le_1_2"] = out["client_rss_growth"] <= 1.2
    out["target_submit_lt_1pct"] = out["submit_share_of_campaign"] < 0.01
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        print(f"{n} table1 runs, {out['machine']}, median of {args.repeats}")
        print(f"  on a Dask cluster of two workers that share nothing  {out['dask_s']:8.2f} s")
        print(f"  on the local pool, two workers                       {out['local_pool_s']:8.2f} s")
        print(
            f"  the cluster's overhead a run: {out['overhead_ms_per_run']} ms "
            f"({100 * out['overhead_share_of_a_run']:+.1f} % of a run)"
        )
        print(
            f"  bytes moved: files {out['files_bytes']:,} (once, to each worker), "
            f"{out['task_bytes_per_run']:,} a task, "
            f"{out['log_bytes_per_run']:,} of log a run back"
        )
        print(
            f"  the client's RSS: {out['client_rss_first_tenth_mib']} MiB after a tenth, {out['client_rss_end_mib']} "
            f"MiB at the end ({out['client_rss_growth']}x; target <= 1.2x)"
        )
        print(
            f"  submitting {args.submit:,} tasks: {out['submit_s']} s "
            f"({100 * out['submit_share_of_campaign']:.2f} % of their runs' time; target < 1 %)"
        )
    return 0 if out["target_rss_growth_le_1_2"] and out["target_submit_lt_1pct"] else 1


if __name__ == "__main__":
    sys.exit(main())
