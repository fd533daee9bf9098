"""``McapLogger``: the master observer that writes one MCAP run log (the contract: ``contract``)."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

import orjson

from ..errors import Interrupted
from ..speedups import speedups
from .contract import CONTRACT_VERSION, PROFILE, SCHEMAS
from .rows import BATCH_STEPS, CHUNK_DURATION_NS, NUMPY_OPTION, JsonRows, dumps, format_frames, quoted_json
from .slack import SlackQueue
from .target import partial_path, partials_of
from .writer import McapWriter

TICK_NS = 50_000  # what a slice of the queue for the writer process may take (32 KiB: 20-30 us)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class McapLogger:
    """Observer writing one MCAP file per run.

    run_info: JSON-able facts for the metadata (scenario file and text, resolved scenario,
    versions, components); monitor: the TargetMonitor whose rows become /targets messages.
    """

    def __init__(
        self,
        path: str | Path,
        run_info: dict,
        monitor=None,
        plant_name: str | None = "plant",  # None: a system without an arm
        controller=None,
        background: bool | str = False,
        metrics=None,
        viz_rate_hz: float | None = None,
        foxglove: bool = True,
        live=None,
        plants: list[str] | None = None,
        io: list | None = None,
        sign=None,
        batch_steps: int = BATCH_STEPS,
    ) -> None:
        self.path = Path(path)
        # steps whose per-step messages and frames go to the chunk together (a paced run: fewer,
        # so that no step takes a batch's cost at once)
        self.batch_steps = batch_steps
        self._paced = False  # (defer)
        self._warmed = False  # (a paced run's first batch: its step 0's)
        self.sign = sign  # an Ed25519 private key: the log ends with its signature (log/signing.py)
        self.writing = partial_path(self.path)  # where the log is until finished
        self.metrics = metrics  # () -> dict: the run's measured metrics, written in the final metadata
        self.run_info = run_info
        self.monitor = monitor
        self.controller = controller  # the component whose I/O goes to /controller/io
        self.plant_name = plant_name  # the arm: what Foxglove shows
        # a system: the plants logging /<name>/joint_state, the components logging /<name>/io
        self.plants = [plant_name] if plants is None else list(plants)
        self.io = ([controller] if controller is not None else []) if io is None else list(io)
        # chunks compressed and written on a worker thread (True), or by a child process
        # ("process": real-time runs, whose process no other thread of ours may hold the GIL in),
        # or the messages made too by a child forked at the start ("fork": a paced run, log/child.py;
        # "process" where forking is not safe)
        self.background = background
        self.topics = {f"/{p}/joint_state": "/plant/joint_state" for p in self.plants}
        self.topics |= {f"/{c.name}/io": "/controller/io" for c in self.io}
        self.topics |= {t: t for t in SCHEMAS if t not in ("/plant/joint_state", "/controller/io")}
        self.counts = dict.fromkeys(self.topics, 0)  # topic -> its schema's topic in SCHEMAS
        self.viz_rate_hz = viz_rate_hz  # /tf and /joint_states for Foxglove (testbench/viz/topics.py)
        self.foxglove = foxglove  # False: the contract's topics only
        if foxglove:  # (loaded now, not in the run's first step: the SDK takes a few ms to import)
            from ..viz.topics import message_types

            message_types()
        self.live = live  # a testbench.viz.live.LiveServer: every record goes there too
        # (typed loosely: the topics are NoTopics or FoxgloveTopics, the writer a McapWriter, its
        # writer process or the live server's tee, the network the CAN transport)
        self._viz: Any = None
        self._writer: Any = None
        self._network: Any = None
        self._file: BinaryIO | None = None
        self.write_error: str | None = None  # why the log could not be written (a full disk), if so
        self._master = None
        self._slack: SlackQueue | None = None  # a paced run's batches, written in its slack (defer)
        self._forked: Any = None  # the ForkedLog the messages go to ("fork"), once started

    # -- lifecycle -------------------------------------------------------------------------
    def _failed(self, e: OSError) -> None:
        """The file cannot take more (ENOSPC, EIO, a quota): stop writing, keep what is on disk
        (readable with verify --partial) and end the run as failed, saying why, in one line."""
        self.write_error = (
            f"log {self.path}: write failed: {e.strerror or e}; what was written is in "
            f"{self.writing} (testbench verify --partial {self.path})"
        )
        f, self._file = self._file, None
        if f is not None:
            try:
                f.close()
            except OSError:
                pass  # the buffered rest cannot be written either
        if self._forked is not None:  # (the child ends with what it was given)
            self._forked.abandon()
        if self._master is not None:
            self._master.request_stop(self.write_error)

    def start(self, master) -> None:
        from ..errors import RunFailed

        self._master = master
        try:
            self._start(master)
        except OSError as e:
            self._failed(e)
            raise RunFailed(self.write_error) from None
        except BaseException:
            f, self._file = self._file, None  # half started: the events that follow are not written
            if f is not None:
                f.close()
            raise

    def _start(self, master) -> None:
        from ..version import __version__

        self.path.parent.mkdir(parents=True, exist_ok=True)
        # written beside its target until finished, then renamed into place (log/target.py)
        self.writing = partial_path(self.path)
        self._file = file = open(self.writing, "wb")
        # our own writer (testbench/log/writer.py): zstd chunks, chunk, data-section and summary CRCs
        w: Any  # a McapWriter, or its process
        from .child import can_fork_log

        fork = self.background == "fork" and self.live is None and can_fork_log()
        if self.background == "fork" and not fork and self._paced:  # (as where it was not asked for)
            self._batches_in_slack = True
        if self.background in ("process", "fork") and self.sign is not None:
            raise ValueError("a log written by a writer process is not signed (testbench run --sign signs)")
        if self.background in ("process", "fork") and not fork:
            from .worker import McapWriterProcess

            self._writer = w = McapWriterProcess(file, chunk_duration_ns=CHUNK_DURATION_NS)
        else:
            self._writer = w = McapWriter(
                file, background=bool(self.background) and not fork, chunk_duration_ns=CHUNK_DURATION_NS
            )
            if self.sign is not None:
                w.keep_digest()
        self._base_writer: Any = w
        if self.live is not None:
            w = self._writer = self.live.tee(w)
        w.start(profile=PROFILE, library=f"testbench {__version__}")
        self._channels = {}
        schema_ids = {}
        for topic, template in self.topics.items():
            if template not in schema_ids:
                name, schema = SCHEMAS[template]
                schema_ids[template] = w.register_schema(
                    name=name, encoding="jsonschema", data=json.dumps(schema).encode()
                )
            self._channels[topic] = w.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_ids[template]
            )
        self._targets_written = 0
        self._h_ns = master.h_ns
        self._t0_ns = master.t0_ns
        self._network = master.transport if hasattr(master.transport, "take_frames") else None
        self._frames_channel = self._channels["/can/frames"]
        self._quoted: dict = {}  # format_frames' cache (quoted names in C, templates in Python)
        # the per-step messages, and what they hold since the last batch: [(t ns, JSON)]; per
        # topic (component | None, channel, topic, message dict, batch); component None: every step
        self._per_step: list[tuple[Any, ...]] = []
        for p in self.plants:
            comp = master.by_name[p]
            # (an FMU arm: its q and v outputs, and its tau_applied output, else its tau input)
            tau = comp.view("tau_applied" if any(o.name == "tau_applied" for o in comp.outputs) else "tau")
            msg = {"t": 0.0, "q": comp.view("q"), "v": comp.view("v"), "tau": tau}
            topic = f"/{p}/joint_state"
            # (every, phase) of a component that does not step every master step, else None
            rate = (comp.every, comp.phase) if (comp.every, comp.phase) != (1, 0) else None
            self._per_step.append((rate, self._channels[topic], topic, msg, []))
        self._io_steps: list[tuple[Any, ...]] = []
        for c in self.io:
            topic = f"/{c.name}/io"
            rate = (c.every, c.phase) if (c.every, c.phase) != (1, 0) else None
            self._io_steps.append(
                (rate, self._channels[topic], topic, {"t": 0.0, "u": c.input_buffer, "y": c.output_buffer}, [])
            )
        # with the C hot path, the same messages batched as rows (JsonRows); else one dump a message
        self._rows = JsonRows(w, master.h_ns, master.t0_ns, self.batch_steps) if speedups is not None else None
        if self._rows is not None:
            for rate, channel, topic, msg, _ in self._per_step:
                self._rows.add(msg, "end", rate, True, channel, self._counter(topic))
            for rate, channel, topic, msg, _ in self._io_steps:
                self._rows.add(msg, "start", rate, False, channel, self._counter(topic))
        self._last_t = master.t0_ns
        self._since_batch = 0
        self._tapped = False  # (use_tap: a run of stretches)
        from ..viz.topics import FoxgloveTopics, NoTopics

        self._viz = (
            NoTopics()
            if not self.foxglove
            else FoxgloveTopics(
                w,
                master.by_name[self.plant_name],
                self.io,
                self._network,
                self.viz_rate_hz,
                str(self.run_info.get("scenario_file", "")),
                h_ns=master.h_ns,
                t0_ns=master.t0_ns,
                rows=self._rows,
            )
        )
        if self._paced and self.live is None:  # (a viewer watching live sees each topic in its step)
            self._viz.defer(events=self._batches_in_slack and not fork)
        if self._paced and self.live is None and self._batches_in_slack and not fork:
            write: dict = {"frames": self._frames_now}
            if self._rows is not None:
                write["rows"] = self._rows.write
            self._slack = SlackQueue(write)
        # (--live --wait: the viewer subscribes to the channels just advertised, every one of them,
        # the Foxglove topics' too, so that it sees each topic's first message)
        if self.live is not None:
            self.live.wait_for_viewer()
        # the run's wall-clock start: exports put frames on the wall time line from it (fixed width:
        # 19 digits, so that two runs of one scenario differ in these bytes only)
        self.run_info = {**self.run_info, "wall_start_ns": str(time.time_ns())}
        w.add_metadata("testbench.start", self._metadata())
        if fork:
            self._fork()

    fork_error: str | None = None  # why the log's child could not be forked (the log is written here)

    def _fork(self) -> None:
        """The messages made by a child from now on (log/child.py): forked once the rows'
        templates are made, this process's writers the ForkedLog.  Where the fork fails (EAGAIN,
        ENOMEM), the log is written by this process, as an offline run's."""
        from .child import ForkedLog

        if self._rows is not None:
            self._rows.lay_out()
        jobs: dict[str, Callable[[Any, bytes], None]] = {
            "rows": self._rows_job,
            "frames": self._frames_job,
            "event": self._event_job,
        }
        try:
            self._forked = log = ForkedLog(self._writer, self._file, jobs, self._child_counts)
        except OSError as e:
            self.fork_error = f"the log's child could not be forked ({e.strerror or e}): written in the loop's process"
            return
        self._writer = log
        if self._rows is not None:
            self._rows.writer = log
        self._viz.writer = log

    # -- what the child does (log/child.py) ----------------------------------------------------
    def _rows_job(self, meta, raw: bytes) -> None:
        import numpy as np

        assert self._rows is not None  # (rows are handed down with the C hot path only)
        self._rows.write(np.frombuffer(raw, dtype=np.float64).reshape(-1, self._rows.width))

    def _frames_job(self, names, raw: bytes) -> None:
        from .child import unpack_frames

        self._frames_now(unpack_frames(raw, names))

    def _event_job(self, event, raw: bytes) -> None:
        t_ns, data, kind, detail = event
        self._writer.add_message(self._channels["/events"], t_ns, data, t_ns)
        self._viz.event(t_ns, kind, detail)  # (the child's viewer topics are not deferred: /log now)

    def _child_counts(self) -> dict:
        return {"logger": dict(self.counts), "viz": dict(self._viz.counts)}

    def _add_child_counts(self) -> None:
        """What the child's messages counted, in this process's counts (the final metadata's)."""
        assert self._forked is not None
        counted = self._forked.counts()
        for k, n in counted["logger"].items():
            self.counts[k] = self.counts.get(k, 0) + n
        for k, n in counted["viz"].items():
            if n:
                self._viz.counts[k] = self._viz.counts.get(k, 0) + n

    def _counter(self, topic: str):
        def count(n: int) -> None:
            self.counts[topic] += n

        return count

    def _metadata(self, **extra) -> dict[str, str]:
        meta = {"contract_version": CONTRACT_VERSION}
        for k, v in self.run_info.items():
            meta[k] = v if isinstance(v, str) else dumps(v).decode()
        for k, v in extra.items():
            meta[k] = v if isinstance(v, str) else dumps(v).decode()
        return meta

    def _write_frames(self) -> None:
        """The frames the network put on its buses since the last sample, in bus order."""
        frames = self._network.take_frames()
        if not frames:
            return
        if self._forked is not None:  # (their messages made by the child; packed in the slack)
            from .child import pack_frames

            def make(frames=frames) -> tuple[tuple, list]:
                data, names = pack_frames(frames)
                return ("job", "frames", names), [data]

            self._forked.later(make)
        elif self._slack is not None:  # (a paced run: their messages made in the slack)
            self._slack.add("frames", frames)
        else:
            self._frames_now(frames)

    def _frames_now(self, frames: list) -> None:
        """The /can/frames and /can/signals messages of frames the network took."""
        self._viz.frames(frames)
        self._writer.add_messages(self._frames_channel, format_frames(frames, self._quoted, quoted_json))
        self.counts["/can/frames"] += len(frames)

    def c_tap(self):
        """The per-step row in C for a run of stretches (testbench/loops.py), or None: the
        Python twins, or a live viewer (its give-up is checked each step)."""
        if self._rows is None or self.live is not None or self._file is None:
            return None
        return self._rows.c_tap(self._network)

    def use_tap(self, tap) -> None:
        """From now on sampled at next_step's steps and where the network has frames to check
        (the tap fires), the rows of the others written by the tap."""
        assert self._rows is not None  # (c_tap gave the tap)
        self._rows.use_tap(tap)
        self._tapped = True

    def next_step(self, k: int) -> int:
        """The first master step from k on whose sample writes (a run of stretches): the batch's
        last step, the viewer topics' next, a target row's (TargetMonitor.next_step)."""
        assert self._rows is not None  # (asked of a tapped logger only)
        due = min(k + self.batch_steps - self._rows.rows - 1, self._viz.next_step(k))
        if self.monitor is not None:
            due = min(due, self.monitor.next_step(k) if hasattr(self.monitor, "next_step") else k)
        return max(k, due)

    def sample(self, t_ns: int) -> None:
        if self._file is None:
            return
        if self.live is not None and self.live.gave_up is not None:  # stopped while waiting for a viewer
            raise Interrupted(self.live.gave_up)
        try:
            self._sample(t_ns)
        except OSError as e:
            self._failed(e)

    def _sample(self, t_ns: int) -> None:
        net = self._network
        if net is not None and net.frames_unchecked:
            self._write_frames()  # frames from outside the nodes: their IDs are checked in their step
        self._last_t = t_ns
        if self._tapped:  # (the row written by the tap: this step's and those before since the last)
            assert self._rows is not None
            self._since_batch = self._rows.rows - 1
        elif self._rows is not None:
            self._rows.sample(t_ns)  # (the joint states, the I/O and Foxglove's named signals)
        else:
            self._dump_per_step(t_ns)
        self._viz.sample(t_ns, t_ns - self._h_ns if t_ns > self._t0_ns else None)
        self._since_batch += 1
        # (a paced run's first step's messages are a batch of their own: its step 0 is its warm-up,
        # off the clock, and a batch's first writing, the decoders' and templates' first use,
        # took 10 ms, a stall at step 4 or 49)
        if self._since_batch >= self.batch_steps or (self._paced and not self._warmed):
            self._warmed = True
            self._write_batches()
        if self.monitor is not None and len(self.monitor.rows) > self._targets_written:
            self._write_targets()
        self._writer.tick(behind_only=self._paced)  # (paced: in the slack, idle, unless it falls behind)
        if self._wake is not None:
            self._wake()

    def _dump_per_step(self, t_ns: int) -> None:
        """The per-step messages, one orjson dump each (JsonRows's twin)."""
        # (one dict a topic, its "t" updated: orjson reads the buffers as they are now); a
        # component with a rate logs after the master steps it took (Master.stepped, inline)
        k = (t_ns - self._t0_ns) // self._h_ns - 1  # the master step that just ended
        for rate, _, _, js, batch in self._per_step:
            if rate is None or k < 0 or (k - rate[1]) % rate[0] == 0:
                # (a component stepping every `every` steps holds the state of its own step's end)
                t_held = t_ns + (rate[0] - 1) * self._h_ns if rate is not None and k >= 0 else t_ns
                js["t"] = t_held * 1e-9
                batch.append((t_held, orjson.dumps(js, option=NUMPY_OPTION)))
        if k >= 0:
            # the step that just ended started at t - h: its inputs are still in the input buffer
            t_step = t_ns - self._h_ns
            for rate, _, _, io, batch in self._io_steps:
                if rate is None or (k - rate[1]) % rate[0] == 0:
                    io["t"] = t_step * 1e-9
                    batch.append((t_step, orjson.dumps(io, option=NUMPY_OPTION)))

    def _write_targets(self) -> None:
        for row in self.monitor.rows[self._targets_written :]:
            msg = {
                "t": row.t_ns * 1e-9,
                "index": row.index,
                "q_target": row.q_target,
                "v_target": row.v_target,
                "q": row.q,
                "v": row.v,
            }
            self._writer.add_message(self._channels["/targets"], row.t_ns, dumps(msg), row.t_ns)
            self.counts["/targets"] += 1
        self._targets_written = len(self.monitor.rows)

    def _write_batches(self) -> None:
        """The per-step messages held since the last batch (frames, joint states, controller I/O)."""
        if self._forked is not None:  # (the batch's commands made in the slack, in their order)
            with self._forked.holding():
                self._batches()
        else:
            self._batches()

    def _batches(self) -> None:
        if self._network is not None:
            self._write_frames()
        if self._rows is not None:  # (the joint states, the I/O and Foxglove's named signals)
            if self._forked is not None:  # (copied now: the next step writes the block's first row)
                rows = self._rows.take(copy=False)
                if rows is not None:
                    raw = rows.tobytes()
                    self._forked.later(lambda: (("job", "rows", None), [raw]))
            elif self._slack is not None:
                rows = self._rows.take()
                if rows is not None:
                    self._slack.add("rows", rows)
            else:
                self._rows.flush()
        w = self._writer
        self._since_batch = 0
        for _, channel, topic, _, batch in self._per_step + self._io_steps:
            if batch:
                w.add_messages(channel, batch)
                self.counts[topic] += len(batch)
                batch.clear()
        self._viz.flush(self._last_t)

    def defer(self, wake=None, batches_in_slack: bool = True) -> None:
        """A paced run: the viewer's topics are drawn, the batches' messages made (log/slack.py)
        and the log's queue handed to the writer process, in the loop's slack (``idle``) instead
        of in the steps; the first step's messages are written in it, the warm-up.  wake(): what
        the logger calls when it queued such work (the loop's slack then has some:
        PaceToWallClock.wake); batches_in_slack False: each batch written in its last step (the
        viewer's topics still in the slack)."""
        self._paced = True
        self._wake = wake
        self._batches_in_slack = batches_in_slack

    _batches_in_slack = False

    _wake = None

    def idle(self, until_ns: int, clock) -> bool:
        """The paced loop's time before its next deadline (until_ns, of clock's): the viewer's
        deferred topics that fit, the batches' rows and frames that fit, then a slice of the
        queue if it fits too (TICK_NS); whether it did some and more is left (where none
        fitted, the next slack to try is the one after the logger's next batch or event: its
        wake; a run of stretches hands the loop's steps to Python for its slack no more often)."""
        if self._file is None or self._viz is None:
            return False
        try:
            did = self._forked is not None and self._forked.make_later(until_ns, clock)
            did = self._viz.idle(until_ns, clock) > 0 or did
            if self._slack is not None:
                did = self._slack.idle(until_ns, clock) > 0 or did
            if clock() + TICK_NS <= until_ns and getattr(self._writer, "pending", False):
                self._writer.tick()
                did = True
        except OSError as e:
            self._failed(e)
            return False
        pending = self._viz.pending or (self._slack is not None and self._slack.pending)
        return did and (pending or bool(getattr(self._writer, "pending", False)))

    def event(self, t_ns: int, kind: str, detail: dict) -> None:
        if self._file is None:
            return
        msg = {"t": t_ns * 1e-9, "kind": kind, "detail": detail}
        try:  # orjson writes NaN and infinity as null, as dumps() does, at a tenth of its cost
            data = orjson.dumps(msg)
        except TypeError:  # what orjson does not take (e.g. a non-string key): as the metadata
            data = dumps(msg)
        try:
            if self._forked is not None and self._forked.job_or_none("event", (t_ns, data, kind, detail)):
                pass  # (/events' message written and /log's made by the child, in one command)
            else:
                self._writer.add_message(self._channels["/events"], t_ns, data, t_ns)
                if self._viz is not None:
                    self._viz.event(t_ns, kind, detail)
        except OSError as e:
            self._failed(e)
            return
        self.counts["/events"] += 1
        if self._wake is not None:
            self._wake()

    def finish(self, status) -> None:
        if self._file is None:
            return
        try:
            self._finish(status)
        except OSError as e:
            self._failed(e)

    def _finish(self, status) -> None:
        self._viz.drain()  # (a paced run's topics and batches the slack left)
        if self._slack is not None:
            self._slack.drain()
            self._slack = None  # (the last batch is written at once)
        if self._tapped:  # (the steps after the last sample are in the rows: the run's end is theirs)
            self._last_t = status.t_end_ns
        self._write_batches()
        w = self._writer
        w.flush()  # every message is in the file before the record that says the log is complete
        if self._forked is not None:
            self._add_child_counts()
        w.add_metadata(
            "testbench",
            self._metadata(
                status=status.status,
                reason=status.reason,
                steps=str(status.steps),
                t_end=repr(status.t_end_ns * 1e-9),
                wall_time_s=f"{status.wall_s:015.6f}",  # fixed width: a rerun differs in these bytes only
                message_counts={**self.counts, **self._viz.counts},
                **({"metrics": self.metrics()} if self.metrics is not None else {}),
                complete="true",  # last: everything above was written
            ),
        )
        if self.sign is not None:
            from .signing import signer

            base = self._base_writer
            base.flush()
            w.finish(signer(self.sign, base.data_digest()))
        else:
            w.finish()
        if self._file is not None:
            self._file.close()
        self._file = None
        os.replace(self.writing, self.path)
        for left in partials_of(self.path):  # what killed runs left: superseded (a live writer's is kept)
            pid = int(left.name[len(self.path.name) + 1 : -len(".partial")])
            if not _alive(pid):
                try:
                    left.unlink()
                except OSError:
                    pass
