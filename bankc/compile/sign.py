"""Offline: sign a bank with an ed25519 key (``bankc sign``), and make a key pair (``bankc keygen``).

The flight side checks the signature on every load (:mod:`bankc.runtime.trust`) and, given
``load_bank(path, trust=PUBLIC_KEYS)``, that one of those keys signed. What is signed:
:func:`bankc.format.signed_message`: the content digest (so every digested element), the
root attributes that say how to read the bank (format name and version, the digest's
algorithm and item list) and the provenance outside the digest (build date, library
versions). Where: four root attributes (:data:`bankc.format.SIGNATURE_ATTRS`):
``signature_algorithm`` (``"ed25519"``), ``signature`` (base64 of 64 bytes),
``signature_public_key`` (base64 of the signer's 32 raw bytes) and ``signature_key`` (its
fingerprint, ``SHA256:...`` as ``ssh-keygen -l`` prints it). A bank with an HDF5 user block
is not signed (the signature could not cover those bytes).

Two ``bankc sign`` of one file at once: each holds an exclusive ``flock`` on the bank it
reads for the whole signing, so the second is refused at once ("being signed by another
process"); one that waited behind a writer that replaced the file, or whose output was
replaced before it was checked, says so (:class:`bankc.errors.BankConflictError`), never
that its signature does not verify.

Keys: the private key is a PEM (PKCS#8) file, or an OpenSSH private key (``ssh-keygen -t
ed25519``), unencrypted; the public key is an OpenSSH line (``ssh-ed25519 AAAA...``), a PEM
file or its 32 raw bytes. Keep the private key off the vehicle: the vehicle needs only the
public key.

Needs the ``cryptography`` package (``pip install 'bankc[sign]'``).
"""

from __future__ import annotations

import base64
import io
import os
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from bankc import format as fmt
from bankc.errors import BankConflictError

__all__ = ["SignResult", "generate_key", "load_private_key", "sign_bank"]


def _crypto():
    try:
        from cryptography.hazmat.primitives import serialization
        from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
    except ImportError as exc:
        raise ImportError(f"signing banks needs the 'cryptography' package: pip install 'bankc[sign]' "
                          f"({exc})") from None
    return serialization, Ed25519PrivateKey


def load_private_key(path):
    """The ed25519 private key of a PEM (PKCS#8) or OpenSSH private key file (unencrypted).

    Raises
    ------
    BankcValueError
        Unreadable, encrypted, or not an ed25519 key.
    """
    from bankc.runtime.trust import key_file

    return key_file(path, private=True, label="--key")


def generate_key(private_path, *, force: bool = False) -> tuple[Path, Path, str]:
    """Write a new ed25519 key pair: ``PRIVATE`` (PEM PKCS#8, mode 0600) and ``PRIVATE.pub``
    (one OpenSSH line). Returns (private path, public path, fingerprint).

    Raises
    ------
    FileExistsError
        A file is in the way (unless ``force``).
    """
    from bankc.runtime.trust import fingerprint

    serialization, Ed25519PrivateKey = _crypto()
    key = Ed25519PrivateKey.generate()
    private = Path(private_path)
    public = private.with_name(private.name + ".pub")
    pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                            serialization.NoEncryption())
    line = key.public_key().public_bytes(serialization.Encoding.OpenSSH,
                                         serialization.PublicFormat.OpenSSH) + b" bankc\n"
    for path, data, mode in ((private, pem, 0o600), (public, line, 0o644)):
        if force and path.is_file() and not path.is_symlink():
            path.unlink()
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), mode)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
    return private, public, fingerprint(key.public_key())


@dataclass(frozen=True)
class SignResult:
    """What :func:`sign_bank` wrote: the file, the signed digest, the key's fingerprint."""

    path: Path
    content_digest: str
    key_fingerprint: str


def _identity(st) -> tuple:
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


