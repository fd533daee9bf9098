"""Signed logs: who wrote a log, and that it has not changed since (``pip install '.[sign]'``).

A CRC shows a log was not damaged by accident; it proves nothing about who wrote it.  A signed
log carries, as its last metadata record ``testbench.signature``, an Ed25519 signature (through
the ``cryptography`` library) of the SHA-256 of every byte of the file before that record: the
header, every chunk of messages and every metadata record, the final ``testbench`` record (how the
run ended, its counts and metrics) included.  What follows it is the summary, an index the
readers rebuild nothing from without the chunks it points into (and whose message counts the
signed final record states).

- ``keygen(path)``: a key pair, ``path`` (the private key, PEM, mode 0600) and ``path.pub``.
- ``load_private(path)`` / ``load_public(path)``: BadInput naming the file when it is not one.
- ``SIGNATURE``, ``signature_record(key, digest)``: what the logger writes.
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
_CONTEXT = b"testbench log signature v1\n"  # (a signature of these bytes means nothing else)


def _crypto():
    try:
        from cryptography.hazmat.primitives import serialization
        from cryptography.hazmat.primitives.asymmetric import ed25519
    except ImportError:
        raise BadInput(
            "signing logs needs the cryptography library: pip install '.[sign]' (or 'cryptography')"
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


def signature_record(private_key, digest: bytes) -> dict[str, str]:
    """The ``testbench.signature`` metadata: the signature of the SHA-256 ``digest`` of every byte
    before it."""
    return {
        "algorithm": "ed25519",
        "covers": "sha256 of every byte of the file before this record",
        "sha256": digest.hex(),
        "public_key": _raw_public(private_key.public_key()).hex(),
        "key": fingerprint(private_key.public_key()),
        "signature": private_key.sign(_CONTEXT + digest).hex(),
    }


def check_signature(log: Path, public_key) -> tuple[bool, str]:
    """(ok, what was found): the log's signature record, its digest of the bytes before it, and
    its signature by ``public_key``."""
    from cryptography.exceptions import InvalidSignature
    from mcap.reader import make_reader

    want = fingerprint(public_key)
    try:
        with open(log, "rb") as f:
            summary = make_reader(f).get_summary()
    except Exception as e:  # (damage is said by the other checks; here: no way to find the record)  # noqa: BLE001
        return False, f"no index to find the signature by ({type(e).__name__})"
    index = [m for m in (summary.metadata_indexes if summary is not None else []) if m.name == SIGNATURE]
    if not index:
        return False, "the log is not signed"
    offset = index[-1].offset
    h = hashlib.sha256()
    with open(log, "rb") as f:
        left = offset
        while left > 0:
            block = f.read(min(left, 1 << 20))
            if not block:
                return False, "the file ends before its signature record"
            h.update(block)
            left -= len(block)
        f.seek(offset)
        record = f.read(index[-1].length)
    from ..log.index import read_metadata_record

    try:
        meta = read_metadata_record(record)
    except ValueError as e:
        return False, f"the signature record is not readable ({e})"
    digest = h.digest()
    if meta.get("sha256") != digest.hex():
        return False, "the bytes before the signature are not the bytes it signed (the log was changed)"
    if meta.get("key") != want:
        return False, f"signed by key {meta.get('key')}, not by {want}"
    try:
        public_key.verify(bytes.fromhex(meta.get("signature", "")), _CONTEXT + digest)
    except (InvalidSignature, ValueError):
        return False, "the signature is not valid"
    return True, f"valid, by key {want}"
