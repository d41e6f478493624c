"""load_bank: real banks from the compiler, and one named error per way a file can be wrong."""

from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest

from bankc import format as fmt
from bankc.compile.pipeline import build_bank
from bankc.compile.write import write_bank
from bankc.errors import (
    BankCorruptError,
    BankError,
    BankFormatError,
    BankHostileError,
    BankNotFoundError,
    BankNotHDF5Error,
    BankVersionError,
)
from bankc.runtime import MMPC, Bank, BankVersionWarning, Status, load_bank

from helpers.banks import bank_values
from helpers.configs import default_config, dump_toml, with_overrides
from helpers.h5 import read_bank_h5

#: A minor version one above the one this reader writes.
NEWER = f"{fmt.SUPPORTED_MAJOR}.{int(fmt.FORMAT_VERSION.split('.')[1]) + 1}"

SMALL = dump_toml(with_overrides(default_config(), {
    "envelope.roll_count": 4, "envelope.pitch_count": 3, "gap.solver": "hamiltonian"}))


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A real bank from the compiler (4 x 3 grid)."""
    path = tmp_path_factory.mktemp("bank") / "small.h5"
    return path, build_bank(SMALL, path, progress=False)


@pytest.fixture
def bank_file(built, tmp_path):
    """A private copy to tamper with."""
    dst = tmp_path / "bank.h5"
    shutil.copyfile(built[0], dst)
    return dst


def expect(err_type, path, key=None, match=None):
    with pytest.raises(err_type, match=match) as info:
        load_bank(path)
    err = info.value
    assert isinstance(err, BankError) and err.file == str(path)
    if key is not None:
        assert err.key == key
    return err


# --- good banks -----------------------------------------------------------------------------

def test_real_bank_loads_verified_read_only_and_equal_to_the_file(built):
    path, res = built
    bank = load_bank(path)
    assert bank.file == str(path) and bank.content_digest == res.content_digest
    assert bank.format_version == fmt.FORMAT_VERSION
    with h5py.File(path, "r") as f:
        for name, key in (("H", "/controllers/H"), ("assignment", "/reduction/assignment"),
                          ("operating_points", "/envelope/operating_points")):
            np.testing.assert_array_equal(getattr(bank, name), f[key][()])
        assert bank.horizon == f["/controllers"].attrs["horizon"]
        assert bank.mode == f["/switching"].attrs["mode"]
    for name in ("H", "F", "A", "u_max", "assignment"):
        arr = getattr(bank, name)
        assert not arr.flags.writeable
        with pytest.raises(ValueError):
            arr.flat[0] = 0
    assert MMPC(bank).step(np.zeros(6), np.zeros(3)).status is Status.OK
    # the default config's rotor polytope: 4 unit rows, read back as written
    assert bank.input_rows.shape == (4, 3) and not bank.input_rows.flags.writeable
    np.testing.assert_array_equal(bank.input_rows, res.controllers.input_rows)
    np.testing.assert_array_equal(bank.input_max, res.controllers.input_max)


def test_writer_round_trip_of_a_periodic_bank(tmp_path):
    vals = bank_values(pitch_bounds=(-0.9, 0.9), mode="models", lam=0.25)
    path = write_bank(tmp_path / "p.h5", vals)
    loaded, mem = load_bank(path), Bank.from_values(vals)
    for name in ("operating_points", "roll_values", "Phi", "Gamma", "K0", "state_rows", "state_max"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(mem, name))
    assert (loaded.roll_periodic, loaded.mode, loaded.lam) == (True, "models", 0.25)
    assert MMPC(path).step(np.zeros(6), np.zeros(3)).status is Status.OK  # a path works too


def test_newer_minor_version_loads_with_a_warning(bank_file):
    with h5py.File(bank_file, "r+") as f:
        f.attrs[fmt.ATTR_VERSION] = "1.7"
    with pytest.warns(BankVersionWarning, match="1.7 is newer"):
        bank = load_bank(bank_file)
    assert bank.format_version == "1.7"


# --- each failure its own error -------------------------------------------------------------

def test_missing_file(tmp_path):
    err = expect(BankNotFoundError, tmp_path / "nope.h5", match="no such file")
    assert isinstance(err, FileNotFoundError)


def test_not_hdf5(tmp_path):
    p = tmp_path / "bank.h5"
    p.write_text("[bank]\nnot = 'hdf5'\n")
    expect(BankNotHDF5Error, p, match="not an HDF5 file")
    expect(BankNotHDF5Error, tmp_path, match="not a regular file")


def test_truncated(bank_file):
    data = bank_file.read_bytes()
    bank_file.write_bytes(data[: len(data) // 2])
    expect(BankCorruptError, bank_file)


def test_corrupted_chunk_fails_its_checksum_and_names_the_key(bank_file):
    with h5py.File(bank_file, "r") as f:
        info = f["/controllers/H"].id.get_chunk_info(0)
    with open(bank_file, "r+b") as fh:
        fh.seek(info.byte_offset + info.size // 2)
        b = fh.read(1)
        fh.seek(-1, 1)
        fh.write(bytes([b[0] ^ 0xFF]))
    expect(BankCorruptError, bank_file, key="/controllers/H", match="unreadable")


def test_changed_scalar_breaks_the_digest(bank_file):
    with h5py.File(bank_file, "r+") as f:
        f["/switching/hysteresis"][()] = 0.1
    expect(BankCorruptError, bank_file, key=f"/@{fmt.ATTR_DIGEST}", match="digest mismatch")


def _redigest(path, extra=None, drop=()):
    """Re-list and re-hash a bank's digested items (a newer writer's or a tamperer's view)."""
    vals, root = read_bank_h5(path)
    items = [p for p in root[fmt.ATTR_DIGEST_ITEMS] if p not in drop]
    vals.update(extra or {})
    items = sorted(set(items) | set(extra or {}))
    with h5py.File(path, "r+") as f:
        f.attrs[fmt.ATTR_DIGEST_ITEMS] = np.array(items, dtype=h5py.string_dtype())
        f.attrs[fmt.ATTR_DIGEST] = digest = fmt.canonical_digest(vals, items)
    return digest


