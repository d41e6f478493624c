"""Signed banks (issue 13): ``bankc sign`` / ``keygen`` / ``verify`` and ``load_bank(path, trust=...)``."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from typer.testing import CliRunner

from bankc import format as fmt
from bankc.cli import app
from bankc.compile.sign import generate_key, sign_bank
from bankc.errors import BankCorruptError, BankcValueError, BankSignatureError
from bankc.runtime import load_bank

from helpers.h5 import read_bank_h5

ROOT_BANK = Path(__file__).resolve().parents[1] / "banks" / "tuned.h5"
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


def test_the_signature_signs_the_documented_message(signed, keys):
    """schemas/bank-format.md: four UTF-8 lines, verified here with the cryptography package alone."""
    with h5py.File(signed, "r") as f:
        digest, sig = f.attrs["content_digest"], bytes.fromhex(f.attrs["signature"])
    message = ("bankc-bank-signature-1\nformat: bankc-bank\ncontent_digest_algorithm: "
               f"sha256-bankc-canonical-1\ncontent_digest: {digest}\n").encode()
    serialization.load_ssh_public_key(keys[0][1].read_bytes()).verify(sig, message)  # raises if not


def test_refused_with_the_wrong_key_and_when_unsigned(signed, keys):
    err = _refused(signed, keys[1][1], match="none of the 1 trusted")
    assert keys[0][2] in err.message  # names the key the bank claims
    _refused(ROOT_BANK, keys[0][1], match="not signed")


def _recompute_digest(path) -> None:
    vals, root = read_bank_h5(path)
    listed = [p.decode() if isinstance(p, bytes) else str(p) for p in root["content_digest_items"]]
    with h5py.File(path, "r+") as f:
        f.attrs["content_digest"] = fmt.canonical_digest(vals, listed)


def _change(f, path):
    """Change the digested element ``path`` (dataset or attribute) a little."""
    obj, attr = fmt.split_path(path)
    if attr is not None:
        old = f[obj].attrs[attr]
        f[obj].attrs[attr] = (old + " ") if isinstance(old, str) else (not old) if isinstance(
            old, (bool, np.bool_)) else old + 1
        return
    ds = f[obj]
    if h5py.check_string_dtype(ds.dtype):
        ds[()] = ds.asstr()[()] + " "
    elif ds.dtype.kind == "b":
        ds[(0,) * ds.ndim] = not ds[(0,) * ds.ndim]
    elif ds.size:
        first = ds[(0,) * ds.ndim]
        ds[(0,) * ds.ndim] = first + 1 if np.isfinite(first) else 0.5  # NaN + 1 is no change
    else:
        return False


def test_any_digested_change_is_refused_even_with_the_digest_recomputed(signed, keys, tmp_path, monkeypatch):
    """Every digested element of the bank, changed and its digest recomputed (a forger's
    bank that passes the digest): refused by the signature, before any dataset is read."""
    with h5py.File(signed, "r") as f:
        listed = [p.decode() if isinstance(p, bytes) else str(p) for p in f.attrs["content_digest_items"]]
    read = []
    get = h5py.Dataset.__getitem__
    tried = 0
    for path in listed:
        copy = tmp_path / "c.h5"
        shutil.copyfile(signed, copy)
        with h5py.File(copy, "r+") as f:
            if _change(f, path) is False:
                continue
        _recompute_digest(copy)
        monkeypatch.setattr(h5py.Dataset, "__getitem__", lambda s, *a, **k: (read.append(s.name), get(s, *a, **k))[1])
        read.clear()
        _refused(copy, keys[0][1])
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


def test_re_signed_with_another_key_only_that_key_is_trusted(signed, keys):
    sign_bank(signed, keys[1][0])
    _refused(signed, keys[0][1])
    assert load_bank(signed, trust=keys[1][1]).content_digest == load_bank(ROOT_BANK).content_digest


def test_what_the_signature_does_not_cover(signed, keys):
    """The non-digested provenance and the format-version label may change under a signature."""
    with h5py.File(signed, "r+") as f:
        f["/provenance"].attrs["created_utc"] = "1970-01-01T00:00:00+00:00"
        f.attrs["format_version"] = "1.2"
    load_bank(signed, trust=keys[0][1])


@pytest.mark.parametrize("attr, value, key", [
    ("signature", "zz", "/@signature"), ("signature", "00" * 63, "/@signature"),
    ("signature_algorithm", "rsa", "/@signature_algorithm"), ("signature", 7, "/@signature")])
def test_a_malformed_signature_is_refused_naming_the_attribute(signed, keys, attr, value, key):
    with h5py.File(signed, "r+") as f:
        f.attrs[attr] = value
    _refused(signed, keys[0][1], key=key)


def test_unusable_trust_arguments_are_the_callers_error(signed, keys, tmp_path):
    for trust, match in ((b"\0" * 31, "32 bytes"), (tmp_path / "missing.pub", "cannot read"),
                         ([], "no key"), (3.0, "expected"), (keys[0][0], "not a PEM or OpenSSH public")):
        with pytest.raises(BankcValueError, match=match):
            load_bank(signed, trust=trust)


def test_an_openssh_private_key_signs(tmp_path):
    """A key from ssh-keygen -t ed25519 (written here in its format by the cryptography package)."""
    key = Ed25519PrivateKey.generate()
    (tmp_path / "id").write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.OpenSSH,
                                                    serialization.NoEncryption()))
    bank = tmp_path / "b.h5"
    shutil.copyfile(ROOT_BANK, bank)
    sign_bank(bank, tmp_path / "id", tmp_path / "signed.h5")
    load_bank(tmp_path / "signed.h5", trust=key.public_key().public_bytes(
        serialization.Encoding.Raw, serialization.PublicFormat.Raw))
    _refused(bank, key.public_key().public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw),
             match="not signed")  # the input is untouched with -o


def test_the_runtime_imports_cryptography_only_for_trust():
    code = ("import sys; from bankc.runtime import load_bank; load_bank(sys.argv[1]); "
            "assert 'cryptography' not in sys.modules, 'imported'; print('ok')")
    out = subprocess.run([sys.executable, "-c", code, str(ROOT_BANK)], capture_output=True, text=True)
    assert out.stdout.strip() == "ok", out.stderr


# --- the CLI ----------------------------------------------------------------------------------

def _invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def _one_error_line(res, code=2):
    assert res.exit_code == code, res.output
    assert "Traceback" not in res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), res.output
    return lines[0]


def test_cli_keygen_sign_verify(tmp_path):
    res = _invoke("keygen", tmp_path / "k")
    assert res.exit_code == 0 and "sha256:" in res.output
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
