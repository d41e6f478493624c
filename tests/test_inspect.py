"""bankc inspect / bankc diff: every option through the CLI, checked against the bank read with plain h5py."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from bankc import format as fmt
from bankc import format_schema
from bankc import gap as gapmod
from bankc import review as rv
from bankc.cli import app
from bankc.compile.pipeline import build_bank
from bankc.compile.write import write_bank

from helpers.configs import default_config, dump_toml, with_overrides

# 5 x 4 points over +-30 deg: 20 models, clusters of several points (M' = 6), built in ~1 s
SMALL_CONFIG = with_overrides(default_config(), {
    "envelope.roll_deg": [-30.0, 30.0], "envelope.roll_count": 5,
    "envelope.pitch_deg": [-30.0, 30.0], "envelope.pitch_count": 4, "gap.solver": "hamiltonian"})
SMALL = dump_toml(SMALL_CONFIG)
# a list envelope: points where the Euclidean nearest point differs from the L1 nearest one
LIST_POINTS = [[0.0, 0.0], [6.0, 6.0], [0.0, 10.0], [20.0, -10.0], [-15.0, 5.0], [30.0, 30.0]]
LIST = dump_toml(with_overrides(SMALL_CONFIG, {"envelope": {"points_deg": LIST_POINTS}}))
# a full roll circle (periodic: -120 ... 180 deg) at pitch 0
CIRCLE = dump_toml(with_overrides(SMALL_CONFIG, {
    "envelope.roll_deg": [-180.0, 180.0], "envelope.roll_count": 6,
    "envelope.pitch_deg": [0.0, 0.0], "envelope.pitch_count": 1}))
REPO = Path(__file__).resolve().parent.parent

runner = CliRunner()


def _read_all(path):
    """Every layout item of a bank with plain h5py (independent of bankc's reader)."""
    vals = {}
    with h5py.File(path, "r") as f:
        for it in fmt.LAYOUT:
            obj, attr = fmt.split_path(it.path)
            if attr is None:
                if obj in f:
                    v = f[obj].asstr()[()] if it.kind == "str" else f[obj][()]
                    vals[it.path] = v
            elif obj in f and attr in f[obj].attrs:
                v = f[obj].attrs[attr]
                vals[it.path] = v.decode() if isinstance(v, bytes) else v
        root = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
    return vals, root


def _rewrite(src, dst, **changes):
    """A consistent bank (fresh digest) with some layout values replaced."""
    vals, _ = _read_all(src)
    vals.update(changes)
    write_bank(dst, vals)
    return dst


def _invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def _one_line_error(res, code=2):
    assert res.exit_code == code, res.output
    assert "Traceback" not in res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1, res.output
    return lines[0]


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    out = tmp_path_factory.mktemp("inspect") / "small.h5"
    build_bank(SMALL, out, progress=False)
    return out


@pytest.fixture(scope="module")
def bank_th3(tmp_path_factory):
    out = tmp_path_factory.mktemp("inspect") / "small_th3.h5"
    build_bank(SMALL, out, threshold=0.3, progress=False)
    return out


@pytest.fixture(scope="module")
def list_bank(tmp_path_factory):
    out = tmp_path_factory.mktemp("inspect") / "list.h5"
    build_bank(LIST, out, progress=False)
    return out


@pytest.fixture(scope="module")
def circle_bank(tmp_path_factory):
    out = tmp_path_factory.mktemp("inspect") / "circle.h5"
    build_bank(CIRCLE, out, progress=False)
    return out


@pytest.fixture(scope="module")
def scenario_bank(tmp_path_factory):
    out = tmp_path_factory.mktemp("inspect") / "scenarios.h5"
    build_bank(dump_toml(with_overrides(SMALL_CONFIG, {
        "uncertainty.inertia_scale": [0.9, 1.1], "uncertainty.inertia_count": 2})), out, progress=False)
    return out


@pytest.fixture(scope="module")
def truth(bank):
    vals, root = _read_all(bank)
    return vals, root


def test_public_api_of_the_review_package():
    assert sorted(rv.__all__) == [
        "BankView", "FIGURE_PIXELS", "Figures", "Problem", "SLOW_TIME_CONSTANT", "Validation", "diff",
        "draw_figures", "draw_margins", "equal_within", "heatmap_order", "margin_warnings", "margins", "near_threshold",
        "nearest_point", "open_bank", "pair", "plot_bank", "plot_margins", "review", "schema_path", "summary",
        "to_json", "validate"]
    assert all(hasattr(rv, name) for name in rv.__all__)


# --- schema ---------------------------------------------------------------------------------

def test_schema_file_is_the_generated_layout():
    text = (REPO / "schemas" / "bank.schema.json").read_text("utf-8")
    assert json.loads(text) == format_schema.json_schema()
    assert text == json.dumps(format_schema.json_schema(), indent=2) + "\n"  # byte-stable regeneration
    paths = json.loads(text)["properties"]["paths"]["properties"]
    assert "/controllers/health_spectral_radius" in paths and "/gap/matrix" in paths


def test_schema_is_a_json_schema_of_the_manifest():
    import jsonschema

    schema = json.loads((REPO / "schemas" / "bank.schema.json").read_text("utf-8"))
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert f"/{fmt.FORMAT_VERSION}/" in schema["$id"]
    required = schema["properties"]["paths"]["required"]
    assert {it.path for it in fmt.LAYOUT if it.required} <= set(required)


@pytest.mark.parametrize("name", ["paper", "tuned"])
def test_committed_banks_manifests_validate(name):
    import jsonschema

    schema = json.loads((REPO / "schemas" / "bank.schema.json").read_text("utf-8"))
    manifest = format_schema.manifest(REPO / "banks" / f"{name}.h5")
    json.dumps(manifest)  # JSON-ready
    jsonschema.Draft202012Validator(schema).validate(manifest)
    assert manifest["paths"]["/gap/matrix"]["fletcher32"] is True


def test_manifest_reads_no_data_and_follows_no_links(tmp_path):
    path = tmp_path / "hostile.h5"
    with h5py.File(path, "w") as f:
        g = f.create_group("loop")
        g["self"] = g  # a hard-link cycle
        f["soft"] = h5py.SoftLink("/nowhere")
        f["ext"] = h5py.ExternalLink("/etc/passwd", "/x")
        f.create_dataset("huge", shape=(2**40,), dtype="f8", chunks=(2**20,))
    m = format_schema.manifest(path)
    assert m["paths"]["/soft"] == {"kind": "soft_link", "target": "/nowhere"}
    assert m["paths"]["/ext"]["kind"] == "external_link"
    assert m["paths"]["/loop/self"]["seen_before"] is True and m["paths"]["/huge"]["shape"] == [2**40]
    assert m["truncated"] is False and m["root_attributes"] == {}
    res = _invoke("inspect", path, "--validate")
    assert res.exit_code == 2 and "not a bankc bank" in res.output


def _schema_fails(bank, tmp_path, change, key, says):
    bad = shutil.copy(bank, tmp_path / "schema_bad.h5")
    with h5py.File(bad, "r+") as f:
        change(f)
    out = _validate_fails(bad, key)
    assert "schema: " in out and says in out, out


def _recreate(f, path, **kw):
    data = f[path][()]
    attrs = dict(f[path].attrs)
    del f[path]
    ds = f.create_dataset(path, data=kw.pop("data", data), **kw)
    ds.attrs.update(attrs)


@pytest.mark.parametrize("key, change, says", [
    ("/controllers/K0", lambda f: f.__delitem__("/controllers/K0"), "required element missing"),
    ("/reduction/assignment", lambda f: _recreate(f, "/reduction/assignment", data=np.zeros(20, "f8"),
                                                  chunks=True, fletcher32=True),
     "expected kind i8, found dtype float"),
    ("/controllers/K0", lambda f: _recreate(f, "/controllers/K0", data=np.zeros((6, 4, 6)),
                                            chunks=True, fletcher32=True),
     "wrong shape; expected ('Mr', 3, 6) instead of (6, 4, 6)"),
    ("/vehicle/inertia", lambda f: f["/vehicle/inertia"].attrs.__delitem__("units"),
     "units attribute missing, expected 'kg*m^2'"),
    ("/gap/matrix", lambda f: _recreate(f, "/gap/matrix", chunks=True), "without the fletcher32 checksum"),
    ("/gap/matrix", lambda f: _recreate(f, "/gap/matrix", data=f["/gap/matrix"][()].T.copy()[:0]),
     "wrong shape"),
    (f"/@{fmt.ATTR_VERSION}", lambda f: f.attrs.__setitem__(fmt.ATTR_VERSION, "2.0"), "'2.0'"),
])
def test_validate_names_the_hdf5_path_of_the_first_schema_failure(bank, tmp_path, key, change, says):
    _schema_fails(bank, tmp_path, change, key, says)


def test_validate_refuses_a_schema_file_that_is_no_json_schema(bank, tmp_path):
    bad = tmp_path / "bad.schema.json"
    bad.write_text(json.dumps({"$schema": "https://json-schema.org/draft/2020-12/schema", "items": [1]}))
    res = rv.validate(bank, schema=bad)
    assert not res.ok and res.problems[0].key is None and "is not a JSON Schema" in res.problems[0].message


def test_prose_spec_names_every_element():
    text = (REPO / "schemas" / "bank-format.md").read_text("utf-8")
    missing = [it.path for it in fmt.LAYOUT if f"| `{it.path}` |" not in text]
    assert not missing
    for it in fmt.LAYOUT:  # the row's units column is the layout's
        row = next(ln for ln in text.splitlines() if ln.startswith(f"| `{it.path}` |"))
        assert row.split("|")[4].strip() == it.units, row


def _spec_digest(vals):
    """The content digest as schemas/bank-format.md describes it (independent of bankc.format)."""
    import hashlib

    skip = {"/provenance@bankc_version", "/provenance@numpy_version", "/provenance@h5py_version",
            "/provenance@hdf5_version", "/provenance@created_utc"}
    h = hashlib.sha256(b"bankc-bank/1\n")
    for path in sorted(vals):
        if path in skip:
            continue
        v = vals[path]
        if isinstance(v, str):
            payload = b"s" + v.encode()
        else:
            a = np.asarray(v)
            tag, a = ((b"b", a.astype("u1")) if a.dtype.kind == "b" else
                      (b"i", a.astype("<i8")) if a.dtype.kind in "iu" else (b"f", a.astype("<f8")))
            payload = tag + json.dumps(list(a.shape)).encode() + b"|" + a.tobytes(order="C")
        h.update(path.encode() + b"\0" + len(payload).to_bytes(8, "little") + payload)
    return h.hexdigest()


def test_digest_follows_the_prose_spec(bank, truth):
    vals, root = truth
    # every required element, and the optional ones a 1.2 writer always writes
    assert set(vals) == {it.path for it in fmt.LAYOUT if it.required} | {"/controllers@input_limits"}
    assert _spec_digest(vals) == root[fmt.ATTR_DIGEST]
    changed = dict(vals, **{"/gap@threshold": 0.25})
    assert _spec_digest(changed) != root[fmt.ATTR_DIGEST]


# --- summary ----------------------------------------------------------------------------------

def test_json_summary_equals_what_the_bank_holds(bank, truth):
    vals, root = truth
    res = _invoke("inspect", bank, "--json")
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert s["format"] == root["format"] == "bankc-bank"
    assert s["format_version"] == root["format_version"]
    assert s["content_digest"] == root["content_digest"] == fmt.canonical_digest(vals)
    for k in ("bankc_version", "created_utc", "config_sha256", "numpy_version", "h5py_version",
              "hdf5_version"):
        assert s["provenance"][k] == vals[f"/provenance@{k}"]
    assert s["vehicle"]["mass_kg"] == vals["/vehicle/mass"]
    assert s["vehicle"]["inertia_kg_m2"] == vals["/vehicle/inertia"].tolist()
    assert s["vehicle"]["rotor_speed_max_rad_s"] == vals["/vehicle/rotor_speed_max"]
    ops = np.rad2deg(vals["/envelope/operating_points"])
    assert s["envelope"]["kind"] == vals["/envelope@kind"] == "grid"
    assert s["envelope"]["roll_deg"] == [ops[:, 0].min(), ops[:, 0].max()]
    assert s["envelope"]["pitch_values_deg"] == np.rad2deg(vals["/envelope/pitch_values"]).tolist()
    assert s["sample_time_s"] == vals["/models/sample_time"]
    reps, assign = vals["/reduction/representatives"], vals["/reduction/assignment"]
    assert s["M"] == len(assign) == 20
    assert s["M_reduced"] == len(reps)
    assert s["metric"] == vals["/gap@metric"] and s["solver"] == vals["/gap@solver"] == "hamiltonian"
    assert s["threshold"] == vals["/gap@threshold"] == 0.2
    assert s["method"] == vals["/reduction@method"]
    assert s["coverage_radius"] == vals["/reduction/coverage_radius"].max()
    assert s["horizon"] == vals["/controllers@horizon"]
    assert s["torque_max_Nm"] == vals["/controllers/u_max"].tolist()
    assert s["input_rows"] == vals["/controllers/input_rows"].shape[0]
    assert s["switching"]["lam"] == vals["/switching@lam"]
    rho, tau = vals["/controllers/health_spectral_radius"], vals["/controllers/health_time_constant"]
    own = vals["/controllers/health_own_time_constant"]
    assert len(s["controllers"]) == len(reps)
    for c, row in enumerate(s["controllers"]):
        served = assign == c
        assert row["representative"] == reps[c]
        assert row["operating_point_deg"] == ops[reps[c]].tolist()
        assert row["size"] == served.sum()
        assert row["coverage_radius"] == vals["/reduction/coverage_radius"][c]
        assert row["max_spectral_radius"] == rho[c, served].max()
        assert row["max_time_constant_s"] == tau[c, served].max()
        assert row["own_time_constant_s"] == own[c]
        assert row["slow"] == (tau[c, served].max() > 1.0)
    assert sum(r["size"] for r in s["controllers"]) == s["M"]
    assert s["max_spectral_radius"] == np.nanmax(rho)
    assert s["problems"] == []


def test_text_summary_lists_every_controller_and_highlights_warnings(bank, truth):
    vals, _ = truth
    res = _invoke("inspect", bank)
    assert res.exit_code == 0, res.output
    out = res.stdout
    Mr = len(vals["/reduction/representatives"])
    assert f"M = 20 -> M' = {Mr}" in out
    assert "threshold 0.2" in out and "nugap (hamiltonian solver)" in out
    assert vals["/provenance@config_sha256"] in out and vals["/provenance@created_utc"] in out
    assert "sample time 0.004 s" in out and "grid 5 x 4" in out
    rows = [ln for ln in out.splitlines() if ln.startswith("  ") and ln.split()[0].isdigit()]
    assert [int(r.split()[0]) for r in rows] == list(range(Mr))
    slow = np.nanmax(vals["/controllers/health_time_constant"], axis=1) > 1.0
    assert slow.any()  # the paper's weights: a near-integrator closed loop
    assert f"WARNING  {slow.sum()} of {Mr} controllers have a closed-loop time constant above 1 s" in out


def _view_with(path, **changes):
    """A review view of a valid bank with some values replaced in memory: review facts the
    reader refuses to load (a controller unstable on a model of eq. 5, a controller serving
    nothing) cannot be written to a file any more, but the review must still judge them."""
    from dataclasses import replace

    view = rv.open_bank(path)
    values = dict(view.values)
    values.update(changes)
    return replace(view, values=values)


def test_unstable_controller_is_warned(bank, truth):
    vals, _ = truth
    reps, assign = vals["/reduction/representatives"], vals["/reduction/assignment"]
    j = int(next(i for i in range(len(assign)) if i not in reps))  # a served, non-representative point
    c = int(assign[j])
    A = vals["/models/A"].copy()
    A[j] = 1.05 * A[j]  # eigenvalues move off the unit circle
    K0 = h5py.File(bank, "r")["/controllers/K0"][c]
    rho_j = float(np.max(np.abs(np.linalg.eigvals(A[j] + vals["/models/B"][j] @ K0))))
    assert rho_j >= 1.0
    rho, tau = vals["/controllers/health_spectral_radius"].copy(), vals["/controllers/health_time_constant"].copy()
    rho[c, j], tau[c, j] = rho_j, np.inf
    view = _view_with(bank, **{"/models/A": A, "/controllers/health_spectral_radius": rho,
                               "/controllers/health_time_constant": tau})
    s = rv.summary(view)
    assert s["controllers"][c]["unstable"] is True
    assert json.loads(rv.to_json(s))["controllers"][c]["max_time_constant_s"] is None  # inf -> null
    assert any(f"controller {c} " in w and "unstable" in w for w in s["warnings"])


def test_a_bank_whose_models_are_not_eq5_is_refused_by_inspect(bank, tmp_path, truth):
    vals, _ = truth
    A = vals["/models/A"].copy()
    A[3] = 1.05 * A[3]
    bad = _rewrite(bank, tmp_path / "forged.h5", **{"/models/A": A})
    line = _one_line_error(_invoke("inspect", bad))
    assert "[/models/A]" in line and "not eq. 5 linearized" in line


# --- pair / near --------------------------------------------------------------------------------

def test_pair_equals_nugap_of_the_nearest_models(bank, truth):
    vals, _ = truth
    ops = np.rad2deg(vals["/envelope/operating_points"])
    a, b = ops[1] + [3.0, -2.0], ops[10] + [-1.0, 4.0]
    ia = int(np.argmin(np.hypot(*(ops - a).T)))
    ib = int(np.argmin(np.hypot(*(ops - b).T)))
    assert (ia, ib) == (1, 10)
    res = _invoke("inspect", bank, "--pair", *a, *b, "--json")
    assert res.exit_code == 0, res.output
    p = json.loads(res.stdout)["pair"]
    Ts = vals["/models/sample_time"]
    sys_ = [(vals["/models/A"][i], vals["/models/B"][i], np.eye(6), np.zeros((6, 3))) for i in (ia, ib)]
    info = gapmod.nugap_info(*sys_, solver="hamiltonian", dt=Ts)
    assert p["gap"] == pytest.approx(gapmod.nugap(*sys_, solver="hamiltonian", dt=Ts), abs=1e-12)
    assert p["gap"] == pytest.approx(vals["/gap/matrix"][ia, ib], rel=1e-9)
    assert p["peak_frequency_rad_per_sample"] == pytest.approx(info.peak_frequency, rel=1e-9)
    assert p["peak_frequency_hz"] == pytest.approx(info.peak_frequency / (2 * np.pi * Ts), rel=1e-9)
    assert [q["index"] for q in p["points"]] == [ia, ib]
    assert p["same_controller"] == (vals["/reduction/assignment"][ia] == vals["/reduction/assignment"][ib])
    text = _invoke("inspect", bank, "--pair", *a, *b)
    assert text.exit_code == 0
    assert f"{info.value:.6f}" in text.stdout and "rad/sample" in text.stdout and "Hz" in text.stdout


def test_pair_picks_the_euclidean_nearest_operating_point(list_bank):
    vals, _ = _read_all(list_bank)
    assert vals["/envelope@kind"] == "list"
    ops = np.rad2deg(vals["/envelope/operating_points"])
    assert np.allclose(ops, LIST_POINTS)
    q = [6.0, 18.0]  # Euclidean: (0, 10) at 10 < (6, 6) at 12; L1: (6, 6) at 12 < (0, 10) at 14
    assert int(np.argmin(np.hypot(*(ops - q).T))) == 2
    p = json.loads(_invoke("inspect", list_bank, "--pair", *q, *ops[0], "--json").stdout)["pair"]
    assert [x["index"] for x in p["points"]] == [2, 0]


def test_pair_wraps_roll_on_a_periodic_grid(circle_bank):
    vals, _ = _read_all(circle_bank)
    assert vals["/envelope@roll_periodic"]
    roll = np.rad2deg(vals["/envelope/operating_points"][:, 0])
    far = int(np.argmax(roll))  # 180 deg: 10 deg from -170 across the wrap, 70 deg from -120 without
    assert roll[far] == pytest.approx(180.0, abs=0.1) and roll.min() == pytest.approx(-120.0, abs=0.1)
    p = json.loads(_invoke("inspect", circle_bank, "--pair", -170, 0, 0, 0, "--json").stdout)["pair"]
    assert p["points"][0]["index"] == far
    assert p["gap"] == pytest.approx(vals["/gap/matrix"][far, p["points"][1]["index"]], rel=1e-9)


def test_pair_needs_four_numbers(bank):
    assert _invoke("inspect", bank, "--pair", "1", "2", "3").exit_code == 2


def test_near_lists_cross_cluster_pairs_closest_to_threshold(bank, truth):
    vals, _ = truth
    G, a, th = vals["/gap/matrix"], vals["/reduction/assignment"], vals["/gap@threshold"]
    brute = sorted((abs(G[i, j] - th), i, j) for i in range(len(a)) for j in range(i + 1, len(a))
                   if a[i] != a[j])
    res = _invoke("inspect", bank, "--near", 4, "--json")
    assert res.exit_code == 0, res.output
    near = json.loads(res.stdout)["near"]
    assert [r["indices"] for r in near] == [[i, j] for _, i, j in brute[:4]]
    for r in near:
        i, j = r["indices"]
        assert r["gap"] == G[i, j] and r["margin"] == pytest.approx(G[i, j] - th, abs=1e-15)
        assert r["controllers"] == [a[i], a[j]] and a[i] != a[j]
    text = _invoke("inspect", bank, "--near", 4)
    assert text.exit_code == 0 and "4 cross-cluster pairs closest to the threshold 0.2" in text.stdout
    assert f"{near[0]['gap']:.4f}  {near[0]['margin']:+.4f}" in text.stdout
    assert _invoke("inspect", bank, "--near", 0).exit_code == 2


# --- validate -------------------------------------------------------------------------------------

def test_validate_passes_on_a_fresh_bank(bank):
    res = _invoke("inspect", bank, "--validate")
    assert res.exit_code == 0, res.output
    assert res.stdout.startswith(f"valid: {bank}")
    assert "schemas/bank.schema.json" in res.stdout
    js = json.loads(_invoke("inspect", bank, "--validate", "--json").stdout)["validation"]
    assert js["ok"] is True and js["key"] is None and js["problems"] == []


def _validate_fails(path, key):
    res = _invoke("inspect", path, "--validate")
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output
    assert res.output.startswith(f"INVALID {path} [{key}]:"), res.output
    js = runner.invoke(app, ["inspect", str(path), "--validate", "--json"])
    assert js.exit_code == 2 and json.loads(js.stdout)["validation"]["key"] == key
    return res.output


@pytest.mark.parametrize("key", ["/gap/matrix", "/controllers/health_own_time_constant", "/vehicle/mass"])
def test_validate_fails_on_a_removed_dataset(bank, tmp_path, key):
    bad = shutil.copy(bank, tmp_path / "removed.h5")
    with h5py.File(bad, "r+") as f:
        del f[key]
    assert "required element missing" in _validate_fails(bad, key)


@pytest.mark.parametrize("obj, attr, value, key, says", [
    ("/gap", "threshold", 0.25, f"/@{fmt.ATTR_DIGEST}", "digest mismatch"),  # value: only the digest sees it
    ("/gap", "threshold", "high", "/gap@threshold", "expected kind f8"),
    ("/gap/matrix", "units", "rad", "/gap/matrix", "units 'rad'"),
    ("/", fmt.ATTR_FORMAT, "someone-elses-bank", f"/@{fmt.ATTR_FORMAT}", "not a bankc bank"),
])
def test_validate_fails_on_a_changed_attribute(bank, tmp_path, obj, attr, value, key, says):
    bad = shutil.copy(bank, tmp_path / "attr.h5")
    with h5py.File(bad, "r+") as f:
        f[obj].attrs[attr] = value
    assert says in _validate_fails(bad, key)


def _flip(path, offset):
    with open(path, "r+b") as fh:
        fh.seek(offset)
        b = fh.read(1)
        fh.seek(offset)
        fh.write(bytes([b[0] ^ 0x10]))


def test_validate_fails_on_a_flipped_byte_in_a_checksummed_chunk(bank, tmp_path):
    bad = shutil.copy(bank, tmp_path / "flip.h5")
    with h5py.File(bad, "r") as f:
        ds = f["/gap/matrix"]
        assert ds.fletcher32
        info = ds.id.get_chunk_info(0)
    _flip(bad, info.byte_offset + info.size // 2)
    out = _validate_fails(bad, "/gap/matrix")
    assert "unreadable" in out
    line = _one_line_error(_invoke("inspect", bad))  # plain inspect refuses it too, in one line
    assert line.startswith("error:") and "/gap/matrix" in line


def test_validate_fails_on_a_flipped_byte_of_a_scalar(bank, tmp_path):
    bad = shutil.copy(bank, tmp_path / "flip_scalar.h5")
    with h5py.File(bad, "r") as f:
        offset = f["/vehicle/mass"].id.get_offset()
        before = f["/vehicle/mass"][()]
    assert offset is not None
    _flip(bad, offset + 3)
    with h5py.File(bad, "r") as f:
        assert f["/vehicle/mass"][()] != before  # the flip landed in the value
    assert "digest mismatch" in _validate_fails(bad, f"/@{fmt.ATTR_DIGEST}")


def test_validate_fails_on_review_data_that_contradicts_itself(bank, tmp_path, truth):
    vals, _ = truth
    radius = vals["/reduction/coverage_radius"].copy()
    radius[0] *= 0.5
    bad = _rewrite(bank, tmp_path / "radius.h5", **{"/reduction/coverage_radius": radius})
    assert "controller 0: stored" in _validate_fails(bad, "/reduction/coverage_radius")
    rho = vals["/controllers/health_spectral_radius"].copy()
    c, j = 0, int(vals["/reduction/representatives"][0])
    rho[c, j] = 0.5
    bad = _rewrite(bank, tmp_path / "rho.h5", **{"/controllers/health_spectral_radius": rho})
    assert "recomputed" in _validate_fails(bad, "/controllers/health_spectral_radius")
    G = vals["/gap/matrix"].copy()
    G[0, 1] += 0.01
    bad = _rewrite(bank, tmp_path / "asym.h5", **{"/gap/matrix": G})
    assert "not symmetric" in _validate_fails(bad, "/gap/matrix")
    # plain inspect still shows such a bank, with the problem highlighted
    res = _invoke("inspect", bad)
    assert res.exit_code == 0 and "PROBLEM  [/gap/matrix] not symmetric" in res.stdout


def test_a_controller_serving_no_point_is_refused_in_one_line_not_a_crash(bank, tmp_path, truth):
    vals, _ = truth
    assign = vals["/reduction/assignment"].copy()
    assign[assign == 0] = 1  # controller 0 now serves nothing
    bad = _rewrite(bank, tmp_path / "idle.h5", **{"/reduction/assignment": assign})
    line = _one_line_error(_invoke("inspect", bad, "--validate"))
    assert "[/reduction/assignment]" in line


def test_versions_newer_minor_warns_unknown_major_refused(bank, tmp_path):
    newer = shutil.copy(bank, tmp_path / "newer.h5")
    with h5py.File(newer, "r+") as f:
        f.attrs[fmt.ATTR_VERSION] = "1.7"
        f.create_dataset("/future/feature", data=np.arange(3.0))
    res = _invoke("inspect", newer, "--validate", "--json")
    assert res.exit_code == 0, res.output
    warns = json.loads(res.stdout)["validation"]["warnings"]
    assert any("1.7 is newer" in w for w in warns)
    assert any("/future/feature" in w for w in warns)
    major = shutil.copy(bank, tmp_path / "major.h5")
    with h5py.File(major, "r+") as f:
        f.attrs[fmt.ATTR_VERSION] = "2.0"
    line = _one_line_error(_invoke("inspect", major))
    assert "2.0 is not supported" in line and f"[/@{fmt.ATTR_VERSION}]" in line


# --- errors -------------------------------------------------------------------------------------

def test_missing_corrupt_or_foreign_file_is_one_line_exit_2(bank, tmp_path):
    assert "no such file" in _one_line_error(_invoke("inspect", tmp_path / "nope.h5"))
    text = tmp_path / "notes.h5"
    text.write_text("not a bank\n")
    assert "not an HDF5 file" in _one_line_error(_invoke("inspect", text))
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = np.arange(4)
    assert "not a bankc bank" in _one_line_error(_invoke("inspect", foreign, "--json"))
    truncated = tmp_path / "truncated.h5"
    data = Path(bank).read_bytes()
    truncated.write_bytes(data[: len(data) // 2])
    assert _one_line_error(_invoke("inspect", truncated)).startswith("error:")
    assert "no such file" in _one_line_error(_invoke("diff", bank, tmp_path / "nope.h5"))
    assert "not an HDF5 file" in _one_line_error(_invoke("diff", text, bank))


@pytest.mark.parametrize("kind", ["foreign HDF5", "text", "empty", "directory", "missing"])
@pytest.mark.parametrize("validate", [[], ["--validate"], ["--validate", "--json"]])
def test_a_file_that_is_not_a_bank_is_one_line_saying_so(tmp_path, kind, validate):
    """Plain, with --validate (which checks a bank against the schema: a foreign HDF5 file
    failed 63 schema rules, one line each) and with --json."""
    path = tmp_path / "notabank.h5"
    if kind == "foreign HDF5":
        with h5py.File(path, "w") as f:
            f["x"] = np.arange(4)
    elif kind == "text":
        path.write_text("not a bank\n")
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "directory":
        path.mkdir()
    res = _invoke("inspect", path, *validate)
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in res.output, res.output
    assert ("no such file" if kind == "missing" else "not a bankc bank") in lines[0], lines[0]


# --- plots ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("which", ["bank", "list_bank", "circle_bank"])
def test_plot_writes_readable_pngs_and_heatmap_follows_the_assignment(which, request, tmp_path):
    import matplotlib.image as mpimg

    bank = request.getfixturevalue(which)
    vals, _ = _read_all(bank)
    res = _invoke("inspect", bank, "--plot", tmp_path / "figs")
    assert res.exit_code == 0, res.output
    names = ["gap_matrix", "cluster_map", "gap_histogram", "coverage_radius"]
    for name in names:
        png = tmp_path / "figs" / f"{name}.png"
        assert png.is_file() and str(png) in res.stdout
        img = mpimg.imread(png)
        assert img.shape[:2] == (rv.FIGURE_PIXELS[1], rv.FIGURE_PIXELS[0]), name
        assert img[..., :3].std() > 0.05, f"{name} looks blank"
        # data drawn, not only axes and text (black on white): coloured pixels
        coloured = (img[..., :3].max(axis=2) - img[..., :3].min(axis=2)) > 0.2
        assert coloured.mean() > 0.002, f"{name}: only {coloured.mean():.2%} coloured pixels"
    figs = rv.plot_bank(rv.open_bank(bank), tmp_path / "again")
    assign, reps = vals["/reduction/assignment"], vals["/reduction/representatives"]
    order = figs.order
    assert sorted(order.tolist()) == list(range(len(assign)))
    assert np.all(np.diff(assign[order]) >= 0)  # grouped by controller, in controller order
    start = 0
    for c in range(len(reps)):
        block = order[start:start + np.count_nonzero(assign == c)]
        assert set(block) == set(np.flatnonzero(assign == c))
        assert block[0] == reps[c]  # each group opens with its representative
        start += block.size


def test_every_figure_title_names_the_bank_and_fits_in_the_figure(bank, list_bank, scenario_bank):
    for path in (bank, list_bank, scenario_bank):
        figs = rv.draw_figures(rv.open_bank(path))
        assert ("worst_case_gap" in figs) == (path == scenario_bank)
        for name, fig in figs.items():
            fig.canvas.draw()
            title = fig.axes[0].title
            assert title.get_text().splitlines()[0] == Path(path).name, name
            box = title.get_window_extent(fig.canvas.get_renderer())
            assert 0 <= box.x0 and box.x1 <= fig.bbox.width, (path.name, name, box)  # not cut at the sides
            assert box.y1 <= fig.bbox.height, (path.name, name, box)  # nor at the top
    # point-level figures of a bank with scenarios say which scenario they show: the one
    # nearest the nominal vehicle, here inertia x1.1 (|ln 1.1| < |ln 0.9|)
    figs = rv.draw_figures(rv.open_bank(scenario_bank))
    for name in ("gap_matrix", "gap_histogram"):
        assert "scenario inertia x1.1, mass x1" in figs[name].axes[0].title.get_text(), name


def test_committed_figures_of_the_paper_bank():
    import matplotlib.image as mpimg

    for name in ("gap_matrix", "cluster_map", "gap_histogram", "coverage_radius"):
        img = mpimg.imread(REPO / "docs" / "figures" / f"{name}.png")
        assert img.shape[:2] == (rv.FIGURE_PIXELS[1], rv.FIGURE_PIXELS[0]), name
        coloured = (img[..., :3].max(axis=2) - img[..., :3].min(axis=2)) > 0.2
        assert img[..., :3].std() > 0.05 and coloured.mean() > 0.05, name


def test_inspect_without_plot_does_not_import_matplotlib(bank):
    code = ("import sys\nfrom typer.testing import CliRunner\nfrom bankc.cli import app\n"
            f"r = CliRunner().invoke(app, ['inspect', {str(bank)!r}, '--json', '--near', '2'])\n"
            "assert r.exit_code == 0, r.output\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('matplotlib', 'cvxpy')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


# --- diff -----------------------------------------------------------------------------------------

def test_diff_names_config_keys_reduction_and_assignments(bank, bank_th3):
    va, _ = _read_all(bank)
    vb, _ = _read_all(bank_th3)
    res = _invoke("diff", bank, bank_th3, "--json")
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["identical_content"] is False
    assert d["config"]["changed"] == {"gap.threshold": [0.2, 0.3]}
    assert "threshold" not in d["summary"]  # one change, reported once: as the config key
    ra, rb = va["/reduction/representatives"], vb["/reduction/representatives"]
    assert ra.size != rb.size  # the threshold change does change the bank
    assert d["summary"]["M_reduced"] == [ra.size, rb.size]
    oa = np.rad2deg(va["/envelope/operating_points"])
    served_a = oa[ra[va["/reduction/assignment"]]]
    served_b = oa[rb[vb["/reduction/assignment"]]]
    assert d["assignment"]["changed"] == int(np.any(served_a != served_b, axis=1).sum())
    assert d["representatives"]["kept"] == len(set(ra) & set(rb))
    assert d["grid"] == {"common": 20, "only_a": 0, "only_b": 0}
    assert d["gap"]["max_abs_difference"] == np.abs(va["/gap/matrix"] - vb["/gap/matrix"]).max()
    text = _invoke("diff", bank, bank_th3)
    assert text.exit_code == 0 and "gap.threshold: 0.2 -> 0.3" in text.stdout
    assert text.stdout.count("0.2 -> 0.3") == 1, text.stdout
    assert f"M_reduced: {ra.size} -> {rb.size}" in text.stdout


def test_diff_lists_the_largest_gap_differences(bank, tmp_path, truth):
    vals, _ = truth
    G = vals["/gap/matrix"].copy()
    G[2, 7] = G[7, 2] = G[2, 7] + 0.03
    G[0, 5] = G[5, 0] = G[0, 5] - 0.01
    other = _rewrite(bank, tmp_path / "gaps.h5", **{"/gap/matrix": G})
    d = json.loads(_invoke("diff", bank, other, "--json", "--top", 3).stdout)
    ops = np.rad2deg(vals["/envelope/operating_points"])
    big = d["gap"]["largest"]
    assert len(big) == 3
    assert big[0]["operating_points_deg"] == [ops[2].tolist(), ops[7].tolist()]
    assert big[0]["difference"] == pytest.approx(0.03, abs=1e-12)
    assert big[1]["operating_points_deg"] == [ops[0].tolist(), ops[5].tolist()]
    assert big[1]["difference"] == pytest.approx(-0.01, abs=1e-12)
    assert big[2]["difference"] == 0.0
    assert d["gap"]["max_abs_difference"] == pytest.approx(0.03, abs=1e-12)
    assert d["config"]["changed"] == {} and d["assignment"]["changed"] == 0
    same = json.loads(_invoke("diff", bank, bank, "--json").stdout)
    assert same["identical_content"] is True and same["gap"]["max_abs_difference"] == 0.0


def _noise(rng, shape, size):
    """Symmetric in the last two axes when they are equal (a gap matrix stays symmetric)."""
    e = rng.uniform(-size, size, shape)
    return (e + np.swapaxes(e, -1, -2)) / 2 if shape[-1] == shape[-2] else e


def test_diff_check_passes_a_rebuild_that_differs_by_round_off(bank, tmp_path, truth):
    """Gaps 1e-8 off, every other float 1e-12 relative off (what another BLAS or solver version
    gives), the not-compared time constants 1e-3 off: another digest, the same bank."""
    vals, _ = truth
    rng = np.random.default_rng(3)
    changes = {"/gap/matrix": vals["/gap/matrix"] + _noise(rng, vals["/gap/matrix"].shape, 1e-8)}
    np.fill_diagonal(changes["/gap/matrix"], 0.0)
    for key in ("/controllers/K0", "/controllers/H", "/models/A"):
        changes[key] = vals[key] * (1 + rng.uniform(-1e-12, 1e-12, vals[key].shape))
    for key in fmt.REBUILD_NOT_COMPARED:
        changes[key] = vals[key] * (1 + 1e-3)
    other = _rewrite(bank, tmp_path / "roundoff.h5", **changes)
    res = _invoke("diff", bank, other, "--check")
    assert res.exit_code == 0, res.output
    assert "content     differs" in res.stdout  # not the same digest
    assert "check       equal within tolerance" in res.stdout
    d = json.loads(_invoke("diff", bank, other, "--check", "--json").stdout)
    assert d["identical_content"] is False
    assert d["check"]["equal"] is True and d["check"]["differences"] == []
    assert d["check"]["tolerances"] == {"gap": fmt.REBUILD_GAP_TOL, "relative": fmt.REBUILD_RTOL}
    assert _invoke("diff", bank, bank, "--check").exit_code == 0
    # the same banks compared with tolerances below their differences
    tight = _invoke("diff", bank, other, "--check", "--gap-tol", "1e-9", "--rtol", "0", "--json")
    assert tight.exit_code == 1
    listed = [x["path"] for x in json.loads(tight.stdout)["check"]["differences"]]
    assert sorted(listed) == ["/controllers/H", "/controllers/K0", "/gap/matrix", "/models/A"]


@pytest.mark.parametrize("key, size", [("/gap/matrix", 1e-4), ("/models/A_continuous", 1e-6)])
def test_diff_check_fails_a_difference_beyond_tolerance_and_names_it(bank, tmp_path, truth, key, size):
    vals, _ = truth
    value = vals[key].copy()
    if key == "/gap/matrix":
        value[2, 7] = value[7, 2] = value[2, 7] + size
    else:
        value *= 1 + size
    other = _rewrite(bank, tmp_path / "off.h5", **{key: value})
    res = _invoke("diff", bank, other, "--check")
    assert res.exit_code == 1, res.output
    assert "check       NOT EQUAL: 1 of" in res.stdout
    assert f"              {key}: max |B - A|" in res.stdout


def test_diff_check_fails_another_config_and_lists_the_largest_differences(bank, bank_th3):
    res = _invoke("diff", bank, bank_th3, "--check", "--json", "--top", "100")
    assert res.exit_code == 1
    c = json.loads(res.stdout)["check"]
    assert c["equal"] is False and c["n_differences"] == len(c["differences"])
    paths = [d["path"] for d in c["differences"]]
    assert {"/gap@threshold", "/provenance/config_toml", "/reduction/representatives"} <= set(paths)
    # differences of kind, shape or value first, in layout order (the config first), then the
    # floats by how far past their tolerance
    exact = [d["path"] for d in c["differences"] if d["difference"] is None]
    assert paths[:len(exact)] == exact == [p for p in (it.path for it in fmt.LAYOUT) if p in exact]
    assert exact[0] == "/provenance@config_sha256"
    ratios = [d["difference"] / d["tolerance"] for d in c["differences"][len(exact):]]
    assert ratios == sorted(ratios, reverse=True)
    threshold = c["differences"][paths.index("/gap@threshold")]
    assert threshold["what"] == "0.2 -> 0.3 (tolerance 1e-09)"
    text = _invoke("diff", bank, bank_th3, "--check", "--top", "3")
    assert text.exit_code == 1
    listed = text.stdout.split("NOT EQUAL")[1].splitlines()[1:]
    assert [ln.split(":")[0].strip() for ln in listed] == paths[:3]


@pytest.mark.parametrize("option, value", [("--gap-tol", "-1e-6"), ("--rtol", "nan"), ("--gap-tol", "inf")])
def test_diff_check_tolerances_must_be_finite_and_not_negative(bank, option, value):
    line = _one_line_error(_invoke("diff", bank, bank, "--check", option, value))
    assert line.startswith(f"error: {option}: must be a finite number >= 0"), line


def test_pair_outside_the_envelope_says_so(bank, truth):
    """`--pair 100 0 0 0` used to snap to roll 60 without a word (issue 15)."""
    vals, _ = truth
    ops = np.rad2deg(vals["/envelope/operating_points"])
    assert ops[:, 0].max() < 100.0
    p = json.loads(_invoke("inspect", bank, "--pair", 100, 0, 0, 0, "--json").stdout)["pair"]
    assert [q["inside_envelope"] for q in p["points"]] == [False, True]
    text = _invoke("inspect", bank, "--pair", 100, 0, 0, 0).stdout
    assert "roll  100.0, pitch    0.0 deg lies outside the envelope" in text


def test_the_nearest_representative_warning_says_why_it_is_expected():
    """banks/flight.h5 assigns 3 points to a representative other than the nearest by gap; the
    warning says that the reduction assigns by attitude among the covering representatives,
    which the bank confirms: each such point's own controller covers it and is its nearest
    covering representative in roll/pitch."""
    from bankc import review as rv
    from bankc.runtime import load_bank

    path = REPO / "banks" / "flight.h5"
    res = runner.invoke(app, ["inspect", str(path)])
    line = next(w for w in res.output.splitlines() if "not served by their nearest" in w)
    assert "still covered" in line and "roll/pitch" in line
    view, bank = rv.open_bank(path), load_bank(path)
    W = view.worst_case[:, view.representative_models]  # (M, Mr) gaps to the representatives
    ops = np.degrees(bank.operating_points)
    rep_ops = ops[bank.representatives]
    for i in np.flatnonzero(W.min(axis=1) < W[np.arange(W.shape[0]), bank.assignment]):
        c = bank.assignment[i]
        assert W[i, c] < view.threshold
        covering = np.flatnonzero(W[i] < view.threshold)
        dist = np.hypot(*(rep_ops[covering] - ops[i]).T)
        assert np.isclose(np.hypot(*(rep_ops[c] - ops[i])), dist.min())
