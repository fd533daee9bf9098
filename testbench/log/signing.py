"""Signed logs: who wrote a log, and that it has not changed since (``pip install 'robot-arm-testbench[sign]'``).

A CRC shows a log was not damaged by accident; it proves nothing about who wrote it.  A signed
log's data section ends with the metadata record ``testbench.signature``: an Ed25519 signature
(through the ``cryptography`` library) of the SHA-256 of **every byte of the finished file**, the
summary, its index and the footer after the record included, read with the signature's own 128
hex characters as ``0`` and the Data End record's CRC as four zero bytes (the two values that can
only be known once the rest is: the writer fills them in last, log/writer.py).  The Data End CRC
is itself checked over the signed bytes, so no byte of the file is left unchecked, and nothing can
be appended or cut.  The record also holds ``data_sha256``, the SHA-256 of the bytes before it, so
that a failed check says whether the change is before the signature (chunks, metadata) or after
it (the summary, the index readers follow, appended bytes).

Why not the record over the bytes before it alone (the first layout, ``sha256``): the summary
after it was unsigned and the readers follow it, so edited chunks appended after the signature,
the summary's chunk index pointed at them and their CRCs zeroed verified as signed.  A log of
that layout is not trusted.

- ``keygen(path)``: a key pair, ``path`` (the private key, PEM, mode 0600) and ``path.pub``.
- ``load_private(path)`` / ``load_public(path)``: BadInput naming the file when it is not one.
- ``SIGNATURE``, ``signer(key, data_digest)``: what the logger hands the writer's ``finish``.
- ``check_signature(log, public_key)``: (ok, what it found), for ``testbench verify --key``.

What a signature does not prove: that the run was run on the bench it names, or correctly; only
that the holder of the private key wrote these bytes.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from ..errors import BadInput

SIGNATURE = "testbench.signature"
_CONTEXT = b"testbench log signature v2\n"  # (a signature of these bytes means nothing else)
_LAYOUT = "2"
_COVERS = (
    "sha256 of every byte of the file, this record's signature characters read as '0' and the Data End CRC as "
    "four zero bytes"
)


def _crypto():
    try:
        from cryptography.hazmat.primitives import serialization
        from cryptography.hazmat.primitives.asymmetric import ed25519
    except ImportError:
        raise BadInput(
            "signing logs needs the cryptography library: pip install 'robot-arm-testbench[sign]' (or 'cryptography')"
        ) from None
    return serialization, ed25519


def keygen(path: Path) -> tuple[Path, Path]:
    """A new Ed25519 key pair: path (private, PEM PKCS#8, mode 0600) and path.pub (public, PEM)."""
    serialization, ed25519 = _crypto()
    pub_path = path.with_name(path.name + ".pub")
    for p in (path, pub_path):
        if p.exists():
            raise BadInput(f"{p}: exists; keygen does not overwrite a key")
    key = ed25519.Ed25519PrivateKey.generate()
    private = key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )
    public = key.public_key().public_bytes(serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(private)
    pub_path.write_bytes(public)
    return path, pub_path


def _read_key(path: Path, what: str) -> bytes:
    from .target import check_input

    check_input(Path(path), what)
    data = Path(path).read_bytes()
    if len(data) > 1 << 16:
        raise BadInput(f"{path}: {len(data):,} bytes: not a {what}")
    return data


def _load_key(path: Path, private: bool):
    """An Ed25519 key from a PEM file: BadInput naming the file when it is not one."""
    serialization, ed25519 = _crypto()
    what = "private key" if private else "public key"
    data = _read_key(path, what)
    try:
        key = (
            serialization.load_pem_private_key(data, password=None)
            if private
            else serialization.load_pem_public_key(data)
        )
    except (ValueError, TypeError) as e:
        raise BadInput(
            f"{path}: not a {what} in PEM ({str(e).splitlines()[0][:120]}); testbench keygen "
            f"{'makes one' if private else 'writes KEY.pub'}"
        ) from None
    if not isinstance(key, ed25519.Ed25519PrivateKey if private else ed25519.Ed25519PublicKey):
        raise BadInput(f"{path}: a {type(key).__name__}; logs are signed with Ed25519 keys (testbench keygen)")
    return key


def load_private(path: Path):
    return _load_key(path, private=True)


def load_public(path: Path):
    return _load_key(path, private=False)


def _raw_public(key) -> bytes:
    serialization, _ = _crypto()
    return key.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)


def fingerprint(public_key) -> str:
    """The first 16 hex digits of the SHA-256 of the raw public key: how a key is named."""
    return hashlib.sha256(_raw_public(public_key)).hexdigest()[:16]


_SIGNATURE_HEX = 128  # an Ed25519 signature, 64 bytes, as hex


def signer(private_key, data_digest: bytes):
    """What the writer's signed finish() needs (log/writer.py ``Signer``): the ``testbench.signature``
    record, ``data_sha256`` the SHA-256 of every byte before it (so that a failed check can say
    where the change is), and the signature of the SHA-256 of the whole finished file."""
    from .writer import Signer

    public = private_key.public_key()
    fields = {
        "algorithm": "ed25519",
        "layout": _LAYOUT,
        "covers": _COVERS,
        "data_sha256": data_digest.hex(),
        "public_key": _raw_public(public).hex(),
        "key": fingerprint(public),
    }

    def sign(digest: bytes) -> str:
        return private_key.sign(_CONTEXT + digest).hex()

    return Signer(SIGNATURE, fields, "signature", _SIGNATURE_HEX, sign)


