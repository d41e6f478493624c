"""Signed banks: ``bankc sign`` / ``keygen`` / ``verify``, ``load_bank(path, trust=...)``, the
signature checked on every load (tamper evidence), what it covers, degenerate keys, ``trust=``
wherever a bank is read, ``inspect``'s signature line, and two ``bankc sign`` at once."""

from __future__ import annotations

import base64
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey
from stress import signing
from typer.testing import CliRunner

from bankc import format as fmt
from bankc.cli import app
from bankc.compile.sign import generate_key, sign_bank
from bankc.errors import BankCorruptError, BankcValueError, BankSignatureError
from bankc.runtime import LMPC, MMPC, load_bank
from bankc.runtime.ed25519 import key_problem
from bankc.runtime.read import load_bank_signed

ROOT = Path(__file__).resolve().parents[1]
ROOT_BANK = ROOT / "banks" / "tuned.h5"
runner = CliRunner()


@pytest.fixture(scope="module")
def keys(tmp_path_factory):
    folder = tmp_path_factory.mktemp("keys")
    return [generate_key(folder / name) for name in ("a", "b")]  # (private, public, fingerprint)


@pytest.fixture
def signed(tmp_path, keys):
    path = tmp_path / "bank.h5"
    shutil.copyfile(ROOT_BANK, path)
    sign_bank(path, keys[0][0])
    return path


def _raw(public_path) -> bytes:
    key = serialization.load_ssh_public_key(public_path.read_bytes())
    return key.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)


def _refused(path, trust, key="/@signature", match=None, err=BankSignatureError):
    with pytest.raises(err, match=match) as info:
        load_bank(path, trust=trust)
    assert info.value.key == key and str(path) in str(info.value)
    return info.value


def _both_refused(path, trust, key="/@signature", match="signature broken"):
    """Refused with the trusted key and without any: tamper evidence."""
    for t in (trust, None):
        _refused(path, t, key=key, match=match)


def test_a_signed_bank_loads_with_its_key_in_every_form(signed, keys, tmp_path):
    (_, pub, fp), (_, other, _) = keys
    pem = tmp_path / "a.pem"
    pem.write_bytes(serialization.load_ssh_public_key(pub.read_bytes()).public_bytes(
        serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo))
    plain = load_bank(ROOT_BANK)
    for trust in (pub, str(pub), _raw(pub), pem, [other, pub], (_raw(other), pem)):
        b = load_bank(signed, trust=trust)
        assert b.content_digest == plain.content_digest
        np.testing.assert_array_equal(b.H, plain.H)
    with h5py.File(signed, "r") as f:
        assert f.attrs[fmt.ATTR_SIGNATURE_KEY] == fp and f.attrs[fmt.ATTR_SIGNATURE_ALGO] == "ed25519"
        assert base64.b64decode(f.attrs[fmt.ATTR_SIGNATURE_PUBLIC_KEY]) == _raw(pub)


def test_the_fingerprint_is_openssh_s(keys):
    """``ssh-keygen -lf KEY.pub`` prints the fingerprint bankc stores and shows."""
    ssh_keygen = shutil.which("ssh-keygen")
    if ssh_keygen is None:
        pytest.skip("no ssh-keygen")
    for _, pub, fp in keys:
        out = subprocess.run([ssh_keygen, "-lf", str(pub)], capture_output=True, text=True, check=True)
        assert out.stdout.split()[1] == fp


def test_the_signature_signs_the_documented_message(signed, keys):
    """schemas/bank-format.md, rebuilt here with h5py and json alone and verified with the
    cryptography package alone."""
    with h5py.File(signed, "r") as f:
        a = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
        listed = [str(x) for x in a["content_digest_items"]]
        prov = {f"/provenance@{k}": str(v) for k, v in f["/provenance"].attrs.items()
                if f"/provenance@{k}" not in listed}
    lines = ["bankc-bank-signature-2"]
    for name in ("signature_algorithm", "signature_public_key", "signature_key", "format", "format_version",
                 "content_digest_algorithm", "content_digest"):
        lines.append(f"/@{name}: {json.dumps(str(a[name]))}")
    lines.append(f"/@content_digest_items: {json.dumps(listed)}")
    lines += [f"{p}: {json.dumps(v)}" for p, v in sorted(prov.items())]
    assert sorted(prov) == ["/provenance@bankc_version", "/provenance@created_utc", "/provenance@h5py_version",
                            "/provenance@hdf5_version", "/provenance@numpy_version"]
    message = ("\n".join(lines) + "\n").encode()
    Ed25519PublicKey.from_public_bytes(_raw(keys[0][1])).verify(base64.b64decode(a["signature"]), message)