def test_digested_items_are_listed_in_the_file(built):
    vals, root = read_bank_h5(built[0])
    assert list(root[fmt.ATTR_DIGEST_ITEMS]) == fmt.digest_items(vals)
    assert "/provenance@created_utc" not in root[fmt.ATTR_DIGEST_ITEMS]
    assert fmt.canonical_digest(vals, root[fmt.ATTR_DIGEST_ITEMS]) == root[fmt.ATTR_DIGEST]


def test_newer_minor_with_an_extra_digested_item_loads(bank_file):
    gain = np.array([1.0, 2.5, -3.0])
    with h5py.File(bank_file, "r+") as f:
        f.attrs[fmt.ATTR_VERSION] = NEWER
        ds = f.create_dataset("/future/gain", data=gain, chunks=gain.shape, fletcher32=True)
        ds.attrs["units"] = "1"
        f["/future"].attrs["mode"] = "fast"
    digest = _redigest(bank_file, {"/future/gain": gain, "/future@mode": "fast"})
    with pytest.warns(BankVersionWarning, match=f"{NEWER} is newer"):
        bank = load_bank(bank_file)
    assert bank.content_digest == digest and bank.format_version == NEWER
    for i, change in enumerate((lambda f: f["/future/gain"].__setitem__(0, 1.5),
                                lambda f: f["/future"].attrs.__setitem__("mode", "slow"))):
        tampered = shutil.copyfile(bank_file, bank_file.with_name(f"tampered{i}.h5"))
        with h5py.File(tampered, "r+") as f:
            change(f)
        with pytest.warns(BankVersionWarning):
            expect(BankCorruptError, tampered, key=f"/@{fmt.ATTR_DIGEST}", match="digest mismatch")


def test_a_layout_item_left_out_of_the_digest_is_refused(bank_file):
    _redigest(bank_file, drop=("/gap@threshold",))  # the digest matches the shorter list
    expect(BankCorruptError, bank_file, key=f"/@{fmt.ATTR_DIGEST_ITEMS}", match="/gap@threshold is left out")


