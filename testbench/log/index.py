"""Fast reading of selected topics of an indexed MCAP file, its CRCs checked.

The data-section CRC (every byte before the summary) and the summary CRC are checked where the
writer recorded them, and each chunk is decompressed once with its own CRC compared; only the
messages of the wanted topics are then cut out of it, at the offsets its message-index records
give, without parsing the other records (a chunk with none of them is skipped where the data
section's CRC covered its bytes).  A file without a summary (cut off) raises ``Unindexed``;
callers fall back to a record-by-record read.
"""

from __future__ import annotations

import json
import struct
import zlib
from operator import itemgetter
from pathlib import Path

import numpy as np
import orjson

_MESSAGE_HEADER = 1 + 8 + 2 + 4 + 8 + 8  # opcode, record length, channel id, sequence, log time, publish time


def message_json(data: bytes):
    """A log message's JSON: orjson (several times faster: a log holds hundreds of thousands), or
    json where orjson refuses what json reads (a NaN literal), so that both read the same logs."""
    try:
        return orjson.loads(data)
    except orjson.JSONDecodeError:
        return json.loads(data)


class Unindexed(Exception):
    """The file has no summary section (its writer did not finish)."""


class CorruptChunk(Exception):
    """A chunk does not decompress or its CRC does not match."""


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise CorruptChunk(f"unknown chunk compression {compression!r}")


_FOOTER = 1 + 8 + 8 + 8 + 4  # opcode, length, summary start, summary offset start, summary CRC
_MAGIC = 8
_DATA_END = 1 + 8 + 4  # opcode, length, data section CRC


def _crc(f, start: int, end: int) -> int:
    f.seek(start)
    crc, left = 0, end - start
    while left > 0:
        block = f.read(min(left, 1 << 20))
        if not block:
            break
        crc = zlib.crc32(block, crc)
        left -= len(block)
    return crc


MCAP_MAGIC = b"\x89MCAP0\r\n"


def require_mcap(path) -> None:
    """BadInput unless the file starts with the MCAP magic (a text file, an image ... is not a log)."""
    from ..errors import BadInput
    from .target import check_input

    check_input(path)  # (a FIFO would block the open below for ever)
    with open(path, "rb") as f:
        head = f.read(len(MCAP_MAGIC))
    if head != MCAP_MAGIC:
        raise BadInput(f"{path}: not an MCAP file (it does not start with the MCAP magic bytes)")


def check_file_crcs(f, size: int) -> bool:
    """The data-section and summary CRCs, where recorded (0 means not recorded); True when the
    data section's was recorded (and matched): every chunk's bytes are then checked."""
    if size < _MAGIC + _FOOTER + _MAGIC:
        raise Unindexed("too short for an MCAP file")
    f.seek(size - _MAGIC - _FOOTER)
    footer = f.read(_FOOTER)
    if footer[0] != 0x02:
        raise Unindexed("no footer")
    summary_start, _, summary_crc = struct.unpack_from("<QQI", footer, 9)
    data_end_at = (summary_start or size - _MAGIC - _FOOTER) - _DATA_END
    f.seek(data_end_at)
    record = f.read(_DATA_END)
    if record[0] != 0x0F:
        raise CorruptChunk("the data section does not end where the footer says")
    (data_crc,) = struct.unpack_from("<I", record, 9)
    if data_crc and _crc(f, 0, data_end_at) != data_crc:
        raise CorruptChunk("data section CRC mismatch")
    if summary_start and summary_crc and _crc(f, summary_start, size - _MAGIC - 4) != summary_crc:
        raise CorruptChunk("summary CRC mismatch")
    return bool(data_crc)


def zeroed_crcs(path) -> list[str]:
    """What of the file's CRCs is recorded as 0 ("not recorded", which the MCAP specification
    allows and the bench's writer never writes): "the data section", "the summary", "chunk at byte
    N"; [] when every one is recorded, or when the file has no footer or summary to say."""
    size = Path(path).stat().st_size
    out = []
    with open(path, "rb") as f:
        if size < _MAGIC + _FOOTER + _MAGIC:
            return []
        f.seek(size - _MAGIC - _FOOTER)
        footer = f.read(_FOOTER)
        if footer[0] != 0x02:
            return []
        summary_start, _, summary_crc = struct.unpack_from("<QQI", footer, 9)
        if not summary_start:
            return []
        f.seek(summary_start - _DATA_END)
        record = f.read(_DATA_END)
        if record[:1] == b"\x0f" and not struct.unpack_from("<I", record, 9)[0]:
            out.append("the data section")
        if not summary_crc:
            out.append("the summary")
        f.seek(summary_start)
        summary = f.read(size - _MAGIC - _FOOTER - summary_start)
    pos = 0
    while pos + 9 <= len(summary):
        opcode, length = summary[pos], struct.unpack_from("<Q", summary, pos + 1)[0]
        if opcode == 0x08 and pos + 9 + 32 <= len(summary):  # a Chunk Index: its chunk's CRC
            chunk_at = struct.unpack_from("<Q", summary, pos + 9 + 16)[0]
            with open(path, "rb") as f:
                f.seek(chunk_at + 9 + 24)  # (opcode, length; start, end, uncompressed size)
                crc = f.read(4)
            if len(crc) == 4 and not struct.unpack("<I", crc)[0]:
                out.append(f"chunk at byte {chunk_at}")
        pos += 9 + length
    return out


