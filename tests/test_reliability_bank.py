"""Issue 7, part A: the bank file under attack (corruption, hostile structure, killed writers,
readers during replacement). The campaigns live in ``tests/stress``; these are their small
versions, plus the hostile-structure cases not already in ``test_runtime_read.py``."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest
from stress import corruption, killed_writer, readers
from stress.common import PAPER_BANK, child_env, temp_files, two_banks
from stress.pool import LoadPool

from bankc import format as fmt
from bankc.errors import BankCorruptError, BankFormatError, BankHostileError
from bankc.runtime import hdf5 as hdf5_module
from bankc.runtime import load_bank

SEED = 20261213


# --- 1. corruption corpus -----------------------------------------------------------------------

@pytest.mark.slow  # a campaign: the slow set (README)
def test_corruption_corpus_is_rejected_or_loads_identical():
    res = corruption.run_campaign(500, SEED, workers=2)
    assert sum(res.by_class.values()) == 500
    for name in corruption.FAILURES:
        assert res.count(name) == 0, res.report()
    # the corpus reaches both sides: refusals of every main kind, and harmless mutations
    assert res.count("rejected:BankCorruptError") > 100 and res.count("rejected:BankFormatError") > 10
    assert res.count("identical") > 50
    assert set(res.by_kind) == set(corruption.mutations.KINDS)


@pytest.mark.parametrize("path", ["/switching/hysteresis", "/vehicle/rotor_speed_max"])
def test_a_scalar_stored_narrower_loads_as_the_layout_type(tmp_path, path):
    """Found by the 10,000-mutation corpus: an f8 scalar rewritten as f4 with an exactly
    representable value keeps its digest (the digest widens it), and loaded, but the bank's
    values held a float32. It loads now with everything identical, values in float64."""
    bank = tmp_path / "b.h5"
    shutil.copy(PAPER_BANK, bank)
    with h5py.File(bank, "r+") as f:
        data, attrs = f[path][()], dict(f[path].attrs)
        del f[path]
        f.create_dataset(path, data=np.float32(data))
        for k, v in attrs.items():
            f[path].attrs[k] = v
    got, ref = load_bank(bank), load_bank(PAPER_BANK)
    assert type(got.values[path]) is type(ref.values[path]) and got.values[path] == ref.values[path]
    assert got.values[path].dtype == np.float64


def test_the_pool_reports_wrong_loads_crashes_and_hangs(tmp_path):
    """The harness can fail: a valid bank with other content, a dead worker, a stuck one."""
    results = {}

    def done(i, payload, res):
        results[i] = corruption.outcome_class(res)

    other = tmp_path / "other.h5"
    shutil.copyfile(PAPER_BANK.with_name("tuned.h5"), other)
    with LoadPool(PAPER_BANK, workers=1, timeout=2.0) as pool:
        pool.run([(0, str(PAPER_BANK), None), (1, str(other), None)], done)
        worker = pool._workers[0].proc
        worker.kill()
        worker.wait()
        pool.run([(2, str(PAPER_BANK), None)], done)
        os.kill(pool._workers[0].proc.pid, signal.SIGSTOP)
        pool.run([(3, str(PAPER_BANK), None), (4, str(PAPER_BANK), None)], done)
        assert pool.restarts == 2
    assert results == {0: "identical", 1: "silent-wrong", 2: "crash", 3: "hang", 4: "identical"}


def _global_heap_objects(data: bytes):
    """(collection offset, object offset, index) of every object of every global heap collection."""
    out, pos = [], data.find(b"GCOL")
    while pos >= 0:
        end, p = pos + int.from_bytes(data[pos + 8:pos + 16], "little"), pos + 16
        while p + 16 <= end:
            index, length = int.from_bytes(data[p:p + 2], "little"), int.from_bytes(data[p + 8:p + 16], "little")
            out.append((pos, p, index))
            p += 16 + -(-length // 8) * 8 if index else length
        pos = data.find(b"GCOL", pos + 4)
    return out


@pytest.mark.parametrize("where, value", [("free", 0), ("object", 2**64 - 1)])
def test_malformed_global_heap_is_refused_not_looped_on(tmp_path, where, value):
    """Regression: libhdf5 2.0 loops forever on a zero-sized free-space object of a global heap
    collection (the variable-length strings) and trusts object sizes; the campaign found it
    (13 hangs in 3000 mutations, seed 2). Loaded in a subprocess so a regression fails, not hangs."""
    data = bytearray(PAPER_BANK.read_bytes())
    objects = _global_heap_objects(bytes(data))
    assert len({c for c, _, _ in objects}) >= 1
    _, p, _ = next(o for o in objects if (o[2] == 0) == (where == "free"))
    data[p + 8:p + 16] = value.to_bytes(8, "little")
    bad = tmp_path / "heap.h5"
    bad.write_bytes(bytes(data))
    code = ("import sys\nfrom bankc.runtime import load_bank\nfrom bankc.errors import BankCorruptError\n"
            "try:\n    load_bank(sys.argv[1])\nexcept BankCorruptError as exc:\n    print(exc)\n")
    res = subprocess.run([sys.executable, "-c", code, str(bad)], env=child_env(), capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert "global heap collection at byte" in res.stdout and f"declares {value} bytes" in res.stdout


def test_every_global_heap_of_the_committed_banks_is_walked_cleanly():
    for name in ("paper.h5", "tuned.h5", "tuned-odd.h5"):
        path = PAPER_BANK.with_name(name)
        assert _global_heap_objects(path.read_bytes())  # there is something to walk
        hdf5_module.check_global_heaps(str(path))


# --- 2. hostile structure, refused before data is read --------------------------------------------

@pytest.fixture
def bank_file(tmp_path):
    dst = tmp_path / "bank.h5"
    shutil.copyfile(PAPER_BANK, dst)
    return dst


@pytest.fixture
def reads(monkeypatch):
    """Every dataset read and attribute read by name, through h5py's high-level API."""
    seen = []
    ds_get, attr_get = h5py.Dataset.__getitem__, h5py.AttributeManager.__getitem__

    def dataset_getitem(self, *args, **kw):
        seen.append(self.name)
        return ds_get(self, *args, **kw)

    def attr_getitem(self, name):
        obj = h5py.h5i.get_name(self._id).decode()
        seen.append(f"/@{name}" if obj == "/" else f"{obj}@{name}")
        return attr_get(self, name)

    monkeypatch.setattr(h5py.Dataset, "__getitem__", dataset_getitem)
    monkeypatch.setattr(h5py.AttributeManager, "__getitem__", attr_getitem)
    return seen


