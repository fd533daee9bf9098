"""Signed logs (testbench/log/signing.py): the signature covers every byte of the file.

The forgeries are the ones an attacker tried against the first layout (whose signature covered
the bytes before its record only): edited copies of the chunks or metadata records appended
after the signature record, the summary's index pointed at them, their CRCs zeroed or made valid
again; then every byte of the file changed one at a time (sampled), bytes appended and cut.
"""

from __future__ import annotations

import json
import random
import struct
import zlib
from pathlib import Path

import pytest
import zstandard
from conftest import TABLE1
from conftest import run_cli_here as run_cli  # (no process boundary under test here)

from testbench.log.signing import check_signature, load_public

OP_CHUNK, OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_METADATA, OP_METADATA_INDEX = 0x06, 0x07, 0x08, 0x0C, 0x0D
OP_DATA_END, OP_FOOTER, OP_SUMMARY_OFFSET = 0x0F, 0x02, 0x0E
MAGIC = b"\x89MCAP0\r\n"


@pytest.fixture(scope="module")
def signed(tmp_path_factory, built_fmus) -> tuple[Path, Path, Path]:
    """(a signed log of a failing run, its key's public half, another key's public half)"""
    d = tmp_path_factory.mktemp("signed")
    assert run_cli("keygen", d / "me").returncode == 0
    assert run_cli("keygen", d / "other").returncode == 0
    log = d / "failing.mcap"
    r = run_cli("run", TABLE1, "-o", log, "--set", "controller.fmu=hermite_pd", "--sign", d / "me")
    assert r.returncode == 1 and log.is_file(), r.stderr  # (its mean_q_error fails)
    return log, d / "me.pub", d / "other.pub"


def _records(buf: bytes, start: int, end: int):
    """(offset, opcode, body) of each MCAP record in buf[start:end]."""
    pos = start
    while pos < end:
        opcode, length = buf[pos], struct.unpack_from("<Q", buf, pos + 1)[0]
        yield pos, opcode, buf[pos + 9 : pos + 9 + length]
        pos += 9 + length


