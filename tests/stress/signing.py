"""Signing campaign: forged and damaged signatures of signed banks; every one refused.

The committed banks are signed with a key A (``bankc.compile.sign.sign_bank``); each case is
a copy of one of them edited with plain h5py, in five families:

* ``stripped``: the signature attributes removed, all four or some of them;
* ``swapped``: the signature attributes of another bank (signed by A, or by a key B)
  copied onto this one (B's signature of ``tuned`` onto ``tuned`` itself would be a genuine
  signature by B, not a swap: left out);
* ``stale``: the bank edited after signing and its content digest recomputed (a digested
  element, drawn at random), or an element outside the digest the signature covers:
  ``format_version``, a provenance attribute changed, added or removed, the digested item
  list reordered;
* ``degenerate-key``: the bank's public key replaced by each of the 14 encodings of the 8
  points of small order (with both sign bits) and of the non-canonical ones (y >= p), its
  fingerprint updated, under the signature ``R = identity, S = 0`` (which verifies every
  message under the identity key) or the original one; and each of them as the trusted key;
* ``malformed``: base64 that is bad (characters outside the alphabet, missing or extra
  padding, spaces, non-canonical trailing bits), of a wrong length, a wrong algorithm name,
  attributes that are not scalar strings, a fingerprint that does not match, S + L (a
  malleated signature), an HDF5 user block.

Each case is loaded with ``load_bank(case, trust=[A])`` and with ``load_bank(case)``.
Accepted means a Bank came back: with the trusted key that is a forgery accepted; without
one it is a broken signature not noticed, except for a bank stripped of every signature
attribute, which is an unsigned bank and loads without ``trust`` by design (only a trusted
key can tell that a signature is missing; counted apart). A degenerate trusted key must be
refused as the caller's error (``BankcValueError``). Control: the genuine signed banks load
both ways, so the refusals are not of everything.

Run::

    python -m tests.stress.signing --n 1000 --seed 7 --out benchmarks/results/reliability-signing.txt
"""

from __future__ import annotations

import base64
import shutil
import sys
import tempfile
import time
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from bankc import format as fmt

from .common import ROOT, publish, script_parser, table

BANKS = ("paper", "tuned", "tuned-odd", "flight")
FAMILIES = ("stripped", "swapped", "stale", "degenerate-key", "malformed")
P = 2**255 - 19
L = 2**252 + 27742317777372353535851937790883648493


def _le(n: int) -> bytes:
    return n.to_bytes(32, "little")


#: The small-order points of edwards25519 as libsodium lists them (``ge25519_has_small_order``
#: in ed25519_ref10.c: y = 0, 1, the two order-8 y, p - 1, and the unreduced p, p + 1), each
#: with the sign bit clear and set: 14 encodings, every one refused as a key.
_SMALL_Y = (
    ("order 4 (y = 0)", 0), ("identity (y = 1)", 1),
    ("order 8", 2707385501144840649318225287225658788936804267575313519463743609750303402022),
    ("order 8", 55188659117513257062467267217118295137698188065244968500265048394206261417927),
    ("order 2 (y = p - 1)", P - 1), ("y = p (0, unreduced)", P), ("y = p + 1 (1, unreduced)", P + 1),
)
SMALL_ORDER_KEYS = tuple((f"{name}, sign {sign}", _le(y | (sign << 255))) for name, y in _SMALL_Y for sign in (0, 1))
IDENTITY = _le(1)
#: R = identity, S = 0: verifies every message under the identity key.
IDENTITY_FORGERY = IDENTITY + bytes(32)


def fingerprint(raw: bytes) -> str:
    """OpenSSH's SHA256 fingerprint of a raw ed25519 key (independent of bankc)."""
    import hashlib

    blob = b"".join(len(x).to_bytes(4, "big") + x for x in (b"ssh-ed25519", raw))
    return "SHA256:" + base64.b64encode(hashlib.sha256(blob).digest()).decode().rstrip("=")


@dataclass
class Keys:
    """Two ed25519 key pairs (A signs the banks, B is another signer) and their raw public keys."""

    a_private: Path
    b_private: Path
    a_raw: bytes
    b_raw: bytes

    @classmethod
    def make(cls, folder: Path) -> "Keys":
        from bankc.compile.sign import generate_key

        raws = []
        for name in ("a", "b"):
            _, pub, _ = generate_key(folder / name)
            raws.append(_raw_of(pub))
        return cls(folder / "a", folder / "b", *raws)


