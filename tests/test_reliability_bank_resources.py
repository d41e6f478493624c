"""Issue 13: bank files of hostile size are refused from their declared sizes, each in its own
process under an address-space limit (the suite-sized run of ``tests/stress/bank_resources.py``;
wall time and peak memory are reported there, never asserted here)."""

from __future__ import annotations

import types

import pytest
from stress import bank_resources as br

from bankc.runtime import hdf5

from helpers.banks import bank_values

CASES = {c.name: c for c in br.CASES}
SUITE = {  # case -> the key load_bank must name ("" for the whole file)
    "3-float dataset with a 1 GiB chunk": "/controllers/u_max",
    "1000 x 1000 periodic grid, 1 model declared": "/envelope/operating_points",
    "a bank with a 2 GB tail (sparse)": "",
    "10^6 objects in one global heap collection": "",
    "8 MiB attribute behind 1000 hard links": None,  # loads: the attribute is counted once, never read
}


@pytest.mark.parametrize("name", list(SUITE))
def test_hostile_sizes_are_refused_in_a_memory_limited_process(tmp_path, name):
    base = types.SimpleNamespace(vals={**bank_values(mixer=True), "/controllers@input_limits": "rotor"})
    (case, key) = CASES[name], SUITE[name]
    path = tmp_path / "hostile.h5"
    case.make(base, path)
    res = br.run_one(path)
    if key is None:
        assert res["verdict"] == "flies", res
    else:
        assert res["verdict"] == "refused" and res["key"] == key, res


def test_the_heap_walk_stops_at_its_object_budget(tmp_path, monkeypatch):
    """The limit the 10^6-object collection hits, seen on an ordinary bank with a budget of 5."""
    from bankc.compile.write import write_bank
    from bankc.errors import BankHostileError
    from bankc.runtime import load_bank

    path = write_bank(tmp_path / "b.h5", bank_values())
    load_bank(path)
    monkeypatch.setattr(hdf5, "MAX_HEAP_OBJECTS", 5)
    with pytest.raises(BankHostileError, match="more than 5 global heap objects"):
        load_bank(path)


def test_attributes_behind_many_links_are_listed_once_per_object(tmp_path, monkeypatch):
    """The element census of load_bank (bank.unknown) listed an object's attributes once per
    link path: 1000 links to a group with an 8 MiB attribute cost 5.5 s. Once per object now."""
    import h5py

    from bankc.runtime import load_bank

    base = types.SimpleNamespace(vals=bank_values())
    path = tmp_path / "links.h5"
    CASES["8 MiB attribute behind 1000 hard links"].make(base, path)
    listed = []
    it = h5py.AttributeManager.__iter__
    monkeypatch.setattr(h5py.AttributeManager, "__iter__", lambda self: (listed.append(1), it(self))[1])
    bank = load_bank(path)
    assert "/link0999@blob" in bank.unknown and "/extra@blob" in bank.unknown
    with h5py.File(path, "r") as f:
        objects = len({f[p].id for p in ["/"] + [f"/{k}" for k in f] + [f"/{g}/{k}" for g in f if isinstance(
            f[g], h5py.Group) for k in f[g]]})
    assert len(listed) <= 2 * objects + 2  # the structure walk and the census, once each
