"""Issue 13: forged banks (self-consistent, digest recomputed) are refused or fly safely.

The campaign of ``tests/stress/forged.py`` on two small synthetic banks (thrust-aware rotor
rows, and the same with fixed limits, the latter only for the families where the two
differ), 200 steps per bank that loads, ``bankc inspect --validate`` on every sixth; the
full run (the committed banks, a compiled 1.2 bank, 2,000 steps, the large size forgeries,
inspect on every one) is ``python -m tests.stress.forged``. Below it, one test per hole the
campaign found.
"""

from __future__ import annotations

import types

import numpy as np
import pytest
from stress import forged, forgeries
from stress.families import FAMILIES

from bankc.errors import BankFormatError
from bankc.runtime import MMPC, Bank, Status
from bankc.runtime.checks import MAX_HESSIAN, MIN_GRID_SPACING

from helpers.banks import bank_values

STEPS = 200


def _bases():
    rotor = {**bank_values(mixer=True), "/controllers@input_limits": "rotor"}
    return [forged.Base("synthetic", rotor, "rotor"), forged.Base("synthetic-fixed", bank_values(mixer=True), "fixed")]


#: The fixed-limits base only where fixed and thrust-aware banks differ.
FIXED_FAMILIES = ("vehicle changed", "torque set", "thrust-aware rows")


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    folder = tmp_path_factory.mktemp("forged")
    families = {"synthetic": tuple(FAMILIES), "synthetic-fixed": FIXED_FAMILIES}
    return forged.campaign(_bases(), folder, steps=STEPS, seed=13, families=families, inspect_every=6)


@pytest.mark.slow  # a campaign: the slow set (README)
def test_every_forgery_is_refused_or_flies_safely(campaign):
    unsafe = [(r.base, r.variant, r.detail) for r in campaign if r.verdict == "unsafe"]
    assert not unsafe, unsafe[:5]
    assert len(campaign) >= 80
    assert {r.family for r in campaign} == set(FAMILIES)
    by = {v: [r for r in campaign if r.verdict == v] for v in ("refused", "safe")}
    assert len(by["refused"]) > 100 and len(by["safe"]) > 20
    assert all(r.steps == STEPS for r in by["safe"])
    assert all(r.key.startswith("/") for r in by["refused"])  # every refusal names its HDF5 key
    for family in ("weights not symmetric", "weights indefinite", "R not positive definite",
                   "QP inconsistent with A, B, Q, R, P", "controllers vs models", "NaN / Inf", "sample time"):
        assert all(r.verdict == "refused" for r in campaign if r.family == family), family
    # the health figures are checked at load now (they must stand for the controllers' radii)
    unread = [r for r in campaign if r.family == "not read in flight"]
    assert all(r.verdict == "safe" for r in unread if "health" not in r.variant)
    assert all(r.verdict == "refused" and r.key == "/controllers/health_spectral_radius"
               for r in unread if "health" in r.variant)


@pytest.mark.slow  # a campaign: the slow set (README)
def test_inspect_validate_never_tracebacks_and_refuses_what_the_runtime_refuses(campaign):
    assert forged.inspect_problems(campaign) == []
    refused = [r for r in campaign if r.verdict == "refused" and r.inspect]
    assert len(refused) >= 20 and all(r.inspect[0] == 2 for r in refused)  # a sample of every family
    # the schema can name another element first (a horizon of 0 empties every 6N axis); else the same key
    same = sum(r.inspect[1] == r.key for r in refused)
    assert same >= len(refused) - 2, [(r.variant, r.key, r.inspect) for r in refused if r.inspect[1] != r.key]


# --- the checker itself -----------------------------------------------------------------------

def test_the_torque_checker_flags_a_torque_the_rotors_cannot_make():
    bank = Bank.from_values({**bank_values(mixer=True), "/controllers@input_limits": "rotor"})
    rot = bank.rotors
    T = 0.9 * rot.thrust_range[1]  # near full thrust: little room for torque
    inside = 0.5 * np.array([0.0, 0.0, rot.row_bound_values(T)[1]])
    res = types.SimpleNamespace(u=inside)
    assert forged.check_u(bank, res, T, rot, forged.Flight()) == ""
    res.u = np.array([0.0, 0.0, -0.9 * bank.u_max[2]])  # in the box, beyond the rotors at T
    assert "outside the rows" in forged.check_u(bank, res, T, rot, forged.Flight())
    # eq. 3 inverted by a solve agrees with the closed form of bankc.quadrotor
    u = np.array([0.01, -0.02, 0.001])
    np.testing.assert_allclose(forged.mixer_speeds_sq(bank, T, u), rot.speeds_sq(T, u), rtol=1e-12)


# --- the holes the campaign found ---------------------------------------------------------------

def _refused(vals, key, match):
    with pytest.raises(BankFormatError, match=match) as info:
        Bank.from_values(vals)
    assert info.value.key == key


@pytest.mark.parametrize("key, value", [("k_torque", 5e-324), ("k_thrust", 5e-324), ("rotor_speed_max", 1e200)])
def test_vehicle_values_whose_rotor_numbers_overflow_are_refused(key, value):
    """kQ = 5e-324 made 1 / (4 kQ) infinite and every rotor row NaN, so the torque-set check
    (comparisons with NaN are False) passed any box; Omega_max = 1e200 raised OverflowError
    (not a BankError) from load_bank."""
    vals = {**bank_values(mixer=True), f"/vehicle/{key}": value}
    _refused(vals, f"/vehicle/{key}", "finite and > 0")


@pytest.mark.parametrize("axis, spacing", [("pitch", 1e-308), ("pitch", 5e-324), ("roll", 1e-308),
                                           ("pitch", 0.5 * MIN_GRID_SPACING)])