@contextmanager
def _exclusive(path: Path):
    """An fd of ``path`` with an exclusive flock (never waited for), and the file's identity;
    the path must still name the locked file."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no lock, the identity checks remain
        fcntl = None
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
    try:
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                raise BankConflictError(f"{path} is being signed by another process (it holds the file's "
                                        "lock); nothing was written: sign again once it is done") from None
        held = _identity(os.fstat(fd))
        if _identity(os.stat(path)) != held:
            raise BankConflictError(f"{path} was replaced while this waited to read it (another writer "
                                    "signed or rebuilt it); nothing was written: sign it again")
        yield fd, held
    finally:
        os.close(fd)


def _read_all(fd: int) -> bytes:
    chunks, offset = [], 0
    while True:
        chunk = os.pread(fd, 1 << 20, offset)
        if not chunk:
            return b"".join(chunks)
        chunks.append(chunk)
        offset += len(chunk)


def _signed_image(data: bytes, private, public: bytes, fp: str) -> bytes:
    """The bytes of the bank ``data`` with its signature attributes (any old ones replaced)."""
    import h5py

    from bankc.errors import BankcValueError
    from bankc.runtime.trust import signed_fields

    buf = io.BytesIO(data)
    with h5py.File(buf, "r+") as f:
        if f.userblock_size:
            raise BankcValueError(f"the bank has a {f.userblock_size}-byte HDF5 user block, which a "
                                  "signature cannot cover; rewrite it without one (bankc never writes one)")
        for name in fmt.SIGNATURE_ATTRS:
            if name in f.attrs:
                del f.attrs[name]
        f.attrs[fmt.ATTR_SIGNATURE_ALGO] = fmt.SIGNATURE_ALGO
        f.attrs[fmt.ATTR_SIGNATURE_PUBLIC_KEY] = base64.b64encode(public).decode("ascii")
        f.attrs[fmt.ATTR_SIGNATURE_KEY] = fp
        f.attrs[fmt.ATTR_SIGNATURE] = base64.b64encode(
            private.sign(fmt.signed_message(*signed_fields(f)))).decode("ascii")
    return buf.getvalue()


def sign_bank(bank, key, output=None) -> SignResult:
    """Sign a bank: its signature in its root attributes (a previous one replaced).

    The bank is loaded and verified first (format, digest, meaning, and its signature if it
    has one: a bank that would not fly is never signed); the signed file replaces ``output``
    (default: the bank itself) atomically, and is loaded back with the key's public half
    as the one trusted key.

    Parameters
    ----------
    bank : str or os.PathLike
    key : str or os.PathLike
        Private key file (:func:`load_private_key`).
    output : str or os.PathLike, optional
        Where to write the signed bank (default: over ``bank``).

    Raises
    ------
    BankError
        The bank does not load.
    BankcValueError
        The key is unusable, or the bank has an HDF5 user block.
    BankConflictError
        Another process holds the bank's lock (a concurrent ``bankc sign``), replaced it
        while this one read it, or replaced the output after this one wrote it.
    ConfigError, BankWriteError
        As :func:`bankc.compile.write.write_image`.
    """
    from bankc.compile.write import write_image
    from bankc.errors import BankSignatureError
    from bankc.runtime.read import load_bank
    from bankc.runtime.trust import fingerprint

    private = load_private_key(key)
    public = private.public_key()
    raw = _raw_public(public)
    fp = fingerprint(raw)
    src = Path(bank)
    with _exclusive(src) as (fd, held):
        digest = load_bank(src).content_digest
        data = _read_all(fd)
        if _identity(os.fstat(fd)) != held or _identity(os.stat(src)) != held:
            raise BankConflictError(f"{src} changed while this read it (another writer); nothing was "
                                    "written: sign it again")
        image = _signed_image(data, private, raw, fp)

        def unchanged():
            if _identity(os.stat(src)) != held:
                raise BankConflictError(f"{src} was replaced while this signed it (another writer); nothing "
                                        "was written: sign it again")

        target = write_image(src if output is None else output, image, before_replace=unchanged)
        try:
            load_bank(target, trust=raw)  # the file as written, with this key as the one trusted
        except BankSignatureError as exc:
            there = _claimed_key(target)
            if there != fp:
                now = f"signed by {there}" if there else "unsigned or unreadable"
                raise BankConflictError(f"the signed bank was written to {target}, then replaced by another "
                                        f"writer before this one checked it (the bank there now is {now}); "
                                        "sign again if yours must be the one there") from None
            raise exc
    return SignResult(target, digest, fp)


def _raw_public(public) -> bytes:
    serialization, _ = _crypto()
    return public.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)


def _claimed_key(path) -> str | None:
    """The ``signature_key`` a bank file names now (None: unreadable or unsigned)."""
    import h5py

    try:
        with h5py.File(path, "r", locking=False) as f:
            value = f.attrs.get(fmt.ATTR_SIGNATURE_KEY)
    except (OSError, ValueError):
        return None
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    return value if isinstance(value, str) else None