def test_the_read_spy_sees_every_read(reads):
    load_bank(PAPER_BANK)
    assert {"/controllers/H", "/provenance/config_toml", "/switching@mode", "/@format"} <= set(reads)


def refused(err_type, path, key, reads, match=None, no_dataset_read=False):
    """load_bank refuses ``path`` with ``err_type`` naming ``key``, which it never read."""
    with pytest.raises(err_type, match=match) as info:
        load_bank(path)
    err = info.value
    assert err.key == key and key in str(err) and str(path) in str(err)
    assert key not in reads
    if no_dataset_read:
        assert not [r for r in reads if "@" not in r], reads
    return err


def _with_filter(f, path, data, filter_id, values=(), fletcher32=False):
    """A chunked float dataset with ``filter_id`` in its pipeline (optional: HDF5 skips a filter
    it does not have, so any id can be written)."""
    dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
    dcpl.set_chunk(data.shape)
    if fletcher32:
        dcpl.set_fletcher32()
    dcpl.set_filter(filter_id, h5py.h5z.FLAG_OPTIONAL, values)
    dsid = h5py.h5d.create(f.id, path.encode(), h5py.h5t.IEEE_F64LE, h5py.h5s.create_simple(data.shape),
                           dcpl=dcpl)
    ds = h5py.Dataset(dsid)
    ds[...] = data
    return ds


@pytest.mark.parametrize("filter_id, values, name", [
    (32123, (1, 2), "an unregistered id"),
    (h5py.h5z.FILTER_SZIP, (32, 8), "szip"),
    (h5py.h5z.FILTER_NBIT, (), "nbit"),
])
def test_unknown_filter_ids_are_refused(bank_file, reads, filter_id, values, name):
    with h5py.File(bank_file, "r+") as f:
        _with_filter(f, "/extra_filtered", np.arange(100.0), filter_id, values)
    refused(BankHostileError, bank_file, "/extra_filtered", reads, match=f"filter {filter_id} ",
            no_dataset_read=True)


