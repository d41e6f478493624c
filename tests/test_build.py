"""The compiler end to end: determinism, job independence, layout, atomic write, CLI."""

import json
import os
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from bankc import format as fmt
from bankc.cli import app
from bankc.compile import write as write_mod
from bankc.compile.pipeline import build_bank

from helpers.configs import default_config, dump_toml, with_overrides
from helpers.h5 import read_bank_h5 as _read_all

SMALL_CONFIG = with_overrides(default_config(), {
    "envelope.roll_count": 4, "envelope.pitch_count": 3, "gap.solver": "hamiltonian"})
SMALL = dump_toml(SMALL_CONFIG)


@pytest.fixture(scope="module")
def small_bank(tmp_path_factory):
    out = tmp_path_factory.mktemp("bank") / "small.h5"
    res = build_bank(SMALL, out, progress=False)
    return out, res


def test_layout_units_checksums_and_digest(small_bank):
    path, res = small_bank
    vals, root = _read_all(path)
    assert root[fmt.ATTR_FORMAT] == "bankc-bank" and root[fmt.ATTR_VERSION] == fmt.FORMAT_VERSION
    missing = [it.path for it in fmt.LAYOUT if it.required and it.path not in vals]
    assert not missing
    assert fmt.canonical_digest(vals) == root[fmt.ATTR_DIGEST] == res.content_digest
    with h5py.File(path, "r") as f:
        def check(name, obj):
            if isinstance(obj, h5py.Dataset):
                assert "units" in obj.attrs, name
                if obj.dtype.kind in "fiu" and obj.ndim > 0 and obj.size > 0:
                    assert obj.fletcher32 and obj.chunks is not None, name
        f.visititems(check)
    M, Mr = 12, res.reduction.representatives.size
    assert vals["/models/A"].shape == (M, 6, 6)
    assert vals["/gap/matrix"].shape == (M, M)
    assert vals["/controllers/H"].shape == (Mr, 15, 15)
    # the rotor polytope of the config (mode "mixer", the default) inside its extent
    G, lo, hi = res.config.vehicle.torque_polytope()
    assert vals["/controllers/input_rows"].shape == (4, 3)
    np.testing.assert_array_equal(vals["/controllers/input_rows"], G)
    np.testing.assert_array_equal(vals["/controllers/input_min"], lo)
    np.testing.assert_array_equal(vals["/controllers/input_max"], hi)
    np.testing.assert_array_equal(vals["/controllers/u_max"], res.config.vehicle.torque_limits())
    # the gap matrix is a symmetric matrix of gaps
    G = vals["/gap/matrix"]
    np.testing.assert_array_equal(G, G.T)
    assert np.all(np.diag(G) == 0) and G.min() >= 0 and G.max() <= 1
    # every grid point lies below the threshold from its controller's model
    reps, a = vals["/reduction/representatives"], vals["/reduction/assignment"]
    assert np.all(G[np.arange(M), reps[a]] < 0.2)


def test_box_mode_writes_the_one_axis_box_and_the_rotor_rows(tmp_path):
    res = build_bank(dump_toml(with_overrides(SMALL_CONFIG, {"vehicle.torque_limits": "box"})),
                     tmp_path / "box.h5", progress=False)
    vals, _ = _read_all(res.path)
    assert vals["/controllers/input_rows"].shape == (4, 3)  # every 1.2 bank: thrust-aware rotor rows
    assert vals["/controllers@input_limits"] == "rotor"
    h = 0.65 * 9.81 / (4 * 1.22e-5)
    np.testing.assert_allclose(vals["/controllers/u_max"][0], 2 * 0.225 * 1.22e-5 * min(700.0**2 - h, h))


def test_same_config_same_digest_and_jobs_do_not_matter(small_bank, tmp_path):
    _, res1 = small_bank
    res2 = build_bank(SMALL, tmp_path / "b2.h5", progress=False, jobs=2)
    assert res2.content_digest == res1.content_digest
    np.testing.assert_array_equal(res2.gaps.matrix, res1.gaps.matrix)


def test_config_text_and_provenance_stored(small_bank):
    path, res = small_bank
    vals, _ = _read_all(path)
    assert vals["/provenance/config_toml"] == res.config.to_toml()
    assert vals["/provenance@bankc_version"]
    assert vals["/provenance@hdf5_version"] == h5py.version.hdf5_version


def test_failed_write_keeps_previous_bank(small_bank, tmp_path, monkeypatch):
    src, _ = small_bank
    target = tmp_path / "bank.h5"
    target.write_bytes(Path(src).read_bytes())
    before = target.read_bytes()

    def boom(fd, data):
        os.write(fd, data[: len(data) // 2])  # half a file, then a crash
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(write_mod, "_write_all", boom)
    with pytest.raises(RuntimeError, match="disk on fire"):
        build_bank(SMALL, target, progress=False)
    assert target.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["bank.h5"]  # no temporary left behind


def test_cli_build_json_and_table(tmp_path):
    runner = CliRunner()
    cfg = tmp_path / "small.toml"
    cfg.write_text(SMALL)
    res = runner.invoke(app, ["build", str(cfg), "-o", str(tmp_path / "b.h5"), "--json", "--jobs", "2"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    assert summary["M"] == 12 and 1 <= summary["M_reduced"] <= 12
    assert set(summary["reduction_alternatives"]) == {"exact", "greedy", "sequential", "none"}
    assert summary["reduction_alternatives"]["exact"] <= summary["reduction_alternatives"]["greedy"]
    res = runner.invoke(app, ["build", str(cfg), "-o", str(tmp_path / "c.h5"), "--threshold", "0.5",
                              "--method", "greedy"])
    assert res.exit_code == 0, res.output
    assert "bank summary" in res.output and "threshold         0.5" in res.output


def test_numerical_failure_exits_1(tmp_path, monkeypatch):
    from bankc.compile import pipeline
    from bankc.errors import NumericalError

    def fail(*a, **k):
        raise NumericalError("gap matrix: pair (0, 1) failed to solve")

    monkeypatch.setattr(pipeline, "compute_gap_matrix", fail)
    cfg = tmp_path / "small.toml"
    cfg.write_text(SMALL)
    res = CliRunner().invoke(app, ["build", str(cfg), "-o", str(tmp_path / "b.h5"), "-q"])
    assert res.exit_code == 1 and "numerical failure" in res.output
    assert not (tmp_path / "b.h5").exists()


def test_the_papers_sluggish_weights_get_advice_on_what_to_build(small_bank):
    """The embedded paper config (read literally, its loops take minutes to settle) ends its
    build with the sluggish-loop warning, which names what to change and the config to fly."""
    _, res = small_bank
    slow = [w for w in res.warnings if "time constant above 1 s" in w]
    assert slow, res.warnings
    assert "mpc.Q" in slow[0] and "examples/flight.toml" in slow[0]
    assert (Path(__file__).resolve().parents[1] / "examples" / "flight.toml").is_file()