def test_refused_with_the_wrong_key_and_when_unsigned(signed, keys):
    err = _refused(signed, keys[1][1], match="none of the 1 trusted")
    assert keys[0][2] in err.message  # names the key that signed
    _refused(ROOT_BANK, keys[0][1], match="not signed")


def test_unsigned_banks_load_without_trust_as_before(signed):
    bank, sig = load_bank_signed(ROOT_BANK)
    assert sig.state == "unsigned" and sig.key is None
    assert bank.content_digest == load_bank(signed).content_digest


def _recompute_digest(path) -> None:
    signing.recompute_digest(Path(path))


def test_any_digested_change_is_refused_with_or_without_trust(signed, keys, tmp_path, monkeypatch):
    """Every digested element of the bank, changed and its digest recomputed (a forger's bank
    that passes the digest): refused by the signature, with the trusted key and without one,
    before any dataset is read."""
    with h5py.File(signed, "r") as f:
        listed = signing._listed(f)
    read = []
    get = h5py.Dataset.__getitem__
    tried = 0
    rng = np.random.default_rng(3)
    for path in listed:
        copy = tmp_path / "c.h5"
        shutil.copyfile(signed, copy)
        with h5py.File(copy, "r+") as f:
            if not signing.change_element(f, path, rng):
                continue
        _recompute_digest(copy)
        monkeypatch.setattr(h5py.Dataset, "__getitem__", lambda s, *a, **k: (read.append(s.name), get(s, *a, **k))[1])
        read.clear()
        _both_refused(copy, keys[0][1])
        assert read == [], path
        monkeypatch.undo()
        tried += 1
    assert tried >= 50
    # without the digest recomputed the signature holds and the digest check refuses
    copy = tmp_path / "d.h5"
    shutil.copyfile(signed, copy)
    with h5py.File(copy, "r+") as f:
        f["/switching"].attrs["lam"] = 0.25
    _refused(copy, keys[0][1], key="/@content_digest", err=BankCorruptError)


@pytest.mark.parametrize("what, edit", [
    ("format_version", lambda f: f.attrs.__setitem__("format_version", "1.1")),
    ("build time", lambda f: f["/provenance"].attrs.__setitem__("created_utc", "1970-01-01T00:00:00+00:00")),
    ("library version", lambda f: f["/provenance"].attrs.__setitem__("numpy_version", "0.0")),
    ("a provenance attribute added", lambda f: f["/provenance"].attrs.__setitem__("operator", "x")),
    ("a provenance attribute removed", lambda f: f["/provenance"].attrs.__delitem__("h5py_version")),
    ("the item list reordered", lambda f: f.attrs.__setitem__(
        "content_digest_items", np.array(signing._listed(f)[::-1], dtype=h5py.string_dtype())))])
def test_what_lies_outside_the_digest_is_covered_too(signed, keys, what, edit):
    with h5py.File(signed, "r+") as f:
        edit(f)
    _both_refused(signed, keys[0][1])


def test_one_signature_attribute_alone_is_a_broken_signature(keys, tmp_path):
    for name in fmt.SIGNATURE_ATTRS:
        path = tmp_path / f"one-{name}.h5"
        shutil.copyfile(ROOT_BANK, path)
        with h5py.File(path, "r+") as f:
            f.attrs[name] = "x"
        _both_refused(path, keys[0][1], key=f"/@{next(n for n in fmt.SIGNATURE_ATTRS if n != name)}",
                      match="incomplete")


