"""Flight stage 1: bank.h5 -> :class:`Bank` (verified, read-only).

Order of checks in :func:`load_bank`, each failure its own :class:`bankc.errors.BankError`
subclass naming the file and, where one applies, the HDF5 key:

1. the file exists (``BankNotFoundError``) and is HDF5 (``BankNotHDF5Error``); its global
   heap collections (where variable-length strings live) are well formed, walked before
   libhdf5 parses them (``BankCorruptError``, :mod:`bankc.runtime.hdf5`); it opens;
2. root attributes: format name (``BankFormatError``), MAJOR.MINOR version (unknown
   major: ``BankVersionError`` naming the supported one; newer minor: a
   :class:`BankVersionWarning`, then loaded);
3. structure, before any data is read (``BankHostileError``, :func:`bankc.runtime.hdf5.scan`):
   links, virtual or external storage, filters, object counts, depth, and the declared
   sizes of datasets, attributes and chunks, each object counted once; then the size caps
   of :mod:`bankc.runtime.checks` on the declared shapes (``BankFormatError``); the
   signature (``BankSignatureError``, :mod:`bankc.runtime.trust`): a signature that does
   not hold is refused whatever ``trust`` says, and with ``trust=`` keys the bank must be
   signed by one of them;
4. layout (``BankFormatError``): every required element present, with the kind, shape
   (symbolic dimensions resolved consistently) and ``units`` of ``bankc.format.LAYOUT``;
   non-empty numeric arrays carry fletcher32;
5. data: chunk checksums on read and the content digest (``BankCorruptError``) over the
   paths of the root attribute ``content_digest_items``, which must list every digested
   layout element present (elements this reader does not know are read generically);
6. meaning (``BankFormatError``): :class:`Bank` checks what the content means
   (:mod:`bankc.runtime.checks`): models, controllers, weights, the torque set against
   the rotors, the envelope, the reduction, and the size caps.
"""

from __future__ import annotations

import os
import re
import warnings

import numpy as np

from bankc import format as fmt
from bankc.errors import (
    BankCorruptError,
    BankcTypeError,
    BankcValueError,
    BankError,
    BankFormatError,
    BankNotFoundError,
    BankNotHDF5Error,
    BankVersionError,
)
from bankc.runtime.bank import SWITCHING_MODES, Bank
from bankc.runtime.checks import beyond_caps
from bankc.runtime.hdf5 import (
    H5_ERRORS,
    MAX_DATASET_BYTES,
    MAX_DEPTH,
    MAX_OBJECTS,
    MAX_TOTAL_BYTES,
    check_global_heaps,
    scan,
)
from bankc.runtime.trust import Signature, check_signature, trusted_keys

__all__ = ["Bank", "load_bank", "load_bank_signed", "as_bank", "BankVersionWarning", "MAX_DATASET_BYTES",
           "MAX_TOTAL_BYTES", "MAX_DEPTH", "MAX_OBJECTS", "SWITCHING_MODES"]


class BankVersionWarning(UserWarning):
    """The bank's minor format version is newer than this reader's; it was loaded anyway."""



def _parse_version(file: str, text) -> tuple[int, int]:
    if isinstance(text, bytes):
        text = text.decode("utf-8", "replace")
    m = re.fullmatch(r"(\d+)\.(\d+)", str(text))
    if m is None:
        raise BankFormatError(file, f"format version {text!r} is not MAJOR.MINOR",
                              key=f"/@{fmt.ATTR_VERSION}")
    return int(m.group(1)), int(m.group(2))


