"""The Dask executor of a sweep: runs go to a Dask distributed cluster (the package's ``dask`` extra).

``address`` is a scheduler (``tcp://HOST:PORT``) or ``local``: a LocalCluster on 127.0.0.1, one
single-threaded worker process per core (the runs hold the GIL; threads would not help).

Nothing is shared with the workers but the package (installed on each, the client's version):

- **What a run needs travels by content.**  The client checked every run (campaign/check.py)
  while recording every file the runs resolve (testbench/shipped.py: each FMU, built-ins and
  model folders built here first, URDF plant models, a DBC).  Each file is scattered once, by its
  sha256, to every worker (one held by a single worker was lost with it, and every task needing
  it cancelled however often it was sent again: a campaign that lost a worker lost its runs);
  a file lost all the same is sent again with the run that needs it.  Each task carries its
  loaded scenario (pickled, compressed: bases, SSP import and overrides already applied) and the
  table of keys -> sha256, and depends on the files' futures.  The worker
  checks each file's sha256, keeps it in its own cache folder (``<tmp>/testbench-shipped-UID``),
  and runs with those copies and only those (a file not sent is an error naming it).
- **Each log comes back as it finishes**, in 4 MiB pieces fetched from the worker that wrote it
  into the client's ``DIR/runs`` (never held whole in memory), then deleted there; or, with
  ``logs_url`` (an fsspec URL: ``s3://bucket/path``, ``gs://``, ``file://``), the worker puts it
  there and the summary and a resume read it from there.
- A worker lost mid-run has its tasks rescheduled by the scheduler (``retries``); one lost after
  its run but before its log was fetched has the run run again elsewhere (twice at most), else
  leaves the row failed, saying so (never a pass without its log).  A fetch asks each second
  whether its worker is still there (one that died after it was asked held the campaign 60 s).
"""

from __future__ import annotations

import hashlib
import os
import pickle
import time
import zlib
from pathlib import Path

from ..errors import BadInput
from .runner import error_row, run_one

# How long a scheduler that does not answer is waited for before the sweep is bad input (exit 2).
CONNECT_TIMEOUT_S = 20
PIECE = 4 << 20  # bytes of a log fetched from a worker at a time
CUT_WAIT_S = 60.0  # how long a second signal keeps asking a run that has not started stepping to stop


def require_dask() -> None:
    """Bad input where Dask distributed is not installed (it is an extra of the package)."""
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        raise BadInput("--dask needs Dask distributed: pip install 'robot-arm-testbench[dask]'") from None


def _client(address: str | None):
    require_dask()
    from dask.distributed import Client, LocalCluster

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


def pack_loaded(loaded) -> bytes:
    """A loaded scenario as a task carries it."""
    return zlib.compress(pickle.dumps(loaded, protocol=pickle.HIGHEST_PROTOCOL), 6)


# -- the worker's side ---------------------------------------------------------------------------
def _cache() -> Path:
    import tempfile

    return Path(tempfile.gettempdir()) / f"testbench-shipped-{os.getuid()}"


def _keep(sha: str, name: str, data: bytes) -> Path:
    """The file sent as ``data`` in this worker's cache (written once; its sha256 checked)."""
    if hashlib.sha256(data).hexdigest() != sha:
        raise BadInput(f"{name}: the bytes received are not the file sent (sha256 differs)")
    path = _cache() / sha[:2] / sha / name
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        part = path.with_name(f".{name}.{os.getpid()}.part")
        part.write_bytes(data)
        os.replace(part, path)
    return path


def executing(dask_worker) -> list[str]:
    """(run on each worker by the client) the keys of the tasks it is executing."""
    return [str(ts.key) for ts in dask_worker.state.executing]


def cut_short(dask_worker) -> bool:
    """(run on each worker by the client, beside the task) ask the run in flight to stop after its
    step, its log finished as interrupted, as the local pool's SIGTERM asks.  A task that has not
    started stepping yet (loading its scenario, its FMUs) is asked again until it steps or ends, by
    a thread of this call (for at most CUT_WAIT_S): it would otherwise run to its end."""
    import threading

    from ..master import interrupt

    why = "the campaign was cut short (a second signal)"
    if interrupt(why):
        return True

    def again() -> None:
        deadline = time.monotonic() + CUT_WAIT_S
        while dask_worker.state.executing and time.monotonic() < deadline:
            if interrupt(why):
                return
            time.sleep(0.05)

    if dask_worker.state.executing:
        threading.Thread(target=again, daemon=True, name="testbench-cut").start()
    return False