def test_a_bank_signed_in_the_first_form_is_refused_with_the_advice_to_re_sign(tmp_path, keys):
    """The old form: a hex signature of the digest alone, no public key in the bank."""
    path = tmp_path / "old.h5"
    shutil.copyfile(ROOT_BANK, path)
    private = serialization.load_pem_private_key(Path(keys[0][0]).read_bytes(), password=None)
    raw = _raw(keys[0][1])
    with h5py.File(path, "r+") as f:
        digest = f.attrs["content_digest"]
        message = ("bankc-bank-signature-1\nformat: bankc-bank\ncontent_digest_algorithm: "
                   f"sha256-bankc-canonical-1\ncontent_digest: {digest}\n").encode()
        f.attrs["signature_algorithm"] = "ed25519"
        f.attrs["signature"] = private.sign(message).hex()
        f.attrs["signature_key"] = "sha256:" + hashlib.sha256(raw).hexdigest()
    for trust in (keys[0][1], None):
        _refused(path, trust, key="/@signature_public_key", match="first signature form.*re-sign")


def test_a_user_block_under_a_signature_is_refused_and_never_signed(signed, keys, tmp_path):
    signing._with_userblock(signed)
    with h5py.File(signed, "r") as f:
        assert f.userblock_size == 512
    _both_refused(signed, keys[0][1], match="user block")
    plain = tmp_path / "plain.h5"
    shutil.copyfile(ROOT_BANK, plain)
    signing._with_userblock(plain)
    load_bank(plain)  # unsigned: the user block is not the reader's business
    with pytest.raises(BankcValueError, match="user block"):
        sign_bank(plain, keys[0][0], tmp_path / "out.h5")
    assert not (tmp_path / "out.h5").exists()


@pytest.mark.parametrize("attr, value, key", [
    ("signature", "zz", "/@signature"), ("signature", base64.b64encode(bytes(63)).decode(), "/@signature"),
    ("signature", "00" * 64, "/@signature"), ("signature_algorithm", "rsa", "/@signature_algorithm"),
    ("signature", 7, "/@signature"), ("signature_public_key", base64.b64encode(bytes(31)).decode(),
                                      "/@signature_public_key"),
    ("signature_key", "SHA256:someone-else", "/@signature_key")])
def test_a_malformed_signature_is_refused_naming_the_attribute(signed, keys, attr, value, key):
    with h5py.File(signed, "r+") as f:
        f.attrs[attr] = value
    _both_refused(signed, keys[0][1], key=key)


# --- degenerate keys ------------------------------------------------------------------------------

def test_the_identity_key_verifies_anything_under_the_crypto_library():
    """Why the check exists: OpenSSL accepts the identity point, and R = identity, S = 0
    verifies every message under it."""
    key = Ed25519PublicKey.from_public_bytes(signing.IDENTITY)
    for message in (b"anything", b"bankc-bank-signature-2\n..."):
        key.verify(signing.IDENTITY_FORGERY, message)  # raises if not


@pytest.mark.parametrize("label, raw", signing.SMALL_ORDER_KEYS, ids=[x[0] for x in signing.SMALL_ORDER_KEYS])
def test_small_order_and_non_canonical_keys_are_never_trusted(label, raw, signed, tmp_path):
    """libsodium's list of the small-order points (both sign bits): refused as a trusted key
    (raw, OpenSSH file) and as the key a bank carries, with or without trust."""
    assert key_problem(raw) is not None
    with pytest.raises(BankcValueError, match="not an ed25519 public key to trust"):
        load_bank(signed, trust=raw)
    pub = tmp_path / "k.pub"
    blob = b"".join(len(x).to_bytes(4, "big") + x for x in (b"ssh-ed25519", raw))
    pub.write_text("ssh-ed25519 " + base64.b64encode(blob).decode() + " x\n")
    try:
        Ed25519PublicKey.from_public_bytes(raw)
    except ValueError:
        pass  # the crypto library itself refuses this encoding: the file is unreadable as a key
    else:
        with pytest.raises(BankcValueError, match="not an ed25519 public key to trust"):
            load_bank(signed, trust=pub)
    with h5py.File(signed, "r+") as f:
        f.attrs[fmt.ATTR_SIGNATURE_PUBLIC_KEY] = signing.b64(raw)
        f.attrs[fmt.ATTR_SIGNATURE_KEY] = signing.fingerprint(raw)
        f.attrs[fmt.ATTR_SIGNATURE] = signing.b64(signing.IDENTITY_FORGERY)
    _refused(signed, None, key="/@signature_public_key", match="signature broken")