def test_unknown_filter_on_a_layout_dataset_is_refused(bank_file, reads):
    with h5py.File(bank_file, "r+") as f:
        H, units = f["/controllers/H"][()], f["/controllers/H"].attrs["units"]
        del f["/controllers/H"]
        _with_filter(f, "/controllers/H", H, 32123, fletcher32=True).attrs["units"] = units
    reads.clear()
    refused(BankHostileError, bank_file, "/controllers/H", reads, match="filter 32123", no_dataset_read=True)


def test_layout_dataset_as_soft_link_to_an_equal_array_is_refused(bank_file, reads):
    with h5py.File(bank_file, "r+") as f:  # the paper bank's P equals its Q: same content, still refused
        assert np.array_equal(f["/controllers/P"][()], f["/controllers/Q"][()])
        del f["/controllers/P"]
        f["/controllers/P"] = h5py.SoftLink("/controllers/Q")
    reads.clear()
    refused(BankHostileError, bank_file, "/controllers/P", reads, match="soft link", no_dataset_read=True)


def test_dangling_soft_link_is_refused(bank_file, reads):
    with h5py.File(bank_file, "r+") as f:
        f["/gap/nowhere"] = h5py.SoftLink("/no/such/object")
    reads.clear()
    refused(BankHostileError, bank_file, "/gap/nowhere", reads, match="soft link", no_dataset_read=True)


def test_layout_group_as_external_link_to_a_valid_bank_is_refused(bank_file, tmp_path, reads):
    donor = shutil.copyfile(PAPER_BANK, tmp_path / "donor.h5")
    with h5py.File(bank_file, "r+") as f:
        del f["/controllers"]
        f["/controllers"] = h5py.ExternalLink(str(donor), "/controllers")
    reads.clear()
    refused(BankHostileError, bank_file, "/controllers", reads, match="external link", no_dataset_read=True)


def test_layout_dataset_as_virtual_dataset_of_its_own_values_is_refused(bank_file, tmp_path, reads):
    src = tmp_path / "src.h5"
    with h5py.File(bank_file, "r+") as f:
        H, units = f["/controllers/H"][()], f["/controllers/H"].attrs["units"]
        with h5py.File(src, "w") as s:
            s["H"] = H
        layout = h5py.VirtualLayout(shape=H.shape, dtype="f8")
        layout[...] = h5py.VirtualSource(str(src), "H", shape=H.shape)
        del f["/controllers/H"]
        f.create_virtual_dataset("/controllers/H", layout).attrs["units"] = units
    reads.clear()
    refused(BankHostileError, bank_file, "/controllers/H", reads, match="virtual", no_dataset_read=True)


def test_huge_contiguous_dataset_is_refused(bank_file, reads):
    with h5py.File(bank_file, "r+") as f:  # declared, never allocated
        f.create_dataset("/extra_huge", shape=(10**7, 10**5), dtype="f8")
    refused(BankHostileError, bank_file, "/extra_huge", reads, match="exceeds", no_dataset_read=True)


def test_huge_string_dataset_is_refused(bank_file, reads):
    with h5py.File(bank_file, "r+") as f:
        f.create_dataset("/provenance/extra_text", shape=(10**9,), dtype=h5py.string_dtype(), chunks=(10,))
    refused(BankHostileError, bank_file, "/provenance/extra_text", reads, match="exceeds",
            no_dataset_read=True)


def test_datasets_declaring_too_much_together_are_refused(bank_file, reads):
    each = hdf5_module.MAX_DATASET_BYTES // 8 - 1  # float64 elements: each one below the limit
    with h5py.File(bank_file, "r+") as f:
        for i in range(5):
            f.create_dataset(f"/extra/d{i}", shape=(each,), dtype="f8", chunks=(1000,))
    with pytest.raises(BankHostileError, match="datasets and attributes declare more than") as info:
        load_bank(bank_file)
    assert info.value.key.startswith("/extra/d") and not [r for r in reads if "@" not in r]