def run_remote(task: dict, loaded: bytes, table: dict[str, list[str]], blobs: dict[str, bytes], logs_url):
    """One run on a worker: the files materialized by content, the run with them only, its log
    in the worker's cache (to be fetched) or put at ``logs_url``.  The row, with ``_fetch`` where
    the log waits to be fetched."""
    from .. import shipped

    local_log = _cache() / "logs" / f"{os.getpid()}-{task['id']}.mcap"
    mine = {**task, "log": str(local_log)}
    try:
        files = {key: _keep(sha, name, blobs[sha]) for key, (sha, name) in table.items()}
        scenario = pickle.loads(zlib.decompress(loaded))  # (the client's own task: its own pickle)
    except BadInput as e:
        row = error_row(task, "error", f"on the Dask cluster: {e}")
        return row
    with shipped.shipped(files):
        row = run_one(mine, scenario)
    row["log"] = task["log"]
    if not local_log.is_file():
        return row
    if logs_url:
        import fsspec

        fs, path = fsspec.core.url_to_fs(task["log"])
        fs.makedirs(fs._parent(path), exist_ok=True)
        with fs.open(path, "wb") as out, open(local_log, "rb") as f:
            while block := f.read(PIECE):
                out.write(block)
        local_log.unlink()
    else:
        from distributed import get_worker

        row["_fetch"] = {"worker": get_worker().address, "path": str(local_log), "size": local_log.stat().st_size}
    return row


def waiting_logs() -> list[str]:
    """(on a worker) the names of the logs in its cache still waiting to be fetched."""
    return sorted(p.name for p in (_cache() / "logs").glob("*.mcap"))


def read_piece(path: str, offset: int, size: int) -> bytes:
    with open(path, "rb") as f:
        f.seek(offset)
        return f.read(size)


def remove(path: str) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


# -- the client's side ---------------------------------------------------------------------------
class Shipping:
    """The bytes a campaign sent and fetched (benchmarks/bench_dask.py reports them per run)."""

    def __init__(self) -> None:
        self.files = 0  # bytes of the files scattered (once each, to every worker)
        self.tasks = 0  # bytes of the loaded scenarios the tasks carried
        self.logs = 0  # bytes of logs fetched back