def _raw_of(public_file: Path) -> bytes:
    from cryptography.hazmat.primitives import serialization

    key = serialization.load_ssh_public_key(public_file.read_bytes())
    return key.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)


def signed_banks(folder: Path, keys: Keys) -> dict:
    """name -> path of each committed bank signed by A, and ``tuned@B`` signed by B."""
    from bankc.compile.sign import sign_bank

    out = {}
    for name in BANKS:
        out[name] = folder / f"{name}.h5"
        sign_bank(ROOT / "banks" / f"{name}.h5", keys.a_private, out[name])
    out["tuned@B"] = folder / "tuned-b.h5"
    sign_bank(ROOT / "banks" / "tuned.h5", keys.b_private, out["tuned@B"])
    return out


# --- edits ---------------------------------------------------------------------------------

def _listed(f) -> list:
    return [x.decode() if isinstance(x, bytes) else str(x) for x in f.attrs[fmt.ATTR_DIGEST_ITEMS]]


def recompute_digest(path: Path) -> None:
    """The content digest of the file's listed items, recomputed and stored (a forger's step)."""
    if str(ROOT / "tests") not in sys.path:
        sys.path.insert(0, str(ROOT / "tests"))
    from helpers.h5 import read_bank_h5

    vals, _ = read_bank_h5(path)
    with h5py.File(path, "r+") as f:
        listed = _listed(f)
        for p in listed:  # an element the layout does not know
            if p not in vals:
                obj, attr = fmt.split_path(p)
                vals[p] = f[obj].attrs[attr] if attr else f[obj][()]
        f.attrs[fmt.ATTR_DIGEST] = fmt.canonical_digest(vals, listed)


def change_element(f, path: str, rng) -> bool:
    """Change one digested element a little (False if it cannot be changed)."""
    obj, attr = fmt.split_path(path)
    if attr is not None:
        old = f[obj].attrs[attr]
        if isinstance(old, (bytes, str)):
            f[obj].attrs[attr] = (old.decode() if isinstance(old, bytes) else old) + " "
        elif isinstance(old, (bool, np.bool_)):
            f[obj].attrs[attr] = not old
        else:
            f[obj].attrs[attr] = old + 1
        return True
    ds = f[obj]
    if h5py.check_string_dtype(ds.dtype):
        ds[()] = ds.asstr()[()] + " "
        return True
    if ds.size == 0:
        return False
    index = tuple(int(rng.integers(n)) for n in ds.shape)
    if ds.dtype.kind == "b":
        ds[index] = not ds[index]
    else:
        v = ds[index]
        ds[index] = v + (1 if ds.dtype.kind in "iu" else 1e-9 * max(1.0, abs(float(v)))) if np.isfinite(v) else 0.5
    return True


def set_attr(f, name: str, value) -> None:
    if name in f.attrs:
        del f.attrs[name]
    if value is not None:
        f.attrs[name] = value


def b64(raw: bytes) -> str:
    return base64.b64encode(raw).decode()


# --- the cases -----------------------------------------------------------------------------

@dataclass
class Case:
    family: str
    what: str
    path: Path
    stripped_all: bool = False


def _copy(src: Path, folder: Path, i: int) -> Path:
    dst = folder / f"case{i}.h5"
    shutil.copyfile(src, dst)
    return dst