def _cut_messages(data: bytes, entries: np.ndarray, chunk_at: int) -> list[tuple[int, bytes]]:
    """(log time, message data) of the Message records at a message index's offsets into a
    chunk's records, every record length read at once (a long log's chunk holds thousands)."""
    if not len(entries):
        return []
    offsets = entries[:, 1].astype(np.int64)
    if offsets.min() < 0 or offsets.max() + _MESSAGE_HEADER > len(data):
        raise CorruptChunk(f"chunk at byte {chunk_at}: a message index points outside its records")
    raw = np.frombuffer(data, dtype=np.uint8)
    lengths = raw[(offsets + 1)[:, None] + np.arange(8)].view("<u8").ravel().astype(np.int64)
    ends = offsets + 9 + np.minimum(lengths, len(data))  # (a damaged length: no overflow)
    if (lengths < _MESSAGE_HEADER - 9).any() or ends.max() > len(data):
        raise CorruptChunk(f"chunk at byte {chunk_at}: a message record runs past its chunk")
    starts = (offsets + _MESSAGE_HEADER).tolist()
    return list(
        zip(entries[:, 0].tolist(), [data[a:b] for a, b in zip(starts, ends.tolist(), strict=True)], strict=True)
    )


def read_topics(
    path: str | Path, topics: list[str], more=None
) -> tuple[dict[str, dict[str, str]], dict[str, list[tuple[int, bytes]]]]:
    """Metadata records by name, and (log_time ns, message data) per wanted topic in log-time order.
    more: metadata records by name -> further topics wanted (those a log's metadata names)."""
    from mcap.data_stream import ReadDataStream
    from mcap.reader import make_reader
    from mcap.records import Chunk

    with open(path, "rb") as f:
        data_checked = check_file_crcs(f, Path(path).stat().st_size)
        f.seek(0)
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None or (not summary.chunk_indexes and summary.statistics and summary.statistics.message_count):
            raise Unindexed("no summary section")
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        if more is not None:
            topics = list(topics) + [t for t in more(metadata) if t not in topics]
        wanted = {cid: ch.topic for cid, ch in summary.channels.items() if ch.topic in topics}
        out: dict[str, list[tuple[int, bytes]]] = {t: [] for t in topics}
        for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            if data_checked and not any(cid in ci.message_index_offsets for cid in wanted):
                continue  # (nothing wanted in it, and its bytes are under the data section's CRC)
            f.seek(ci.chunk_start_offset + 1 + 8)
            chunk = Chunk.read(ReadDataStream(f))
            try:
                data = _decompress(chunk.compression, chunk.data, chunk.uncompressed_size)
            except CorruptChunk:
                raise
            except Exception as e:  # noqa: BLE001 (zstd and lz4 raise their own kinds for damaged bytes)
                raise CorruptChunk(f"chunk at byte {ci.chunk_start_offset} does not decompress: {e}") from None
            if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
                raise CorruptChunk(f"chunk at byte {ci.chunk_start_offset}: CRC mismatch")
            for cid, topic in wanted.items():
                index_at = ci.message_index_offsets.get(cid)
                if index_at is None:
                    continue
                f.seek(index_at + 1)
                (length,) = struct.unpack("<Q", f.read(8))
                raw = f.read(length)
                entries = np.frombuffer(raw, dtype="<u8", offset=2 + 4).reshape(-1, 2)  # (log time, offset)
                out[topic].extend(_cut_messages(data, entries, ci.chunk_start_offset))
    for topic in out:
        out[topic].sort(key=itemgetter(0))  # (stable; in order already unless chunks overlap)
    return metadata, out


def read_metadata_record(record: bytes) -> dict[str, str]:
    """The key-value map of one MCAP Metadata record, as written (opcode, length, name, map);
    ValueError when it is not one."""
    if len(record) < 9 or record[0] != 0x0C:
        raise ValueError("not a metadata record")
    body = memoryview(record)[9:]
    pos = 0

    def string() -> str:
        nonlocal pos
        if pos + 4 > len(body):
            raise ValueError("cut short")
        n = struct.unpack_from("<I", body, pos)[0]
        pos += 4
        if pos + n > len(body):
            raise ValueError("cut short")
        text = bytes(body[pos : pos + n]).decode()
        pos += n
        return text

    string()  # its name
    size = struct.unpack_from("<I", body, pos)[0] if pos + 4 <= len(body) else -1
    if size < 0:
        raise ValueError("cut short")
    pos += 4
    end = pos + size
    out = {}
    while pos < end:
        k = string()
        out[k] = string()
    return out