def _from(client, worker: str, fut, timeout_s: float = 60.0):
    """The result of a task pinned to worker, asked each second whether the worker is still there:
    one that died after it was given the task would have held the campaign the whole timeout."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return fut.result(timeout=1.0)
        except TimeoutError:
            if worker not in client.scheduler_info()["workers"]:
                raise LookupError(f"worker {worker} left the cluster") from None
            if time.monotonic() > deadline:
                raise


def _fetch(client, row: dict, stats: Shipping) -> str:
    """The run's log from its worker into ``row["log"]``, piece by piece, the worker's copy then
    removed: "" once it is there, else why not (the worker is gone, or did not answer)."""
    from distributed import fire_and_forget

    where = row["_fetch"]
    target = Path(row["log"])
    part = target.with_name(target.name + ".fetching")
    try:
        with open(part, "wb") as out:
            for offset in range(0, where["size"], PIECE):
                if where["worker"] not in client.scheduler_info()["workers"]:
                    raise LookupError(f"worker {where['worker']} left the cluster")
                piece = _from(
                    client,
                    where["worker"],
                    client.submit(
                        read_piece,
                        where["path"],
                        offset,
                        PIECE,
                        workers=[where["worker"]],
                        allow_other_workers=False,
                        pure=False,
                    ),
                )
                out.write(piece)
                stats.logs += len(piece)
        os.replace(part, target)
    except Exception as e:  # noqa: BLE001 (the worker gone, a timeout: the run has no log here)
        part.unlink(missing_ok=True)
        return f"its log was lost with worker {where['worker']} before it was fetched ({type(e).__name__}: {e})"
    fire_and_forget(
        client.submit(remove, where["path"], workers=[where["worker"]], allow_other_workers=False, pure=False)
    )
    del row["_fetch"]
    return ""


def run_dask(
    tasks: list[dict],
    address: str | None,
    on_row=None,
    stop=None,
    loaded: list[bytes] | None = None,
    files: dict | None = None,
    logs_url: str | None = None,
    stats: Shipping | None = None,
) -> list[dict | None]:
    """Every task's row, in the order of ``tasks`` (None: not run).  loaded: each task's scenario
    (pack_loaded); files: key -> path of every file the runs resolve (shipped.recording()); both
    given, nothing but the package is needed on the workers.  A ``Stop`` asked once cancels the
    runs no worker has started; asked twice, every run not finished."""
    if not tasks:
        return []
    require_dask()
    from dask.distributed import as_completed

    stats = stats if stats is not None else Shipping()
    client, cluster = _client(address)
    try:
        key = [f"testbench-run-{t['id']}-{os.getpid()}" for t in tasks]
        args: tuple = ()
        blobs: dict = {}
        paths: dict = {}
        if loaded is None:  # (the workers read the files where the client does: one machine, or a shared folder)
            futures = client.map(run_one, tasks, key=key, pure=False, retries=2)
        else:
            table, blobs, paths = _scatter(client, files or {}, stats)
            stats.tasks += sum(len(b) for b in loaded)
            args = (table, blobs, logs_url)
            futures = client.map(
                run_remote, tasks, loaded, *([a] * len(tasks) for a in args), key=key, pure=False, retries=2
            )
        where = {f.key: i for i, f in enumerate(futures)}
        again: dict[int, int] = {}  # task -> times run again (its log lost with its worker)

        def run_again(i: int) -> None:
            again[i] = again.get(i, 0) + 1
            if loaded is not None:  # (a file every worker that held it lost is sent again)
                _scatter_lost(client, paths, blobs, stats)
            fn, extra = (run_one, ()) if loaded is None else (run_remote, (loaded[i], *args))
            fut = client.submit(fn, tasks[i], *extra, key=f"{key[i]}-again-{again[i]}", pure=False, retries=2)
            where[fut.key], pending[fut.key] = i, fut
            done.add(fut)

        pending = {f.key: f for f in futures}
        rows: list[dict | None] = [None] * len(tasks)
        done = as_completed(futures)
        del futures  # (each future is let go once its row is in: the cluster forgets the result)
        level = 0
        while pending:
            if stop is not None and stop.level > level:
                level = stop.level
                running = _on_workers(client, executing, {})
                client.cancel([f for k, f in pending.items() if not f.done() and k not in running])
                if level >= 2:  # the runs in flight stop after their step; their logs come back finished
                    _on_workers(client, cut_short, {})
            batch = [f for f in done.next_batch(block=False) if f.key in pending]
            if not batch:
                if level and all(f.cancelled() for f in pending.values()):
                    break  # (every one left was cancelled: not run)
                time.sleep(0.05)
                continue
            for fut in batch:
                pending.pop(fut.key)
                i = where[fut.key]
                if fut.cancelled():
                    if not level and again.get(i, 0) < 2:  # (not by this campaign: the cluster lost it)
                        run_again(i)
                    continue  # not run
                try:
                    row = fut.result()
                except Exception as e:  # the task itself failed on the cluster (not the run: run_one catches those)  # noqa: BLE001
                    row = error_row(tasks[i], "error", f"on the Dask cluster: {type(e).__name__}: {e}")
                if "_fetch" in row:
                    lost = _fetch(client, row, stats)
                    if lost and again.get(i, 0) < 2 and not level:  # (run again where a worker is)
                        run_again(i)
                        continue
                    if lost:
                        row = error_row(tasks[i], "error", f"on the Dask cluster: {lost}")
                rows[i] = row
                if on_row is not None:
                    on_row(row)
        return rows
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _on_workers(client, fn, default) -> set:
    """What ``fn`` says on every worker (client.run: beside their tasks), as one set of keys; a
    worker that cannot say (gone, another version of the package) says nothing."""
    try:
        said = client.run(fn, on_error="return")
    except Exception:  # noqa: BLE001 (a scheduler that went away: the loop says so next)
        return set(default)
    out: set = set()
    for value in said.values():
        if isinstance(value, list):
            out.update(value)
    return out


def _scatter(client, files: dict, stats: Shipping) -> tuple[dict[str, list[str]], dict, dict]:
    """(key -> [sha256, file name], sha256 -> the file's future, sha256 -> its path): each file
    read and scattered once."""
    from ..execution import sha256_of

    table, paths = {}, {}
    for key, path in files.items():
        path = Path(path)
        sha = sha256_of(path)
        table[key] = [sha, path.name]
        paths[sha] = path
    blobs: dict = {}
    _scatter_lost(client, paths, blobs, stats)
    return table, blobs, paths


def _scatter_lost(client, paths: dict, blobs: dict, stats: Shipping) -> None:
    """Each file (sha256 -> path) not in blobs or lost there, scattered to every worker: a file
    held by one worker is lost with it, and every task that needs it is cancelled, each time it
    is submitted again (a campaign that lost a worker had its runs "not run")."""
    for sha, path in paths.items():
        if sha in blobs and blobs[sha].status == "finished":
            continue
        data = path.read_bytes()
        stats.files += len(data)
        blobs[sha] = client.scatter(data, hash=False, broadcast=True)