def cases(folder: Path, banks: dict, n: int, seed: int):
    """Yield every case (the fixed ones, then ``n`` drawn ones); each file is written fresh."""
    rng = np.random.default_rng(seed)
    i = 0
    names = list(BANKS)

    def new(name):
        nonlocal i
        i += 1
        return _copy(banks[name], folder, i)

    for name in names:  # stripped: all, and every non-empty proper subset of the four attributes
        for mask in range(1, 16):
            drop = [a for k, a in enumerate(fmt.SIGNATURE_ATTRS) if mask >> k & 1]
            p = new(name)
            with h5py.File(p, "r+") as f:
                for a in drop:
                    del f.attrs[a]
            yield Case("stripped", f"{'all' if mask == 15 else '+'.join(drop)} removed", p, mask == 15)
    for name in names:  # swapped: another bank's signature attributes (by A, or by B)
        for other in [o for o in names if o != name] + (["tuned@B"] if name != "tuned" else []):
            p = new(name)
            with h5py.File(banks[other], "r") as g:
                attrs = {a: g.attrs[a] for a in fmt.SIGNATURE_ATTRS}
            with h5py.File(p, "r+") as f:
                for a, v in attrs.items():
                    f.attrs[a] = v
            yield Case("swapped", f"signature of {other}", p)
    for name in names:  # stale: what lies outside the digest but under the signature
        for what, edit in _stale_edits():
            p = new(name)
            with h5py.File(p, "r+") as f:
                edit(f)
            yield Case("stale", what, p)
    for name in names[:2]:  # degenerate keys in the bank, with the identity forgery or the old signature
        for label, raw in SMALL_ORDER_KEYS:
            for sig_kind in ("identity forgery", "original signature"):
                p = new(name)
                with h5py.File(p, "r+") as f:
                    f.attrs[fmt.ATTR_SIGNATURE_PUBLIC_KEY] = b64(raw)
                    f.attrs[fmt.ATTR_SIGNATURE_KEY] = fingerprint(raw)
                    if sig_kind == "identity forgery":
                        f.attrs[fmt.ATTR_SIGNATURE] = b64(IDENTITY_FORGERY)
                yield Case("degenerate-key", f"{label}, {sig_kind}", p)
        p = new(name)  # the identity key and its forgery over an edited bank (the attack it enables)
        with h5py.File(p, "r+") as f:
            f["/switching"].attrs["lam"] = 0.123
            f.attrs[fmt.ATTR_SIGNATURE_PUBLIC_KEY] = b64(IDENTITY)
            f.attrs[fmt.ATTR_SIGNATURE_KEY] = fingerprint(IDENTITY)
            f.attrs[fmt.ATTR_SIGNATURE] = b64(IDENTITY_FORGERY)
        recompute_digest(p)
        yield Case("degenerate-key", "identity key and forgery over an edited, re-digested bank", p)
    for name in names:
        for what, edit in _malformed_edits():
            p = new(name)
            with h5py.File(p, "r+") as f:
                edit(f)
            yield Case("malformed", what, p)
        p = new(name)
        _with_userblock(p)
        yield Case("malformed", "an HDF5 user block of 512 junk bytes", p)
    for k in range(n):  # drawn: a digested element changed, the digest recomputed; or random bytes
        name = names[int(rng.integers(len(names)))]
        p = new(name)
        if k % 2 == 0:
            with h5py.File(p, "r+") as f:
                listed = _listed(f)
                path = listed[int(rng.integers(len(listed)))]
                changed = change_element(f, path, rng)
            if not changed:
                continue
            recompute_digest(p)
            yield Case("stale", f"digested {path} changed, digest recomputed", p)
        else:
            attr = (fmt.ATTR_SIGNATURE, fmt.ATTR_SIGNATURE_PUBLIC_KEY)[int(rng.integers(2))]
            size = int(rng.integers(0, 100))
            junk = rng.bytes(size)
            text = b64(junk) if rng.random() < 0.5 else junk.decode("latin-1").replace("\0", "")
            with h5py.File(p, "r+") as f:
                set_attr(f, attr, text)
            yield Case("malformed", f"{attr}: random {size} bytes{' in base64' if text.isascii() else ''}", p)


def _stale_edits():
    def version(v):
        return lambda f: set_attr(f, fmt.ATTR_VERSION, v)

    def prov(name, v):
        return lambda f: set_attr(f["/provenance"], name, v)

    def reorder(f):
        items = _listed(f)
        f.attrs[fmt.ATTR_DIGEST_ITEMS] = np.array(items[::-1], dtype=h5py.string_dtype())

    def digest_algo(f):
        f.attrs[fmt.ATTR_DIGEST_ALGO] = fmt.DIGEST_ALGO + " "

    return [("format_version 1.2 -> 1.1", version("1.1")), ("format_version 1.2 -> 1.9", version("1.9")),
            ("provenance created_utc changed", prov("created_utc", "1970-01-01T00:00:00+00:00")),
            ("provenance bankc_version changed", prov("bankc_version", "9.9.9")),
            ("provenance hdf5_version removed", prov("hdf5_version", None)),
            ("provenance attribute added", prov("operator", "someone else")),
            ("content_digest_items reordered", reorder),
            ("content_digest_algorithm changed", digest_algo)]