def test_too_many_objects_are_refused(bank_file, reads):
    with h5py.File(bank_file, "r+") as f:
        g = f.create_group("/extra")
        for i in range(hdf5_module.MAX_OBJECTS):
            g.create_group(f"g{i}")
    with pytest.raises(BankHostileError, match=f"more than {hdf5_module.MAX_OBJECTS} objects") as info:
        load_bank(bank_file)
    assert info.value.key.startswith("/extra/") and not [r for r in reads if "@" not in r]


def test_large_attribute_is_refused_by_its_declared_size(bank_file, reads, monkeypatch):
    """A declared-only huge attribute cannot exist: HDF5 stores an attribute's value in its
    header and refuses a dataspace larger than the stored data (next test). The size check
    is exercised with the limit lowered to 4 KiB, below a 5000-byte attribute on the root."""
    with h5py.File(bank_file, "r+") as f:
        f.attrs["big"] = np.zeros(5000, dtype="u1")
    monkeypatch.setattr(hdf5_module, "MAX_DATASET_BYTES", 4096)
    refused(BankHostileError, bank_file, "/@big", reads, match="5000 bytes", no_dataset_read=True)


def test_attribute_with_a_forged_huge_dataspace_is_refused_naming_its_object(bank_file, reads):
    with h5py.File(bank_file, "r+") as f:
        f.create_group("/extra_attr").attrs["big"] = np.zeros(7919, dtype="u1")
    data = bytearray(bank_file.read_bytes())
    dims = (7919).to_bytes(8, "little")
    assert data.count(dims) == 2  # dimension and maximum dimension of the dataspace message
    bank_file.write_bytes(bytes(data).replace(dims, (2**40).to_bytes(8, "little")))
    refused(BankCorruptError, bank_file, "/extra_attr", reads, match="attributes cannot be listed",
            no_dataset_read=True)


def _retype_dataset(f, path, data, **kw):
    units = f[path].attrs["units"]
    del f[path]
    f.create_dataset(path, data=data, **kw).attrs["units"] = units


def _retype_attr(f, path, value):
    obj, name = fmt.split_path(path)
    f[obj].attrs[name] = value


WRONG_DTYPES = {
    "compound where float": ("/controllers/H", lambda f, p: _retype_dataset(
        f, p, np.zeros(f[p].shape, dtype=[("re", "<f8"), ("im", "<f8")]), chunks=True, fletcher32=True)),
    "complex where float": ("/controllers/A", lambda f, p: _retype_dataset(
        f, p, f[p][()].astype(complex), chunks=True, fletcher32=True)),
    "opaque where float": ("/controllers/B", lambda f, p: _retype_dataset(
        f, p, np.zeros(f[p].shape, dtype="V8"), chunks=True, fletcher32=True)),
    "reference where float": ("/controllers/K0", lambda f, p: _retype_dataset(
        f, p, np.full(f[p].shape, f["/controllers"].ref, dtype=h5py.ref_dtype))),
    "string where float": ("/vehicle/mass", lambda f, p: _retype_dataset(f, p, "0.65")),
    "string attribute where float": ("/gap@threshold", lambda f, p: _retype_attr(f, p, "0.2")),
    "int where str": ("/provenance/config_toml", lambda f, p: _retype_dataset(f, p, 7)),
    "int attribute where str": ("/switching@mode", lambda f, p: _retype_attr(f, p, 1)),
    "float where int": ("/reduction/assignment", lambda f, p: _retype_dataset(
        f, p, f[p][()].astype(float), chunks=True, fletcher32=True)),
    "float attribute where int": ("/controllers@horizon", lambda f, p: _retype_attr(f, p, 5.0)),
    "string attribute where bool": ("/envelope@roll_periodic", lambda f, p: _retype_attr(f, p, "False")),
    "group where dataset": ("/controllers/F", lambda f, p: (f.__delitem__(p), f.create_group(p))),
}


@pytest.mark.parametrize("case", list(WRONG_DTYPES))
def test_wrong_dtypes_are_refused_before_the_value_is_read(bank_file, reads, case):
    path, change = WRONG_DTYPES[case]
    with h5py.File(bank_file, "r+") as f:
        change(f, path)
    reads.clear()
    refused(BankFormatError, bank_file, path, reads, match="expected")