def _record(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


def _string(s: str) -> bytes:
    return struct.pack("<I", len(s.encode())) + s.encode()


def _edited_chunk(body: bytes, valid_crc: bool) -> bytes:
    """A chunk's record body with its first joint position's leading digit changed (same length)."""
    start, end, size, _ = struct.unpack_from("<QQQI", body)
    n = struct.unpack_from("<I", body, 28)[0]
    compression = body[32 : 32 + n].decode()
    at = 32 + n
    (length,) = struct.unpack_from("<Q", body, at)
    raw = bytearray(zstandard.ZstdDecompressor().decompress(body[at + 8 : at + 8 + length], max_output_size=size))
    q = raw.find(b'"q":[') + 5
    if q >= 5 and chr(raw[q]).isdigit():
        raw[q] = ord("1") if raw[q] != ord("1") else ord("2")
    data = zstandard.ZstdCompressor().compress(bytes(raw))
    crc = zlib.crc32(raw) if valid_crc else 0
    return struct.pack("<QQQI", start, end, size, crc) + _string(compression) + struct.pack("<Q", len(data)) + data


def forge_after_signature(src: Path, dst: Path, what: str, valid_crcs: bool) -> None:
    """The signed prefix kept byte for byte (the signature record included); after it, edited
    copies of every chunk (what="chunks") or of every metadata record, its scenario_file
    rewritten (what="metadata"); the summary's index pointed at the copies; every CRC zeroed
    ("not recorded"), or made valid again (valid_crcs)."""
    buf = src.read_bytes()
    summary_start = struct.unpack_from("<Q", buf, len(buf) - 8 - 29 + 9)[0]
    data_end_at = summary_start - 13
    out = bytearray(buf[:data_end_at])
    moved: dict[int, int] = {}  # an old record's offset -> its copy's
    sizes: dict[int, int] = {}
    index_moved: dict[int, int] = {}  # an old message index record's offset -> its copy's
    data = list(_records(buf, 8, data_end_at))
    for i, (pos, opcode, body) in enumerate(data):
        if what == "chunks" and opcode == OP_CHUNK:
            moved[pos] = len(out)
            out += _record(OP_CHUNK, _edited_chunk(body, valid_crcs))
            sizes[pos] = len(out) - moved[pos]
            for pos2, opcode2, body2 in data[i + 1 :]:
                if opcode2 != OP_MESSAGE_INDEX:
                    break
                index_moved[pos2] = len(out)
                out += _record(OP_MESSAGE_INDEX, body2)
        elif what == "metadata" and opcode == OP_METADATA:
            text = body.replace(b"table1.yaml", b"tab1e1.yaml")  # (the same length)
            moved[pos] = len(out)
            out += _record(OP_METADATA, text)
    crc = zlib.crc32(out) if valid_crcs else 0
    out += struct.pack("<BQI", OP_DATA_END, 4, crc)
    summary = bytearray()
    new_summary_start = len(out)
    for _pos, opcode, body in _records(buf, summary_start, len(buf) - 8 - 29):
        if opcode == OP_SUMMARY_OFFSET:
            continue  # (optional records; the readers do without)
        if opcode == OP_CHUNK_INDEX and what == "chunks":
            head = bytearray(body)
            old = struct.unpack_from("<Q", head, 16)[0]
            struct.pack_into("<QQ", head, 16, moved[old], sizes[old])
            n = struct.unpack_from("<I", head, 32)[0]
            for k in range(n // 10):
                at = 36 + 10 * k + 2
                struct.pack_into("<Q", head, at, index_moved[struct.unpack_from("<Q", head, at)[0]])
            tail = 36 + n + 8
            m = struct.unpack_from("<I", head, tail)[0]
            new_size = sizes[old] - 9 - (28 + 4 + m + 8)
            struct.pack_into("<Q", head, tail + 4 + m, new_size)
            body = bytes(head)
        elif opcode == OP_METADATA_INDEX and what == "metadata":
            head = bytearray(body)
            old = struct.unpack_from("<Q", head, 0)[0]
            if old in moved:
                struct.pack_into("<Q", head, 0, moved[old])
            body = bytes(head)
        summary += _record(opcode, body)
    footer_head = struct.pack("<BQQQ", OP_FOOTER, 20, new_summary_start, 0)
    summary_crc = zlib.crc32(bytes(summary) + footer_head) if valid_crcs else 0
    dst.write_bytes(bytes(out) + bytes(summary) + footer_head + struct.pack("<I", summary_crc) + MAGIC)


def _verify(*args) -> tuple[int, dict[str, dict]]:
    r = run_cli("verify", *map(str, args), "--json")
    return r.returncode, {c["name"]: c for c in json.loads(r.stdout)["checks"]}


def test_a_signed_log_verifies_by_its_key_over_every_byte(signed):
    log, key, other = signed
    rc, checks = _verify(log, "--key", key)
    assert checks["signature"]["ok"] and f"over all {log.stat().st_size:,} bytes" in checks["signature"]["value"]
    assert checks["CRCs recorded"]["ok"] and rc == 1  # (the run failed: the log says so, signed)
    assert not checks["mean_q_error"]["ok"]
    rc, checks = _verify(log, "--key", other)
    assert not checks["signature"]["ok"] and "not by" in checks["signature"]["value"]


@pytest.mark.parametrize("what", ["chunks", "metadata"])
@pytest.mark.parametrize("valid_crcs", [False, True], ids=["crcs-zeroed", "crcs-valid"])
def test_copies_appended_after_the_signature_and_indexed_fail(signed, tmp_path, what, valid_crcs):
    """The attack that passed the first layout as "signature valid": the readers now follow the
    copies (the forgery reads as a log), and verify --key fails naming why, exit 1."""
    log, key, _ = signed
    forged = tmp_path / "forged.mcap"
    forge_after_signature(log, forged, what, valid_crcs)
    from testbench.log.index import read_topics

    metadata, topics = read_topics(forged, ["/plant/joint_state"])  # (the forgery is a readable log)
    assert topics["/plant/joint_state"]
    if what == "metadata":
        assert "tab1e1.yaml" in metadata["testbench.start"]["scenario_file"]
    rc, checks = _verify(forged, "--key", key)
    assert rc == 1 and not checks["signature"]["ok"]
    said = checks["signature"]["value"]
    if what == "chunks":  # (the signature record where it was, the copies after it)
        assert said == "the signature record is not the last of the data section (records were added after it)"
    elif valid_crcs:  # (the signature record copied too, last again: the bytes before it are not those it signed)
        assert said.startswith("the bytes before the signature are not the bytes it signed")
    else:
        assert said == "its data section CRC is zeroed (a log the bench wrote always has it)"
    assert checks["CRCs recorded"]["ok"] == valid_crcs
    if not valid_crcs:
        assert "the data section" in checks["CRCs recorded"]["value"]
        assert "the summary" in checks["CRCs recorded"]["value"]
        rc, checks = _verify(forged)  # (without a key too: a log the bench wrote always has its CRCs)
        assert rc == 1 and not checks["CRCs recorded"]["ok"]


def _regions(buf: bytes) -> dict[str, int]:
    """A byte offset in each part of a signed log."""
    summary_start = struct.unpack_from("<Q", buf, len(buf) - 8 - 29 + 9)[0]
    data = list(_records(buf, 8, summary_start - 13))
    chunk = next(pos for pos, op, _ in data if op == OP_CHUNK)
    sig_at, _, sig_body = data[-1]
    value = sig_body.index(_string("signature")) + 4 + len("signature") + 4
    return {
        "magic": 3,
        "header": 12,
        "a chunk's header": chunk + 12,
        "a chunk's data": chunk + 200,
        "the last metadata record before the signature": data[-2][0] + 20,
        "the signature record's key": sig_at + 9 + sig_body.index(b"public_key") + 20,
        "the signature itself": sig_at + 9 + value + 5,  # (a hex letter or digit)
        "the data end CRC": summary_start - 2,
        "a summary record": summary_start + 20,
        "the chunk index": next(p for p, op, _ in _records(buf, summary_start, len(buf) - 37) if op == OP_CHUNK_INDEX)
        + 30,
        "the footer": len(buf) - 8 - 10,
        "the closing magic": len(buf) - 2,
    }


def test_any_byte_changed_added_or_cut_fails_the_signature(signed, tmp_path):
    log, key_path, _ = signed
    key = load_public(key_path)
    buf = log.read_bytes()
    ok, _ = check_signature(log, key)
    assert ok
    spots = _regions(buf)
    rng = random.Random(41)
    spots |= {f"byte {i}": i for i in rng.sample(range(len(buf)), 60)}
    forged = tmp_path / "f.mcap"
    passed = []
    for where, at in spots.items():
        b = bytearray(buf)
        b[at] ^= 0x01 if where != "the signature itself" else 0x20  # (there: a hex digit's case)
        forged.write_bytes(bytes(b))
        if check_signature(forged, key)[0]:
            passed.append(where)
    for where, changed in {
        "a byte appended": buf + b"\0",
        "a record appended": buf + _record(OP_METADATA, _string("x") + struct.pack("<I", 0)),
        "the last byte cut": buf[:-1],
        "a byte cut in a chunk": buf[:300] + buf[301:],
        "a byte inserted in the summary": buf[:-100] + b"\0" + buf[-100:],
    }.items():
        forged.write_bytes(changed)
        if check_signature(forged, key)[0]:
            passed.append(where)
    assert passed == []


def test_where_a_change_is_said(signed, tmp_path):
    log, key_path, _ = signed
    key = load_public(key_path)
    buf = log.read_bytes()
    spots = _regions(buf)
    forged = tmp_path / "f.mcap"

    def found(where: str, crcs_made_valid: bool = False) -> str:
        b = bytearray(buf)
        b[spots[where]] ^= 0x01 if where != "the signature itself" else 0x20
        if crcs_made_valid:  # (the data section's and the summary's CRCs computed again over the change)
            summary_start = struct.unpack_from("<Q", b, len(b) - 37 + 9)[0]
            struct.pack_into("<I", b, summary_start - 4, zlib.crc32(bytes(b[: summary_start - 13])))
            struct.pack_into("<I", b, len(b) - 12, zlib.crc32(bytes(b[summary_start : len(b) - 12])))
        forged.write_bytes(bytes(b))
        ok, text = check_signature(forged, key)
        assert not ok
        return text

    assert "CRC" in found("a chunk's data") or "before the signature" in found("a chunk's data")
    assert found("the chunk index").startswith("summary CRC mismatch")
    assert found("the chunk index", crcs_made_valid=True).startswith("the signature record or the bytes after it")
    assert found("the data end CRC").startswith("data section CRC mismatch")
    assert found("the signature itself").startswith("data section CRC mismatch")
    said = found("the signature itself", crcs_made_valid=True)  # (a digit's case: the same signature to fromhex)
    assert said in ("the signature field is not 128 lowercase hex digits", "the signature is not valid"), said
    assert found("the signature record's key", crcs_made_valid=True).startswith("the signature record or the bytes")
    assert found("a chunk's header", crcs_made_valid=True).startswith("the bytes before the signature are not")