def test_genuine_keys_pass_and_a_torsion_component_does_not():
    """RFC 8032's test keys and fresh ones are usable; a key plus an order-8 point is not."""
    rfc8032 = ["d75a980182b10ab7d54bfed3c964073a0ee172f3daa62325af021a68f707511a",
               "3d4017c3e843895a92b70aa74d1b7ebc9c982ccf2ec4968cc0cd55f12af4660c",
               "fc51cd8e6218a1a38da47ed00230f0580816ed13ba3303ac5deb911548908025"]
    fresh = [Ed25519PrivateKey.generate().public_key().public_bytes(
        serialization.Encoding.Raw, serialization.PublicFormat.Raw) for _ in range(20)]
    for raw in [bytes.fromhex(h) for h in rfc8032] + fresh:
        assert key_problem(raw) is None
    from bankc.runtime import ed25519 as ed

    point, _ = ed._decode(bytes.fromhex(rfc8032[0]))
    torsion, _ = ed._decode(signing.SMALL_ORDER_KEYS[4][1])  # an order-8 point
    x, y, z, _ = ed._add(point, torsion)
    zi = pow(z, ed.P - 2, ed.P)
    x, y = x * zi % ed.P, y * zi % ed.P
    mixed = (y | ((x & 1) << 255)).to_bytes(32, "little")
    assert "prime-order subgroup" in key_problem(mixed)


# --- trust= wherever a bank is read ---------------------------------------------------------------

def test_mmpc_and_lmpc_take_trust_with_a_path(signed, keys):
    for cls in (MMPC, LMPC):
        ctl = cls(signed, trust=keys[0][1])
        assert ctl.step(np.zeros(6), np.zeros(3)).u.shape == (3,)
        with pytest.raises(BankSignatureError, match="none of the 1 trusted"):
            cls(signed, trust=keys[1][1])
        with pytest.raises(BankcValueError, match="already loaded"):
            cls(load_bank(signed), trust=keys[0][1])
    with pytest.raises(BankSignatureError, match="none of the 1 trusted"):  # the C backend: before any compile
        MMPC(signed, backend="c", trust=keys[1][1])
    with h5py.File(signed, "r+") as f:  # and a broken signature without trust
        f["/provenance"].attrs["created_utc"] = "x"
    with pytest.raises(BankSignatureError, match="signature broken"):
        MMPC(signed)


def test_the_runtime_imports_cryptography_only_for_a_signature():
    code = ("import sys; from bankc.runtime import load_bank; load_bank(sys.argv[1]); "
            "assert 'cryptography' not in sys.modules, 'imported'; print('ok')")
    out = subprocess.run([sys.executable, "-c", code, str(ROOT_BANK)], capture_output=True, text=True)
    assert out.stdout.strip() == "ok", out.stderr


def test_a_signed_bank_without_the_crypto_package_is_refused_not_loaded(signed, tmp_path):
    """Fail closed: a signature that cannot be checked is not taken on trust."""
    block = tmp_path / "block"
    (block / "cryptography").mkdir(parents=True)
    (block / "cryptography" / "__init__.py").write_text("raise ImportError('blocked for the test')\n")
    code = ("import sys; from bankc.runtime import load_bank\ntry:\n    load_bank(sys.argv[1])\n"
            "except Exception as e:\n    print(type(e).__name__, e.key, e.message)\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(block), str(ROOT)])}
    out = subprocess.run([sys.executable, "-c", code, str(signed)], capture_output=True, text=True, env=env)
    assert out.stdout.startswith("BankSignatureError /@signature") and "pip install" in out.stdout, out


def test_unusable_trust_arguments_are_the_callers_error(signed, keys, tmp_path):
    for trust, match in ((b"\0" * 31, "32 bytes"), (tmp_path / "missing.pub", "cannot read"),
                         ([], "no key"), (3.0, "expected"), (keys[0][0], "not a PEM or OpenSSH public"),
                         (signing.IDENTITY, "small order 1")):
        with pytest.raises(BankcValueError, match=match):
            load_bank(signed, trust=trust)


def test_re_signed_with_another_key_only_that_key_is_trusted(signed, keys):
    sign_bank(signed, keys[1][0])
    _refused(signed, keys[0][1])
    assert load_bank(signed, trust=keys[1][1]).content_digest == load_bank(ROOT_BANK).content_digest


def test_an_openssh_private_key_signs(tmp_path):
    """A key from ssh-keygen -t ed25519 (written here in its format by the cryptography package)."""
    key = Ed25519PrivateKey.generate()
    (tmp_path / "id").write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.OpenSSH,
                                                    serialization.NoEncryption()))
    bank = tmp_path / "b.h5"
    shutil.copyfile(ROOT_BANK, bank)
    sign_bank(bank, tmp_path / "id", tmp_path / "signed.h5")
    raw = key.public_key().public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
    load_bank(tmp_path / "signed.h5", trust=raw)
    _refused(bank, raw, match="not signed")  # the input is untouched with -o