def test_digest_item_list_of_integers_is_refused(bank_file, reads):
    with h5py.File(bank_file, "r+") as f:
        f.attrs[fmt.ATTR_DIGEST_ITEMS] = np.arange(53)
    reads.clear()
    refused(BankFormatError, bank_file, f"/@{fmt.ATTR_DIGEST_ITEMS}", reads, match="1-D array of strings")


# --- 3. killed writer ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def tiny_banks(tmp_path_factory):
    """Banks a and b of two tiny configs (3 x 3 grid), built once with the CLI."""
    return two_banks(tmp_path_factory.mktemp("tiny"))


@pytest.mark.slow  # a campaign: the slow set (README)
def test_killed_writer_never_loses_the_bank(tiny_banks):
    res = killed_writer.run_kills(20, SEED, banks=tiny_banks)
    report = res.report()
    assert res.lost == 0 and res.kills >= 20, report
    assert set(res.outcomes) <= {"kept-previous", "replaced-by-new"}, report
    # both sides were hit: kills are aimed at each, and rounds go on (bounded) until they are
    assert set(killed_writer.REQUIRED_PHASES) <= res.phases(), report
    # leftovers of dead writers: hidden temp names only, never loaded as something else
    assert all(n.startswith(".bank.h5.") and n.endswith(".tmp") for n in res.stale_names), report
    assert not [k for k in res.stale_loads if k == "OTHER DIGEST"], report
    assert res.final_build_rc == 0 and res.final_digest_ok and res.inspect_rc == 0, report
    assert res.left_after_final == 0, report
    assert res.removed_during + res.removed_by_final == len(res.stale_names), report


def test_leftover_temp_files_go_only_when_no_writer_is_alive(tmp_path):
    """Leftovers go when no writer of the folder holds its flock, and only the target's
    ``.NAME.*.tmp`` files older than STALE_AGE; a live writer's lock stops the cleaning."""
    import fcntl

    from bankc.compile.write import STALE_AGE, remove_stale_temp_files, write_bank

    from helpers.banks import bank_values

    target = tmp_path / "bank.h5"
    names = (".bank.h5.dead1.tmp", ".bank.h5.dead2.tmp", ".bank.h5.young.tmp", ".other.h5.dead.tmp",
             "bank.h5.dead.tmp")
    past = time.time() - STALE_AGE - 5.0
    for name in names:
        (tmp_path / name).write_bytes(b"partial")
        if "young" not in name:
            os.utime(tmp_path / name, (past, past))
    live = os.open(tmp_path, os.O_RDONLY)
    try:
        fcntl.flock(live, fcntl.LOCK_SH | fcntl.LOCK_NB)  # a writer at work in the folder
        assert remove_stale_temp_files(target) == []
        assert len(list(tmp_path.iterdir())) == len(names)
    finally:
        os.close(live)
    assert sorted(p.name for p in remove_stale_temp_files(target)) == [".bank.h5.dead1.tmp",
                                                                        ".bank.h5.dead2.tmp"]
    os.utime(tmp_path / ".bank.h5.young.tmp", (past, past))
    write_bank(target, bank_values())  # a build cleans before it writes
    assert sorted(p.name for p in tmp_path.iterdir()) == [".other.h5.dead.tmp", "bank.h5",
                                                          "bank.h5.dead.tmp"]
    assert load_bank(target).n_controllers >= 1


def test_temp_files_are_recognized_by_the_target_name(tmp_path):
    target = tmp_path / "bank.h5"
    for name in (".bank.h5.abc123.tmp", ".bank.h5.x.tmp", "bank.h5.tmp", ".other.h5.a.tmp", "bank.h5"):
        (tmp_path / name).write_bytes(b"")
    assert [p.name for p in temp_files(target)] == [".bank.h5.abc123.tmp", ".bank.h5.x.tmp"]


# --- 4. readers during replacement -----------------------------------------------------------------

@pytest.mark.slow  # a campaign: the slow set (README)
def test_readers_during_replacement_see_old_or_new_never_torn(tiny_banks):
    res = readers.run_readers(readers=2, rebuilds=3, banks=tiny_banks)
    report = res.report()
    assert res.builds == [0, 0, 0] and res.replacements == 3, report
    assert res.failed_loads == 0 and res.failed_opens == 0, report
    assert set(res.loads) == {"bank a", "bank b"}, report  # both banks were read
    assert sum(res.opens.values()) > 0
