"""Signed banks: a broken signature is refused always; ``trust=`` names the keys that may sign.

The content digest protects a bank against corruption, not against forgery: anyone can
change a value and recompute it. ``bankc sign`` (:mod:`bankc.compile.sign`) signs
:func:`bankc.format.signed_message` (the digest, the root attributes, the provenance
outside the digest) with an ed25519 key and stores the signature, the public key and its
fingerprint in root attributes (:data:`bankc.format.SIGNATURE_ATTRS`).
:func:`check_signature` runs on every load, before any data is read:

* no signature attribute: the bank is unsigned (refused only when ``trust`` is given);
* any signature attribute: the signature must be whole, well formed, by a usable key
  (:func:`bankc.runtime.ed25519.key_problem`: no small-order or off-subgroup point) and
  verify under the public key the bank carries, and the bank must have no HDF5 user block
  (bytes the signature cannot cover). Otherwise the bank is refused whatever ``trust``
  says: a bank edited after signing is tamper-evident without any trusted key. A bank
  signed in the first signature form (the digest alone, no public key) is refused with the
  advice to re-sign it;
* with ``trust`` keys, the signing key must be one of them.

Then the digest is checked against the content as always, so a verified signature vouches
for every digested element. Verifying needs the ``cryptography`` package (the optional
``sign`` extra), imported only for a signed bank or a ``trust`` argument: an unsigned bank
loads with numpy + h5py + DAQP alone.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import os
from dataclasses import dataclass

import numpy as np

from bankc import format as fmt
from bankc.errors import BankcValueError, BankSignatureError
from bankc.runtime.ed25519 import key_problem, scalar_problem

__all__ = ["Signature", "trusted_keys", "fingerprint", "check_signature", "signed_fields", "key_file"]

_INSTALL = "signed banks need the 'cryptography' package: pip install 'bankc[sign]'"
#: Prefix of every refusal of a signature that does not hold (tamper evidence).
BROKEN = "signature broken: "


def _crypto():
    try:
        from cryptography.exceptions import InvalidSignature
        from cryptography.hazmat.primitives import serialization
        from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey
    except ImportError as exc:  # pragma: no cover - the extra is installed in the test env
        raise ImportError(f"{_INSTALL} ({exc})") from None
    return InvalidSignature, serialization, Ed25519PublicKey


@dataclass(frozen=True)
class Signature:
    """What :func:`check_signature` found.

    Attributes
    ----------
    state : str
        ``"unsigned"``; ``"verified"`` (signed by one of the trusted keys); or
        ``"unverified"`` (the signature holds under the key the bank carries, but no trusted
        key was given to say whether that key may sign).
    key : str or None
        Fingerprint of the signing key (:func:`fingerprint`); None when unsigned.
    """

    state: str
    key: str | None = None

    def describe(self) -> str:
        """One line for people (``bankc inspect``)."""
        if self.state == "unsigned":
            return "unsigned"
        if self.state == "verified":
            return f"signed and verified: key {self.key} is a trusted key"
        return (f"signed by key {self.key}, intact but not verified: no trusted key given "
                "(--trust / trust=)")


def _raw(key) -> bytes:
    """The 32 raw bytes of an ed25519 public key object (or of 32 bytes)."""
    if isinstance(key, (bytes, bytearray, memoryview)):
        return bytes(key)
    _, serialization, _ = _crypto()
    return key.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)


def fingerprint(key) -> str:
    """The key's OpenSSH fingerprint: ``SHA256:`` and the unpadded base64 of the SHA-256 of its
    SSH wire form (``ssh-keygen -lf KEY.pub`` prints the same).

    Parameters
    ----------
    key : bytes or Ed25519PublicKey
        32 raw bytes, or a key object of the ``cryptography`` package.
    """
    raw = _raw(key)
    blob = b"".join(len(x).to_bytes(4, "big") + x for x in (b"ssh-ed25519", raw))
    return "SHA256:" + base64.b64encode(hashlib.sha256(blob).digest()).decode("ascii").rstrip("=")


def key_file(path, *, private: bool, label: str):
    """The ed25519 key of a PEM or OpenSSH key file (a private one unencrypted); ``label``
    starts the error message (the argument or option it came from).

    Raises
    ------
    BankcValueError
        Unreadable, not a key of that kind, not ed25519, or (a public key) a point no
        signature should be trusted under (:func:`bankc.runtime.ed25519.key_problem`).
    """
    _, serialization, Ed25519PublicKey = _crypto()
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

    what = "private" if private else "public"
    name = os.fspath(path)
    try:
        with open(name, "rb") as fh:
            data = fh.read(64 * 1024)
    except OSError as exc:
        raise BankcValueError(f"{label}: cannot read the {what} key file {name!r}: {exc.strerror or exc}") from None
    try:
        if private:
            key = (serialization.load_ssh_private_key(data, password=None) if b"OPENSSH PRIVATE KEY" in data
                   else serialization.load_pem_private_key(data, password=None))
        else:
            key = (serialization.load_ssh_public_key(data.strip()) if data.lstrip().startswith(b"ssh-")
                   else serialization.load_pem_public_key(data))
    except (ValueError, TypeError) as exc:
        raise BankcValueError(f"{label}: {name!r} is not a PEM or OpenSSH {what} key"
                              f"{' (unencrypted)' if private else ''}: {exc}") from None
    if not isinstance(key, Ed25519PrivateKey if private else Ed25519PublicKey):
        raise BankcValueError(f"{label}: {name!r} holds a {type(key).__name__}, not an ed25519 {what} key")
    if not private:
        _usable(_raw(key), f"{label}: {name!r}")
    return key


def _usable(raw: bytes, where: str) -> bytes:
    why = key_problem(raw)
    if why is not None:
        raise BankcValueError(f"{where}: not an ed25519 public key to trust: {why}")
    return raw


def _one_key(item):
    _, _, Ed25519PublicKey = _crypto()
    if isinstance(item, Ed25519PublicKey):
        return Ed25519PublicKey.from_public_bytes(_usable(_raw(item), "trust"))
    if isinstance(item, (bytes, bytearray, memoryview)):
        raw = bytes(item)
        if len(raw) != 32:
            raise BankcValueError(f"trust: a raw ed25519 public key has 32 bytes, got {len(raw)}")
        return Ed25519PublicKey.from_public_bytes(_usable(raw, "trust"))
    if isinstance(item, (str, os.PathLike)):
        return key_file(item, private=False, label="trust")
    raise BankcValueError(f"trust: expected 32 raw key bytes, a public key file path or an ed25519 "
                          f"public key, got {type(item).__name__}")


def trusted_keys(trust) -> list:
    """The ed25519 public keys of a ``trust`` argument.

    Parameters
    ----------
    trust : bytes, str, os.PathLike, Ed25519PublicKey, or a list / tuple of these
        32 raw public-key bytes; the path of a PEM (``-----BEGIN PUBLIC KEY-----``) or
        OpenSSH (``ssh-ed25519 AAAA...``) public key file; or a key object.

    Raises
    ------
    BankcValueError
        An unusable key (unreadable, not ed25519, the identity or another small-order
        point, off the prime-order subgroup) or an empty list: the caller's mistake, not
        the bank's.
    ImportError
        ``cryptography`` is not installed.
    """
    items = list(trust) if isinstance(trust, (list, tuple)) else [trust]
    if not items:
        raise BankcValueError("trust: no key given (an empty list would trust nothing)")
    return [_one_key(k) for k in items]


def _text(h5, name: str):
    """(present, text): a root attribute as text, or (True, None) when it is not a scalar string."""
    if name not in h5.attrs:
        return False, None
    import h5py

    aid = h5.attrs.get_id(name)
    if h5py.check_string_dtype(aid.dtype) is None or aid.shape != ():
        return True, None
    value = h5.attrs[name]
    return True, value.decode("utf-8", "replace") if isinstance(value, bytes) else str(value)


def signed_fields(h5) -> tuple[dict, dict]:
    """(root, outside) of :func:`bankc.format.signed_message` for an open bank: the root
    attributes it signs, and the attributes of ``/provenance`` the digest does not list."""
    root = {name: h5.attrs[name] for name in fmt.SIGNED_ROOT_ATTRS if name in h5.attrs}
    items = root.get(fmt.ATTR_DIGEST_ITEMS)
    listed = set() if items is None else {x.decode("utf-8", "replace") if isinstance(x, bytes) else str(x)
                                          for x in np.ravel(items)}
    outside = {}
    group = h5.get(fmt.SIGNED_GROUP)
    if group is not None:
        for name in group.attrs:
            path = f"{fmt.SIGNED_GROUP}@{name}"
            if path not in listed:
                outside[path] = group.attrs[name]
    return root, outside


def _decoded(file: str, text, name: str, size: int) -> bytes:
    """The bytes of a base64 attribute, exactly ``size`` of them, in its one canonical spelling."""
    key = f"/@{name}"
    if text is None:
        raise BankSignatureError(file, f"{BROKEN}{name} is not a string", key=key)
    try:
        raw = base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):
        raise BankSignatureError(file, f"{BROKEN}{name} is not base64", key=key) from None
    if len(raw) != size or base64.b64encode(raw).decode("ascii") != text:
        raise BankSignatureError(file, f"{BROKEN}{name} must be the base64 of {size} bytes, "
                                 f"got {len(raw)} bytes", key=key)
    return raw


def check_signature(file: str, h5, keys: list | None) -> Signature:
    """The signature state of an open bank; refuses a signature that does not hold.

    Parameters
    ----------
    file : str
        For messages.
    h5 : h5py.File
        The bank, open.
    keys : list or None
        Trusted keys (:func:`trusted_keys`); None: any key whose signature holds.

    Raises
    ------
    BankSignatureError
        Incomplete, malformed, of another algorithm or form, by a degenerate key, under a
        user block, or not verifying (``signature broken: ...``), whatever ``keys`` says;
        with ``keys``: unsigned, or signed by another key. Each names the attribute.
    """
    present = {name: _text(h5, name) for name in fmt.SIGNATURE_ATTRS}
    if not any(p for p, _ in present.values()):
        if keys is not None:
            raise BankSignatureError(file, "the bank is not signed (no signature attributes); a trusted "
                                     "bank must be signed with `bankc sign`", key=f"/@{fmt.ATTR_SIGNATURE}")
        return Signature("unsigned")
    missing = [name for name in fmt.SIGNATURE_ATTRS if not present[name][0]]
    if missing == [fmt.ATTR_SIGNATURE_PUBLIC_KEY] and (present[fmt.ATTR_SIGNATURE_KEY][1] or "").startswith("sha256:"):
        raise BankSignatureError(file, "signed in the first signature form (bankc-bank-signature-1), which covers neither the format "
                                 "version nor the provenance and carries no public key: re-sign the bank "
                                 "with `bankc sign`", key=f"/@{fmt.ATTR_SIGNATURE_PUBLIC_KEY}")
    if missing:
        raise BankSignatureError(file, f"{BROKEN}incomplete: {', '.join(missing)} missing (the bank "
                                 f"carries {', '.join(n for n in fmt.SIGNATURE_ATTRS if n not in missing)})",
                                 key=f"/@{missing[0]}")
    algo = present[fmt.ATTR_SIGNATURE_ALGO][1]
    if algo != fmt.SIGNATURE_ALGO:
        raise BankSignatureError(file, f"{BROKEN}algorithm {algo!r}, expected {fmt.SIGNATURE_ALGO!r}",
                                 key=f"/@{fmt.ATTR_SIGNATURE_ALGO}")
    sig = _decoded(file, present[fmt.ATTR_SIGNATURE][1], fmt.ATTR_SIGNATURE, 64)
    pub = _decoded(file, present[fmt.ATTR_SIGNATURE_PUBLIC_KEY][1], fmt.ATTR_SIGNATURE_PUBLIC_KEY, 32)
    why = key_problem(pub)
    if why is not None:
        raise BankSignatureError(file, f"{BROKEN}the signing key is {why}",
                                 key=f"/@{fmt.ATTR_SIGNATURE_PUBLIC_KEY}")
    fp, named = fingerprint(pub), present[fmt.ATTR_SIGNATURE_KEY][1]
    if named != fp:
        raise BankSignatureError(file, f"{BROKEN}{fmt.ATTR_SIGNATURE_KEY} names {named!r}, the key the bank "
                                 f"carries is {fp}", key=f"/@{fmt.ATTR_SIGNATURE_KEY}")
    if h5.userblock_size:
        raise BankSignatureError(file, f"{BROKEN}the file has a {h5.userblock_size}-byte HDF5 user block, "
                                 "which no signature covers (bankc never writes one)",
                                 key=f"/@{fmt.ATTR_SIGNATURE}")
    why = scalar_problem(sig)
    if why is not None:
        raise BankSignatureError(file, f"{BROKEN}{why}", key=f"/@{fmt.ATTR_SIGNATURE}")
    InvalidSignature, _, Ed25519PublicKey = _crypto_for(file)
    try:
        Ed25519PublicKey.from_public_bytes(pub).verify(sig, fmt.signed_message(*signed_fields(h5)))
    except InvalidSignature:
        raise BankSignatureError(file, f"{BROKEN}it does not verify under the key the bank names ({fp}): "
                                 "the bank changed after signing (content, format version or provenance), "
                                 "or the signature is another bank's", key=f"/@{fmt.ATTR_SIGNATURE}") from None
    if keys is None:
        return Signature("unverified", fp)
    if any(_raw(k) == pub for k in keys):
        return Signature("verified", fp)
    raise BankSignatureError(file, f"signed by key {fp}, which is none of the {len(keys)} trusted key(s)",
                             key=f"/@{fmt.ATTR_SIGNATURE}")


def _crypto_for(file: str):
    """:func:`_crypto`, or the refusal of a signed bank whose signature cannot be checked here."""
    try:
        return _crypto()
    except ImportError:
        raise BankSignatureError(file, "the bank is signed, and checking its signature needs the "
                                 "'cryptography' package: pip install 'bankc[sign]' (or "
                                 "'bankc-runtime[sign]')", key=f"/@{fmt.ATTR_SIGNATURE}") from None
