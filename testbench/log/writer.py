"""A lean MCAP writer for the run log's hot path, written from the MCAP specification.

The records the run log needs, with the file laid out as the specification's indexed form:
magic, Header, Schemas and Channels, Metadata and Chunks (each chunk followed by its Message
Index records) in the data section, Data End with the data-section CRC, then the summary
(Schemas, Channels, Statistics, Chunk Indexes, Metadata Indexes), Summary Offsets, Footer with the
summary CRC, magic.  Chunks are zstd-compressed, with their CRCs.  All times are integer
nanoseconds.  Lifecycle: ``start``, ``register_schema``/``register_channel``, ``add_message``,
``add_metadata``, ``flush``, ``finish``.

Why not the mcap library's writer: its add_message costs about 10 us a message here (Python-level
record building per call); this one packs one header with struct and appends to the chunk buffer,
about 1 us.  The mcap library still reads everything this writes (the tests do).
"""

from __future__ import annotations

import queue
import struct
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, BinaryIO

from ..speedups import speedups

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_METADATA = 0x07, 0x08, 0x0B, 0x0C
OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 0x0D, 0x0E, 0x0F

_MESSAGE = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time
_ENTRY = struct.Struct("<QQ")  # a message index entry: log time, offset in the chunk


def _string(s: str) -> bytes:
    b = s.encode()
    return struct.pack("<I", len(b)) + b


def _string_map(m: dict[str, str]) -> bytes:
    body = b"".join(_string(k) + _string(v) for k, v in sorted(m.items()))
    return struct.pack("<I", len(body)) + body


def _record(opcode: int, content: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(content)) + content


@dataclass
class Signer:
    """What a signed finish() needs (log/signing.py makes one): the signature record's name and
    fields, the field that holds the signature, its length in characters, and sign(digest) -> it."""

    name: str
    fields: dict[str, str]
    field: str
    length: int
    sign: Callable[[bytes], str]