def _dims(file: str, item: fmt.Item, shape: tuple, bound: dict) -> None:
    """Check ``shape`` against the symbolic shape of ``item``, binding symbols in ``bound``."""
    if len(shape) != len(item.shape):
        raise BankFormatError(file, f"wrong rank; expected shape {item.shape} instead of {shape}",
                              key=item.path)
    for sym, got in zip(item.shape, shape):
        if isinstance(sym, int):
            if got != sym:
                raise BankFormatError(file, f"wrong shape; expected {item.shape} instead of {shape}",
                                      key=item.path)
            continue
        m = re.fullmatch(r"(\d*)(\w+)", sym)
        coef, name = int(m.group(1) or 1), m.group(2)
        if got % coef:
            raise BankFormatError(file, f"dimension {sym} = {got} is not a multiple of {coef}",
                                  key=item.path)
        val = got // coef
        if name in bound and bound[name] != val:
            raise BankFormatError(
                file, f"dimension {name} is {val} here but {bound[name]} elsewhere "
                f"(shape {shape}, expected {item.shape})", key=item.path)
        bound[name] = val


def _kind_ok(kind: str, dtype, h5py) -> bool:
    if kind == "str":
        return h5py.check_string_dtype(dtype) is not None
    if kind == "bool":
        return dtype.kind == "b"
    if kind == "i8":
        return dtype.kind in "iu"
    return dtype.kind in "fiu"  # f8 (integers widen exactly)


def _read_item(file: str, item: fmt.Item, objects: dict, h5py, bound: dict):
    """Value of one layout item, or KeyError when absent."""
    obj_path, attr = fmt.split_path(item.path)
    obj = objects.get(obj_path)
    if obj is None:
        raise KeyError(item.path)
    if attr is not None:
        if attr not in obj.attrs:
            raise KeyError(item.path)
        aid = obj.attrs.get_id(attr)
        if not _kind_ok(item.kind, aid.dtype, h5py):
            raise BankFormatError(file, f"expected kind {item.kind}, found dtype {aid.dtype}", key=item.path)
        _dims(file, item, tuple(aid.shape or ()), bound)
        value = obj.attrs[attr]
    else:
        if not isinstance(obj, h5py.Dataset):
            raise BankFormatError(file, "expected a dataset, found a group", key=item.path)
        if not _kind_ok(item.kind, obj.dtype, h5py):
            raise BankFormatError(file, f"expected kind {item.kind}, found dtype {obj.dtype}", key=item.path)
        _dims(file, item, tuple(obj.shape), bound)
        units = obj.attrs.get("units")
        if isinstance(units, bytes):
            units = units.decode("utf-8", "replace")
        if units != item.units:
            raise BankFormatError(file, f"units {units!r}, expected {item.units!r}", key=item.path)
        if item.kind != "str" and obj.ndim > 0 and obj.size > 0 and not obj.fletcher32:
            raise BankFormatError(file, "numeric array without the fletcher32 checksum", key=item.path)
        value = obj.asstr()[()] if item.kind == "str" else obj[()]
    if item.kind == "str" and isinstance(value, bytes):
        value = value.decode("utf-8")
    if item.kind != "str" and isinstance(value, (np.ndarray, np.generic)) and value.dtype.kind in "iuf":
        # the layout's type, for arrays and scalars alike (an f4 or i4 value widens exactly)
        value = value.astype("<f8" if item.kind == "f8" else "<i8", copy=False)
    return value


def _digest_items(file: str, h5, h5py, values: dict) -> list[str]:
    """The root attribute ``content_digest_items``, checked to cover this reader's digested items."""
    key = f"/@{fmt.ATTR_DIGEST_ITEMS}"
    if fmt.ATTR_DIGEST_ITEMS not in h5.attrs:
        raise BankFormatError(file, "list of digested items missing", key=key)
    aid = h5.attrs.get_id(fmt.ATTR_DIGEST_ITEMS)
    if h5py.check_string_dtype(aid.dtype) is None or len(aid.shape or ()) != 1:
        raise BankFormatError(file, f"expected a 1-D array of strings, found dtype {aid.dtype} "
                              f"shape {aid.shape}", key=key)
    listed = [p.decode("utf-8") if isinstance(p, bytes) else str(p) for p in h5.attrs[fmt.ATTR_DIGEST_ITEMS]]
    own = {f"/@{fmt.ATTR_DIGEST}", key, *(f"/@{a}" for a in fmt.SIGNATURE_ATTRS)}
    for p in listed:
        if not p.startswith("/") or p in own:
            raise BankFormatError(file, f"{p!r} cannot be a digested item", key=key)
    if len(set(listed)) != len(listed):
        raise BankFormatError(file, "digested items listed twice", key=key)
    for it in fmt.LAYOUT:
        if it.digest and it.path in values and it.path not in listed:
            raise BankCorruptError(file, f"{it.path} is left out of the content digest", key=key)
    return sorted(listed)


