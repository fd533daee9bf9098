"""The Dask executor of a sweep: runs go to a Dask distributed cluster (``pip install '.[dask]'``).

``address`` is a scheduler (``tcp://HOST:PORT``) or ``local``: a LocalCluster on 127.0.0.1, one
single-threaded worker process per core (the runs hold the GIL; threads would not help).  Each
run is one task calling the same ``run_one`` as the local pool; a worker lost mid-run has its
tasks rescheduled by the scheduler, so no run is lost.  The workers write the logs where the
task says (``DIR/runs``): a cluster on other machines needs that folder on a shared filesystem,
and the project installed on every worker.
"""

from __future__ import annotations

import os
import time

from ..errors import BadInput
from .runner import error_row, run_one

# How long a scheduler that does not answer is waited for before the sweep is bad input (exit 2).
CONNECT_TIMEOUT_S = 20


def _client(address: str | None):
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise BadInput("--dask needs Dask distributed: pip install '.[dask]' (or 'dask[distributed]')") from None
    if address in (None, "local"):
        cluster = LocalCluster(
            n_workers=os.cpu_count() or 1,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        )
        return Client(cluster), cluster
    if not address.startswith(("tcp://", "tls://", "inproc://", "ws://", "wss://")):
        raise BadInput(f"--dask {address}: expected a scheduler address like tcp://127.0.0.1:8786, or local")
    try:
        return Client(address, timeout=f"{CONNECT_TIMEOUT_S}s"), None
    except (OSError, TimeoutError) as e:
        raise BadInput(f"--dask {address}: cannot reach the scheduler ({e})") from None


def run_dask(tasks: list[dict], address: str | None, on_row=None, stop=None) -> list[dict | None]:
    """Every task's row, in the order of ``tasks`` (None: not run).  A ``Stop`` asked once
    cancels the runs no worker has started; asked twice, every run not finished."""
    if not tasks:
        return []
    from dask.distributed import as_completed

    client, cluster = _client(address)
    try:
        # pure=False: a rerun is a new task; retries: a task whose worker died is run again
        futures = client.map(
            run_one, tasks, key=[f"testbench-run-{t['id']}-{os.getpid()}" for t in tasks], pure=False, retries=2
        )
        where = {f.key: i for i, f in enumerate(futures)}
        rows: list[dict | None] = [None] * len(tasks)
        done = as_completed(futures)
        seen: set = set()
        level = 0
        while len(seen) < len(futures):
            if stop is not None and stop.level > level:
                level = stop.level
                running = set() if level >= 2 else {k for keys in client.processing().values() for k in keys}
                client.cancel([f for f in futures if not f.done() and f.key not in running])
            batch = [f for f in done.next_batch(block=False) if f.key not in seen]
            if not batch:
                if level and all(f.cancelled() for f in futures if f.key not in seen):
                    break  # (every one left was cancelled: not run)
                time.sleep(0.05)
                continue
            for fut in batch:
                seen.add(fut.key)
                i = where[fut.key]
                if fut.cancelled():
                    continue  # not run
                try:
                    row = fut.result()
                except Exception as e:  # the task itself failed on the cluster (not the run: run_one catches those)  # noqa: BLE001
                    row = error_row(tasks[i], "error", f"on the Dask cluster: {type(e).__name__}: {e}")
                rows[i] = row
                if on_row is not None:
                    on_row(row)
        return rows
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