class McapWriter:
    """Writes one MCAP file to a binary stream; call finish() to close the file properly."""

    def __init__(
        self,
        stream: BinaryIO,
        chunk_size: int = 1 << 20,
        compression_level: int = 1,
        background: bool = False,
        chunk_duration_ns: int = 1_000_000_000,
    ) -> None:
        """chunk_size (bytes, uncompressed) and chunk_duration_ns (log time): a chunk is finished
        when it reaches either, and handed to the stream with a flush, so that a writer killed
        outright (SIGKILL, power) loses at most that much.
        background: compress and write finished chunks on a worker thread (zstd releases the
        GIL), so that a real-time loop never waits the few ms a 1 MB chunk takes; records keep
        their order, and flush()/finish() wait for the worker."""
        import zstandard

        self._out = stream
        # finished chunks for the worker: (bytes, message index, start ns, end ns), None to stop
        self._jobs: queue.Queue[tuple[bytes, dict[int, bytearray], int, int] | None] | None = None
        self._worker_error: OSError | None = None
        if background:
            import threading

            from ..hil.pacing import GIL_SPANS

            self._gil_spans = GIL_SPANS  # what this thread holds the GIL for, for a real-time loop's accounting
            self._jobs = queue.Queue()
            self._worker = threading.Thread(target=self._work, name="mcap-writer", daemon=True)
            self._worker.start()
        self._chunk_size = chunk_size
        self._chunk_ns = chunk_duration_ns
        self._compressor = zstandard.ZstdCompressor(level=compression_level)
        self._crc = 0  # of the data section so far
        self._sha: Any = None  # (a hashlib sha256) of every byte so far, for a signed log (keep_digest)
        self._pos = 0
        self._schemas: list[bytes] = []
        self._channels: list[bytes] = []
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._channel_counts: dict[int, int] = {}
        self._counts = {"messages": 0, "metadata": 0, "chunks": 0}
        self._start_time: int | None = None
        self._end_time = 0
        self._reset_chunk()

    # -- low level -------------------------------------------------------------------------
    def _write(self, data: bytes) -> None:
        self._out.write(data)
        self._crc = zlib.crc32(data, self._crc)
        self._pos += len(data)
        if self._sha is not None:
            self._sha.update(data)

    def keep_digest(self) -> None:
        """Keep a SHA-256 of every byte written (before start: a signed log's, finish(signer))."""
        import hashlib

        self._sha = hashlib.sha256()

    def data_digest(self) -> bytes:
        """The SHA-256 of every byte written so far (keep_digest; after flush())."""
        if self._sha is None:
            raise RuntimeError("data_digest() of a writer without keep_digest()")
        return self._sha.copy().digest()

    def _patch(self, at: int, data: bytes) -> None:
        """Overwrite bytes already written (a signed finish's two placeholders)."""
        self._out.seek(at)
        self._out.write(data)
        self._out.seek(self._pos)

    def _reset_chunk(self) -> None:
        self._buf = bytearray()
        # channel id -> its message index entries as written: (log_time, offset) as <QQ, packed
        self._index: dict[int, bytearray] = {}
        self._chunk_start: int | None = None
        self._chunk_end = 0

    # -- lifecycle -------------------------------------------------------------------------
    def start(self, profile: str = "", library: str = "") -> None:
        self._write(MAGIC)
        self._write(_record(OP_HEADER, _string(profile) + _string(library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self._schemas) + 1
        rec = _record(
            OP_SCHEMA, struct.pack("<H", sid) + _string(name) + _string(encoding) + struct.pack("<I", len(data)) + data
        )
        self._schemas.append(rec)
        self._write(rec)
        return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict | None = None) -> int:
        cid = len(self._channels)
        rec = _record(
            OP_CHANNEL,
            struct.pack("<HH", cid, schema_id)
            + _string(topic)
            + _string(message_encoding)
            + _string_map(metadata or {}),
        )
        self._channels.append(rec)
        self._channel_counts[cid] = 0
        self._write(rec)
        return cid

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        """Append a message (times in ns) to the chunk in progress."""
        buf = self._buf
        offset = len(buf)
        buf += _MESSAGE.pack(OP_MESSAGE, 22 + len(data), channel_id, sequence, log_time, publish_time)
        buf += data
        idx = self._index.get(channel_id)
        if idx is None:
            idx = self._index[channel_id] = bytearray()
        idx += _ENTRY.pack(log_time, offset)
        self._channel_counts[channel_id] += 1
        self._cover(log_time, log_time)
        if len(buf) >= self._chunk_size or self._chunk_end - (self._chunk_start or 0) >= self._chunk_ns:
            self._finish_chunk()

    def _cover(self, lo: int, hi: int) -> None:
        """Widen the chunk in progress's time range to [lo, hi] ns."""
        if self._chunk_start is None or lo < self._chunk_start:
            self._chunk_start = lo
        if hi > self._chunk_end:
            self._chunk_end = hi

    def add_messages(self, channel_id: int, messages: list[tuple[int, bytes]]) -> None:
        """Append several messages of one channel, each (log_time ns = publish_time, data): the
        bookkeeping of add_message done once per batch."""
        idx = self._index.get(channel_id)
        if idx is None:
            idx = self._index[channel_id] = bytearray()
        if speedups is not None:  # the same records, packed in C
            start, n, pack_c = 0, len(messages), speedups.pack_messages
            while start < n:
                start, lo, hi = pack_c(self._buf, idx, channel_id, messages, start, self._chunk_size)
                if lo is not None:
                    self._cover(lo, hi)
                if len(self._buf) >= self._chunk_size:
                    self._finish_chunk()
                    idx = self._index[channel_id] = bytearray()
            self._channel_counts[channel_id] += n
            self._finish_if_long()
            return
        pack, head, entry = _MESSAGE.pack, OP_MESSAGE, _ENTRY.pack
        for log_time, data in messages:
            buf = self._buf
            offset = len(buf)
            buf += pack(head, 22 + len(data), channel_id, 0, log_time, log_time)
            buf += data
            idx += entry(log_time, offset)
            self._cover(log_time, log_time)
            if len(buf) >= self._chunk_size:
                self._finish_chunk()
                idx = self._index[channel_id] = bytearray()
        self._channel_counts[channel_id] += len(messages)
        self._finish_if_long()

    def _finish_if_long(self) -> None:
        """A batch's chunk is finished once it spans chunk_duration_ns (checked after the batch, in
        both packers alike, so that the C and the Python writer cut chunks at the same places)."""
        if self._chunk_start is not None and self._chunk_end - self._chunk_start >= self._chunk_ns:
            self._finish_chunk()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._wait()  # after every chunk already finished (rare: the start and the end of a log)
        rec = _record(OP_METADATA, _string(name) + _string_map(data))
        self._metadata_indexes.append(
            _record(OP_METADATA_INDEX, struct.pack("<QQ", self._pos, len(rec)) + _string(name))
        )
        self._counts["metadata"] += 1
        self._write(rec)
        self._out.flush()  # the run's description is on disk before its first message

    def _work(self) -> None:
        jobs = self._jobs
        assert jobs is not None  # (the worker runs for a background writer only)
        while True:
            job = jobs.get()
            try:
                if job is None:
                    return
                if self._worker_error is None:
                    self._write_chunk(*job, spans=self._gil_spans)
            except OSError as e:  # a full disk: said by the next call of the writing thread
                self._worker_error = e
            finally:
                jobs.task_done()

    def _raise_worker_error(self) -> None:
        if self._worker_error is not None:
            raise self._worker_error

    def _wait(self) -> None:
        """Every chunk handed to the worker is in the stream."""
        if self._jobs is not None:
            self._jobs.join()
            self._raise_worker_error()

    def _finish_chunk(self) -> None:
        if not self._buf:
            return
        job = (bytes(self._buf), self._index, self._chunk_start or 0, self._chunk_end)
        self._reset_chunk()
        if self._jobs is not None:
            self._raise_worker_error()
            self._jobs.put(job)
        else:
            self._write_chunk(*job)

    def _write_chunk(self, raw: bytes, index: dict, start: int, end: int, spans=None) -> None:
        """spans: where to record (perf_counter_ns) the spans this call holds the GIL, piece by
        piece (zstd, zlib.crc32 of large buffers and the file writes release it); a background
        writer does, for the real-time loop it runs beside.  No large buffer is concatenated:
        the compressed data is written as it is, after its record's header."""
        clock = time.perf_counter_ns
        compressed = self._compressor.compress(raw)
        crc = zlib.crc32(raw)
        a = clock()
        head = struct.pack("<QQQI", start, end, len(raw), crc) + _string("zstd") + struct.pack("<Q", len(compressed))
        chunk_start = self._pos
        record_head = struct.pack("<BQ", OP_CHUNK, len(head) + len(compressed)) + head
        if spans is not None:
            spans.append((a, clock()))
        self._write(record_head)
        self._write(compressed)
        chunk_length = self._pos - chunk_start
        index_start = self._pos
        offsets = []
        for cid in sorted(index):
            a = clock()
            body = bytes(index[cid])  # (log_time, offset) pairs, <QQ each, as the record holds them
            offsets.append((cid, self._pos))
            rec = _record(OP_MESSAGE_INDEX, struct.pack("<HI", cid, len(body)) + body)
            if spans is not None:
                spans.append((a, clock()))
            self._write(rec)
        a = clock()
        offset_map = b"".join(struct.pack("<HQ", cid, off) for cid, off in offsets)
        self._chunk_indexes.append(
            _record(
                OP_CHUNK_INDEX,
                struct.pack("<QQQQ", start, end, chunk_start, chunk_length)
                + struct.pack("<I", len(offset_map))
                + offset_map
                + struct.pack("<Q", self._pos - index_start)
                + _string("zstd")
                + struct.pack("<QQ", len(compressed), len(raw)),
            )
        )
        self._counts["chunks"] += 1
        self._counts["messages"] += sum(len(e) // 16 for e in index.values())
        self._start_time = start if self._start_time is None else min(self._start_time, start)
        self._end_time = max(self._end_time, end)
        if spans is not None:
            spans.append((a, clock()))
        self._out.flush()  # to the OS: a writer killed now loses no finished chunk

    def tick(self, behind_only: bool = False) -> None:
        """A step of the loop went by (the writer process hands its queue down a slice a step)."""

    def flush(self) -> None:
        """Finish the chunk in progress and push everything to the stream."""
        self._finish_chunk()
        self._wait()
        self._out.flush()

    def finish(self, signer: Signer | None = None) -> None:
        """The Data End record, the summary and the footer.  signer: the data section ends with
        the signer's metadata record, whose ``signer.field`` holds the signature of the SHA-256 of
        the whole finished file read with that field's characters as "0"s and the Data End CRC as
        zero bytes (log/signing.py says why); both are written in place once it is known."""
        self._finish_chunk()
        if self._jobs is not None:
            self._wait()
            self._jobs.put(None)
            self._worker.join()
            self._jobs = None
        crc_before, placeholder = self._crc, None
        if signer is not None:
            if self._sha is None:
                raise RuntimeError("a signed finish() of a writer without keep_digest()")
            fields = {**signer.fields, signer.field: "0" * signer.length}
            record = _record(OP_METADATA, _string(signer.name) + _string_map(fields))
            value_at = record.index(_string(signer.field) + _string(fields[signer.field])) + 8 + len(signer.field)
            placeholder = (record, self._pos + value_at, value_at)
            self.add_metadata(signer.name, fields)  # (the same bytes as record)
        data_end_at = self._pos
        # every byte before the Data End record (a signed log's: patched below, over the signature)
        self._write(struct.pack("<BQI", OP_DATA_END, 4, 0 if placeholder else self._crc))
        summary_start = self._pos
        summary = bytearray()
        groups = []

        def group(opcode: int, records: list[bytes]) -> None:
            if records:
                groups.append((opcode, summary_start + len(summary), sum(len(r) for r in records)))
                for r in records:
                    summary.extend(r)

        counts = b"".join(struct.pack("<HQ", cid, n) for cid, n in sorted(self._channel_counts.items()))
        stats = _record(
            OP_STATISTICS,
            struct.pack(
                "<QHIIIIQQ",
                self._counts["messages"],
                len(self._schemas),
                len(self._channels),
                0,
                self._counts["metadata"],
                self._counts["chunks"],
                self._start_time or 0,
                self._end_time,
            )
            + struct.pack("<I", len(counts))
            + counts,
        )
        group(OP_SCHEMA, self._schemas)
        group(OP_CHANNEL, self._channels)
        group(OP_STATISTICS, [stats])
        group(OP_CHUNK_INDEX, self._chunk_indexes)
        group(OP_METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + len(summary)
        for opcode, start, length in groups:
            summary.extend(_record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", opcode, start, length)))
        footer_head = struct.pack("<BQQQ", OP_FOOTER, 8 + 8 + 4, summary_start, summary_offset_start)
        summary_crc = zlib.crc32(bytes(summary) + footer_head)
        self._write(bytes(summary) + footer_head + struct.pack("<I", summary_crc) + MAGIC)
        if placeholder is not None:
            assert signer is not None and self._sha is not None
            record, file_at, value_at = placeholder
            value = signer.sign(self._sha.digest()).encode()
            if len(value) != signer.length:
                raise RuntimeError(f"a signature of {len(value)} characters for a field of {signer.length}")
            self._patch(file_at, value)
            signed = record[:value_at] + value + record[value_at + len(value) :]
            self._patch(data_end_at + 9, struct.pack("<I", zlib.crc32(signed, crc_before)))
        self._out.flush()