@pytest.mark.slow  # a campaign: the slow set (README)
def test_the_signing_campaign_accepts_nothing(tmp_path):
    """A small run of tests/stress/signing.py: every family, 20 drawn cases."""
    res = signing.run(20, 11, workdir=tmp_path)
    text = res.report()
    assert res.accepted == 0 and res.unnamed == 0, text
    assert res.trust_refused == res.trust_tried == 14, text
    assert all(res.tried[f] > 0 for f in signing.FAMILIES), text
    assert all(c.endswith("loads both ways") for c in res.control), text
    assert res.unsigned_loads == len(signing.BANKS)  # stripped of all four: unsigned, by design


# --- the CLI ----------------------------------------------------------------------------------

def _invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def _one_error_line(res, code=2):
    assert res.exit_code == code, res.output
    assert "Traceback" not in res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(("error:", "INVALID")), res.output
    return lines[0]


def test_cli_keygen_sign_verify(tmp_path):
    res = _invoke("keygen", tmp_path / "k")
    assert res.exit_code == 0 and "SHA256:" in res.output
    assert (tmp_path / "k").stat().st_mode & 0o777 == 0o600
    assert "exists" in _one_error_line(_invoke("keygen", tmp_path / "k"))
    assert _invoke("keygen", tmp_path / "k", "--force").exit_code == 0
    bank = tmp_path / "b.h5"
    shutil.copyfile(ROOT_BANK, bank)
    assert "[/@signature]" in _one_error_line(_invoke("verify", bank, "--trust", tmp_path / "k.pub"))
    res = _invoke("sign", bank, "--key", tmp_path / "k")
    assert res.exit_code == 0 and "signed" in res.output, res.output
    res = _invoke("verify", bank, "--trust", tmp_path / "k.pub")
    assert res.exit_code == 0 and "verified" in res.output
    assert _invoke("inspect", bank, "--validate").exit_code == 0  # the signature is no unknown element
    _invoke("keygen", tmp_path / "other")
    assert "none of the 1 trusted" in _one_error_line(_invoke("verify", bank, "--trust", tmp_path / "other.pub"))
    assert _invoke("verify", bank, "-t", tmp_path / "other.pub", "-t", tmp_path / "k.pub").exit_code == 0


def test_cli_sign_refuses_bad_input_with_one_line(tmp_path):
    _invoke("keygen", tmp_path / "k")
    bank = tmp_path / "b.h5"
    shutil.copyfile(ROOT_BANK, bank)
    assert "not an HDF5 file" in _one_error_line(_invoke("sign", tmp_path / "k", "--key", tmp_path / "k"))
    assert "private key" in _one_error_line(_invoke("sign", bank, "--key", tmp_path / "k.pub"))
    assert "cannot read" in _one_error_line(_invoke("sign", bank, "--key", tmp_path / "nope"))
    assert "--output" in _one_error_line(_invoke("sign", bank, "--key", tmp_path / "k", "-o", tmp_path))
    with h5py.File(bank, "r+") as f:  # a bank that no longer passes its digest is never signed
        f["/switching"].attrs["lam"] = 0.25
    assert "[/@content_digest]" in _one_error_line(_invoke("sign", bank, "--key", tmp_path / "k"))