def _where(f, size: int) -> tuple[int, int, int]:
    """(the signature record's offset, its length, the Data End record's offset) as the file's
    footer and summary say; ValueError saying what is wrong."""
    import struct

    from mcap.reader import make_reader

    from .index import check_file_crcs

    if size < 8 + 29 + 8:
        raise ValueError("too short for an MCAP file")
    f.seek(size - 8 - 29)
    footer = f.read(29)
    if footer[0] != 0x02:
        raise ValueError("no MCAP footer at the end of the file (bytes appended or cut off)")
    summary_start = struct.unpack_from("<Q", footer, 9)[0]
    if not summary_start:
        raise ValueError("no summary section")
    f.seek(0)
    try:
        summary = make_reader(f).get_summary()
    except Exception as e:  # noqa: BLE001 (damage is said by the other checks; here: no way to find the record)
        raise ValueError(f"no index to find the signature by ({type(e).__name__})") from None
    index = [m for m in (summary.metadata_indexes if summary is not None else []) if m.name == SIGNATURE]
    if not index:
        raise LookupError("the log is not signed")
    if len(index) > 1:
        raise ValueError(f"{len(index)} signature records: a signed log has one")
    data_end_at = summary_start - 13
    f.seek(data_end_at)
    if f.read(1) != b"\x0f":
        raise ValueError("the data section does not end where the footer says")
    if index[0].offset + index[0].length != data_end_at:
        raise ValueError("the signature record is not the last of the data section (records were added after it)")
    try:
        recorded = check_file_crcs(f, size)
    except Exception as e:  # noqa: BLE001 (CorruptChunk, Unindexed: index.py's own)
        raise ValueError(f"{e} (the log was changed)") from None
    if not recorded:
        raise ValueError("its data section CRC is zeroed (a log the bench wrote always has it)")
    return index[0].offset, index[0].length, data_end_at


def check_signature(log: Path, public_key) -> tuple[bool, str]:
    """(ok, what was found): the log's one signature record, last of its data section, by
    ``public_key``, over every byte of the file (the module's docstring)."""
    from cryptography.exceptions import InvalidSignature

    from .index import read_metadata_record

    want = fingerprint(public_key)
    size = Path(log).stat().st_size
    with open(log, "rb") as f:
        try:
            offset, length, data_end_at = _where(f, size)
        except (LookupError, ValueError) as e:
            return False, str(e)
        f.seek(offset)
        record = f.read(length)
        try:
            meta = read_metadata_record(record)
        except ValueError as e:
            return False, f"the signature record is not readable ({e})"
        if meta.get("layout") != _LAYOUT:
            return False, (
                "signed in an earlier layout, whose signature leaves the summary unsigned: not trusted"
                if "sha256" in meta
                else f"a signature of unknown layout {_cut(meta.get('layout'))}"
            )
        if meta.get("key") != want:
            return False, f"signed by key {_cut(meta.get('key'))}, not by {want}"
        value = meta.get("signature", "")
        needle = _string("signature") + _string(value)
        # (lowercase hex only: bytes.fromhex reads "AB" as "ab", a byte changed that verifies)
        if len(value) != _SIGNATURE_HEX or value.strip("0123456789abcdef") or record.count(needle) != 1:
            return False, "the signature field is not 128 lowercase hex digits"
        value_at = offset + record.index(needle) + 8 + len("signature")
        # the whole file as it was signed: the two placeholders in place of what was written after
        before = _hash_range(f, hashlib.sha256(), 0, offset)
        whole = before.copy()
        _hash_range(f, whole, offset, value_at)
        whole.update(b"0" * _SIGNATURE_HEX)
        _hash_range(f, whole, value_at + _SIGNATURE_HEX, data_end_at + 9)
        whole.update(bytes(4))
        _hash_range(f, whole, data_end_at + 13, size)
    if meta.get("data_sha256") != before.hexdigest():
        return False, "the bytes before the signature are not the bytes it signed (its chunks or metadata were changed)"
    try:
        public_key.verify(bytes.fromhex(value), _CONTEXT + whole.digest())
    except (InvalidSignature, ValueError):
        return False, (
            "the signature record or the bytes after it are not the bytes it signed (the record, the summary "
            "or its index was changed)"
        )
    return True, f"valid, by key {want}, over all {size:,} bytes"


def _hash_range(f, h, start: int, end: int):
    """h updated with the file's bytes [start, end); h."""
    f.seek(start)
    left = end - start
    while left > 0:
        block = f.read(min(left, 1 << 20))
        if not block:
            break
        h.update(block)
        left -= len(block)
    return h


def _string(text: str) -> bytes:
    import struct

    b = text.encode()
    return struct.pack("<I", len(b)) + b


def _cut(value, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text):,} characters)"