def _malformed_edits():
    def attr(name, value):
        return lambda f: set_attr(f, name, value)

    def mutate(name, fn):
        def edit(f):
            text = f.attrs[name]
            f.attrs[name] = fn(text.decode() if isinstance(text, bytes) else str(text))
        return edit

    def malleate(f):
        sig = base64.b64decode(f.attrs[fmt.ATTR_SIGNATURE])
        s = int.from_bytes(sig[32:], "little") + L
        f.attrs[fmt.ATTR_SIGNATURE] = b64(sig[:32] + s.to_bytes(32, "little"))

    def trailing_bits(t):  # the last base64 digit's unused bits set: decodes to the same bytes
        alphabet = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/"
        body = t.rstrip("=")
        return body[:-1] + alphabet[alphabet.index(body[-1]) | 1] + t[len(body):]

    out = []
    for name in (fmt.ATTR_SIGNATURE, fmt.ATTR_SIGNATURE_PUBLIC_KEY):
        size = 64 if name == fmt.ATTR_SIGNATURE else 32
        out += [(f"{name}: a character outside base64", mutate(name, lambda t: "!" + t[1:])),
                (f"{name}: padding removed", mutate(name, lambda t: t.rstrip("="))),
                (f"{name}: padding added", mutate(name, lambda t: t + "==")),
                (f"{name}: a space inside", mutate(name, lambda t: t[:10] + " " + t[10:])),
                (f"{name}: a newline at the end", mutate(name, lambda t: t + "\n")),
                (f"{name}: non-canonical trailing bits", mutate(name, trailing_bits)),
                (f"{name}: hex instead of base64", attr(name, "ab" * size))]
        for n in (0, 1, size - 1, size + 1, 2 * size):
            out.append((f"{name}: {n} bytes", attr(name, b64(bytes(k % 256 for k in range(n))))))
    for value in ("Ed25519", "ed25519 ", "ed448", "rsa", "", "sha256"):
        out.append((f"signature_algorithm {value!r}", attr(fmt.ATTR_SIGNATURE_ALGO, value)))
    for name in fmt.SIGNATURE_ATTRS:
        out += [(f"{name}: an integer", attr(name, 7)), (f"{name}: a float", attr(name, 1.5)),
                (f"{name}: a 1-D array of strings", attr(name, np.array(["a", "b"], dtype=h5py.string_dtype()))),
                (f"{name}: opaque bytes", attr(name, np.void(b"\x00" * 8)))]
    out += [("signature_key names another key", attr(fmt.ATTR_SIGNATURE_KEY, fingerprint(bytes(range(32))))),
            ("signature_key in the old sha256:hex form", attr(fmt.ATTR_SIGNATURE_KEY, "sha256:" + "0" * 64)),
            ("S + L (a malleated signature)", malleate)]
    return out


def _with_userblock(path: Path) -> None:
    """Rewrite ``path`` with a 512-byte user block of junk before the superblock (h5jam's job)."""
    tmp = path.with_suffix(".ub")
    with h5py.File(path, "r") as src, h5py.File(tmp, "w", userblock_size=512) as dst:
        for name in src:
            src.copy(src[name], dst, name=name)
        for k, v in src.attrs.items():
            dst.attrs[k] = v
    with open(tmp, "r+b") as fh:
        fh.write(b"#!/bin/sh\necho forged\n".ljust(512, b"\0"))
    tmp.replace(path)


# --- the run ---------------------------------------------------------------------------------

def _try(path: Path, trust):
    """("accepted", None) or ("refused", "ErrorClass [key]")."""
    from bankc.errors import BankcValueError, BankError
    from bankc.runtime import BankVersionWarning, load_bank

    try:
        with warnings.catch_warnings():  # a forged format_version 1.9 warns before it is refused
            warnings.simplefilter("ignore", BankVersionWarning)
            load_bank(path, trust=trust)
    except BankError as exc:
        return "refused", f"{type(exc).__name__} [{exc.key}]"
    except BankcValueError as exc:
        return "refused", f"BankcValueError: {exc}"[:60]
    return "accepted", None