def test_a_listed_item_must_exist(bank_file):
    with h5py.File(bank_file, "r+") as f:
        items = list(f.attrs[fmt.ATTR_DIGEST_ITEMS]) + ["/future/missing"]
        f.attrs[fmt.ATTR_DIGEST_ITEMS] = np.array(items, dtype=h5py.string_dtype())
    expect(BankCorruptError, bank_file, key="/future/missing", match="absent")
    with h5py.File(bank_file, "r+") as f:
        del f.attrs[fmt.ATTR_DIGEST_ITEMS]
    expect(BankFormatError, bank_file, key=f"/@{fmt.ATTR_DIGEST_ITEMS}", match="missing")


def _changed(value):
    if isinstance(value, (str, bytes)):
        return (value.decode() if isinstance(value, bytes) else value) + " "
    a = np.array(value)
    if a.dtype.kind == "b":
        return ~a
    a.flat[0] = a.flat[0] + 1 if np.isfinite(a.flat[0]) else 0.5
    return a


def test_changing_any_digested_value_fails_the_digest(built, tmp_path):
    vals, _ = read_bank_h5(built[0])
    for i, path in enumerate(fmt.digest_items(vals)):
        if np.size(vals[path]) == 0:
            continue
        # one file each: HDF5 keeps a file open while a caught error's traceback holds its objects
        bad = shutil.copyfile(built[0], tmp_path / f"bad{i}.h5")
        obj, attr = fmt.split_path(path)
        with h5py.File(bad, "r+") as f:
            if attr is None:
                f[obj][()] = _changed(vals[path])
            else:
                f[obj].attrs[attr] = _changed(vals[path])
        if path == "/controllers@horizon":  # caught even earlier: it contradicts the arrays
            expect(BankFormatError, bad, key=path, match="horizon attribute")
        else:
            expect(BankCorruptError, bad, key=f"/@{fmt.ATTR_DIGEST}", match="digest mismatch")


def test_wrong_format_name(bank_file):
    with h5py.File(bank_file, "r+") as f:
        f.attrs[fmt.ATTR_FORMAT] = "anndata"
    expect(BankFormatError, bank_file, key="/@format", match="not a bankc bank")


def test_unknown_major_version_names_the_supported_one(bank_file):
    with h5py.File(bank_file, "r+") as f:
        f.attrs[fmt.ATTR_VERSION] = "2.0"
    expect(BankVersionError, bank_file, key="/@format_version", match=r"reads format 1\.x")


def test_malformed_version(bank_file):
    with h5py.File(bank_file, "r+") as f:
        f.attrs[fmt.ATTR_VERSION] = "one"
    expect(BankFormatError, bank_file, key="/@format_version", match="MAJOR.MINOR")


def test_missing_required_element(bank_file):
    with h5py.File(bank_file, "r+") as f:
        del f["/controllers/K0"]
    expect(BankFormatError, bank_file, key="/controllers/K0", match="required element missing")


def test_wrong_units(bank_file):
    with h5py.File(bank_file, "r+") as f:
        f["/models/sample_time"].attrs["units"] = "ms"
    expect(BankFormatError, bank_file, key="/models/sample_time", match="units 'ms', expected 's'")


def test_wrong_shape(bank_file):
    with h5py.File(bank_file, "r+") as f:
        k0 = f["/controllers/K0"][()]
        del f["/controllers/K0"]
        ds = f.create_dataset("/controllers/K0", data=k0[:, :, :5], chunks=True, fletcher32=True)
        ds.attrs["units"] = "mixed"
    expect(BankFormatError, bank_file, key="/controllers/K0", match="expected")


def test_dimensions_must_agree_across_arrays(bank_file):
    with h5py.File(bank_file, "r+") as f:
        a = f["/reduction/assignment"][()]
        del f["/reduction/assignment"]
        ds = f.create_dataset("/reduction/assignment", data=a[:-1], chunks=True, fletcher32=True)
        ds.attrs["units"] = ""
    expect(BankFormatError, bank_file, key="/reduction/assignment", match="dimension M")


def test_numeric_array_without_checksum(bank_file):
    with h5py.File(bank_file, "r+") as f:
        h = f["/controllers/H"][()]
        del f["/controllers/H"]
        f.create_dataset("/controllers/H", data=h).attrs["units"] = "mixed"
    expect(BankFormatError, bank_file, key="/controllers/H", match="fletcher32")