def test_inspect_shows_the_signature_state_and_key(signed, keys):
    _, pub, fp = keys[0]
    lines = {"unsigned": _invoke("inspect", ROOT_BANK), "unverified": _invoke("inspect", signed),
             "verified": _invoke("inspect", signed, "--trust", pub)}
    for state, res in lines.items():
        assert res.exit_code == 0, res.output
        line = next(ln for ln in res.stdout.splitlines() if ln.startswith("signature"))
        assert {"unsigned": "unsigned", "unverified": f"signed by key {fp}, intact but not verified: no trusted key",
                "verified": f"signed and verified: key {fp} is a trusted key"}[state] in line, line
    obj = json.loads(_invoke("inspect", signed, "--trust", pub, "--json").stdout)
    assert obj["signature"]["state"] == "verified" and obj["signature"]["key"] == fp
    res = _invoke("inspect", signed, "--validate", "--trust", pub)
    assert res.exit_code == 0 and f"signed and verified: key {fp}" in res.stdout
    assert "none of the 1 trusted" in _one_error_line(_invoke("inspect", signed, "--trust", keys[1][1]))
    assert "none of the 1 trusted" in _one_error_line(_invoke("inspect", signed, "--validate", "--trust", keys[1][1]))
    assert "is not a PEM or OpenSSH public key" in _one_error_line(_invoke("inspect", signed, "--trust", keys[0][0]))
    with h5py.File(signed, "r+") as f:
        f.attrs["format_version"] = "1.1"
    for extra in ([], ["--validate"]):
        assert "signature broken" in _one_error_line(_invoke("inspect", signed, *extra))


def test_export_and_simulate_take_trust(signed, keys, tmp_path):
    """Refused before any work with a key that did not sign; export writes with the one that did."""
    _, pub, _ = keys[0]
    other = keys[1][1]
    line = _one_error_line(_invoke("export", signed, "-o", tmp_path / "c", "--no-measure", "--trust", other))
    assert "none of the 1 trusted" in line and not (tmp_path / "c").exists()
    line = _one_error_line(_invoke("simulate", "--bank", signed, "--controllers", "mmpc", "--duration", "0.1",
                                   "--trust", other, "--quiet"))
    assert "none of the 1 trusted" in line
    res = _invoke("simulate", "--bank", signed, "--controllers", "mmpc", "--duration", "0.05", "--trust", pub,
                  "--json")
    assert res.exit_code == 0, res.output
    res = _invoke("export", signed, "-o", tmp_path / "c", "--no-measure", "--trust", pub, "--mode", "moves")
    assert res.exit_code == 0, res.output
    assert (tmp_path / "c" / "bank_data.c").exists()


# --- two bankc sign at once ---------------------------------------------------------------------

_SIGNER = """
import os, sys, time
from bankc.cli import main
go = sys.argv[1]
while not os.path.exists(go):
    time.sleep(0.0005)
sys.argv = ["bankc", "sign"] + sys.argv[2:]
main()
"""


@pytest.mark.slow  # a campaign: the slow set (README)
def test_two_concurrent_signs_tell_the_truth(tmp_path, keys):
    """Real processes, started together (both wait for one file, the CLI imported): each
    either signs, or says another process is signing or changed the file; the file always
    verifies with the key of one that said it signed, never 'none of the trusted keys' for a
    write that succeeded."""
    (a, a_pub, _), (b, b_pub, _) = keys
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    outcomes = []
    for round_ in range(8):
        bank = tmp_path / f"r{round_}.h5"
        shutil.copyfile(ROOT_BANK, bank)
        go = tmp_path / f"go{round_}"
        procs = [subprocess.Popen([sys.executable, "-c", _SIGNER, str(go), str(bank), "--key", str(k)],
                                  env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                 for k in (a, b)]
        time.sleep(1.0)  # both have imported the CLI and wait
        go.touch()
        results = [(p.wait(timeout=120), *p.communicate()) for p in procs]
        signed_by = []
        for (rc, out, err), pub in zip(results, (a_pub, b_pub)):
            assert "Traceback" not in err and "none of the" not in err, err
            if rc == 0:
                assert out.startswith("signed "), out
                signed_by.append(pub)
            else:
                assert rc == 1 and ("being signed by another process" in err or "replaced" in err
                                    or "changed while" in err), err
            outcomes.append("signed" if rc == 0 else err.split(":")[1].strip()[:30])
        assert signed_by, results
        assert any(_verifies(bank, pub) for pub in signed_by), results
    print(sorted(set(outcomes)))


def _verifies(bank, pub) -> bool:
    try:
        load_bank(bank, trust=pub)
    except BankSignatureError:
        return False
    return True