def _declared_sizes(file: str, objects: dict, h5py) -> None:
    """The size caps of :mod:`bankc.runtime.checks` on the *declared* shapes (and the horizon
    and envelope-kind attributes), before any data is read: a bank too large to fly is refused
    without reading it (a 4097-point list envelope declares 270 MB of gap matrices). Each
    symbol takes its largest declared value; inconsistent shapes are refused later (step 4)."""
    dims: dict = {}
    for item in fmt.LAYOUT:
        obj_path, attr = fmt.split_path(item.path)
        obj = objects.get(obj_path)
        try:
            if attr is None:
                shape = obj.shape if isinstance(obj, h5py.Dataset) else None
            else:
                shape = obj.attrs.get_id(attr).shape if obj is not None and attr in obj.attrs else None
        except H5_ERRORS:
            continue
        if shape is None or len(shape) != len(item.shape):
            continue
        for sym, got in zip(item.shape, shape):
            if isinstance(sym, str):
                m = re.fullmatch(r"(\d*)(\w+)", sym)
                dims[m.group(2)] = max(dims.get(m.group(2), 0), int(got) // int(m.group(1) or 1))
    small = {}
    for path in ("/controllers@horizon", "/envelope@kind"):  # read only when of the layout's kind
        obj_path, attr = fmt.split_path(path)
        obj = objects.get(obj_path)
        try:
            aid = obj.attrs.get_id(attr) if obj is not None and attr in obj.attrs else None
            if aid is not None and aid.shape == () and _kind_ok(fmt.BY_PATH[path].kind, aid.dtype, h5py):
                small[path] = obj.attrs[attr]
        except H5_ERRORS:
            continue
    horizon = small.get("/controllers@horizon")
    if isinstance(horizon, (int, np.integer)):
        dims["N"] = max(dims.get("N", 0), int(horizon))
    kind = small.get("/envelope@kind")
    kind = kind.decode("utf-8", "replace") if isinstance(kind, bytes) else kind
    over = beyond_caps(dims, kind if isinstance(kind, str) else "grid")
    if over is not None:
        raise BankFormatError(file, f"declared size {over[1]} exceeds the cap {over[2]} "
                              "(bankc.runtime.checks.CAPS)", key=fmt.BY_FIELD[over[0]].path)


def _read_other(file: str, path: str, objects: dict, h5py):
    """Value of a digested element this reader's layout does not know (dataset or attribute)."""
    obj_path, attr = fmt.split_path(path)
    obj = objects.get(obj_path)
    if obj is None or (attr is not None and attr not in obj.attrs):
        raise BankCorruptError(file, f"listed in {fmt.ATTR_DIGEST_ITEMS} but absent", key=path)
    if attr is None and not isinstance(obj, h5py.Dataset):
        raise BankFormatError(file, f"listed in {fmt.ATTR_DIGEST_ITEMS} but a group", key=path)
    dtype = obj.attrs.get_id(attr).dtype if attr is not None else obj.dtype
    is_str = h5py.check_string_dtype(dtype) is not None
    if not is_str and dtype.kind not in "biuf":
        raise BankFormatError(file, f"dtype {dtype} cannot be digested", key=path)
    if attr is not None:
        return obj.attrs[attr]
    return obj.asstr()[()] if is_str else obj[()]


class _At:
    """The HDF5 key :func:`load_bank` is reading (None between elements)."""

    key = None


def _preflight(file: str, h5py) -> None:
    """Exists, is a regular HDF5 file, and its global heaps are well formed (before h5py
    walks them: libhdf5 can loop forever on a malformed one)."""
    if not os.path.exists(file):
        raise BankNotFoundError(file, "no such file")
    if not os.path.isfile(file):
        raise BankNotHDF5Error(file, "not a bankc bank: not a regular file"
                               + (" (a directory)" if os.path.isdir(file) else ""))
    try:
        is_h5 = h5py.is_hdf5(file)
    except OSError as exc:
        raise BankCorruptError(file, f"cannot be read: {exc}") from None
    if not is_h5:
        raise BankNotHDF5Error(file, "not a bankc bank: not an HDF5 file (no HDF5 signature)")
    try:
        check_global_heaps(file)
    except OSError as exc:
        if isinstance(exc, BankError):
            raise
        raise BankCorruptError(file, f"cannot be read: {exc}") from None


def _text_attr(h5, name: str):
    value = h5.attrs.get(name)
    return value.decode("utf-8", "replace") if isinstance(value, bytes) else value


def foreign_format(name) -> str:
    """What a file whose root attribute ``format`` is ``name`` (None: absent) is, in words."""
    if name is None:
        return (f"not a bankc bank: it has no root attribute '{fmt.ATTR_FORMAT}' (a bank's is "
                f"'{fmt.FORMAT_NAME}')")
    return f"not a bankc bank: format is '{name}', expected '{fmt.FORMAT_NAME}'"


def _format_version(file: str, h5, at: _At) -> str:
    """The root's format name and "MAJOR.MINOR" version, checked (a newer minor warns)."""
    at.key = f"/@{fmt.ATTR_FORMAT}"
    name = _text_attr(h5, fmt.ATTR_FORMAT)
    if name != fmt.FORMAT_NAME:
        raise BankFormatError(file, foreign_format(name), key=at.key)
    at.key = f"/@{fmt.ATTR_VERSION}"
    if fmt.ATTR_VERSION not in h5.attrs:
        raise BankFormatError(file, "format version missing", key=at.key)
    major, minor = _parse_version(file, h5.attrs[fmt.ATTR_VERSION])
    my_minor = int(fmt.FORMAT_VERSION.split(".")[1])
    if major != fmt.SUPPORTED_MAJOR:
        raise BankVersionError(
            file, f"format version {major}.{minor} is not supported; this bankc reads "
            f"format {fmt.SUPPORTED_MAJOR}.x (up to {fmt.FORMAT_VERSION}): rebuild the bank "
            f"with this bankc or use a bankc that reads {major}.x", key=at.key)
    if minor > my_minor:
        warnings.warn(f"{file}: bank format {major}.{minor} is newer than this reader's "
                      f"{fmt.FORMAT_VERSION}; elements it does not know are ignored",
                      BankVersionWarning, stacklevel=3)
    at.key = None
    return f"{major}.{minor}"


def _stored_digest(file: str, h5, at: _At) -> str:
    """The content digest the root claims (its algorithm checked)."""
    at.key = f"/@{fmt.ATTR_DIGEST_ALGO}"
    algo = _text_attr(h5, fmt.ATTR_DIGEST_ALGO)
    if algo != fmt.DIGEST_ALGO:
        raise BankFormatError(file, f"digest algorithm {algo!r}, expected {fmt.DIGEST_ALGO!r}", key=at.key)
    at.key = f"/@{fmt.ATTR_DIGEST}"
    digest = _text_attr(h5, fmt.ATTR_DIGEST)
    if not isinstance(digest, str):
        raise BankFormatError(file, "content digest missing", key=at.key)
    return digest


def _read_layout(file: str, objects: dict, h5py, at: _At) -> dict:
    """Every element of :data:`bankc.format.LAYOUT` present in the file (required ones must
    be), checked for kind, shape and units; the arrays' N agrees with the horizon."""
    values: dict = {}
    bound: dict = {}
    for item in fmt.LAYOUT:
        at.key = item.path
        try:
            values[item.path] = _read_item(file, item, objects, h5py, bound)
        except KeyError:
            if item.required:
                raise BankFormatError(file, "required element missing", key=item.path) from None
    at.key = f"/@{fmt.ATTR_DIGEST}"
    horizon = int(values["/controllers@horizon"])
    if "N" in bound and bound["N"] != horizon:
        raise BankFormatError(file, f"horizon attribute is {horizon} but the arrays have "
                              f"N = {bound['N']}", key="/controllers@horizon")
    return values


def _verify_digest(file: str, h5, h5py, objects: dict, values: dict, digest: str, at: _At) -> None:
    """The canonical digest of the items the root lists equals the stored one."""
    listed = _digest_items(file, h5, h5py, values)
    digested = {}
    for path in listed:
        at.key = path
        digested[path] = values[path] if path in values else _read_other(file, path, objects, h5py)
    at.key = f"/@{fmt.ATTR_DIGEST}"
    actual = fmt.canonical_digest(digested, listed)
    if actual != digest:
        raise BankCorruptError(file, f"content digest mismatch: the file records {digest[:16]}..., "
                               f"its content hashes to {actual[:16]}...", key=at.key)


def load_bank(path, *, trust=None) -> Bank:
    """Load and verify a bank file (:func:`load_bank_signed` without the signature state).

    Parameters
    ----------
    path : str or os.PathLike
        The bank (HDF5, ``bankc.format`` layout).
    trust : bytes, str, os.PathLike, or a list of these, optional
        Trusted ed25519 public keys (32 raw bytes, or PEM / OpenSSH public key files; see
        :func:`bankc.runtime.trust.trusted_keys`): the bank must be signed by one of them
        (``bankc sign``), checked before any data is read. None (default): an unsigned bank
        loads; a signed one loads when its signature holds under the key it carries
        (``cryptography`` is imported only for a signed bank or with ``trust``).

    Returns
    -------
    Bank
        Read-only arrays.

    Raises
    ------
    BankNotFoundError, BankNotHDF5Error, BankCorruptError, BankFormatError,
    BankVersionError, BankHostileError
        See the module docstring; every one names the file (and the key).
    BankSignatureError
        A signature that does not hold (``signature broken: ...``: edited after signing,
        malformed, a degenerate key, a user block), or one of the first form (signature-1); with
        ``trust``: no signature, or one by a key not trusted.
    BankcValueError
        With ``trust``: an unusable key (raised before the file is opened).

    Warns
    -----
    BankVersionWarning
        The file's minor version is newer than this reader's.
    """
    return load_bank_signed(path, trust=trust)[0]


def load_bank_signed(path, *, trust=None) -> tuple[Bank, Signature]:
    """:func:`load_bank`, and what it found about the signature (one read of the file).

    Returns
    -------
    (Bank, bankc.runtime.trust.Signature)
        The signature's state (``"unsigned"``, ``"verified"`` by a trusted key, or
        ``"unverified"``: intact, no ``trust`` given) and the signing key's fingerprint.
    """
    import h5py

    keys = None if trust is None else trusted_keys(trust)
    file = os.fspath(path)
    _preflight(file, h5py)
    at = _At()  # the element being read, for the message of an unexpected low-level error
    try:
        with h5py.File(file, "r", locking=False) as h5:
            version = _format_version(file, h5, at)
            objects = scan(file, h5, h5py)
            _declared_sizes(file, objects, h5py)
            digest = _stored_digest(file, h5, at)
            at.key = f"/@{fmt.ATTR_SIGNATURE}"  # the claimed digest is signed; _verify_digest checks it
            signature = check_signature(file, h5, keys)
            values = _read_layout(file, objects, h5py, at)
            _verify_digest(file, h5, h5py, objects, values, digest, at)
            at.key = None
            values.update(_root_values(h5))
            unknown = _unknown(objects, h5, h5py)
    except BankError:
        raise
    except (OSError, KeyError, ValueError, RuntimeError, TypeError, AttributeError, IndexError) as exc:
        where = f" while reading {at.key}" if at.key else ""
        raise BankCorruptError(file, f"unreadable{where}: {type(exc).__name__}: {exc}", key=at.key) from None
    bank = Bank.from_values(values, file=file, format_version=version, content_digest=digest, unknown=unknown)
    return bank, signature


def as_bank(bank, trust=None) -> Bank:
    """A :class:`Bank` from a Bank or the path of a bank file (what ``MMPC(bank)`` takes).

    A path is loaded with :func:`load_bank` (``trust`` passed on); ``trust`` with a Bank
    already loaded is refused: its file's signature can only be checked when it is read.

    Raises
    ------
    BankError, BankcValueError
        As :func:`load_bank`; ``trust`` given with a Bank.
    BankcTypeError
        Neither a Bank nor a path.
    """
    if isinstance(bank, (str, os.PathLike)):
        return load_bank(bank, trust=trust)
    if not isinstance(bank, Bank):
        raise BankcTypeError(f"bank must be a Bank or a path, got {type(bank).__name__}")
    if trust is not None:
        raise BankcValueError("trust: a Bank is already loaded; give the bank's path, or load it "
                              "with load_bank(path, trust=...)")
    return bank


def _root_values(h5) -> dict:
    """The root attributes the format defines, keyed ``/@name`` (text decoded)."""
    out = {}
    for name in (fmt.ATTR_FORMAT, fmt.ATTR_VERSION, fmt.ATTR_DIGEST, fmt.ATTR_DIGEST_ALGO, fmt.ATTR_DIGEST_ITEMS):
        v = h5.attrs.get(name)
        if isinstance(v, bytes):
            v = v.decode("utf-8", "replace")
        elif isinstance(v, np.ndarray) and v.dtype.kind in "OS":
            v = tuple(x.decode("utf-8", "replace") if isinstance(x, bytes) else str(x) for x in v)
        out[f"/@{name}"] = v
    return out


def _unknown(objects: dict, h5, h5py) -> tuple:
    """HDF5 paths (``/g/d``, ``/g@a``) the file holds that the layout does not define (a newer
    minor version's elements, or anything else), for review tools; ``units``/``doc`` of
    datasets and the format's root attributes are known."""
    known = {"/"}
    for it in fmt.LAYOUT:
        parts = fmt.split_path(it.path)[0].strip("/").split("/")
        known.update("/" + "/".join(parts[:k]) for k in range(1, len(parts) + 1))
    root = {fmt.ATTR_FORMAT, fmt.ATTR_VERSION, fmt.ATTR_DIGEST, fmt.ATTR_DIGEST_ALGO, fmt.ATTR_DIGEST_ITEMS,
            *fmt.SIGNATURE_ATTRS}
    out = [f"/@{a}" for a in h5.attrs if a not in root]
    names: dict = {}  # attribute names of each object, listed once however many links reach it
    for path, obj in objects.items():
        if path == "/":
            continue
        if path not in known:
            out.append(path)
        allowed = {"units", "doc"} if isinstance(obj, h5py.Dataset) else set()
        if obj.id not in names:
            names[obj.id] = list(obj.attrs)  # 5 ms for an object with dense attribute storage
        out += [f"{path}@{a}" for a in names[obj.id] if a not in allowed and f"{path}@{a}" not in fmt.BY_PATH]
    return tuple(sorted(out))
