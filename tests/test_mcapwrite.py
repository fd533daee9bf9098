"""Our MCAP writer, read back by the mcap library's own readers with every CRC checked."""

from __future__ import annotations

import io
import json

from mcap.reader import make_reader
from mcap.records import Chunk, DataEnd, Footer, Message, MessageIndex
from mcap.stream_reader import StreamReader

from testbench.log.index import read_topics
from testbench.log.writer import McapWriter


def _write(chunk_size=2048):
    buf = io.BytesIO()
    w = McapWriter(buf, chunk_size=chunk_size)
    w.start("", "testbench test")
    sid = w.register_schema("Thing", "jsonschema", b'{"type":"object"}')
    a = w.register_channel("/a", "json", sid)
    b = w.register_channel("/b", "json", sid, {"unit": "rad"})
    w.add_metadata("first", {"k": "v"})
    for i in range(3000):
        w.add_message(a if i % 4 else b, 1_000_000 * i, json.dumps({"i": i}).encode(), 1_000_000 * i, sequence=i)
    w.flush()
    w.add_metadata("last", {"complete": "true"})
    w.finish()
    return buf.getvalue()


def test_the_seeking_reader_reads_messages_metadata_and_statistics():
    data = _write()
    reader = make_reader(io.BytesIO(data), validate_crcs=True)
    summary = reader.get_summary()
    assert (
        summary.statistics.message_count == 3000 and summary.statistics.chunk_count == len(summary.chunk_indexes) > 10
    )
    assert summary.statistics.channel_message_counts == {0: 2250, 1: 750}
    assert summary.statistics.message_start_time == 0 and summary.statistics.message_end_time == 2_999_000_000
    assert {c.topic: c.metadata for c in summary.channels.values()} == {"/a": {}, "/b": {"unit": "rad"}}
    assert [m.name for m in reader.iter_metadata()] == ["first", "last"]
    b = [(m.log_time, json.loads(m.data)["i"], m.sequence) for _, _, m in reader.iter_messages(topics=["/b"])]
    assert b == [(1_000_000 * i, i, i) for i in range(0, 3000, 4)]


def test_the_stream_reader_checks_every_crc_and_sees_the_layout():
    records = list(StreamReader(io.BytesIO(_write()), skip_magic=False, validate_crcs=True, emit_chunks=True).records)
    kinds = [type(r) for r in records]
    assert Chunk in kinds and MessageIndex in kinds and kinds[-1] is Footer
    data_end = next(r for r in records if isinstance(r, DataEnd))
    assert data_end.data_section_crc != 0
    # the final metadata record comes after the last chunk
    last_chunk = max(i for i, k in enumerate(kinds) if k is Chunk)
    last_meta = max(i for i, r in enumerate(records) if type(r).__name__ == "Metadata")
    assert last_meta > last_chunk


def test_the_index_reader_cuts_the_same_messages_out(tmp_path):
    path = tmp_path / "x.mcap"
    path.write_bytes(_write(chunk_size=4096))
    meta, out = read_topics(path, ["/a", "/b"])
    assert list(meta) == ["first", "last"]
    assert [json.loads(d)["i"] for _, d in out["/a"]] == [i for i in range(3000) if i % 4]
    messages = list(StreamReader(io.BytesIO(path.read_bytes()), skip_magic=False).records)
    assert sum(isinstance(r, Message) for r in messages) == 3000