def test_qp_matrices_must_be_the_condensation_of_the_models(tmp_path):
    vals = bank_values()
    H = vals["/controllers/H"].copy()
    H[2] *= 1.01
    path = write_bank(tmp_path / "h.h5", {**vals, "/controllers/H": H})  # a valid digest
    expect(BankFormatError, path, key="/controllers/H", match="condensation")


def test_semantic_errors_name_the_key(tmp_path):
    vals = bank_values()
    cases = {
        "/switching@lam": (1.5, "lambda"),
        "/switching@mode": ("blend", "switching mode"),
        "/reduction/assignment": (np.full(18, 99), "controller indices"),
        "/controllers/u_min": (np.array([1.0, 0.0, 0.0]), "contain u = 0"),
    }
    for key, (value, msg) in cases.items():
        path = write_bank(tmp_path / "s.h5", {**vals, key: value})
        expect(BankFormatError, path, key=key, match=msg)
    vals = bank_values(mixer=True)
    G = vals["/controllers/input_rows"]
    cases = {
        "/controllers/input_rows": (2.0 * G, "unit norm"),
        "/controllers/input_min": (np.abs(vals["/controllers/input_min"]), "hold u = 0"),
    }
    for key, (value, msg) in cases.items():
        path = write_bank(tmp_path / "s.h5", {**vals, key: value})
        expect(BankFormatError, path, key=key, match=msg)
    path = write_bank(tmp_path / "s.h5", {**vals, "/controllers/input_min": np.zeros(3)})
    expect(BankFormatError, path, key="/controllers/input_min", match="dimension ni")


# --- hostile structure, refused before data is read --------------------------------------------

@pytest.mark.parametrize("make", [
    lambda f: f.__setitem__("/controllers/alias", h5py.SoftLink("/controllers/H")),
    lambda f: f.__setitem__("/extra", h5py.ExternalLink("/etc/passwd", "/x")),
])
def test_links_are_refused(bank_file, make):
    with h5py.File(bank_file, "r+") as f:
        make(f)
    expect(BankHostileError, bank_file, match="link")


def test_virtual_dataset_is_refused(bank_file, tmp_path):
    src = tmp_path / "src.h5"
    with h5py.File(src, "w") as s:
        s["x"] = np.arange(4.0)
    with h5py.File(bank_file, "r+") as f:
        layout = h5py.VirtualLayout(shape=(4,), dtype="f8")
        layout[:] = h5py.VirtualSource(str(src), "x", shape=(4,))
        f.create_virtual_dataset("/extra_vds", layout)
    expect(BankHostileError, bank_file, key="/extra_vds", match="virtual")


def test_external_raw_storage_is_refused(bank_file, tmp_path):
    with h5py.File(bank_file, "r+") as f:
        f.create_dataset("/extra_ext", shape=(4,), dtype="f8", external=[(str(tmp_path / "raw"), 0, 32)])
    expect(BankHostileError, bank_file, key="/extra_ext", match="external")


@pytest.mark.parametrize("kw", [dict(compression="lzf"), dict(scaleoffset=2)])
def test_unknown_filters_are_refused(bank_file, kw):
    with h5py.File(bank_file, "r+") as f:
        f.create_dataset("/extra_filtered", data=np.arange(100.0), chunks=(10,), **kw)
    expect(BankHostileError, bank_file, key="/extra_filtered", match="filter")


def test_absurd_declared_shape_is_refused(bank_file):
    with h5py.File(bank_file, "r+") as f:  # declared, never allocated: a tiny file
        f.create_dataset("/extra_huge", shape=(10**6, 10**6), dtype="f8", chunks=(10, 10))
    expect(BankHostileError, bank_file, key="/extra_huge", match="exceeds")


def test_absurd_declared_shape_of_a_layout_item_is_refused(bank_file):
    with h5py.File(bank_file, "r+") as f:
        del f["/gap/matrix"]
        f.create_dataset("/gap/matrix", shape=(10**5, 10**5), dtype="f8", chunks=(10, 10),
                         fletcher32=True).attrs["units"] = "1"
    expect(BankHostileError, bank_file, key="/gap/matrix")


def test_deep_nesting_is_refused(bank_file):
    with h5py.File(bank_file, "r+") as f:
        f.require_group("/a/b/c/d/e/f/g/h/i/j")
    expect(BankHostileError, bank_file, match="deeper")