def test_grid_values_closer_than_the_minimum_spacing_are_refused(axis, spacing):
    """Two pitch values 1e-308 rad apart made every step raise OverflowError in the selector's
    O(1) index arithmetic (it divides by the spacing)."""
    base = types.SimpleNamespace(vals=bank_values(mixer=True))
    vals = forgeries.close_axis(base, axis, spacing)
    _refused(vals, f"/envelope/{axis}_values", "apart")
    ok = forgeries.close_axis(base, axis, 2.0 * MIN_GRID_SPACING)
    res = MMPC(Bank.from_values(ok)).step(np.array([0.0, 1e-7, 0.0, 0.1, 0.0, 0.0]), np.zeros(3))
    assert res.status is Status.OK and np.all(np.isfinite(res.u))


def test_a_hessian_near_the_solvers_infinity_is_refused():
    """Weights x 1e150 passed every check and failed DAQP's setup (refused only at MMPC(), so
    `bankc inspect --validate` called the bank valid); x 1e28 made most solves fail."""
    base = types.SimpleNamespace(vals=bank_values(mixer=True))
    for scale in (1e28, 1e150):
        vals = forgeries.with_changes(base, {f"/controllers/{k}": scale * forgeries.ctl(base, k) for k in "QRP"},
                               condense=True)
        assert np.abs(vals["/controllers/H"]).max() > MAX_HESSIAN
        _refused(vals, "/controllers/H", "numerically unusable")
    vals = forgeries.with_changes(base, {f"/controllers/{k}": 1e20 * forgeries.ctl(base, k) for k in "QRP"}, condense=True)
    res = MMPC(Bank.from_values(vals)).step(np.array([0.1, 0.0, 0.0, 0.2, 0.0, 0.0]), np.zeros(3))
    assert res.status is Status.OK  # large weights below the cap still solve


def test_sizes_beyond_the_caps_are_refused_from_the_declared_shapes_before_any_data_is_read(
        tmp_path, monkeypatch):
    """A horizon of 51 (cap 50) or 250,001 declared grid points (cap 250,000) is refused naming
    the key, and no dataset is read first (a 4097-point list bank declares 270 MB of gap data)."""
    import h5py

    from bankc.compile.write import write_bank
    from bankc.runtime import load_bank

    path = write_bank(tmp_path / "b.h5", bank_values(mixer=True))
    read = []
    get = h5py.Dataset.__getitem__
    monkeypatch.setattr(h5py.Dataset, "__getitem__", lambda self, *a, **k: (read.append(self.name), get(self, *a, **k))[1])
    for key, change in (("/controllers@horizon", lambda f: f["/controllers"].attrs.__setitem__("horizon", 51)),
                        ("/envelope/operating_points", lambda f: (f.__delitem__("/envelope/operating_points"),
                         f.create_dataset("/envelope/operating_points", shape=(250_001, 2), dtype="<f8",
                                          chunks=(1024, 2), fletcher32=True).attrs.__setitem__("units", "rad")))):
        dst = tmp_path / "c.h5"
        dst.write_bytes(path.read_bytes())
        with h5py.File(dst, "r+") as f:
            change(f)
        read.clear()
        with pytest.raises(BankFormatError, match="declared size .* exceeds the cap") as info:
            load_bank(dst)
        assert info.value.key == key and read == []


# --- bankc inspect never tracebacks ---------------------------------------------------------

def _nan_in_models(base):
    A = np.array(base.vals["/models/A"], float)
    A[3, 0, 4] = np.nan
    return forgeries.with_changes(base, {"/models/A": A})


CLI_FORGERIES = {  # name -> (forgery of a base, the key every command must name)
    "NaN in /models": (_nan_in_models, "/models/A"),
    "P not symmetric": (lambda b: forgeries.with_changes(b, {"/controllers/P": forgeries.per_controller(
        b, "P", 0, lambda P: P + np.triu(np.ones((6, 6)), 1))}), "/controllers/P"),
    "box excluding 0": (lambda b: forgeries.with_changes(b, {"/controllers/u_min": 0.1 * forgeries.ctl(b, "u_max")}),
                        "/controllers/u_min"),
    "weights x 1e150 (DAQP's setup fails)": (lambda b: forgeries.with_changes(
        b, {f"/controllers/{k}": 1e150 * forgeries.ctl(b, k) for k in "QRP"}, condense=True), "/controllers/H"),
}


@pytest.mark.parametrize("name", list(CLI_FORGERIES))
def test_every_inspect_command_refuses_a_forgery_in_one_line_naming_the_key(tmp_path, name):
    """bankc inspect (plain, --validate, --validate --json, --near) and diff go through load_bank:
    exit 2, one error line naming the key, no traceback (NaN in /models once gave LinAlgError)."""
    from typer.testing import CliRunner

    from bankc.cli import app
    from bankc.compile.write import write_bank

    forge, key = CLI_FORGERIES[name]
    base = types.SimpleNamespace(vals=_bases()[0].vals)
    path = write_bank(tmp_path / "forged.h5", forge(base))
    good = write_bank(tmp_path / "good.h5", base.vals)
    runner = CliRunner()
    for args in (["inspect", path], ["inspect", path, "--validate"], ["inspect", path, "--validate", "--json"],
                 ["inspect", path, "--near", "3"], ["diff", good, path]):
        res = runner.invoke(app, [str(a) for a in args])
        assert res.exit_code == 2 and "Traceback" not in res.output, (args, res.output)
        assert res.exception is None or isinstance(res.exception, SystemExit), (args, res.exception)
        errors = [ln for ln in res.output.splitlines() if ln.startswith(("INVALID", "error"))]
        assert len(errors) == 1 and f"[{key}]" in errors[0], (args, res.output)