@dataclass
class Result:
    n: int
    seed: int
    seconds: float = 0.0
    tried: Counter = field(default_factory=Counter)
    accepted_trusted: Counter = field(default_factory=Counter)
    accepted_untrusted: Counter = field(default_factory=Counter)
    unsigned_loads: int = 0
    refusals: Counter = field(default_factory=Counter)
    unnamed: int = 0
    trust_refused: int = 0
    trust_tried: int = 0
    control: list = field(default_factory=list)
    examples: list = field(default_factory=list)

    @property
    def accepted(self) -> int:
        return sum(self.accepted_trusted.values()) + sum(self.accepted_untrusted.values())

    def report(self) -> str:
        total = sum(self.tried.values())
        rows = [(fam, self.tried[fam], self.accepted_trusted[fam], self.accepted_untrusted[fam])
                for fam in FAMILIES]
        lines = [f"signing: {total} forged or damaged signatures of the 4 committed banks signed by key A, "
                 f"seed {self.seed}, {self.seconds:.0f} s; each loaded with trust=[A] and without trust",
                 "", table(rows + [("total", total, sum(self.accepted_trusted.values()),
                                    sum(self.accepted_untrusted.values()))],
                           ("family", "cases", "accepted with trust=[A]", "accepted without trust")),
                 "",
                 f"stripped of all four attributes: {self.unsigned_loads} load without trust as unsigned banks "
                 "(by design: only a trusted key tells a missing signature), refused with trust=[A]",
                 f"refusals naming no HDF5 key: {self.unnamed}",
                 f"degenerate keys given as the trusted key: {self.trust_refused} of {self.trust_tried} refused "
                 "(BankcValueError, the caller's error)",
                 "control, the genuine signed banks: " + ", ".join(self.control),
                 "", table(sorted(self.refusals.items(), key=lambda kv: -kv[1]), ("refused as", "loads"))]
        if self.examples:
            lines += ["", "accepted cases:"] + [f"  {e}" for e in self.examples[:20]]
        return "\n".join(lines)


def run(n: int, seed: int, workdir=None) -> Result:
    """The campaign with ``n`` drawn cases on top of the fixed ones."""
    from bankc.errors import BankcValueError
    from bankc.runtime import load_bank

    out = Result(n, seed)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bankc-sign-", dir=workdir) as tmp:
        work = Path(tmp)
        keys = Keys.make(work)
        banks = signed_banks(work, keys)
        for name in BANKS:
            ok = [load_bank(banks[name]).content_digest, load_bank(banks[name], trust=[keys.a_raw]).content_digest]
            out.control.append(f"{name} loads both ways" if len(set(ok)) == 1 else f"{name} FAILED")
        cases_dir = work / "cases"
        cases_dir.mkdir()
        for case in cases(cases_dir, banks, n, seed):
            out.tried[case.family] += 1
            for trust in ([keys.a_raw], None):
                verdict, why = _try(case.path, trust)
                if verdict == "refused":
                    out.refusals[why.split(":")[0] if why.startswith("BankcValueError") else why] += 1
                    out.unnamed += why.endswith("[None]")
                elif trust is None and case.stripped_all:
                    out.unsigned_loads += 1
                else:
                    (out.accepted_trusted if trust else out.accepted_untrusted)[case.family] += 1
                    out.examples.append(f"{case.family}: {case.what} ({'trust=[A]' if trust else 'no trust'})")
            case.path.unlink()
        for _, raw in SMALL_ORDER_KEYS:
            out.trust_tried += 1
            try:
                load_bank(banks["tuned"], trust=[raw])
            except BankcValueError:
                out.trust_refused += 1
    out.seconds = time.perf_counter() - t0
    return out


def main(argv=None) -> int:
    ap = script_parser(__doc__, n=(1000, "drawn cases (half digested edits, half random bytes)"))
    args = ap.parse_args(argv)
    res = run(args.n, args.seed)
    publish(res.report(), "signing", argv, args.out)
    ok = res.accepted == 0 and res.trust_refused == res.trust_tried and res.unnamed == 0 and \
        all(c.endswith("loads both ways") for c in res.control)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
