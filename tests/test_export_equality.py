"""The C step (``MMPC(bank, backend="c")``) against the Python runtime, step by step.

The truth is the pure-Python runtime (bankc's solver); the inputs are those of
``tests/stress/export_equality.py`` (sweeps across controller borders, hostile inputs,
thrusts, solver failures injected into both), whose full run takes 100,000 steps per bank.
Here: every committed bank, and synthetic banks for what the committed ones lack (list and
non-uniform grid envelopes, periodic roll, state rows, per-controller weights, hysteresis,
thrust-aware rotor rows).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from stress import export_equality as eq

from bankc.errors import BankcTypeError, ShapeError, Status
from bankc.runtime import MMPC, Bank, StepResult, load_bank

from helpers.banks import bank_values

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", autouse=True)
def _c_backend():
    """Skip (with the reason) where the C backend cannot be built: no cffi, no compiler."""
    pytest.importorskip("cffi", reason="the C backend needs cffi")
    from bankc.export.build import find_compiler

    if find_compiler() is None:
        pytest.skip("no C compiler (cc, gcc, clang or $CC)")


def _synthetic(name: str) -> Bank:
    if name == "periodic-rows":  # periodic roll, pitch bounds on every stage, own weights
        v = bank_values(periodic=True, pitch_bounds=(-0.9, 0.9), Q_scale=[1.0, 2.0, 0.5, 1.5, 3.0, 1.0, 0.7, 1.2, 2.2],
                        mode="moves", hysteresis=0.02)
    elif name == "nonuniform-rotor":  # uneven roll axis (uniform pitch), thrust-aware rotor rows
        v = bank_values(periodic=True, mixer=True, mode="moves", n_roll=6, n_pitch=3,
                        roll_deg=[-150.0, -95.0, -20.0, 35.0, 100.0, 180.0])
        v["/controllers@input_limits"] = "rotor"
    elif name == "fixed-mixer":  # rotor rows at hover bounds ("fixed"): the polytope guard at a thrust
        v = bank_values(periodic=True, mixer=True, mode="moves")
    elif name == "list":  # scattered points, state rows, hysteresis, mode "weights" (same weights)
        v = bank_values(periodic=True, pitch_bounds=(-1.0, 1.0), mode="weights", hysteresis=0.05)
        v["/envelope@kind"] = "list"
        v["/envelope/roll_values"] = v["/envelope/pitch_values"] = np.zeros(0)
    else:
        raise KeyError(name)
    return Bank.from_values(v)


def _assert_equal(t: eq.Tally) -> None:
    assert t.mismatch == {}, t.examples[:3]
    assert t.max_du_scaled <= eq.TOLERANCE["double"]


@pytest.mark.parametrize("name", eq.BANKS)
def test_committed_bank_steps_equal_the_python_runtime(name):
    """4,000 steps under each switching setting the C library runs for the bank: identical
    statuses, controllers, grid points, flags and solver statuses; torques within 1e-9 N m."""
    from bankc.export.constants import exportable_modes

    bank = load_bank(eq.ROOT / "banks" / f"{name}.h5")
    total = eq.Tally()
    for v, (_, kw) in enumerate(eq.VARIANTS):
        if kw["mode"] not in exportable_modes(bank):
            continue
        t = eq.compare(bank, 4000, seed=100 + v, settings=kw)
        _assert_equal(t)
        total.merge(t)
    # the run reached every path: blended switches, both fallbacks, invalid input, outside
    assert total.switch_steps > 500 and total.faults > 20
    for s in ("OK", "OUTSIDE_ENVELOPE", "FALLBACK_PLAN", "FALLBACK_GAIN", "INVALID_INPUT",
              "THRUST_OUT_OF_RANGE"):
        assert total.statuses[s] > 0, (s, total.statuses)


@pytest.mark.parametrize("name", ["periodic-rows", "nonuniform-rotor", "fixed-mixer", "list"])
def test_synthetic_bank_steps_equal_the_python_runtime(name):
    bank = _synthetic(name)
    t = eq.compare(bank, 4000, seed=7, settings={})
    _assert_equal(t)
    assert t.switch_steps > 100 and t.statuses["FALLBACK_PLAN"] > 0


def test_synthetic_banks_cover_what_they_are_for():
    """The selector paths and features the synthetic banks exist for (else the test above
    would not test them)."""
    from bankc.runtime.selector import Selector

    rows, rotor, listed = (_synthetic(n) for n in ("periodic-rows", "nonuniform-rotor", "list"))
    assert Selector(rows).fast and rows.roll_periodic and rows.state_rows.size and rows.hysteresis > 0
    assert not np.array_equal(rows.Q[0], rows.Q[1])
    assert not Selector(rotor).fast and rotor.input_limits == "rotor"
    assert listed.envelope_kind == "list" and listed.state_rows.size and listed.hysteresis > 0
    fixed = _synthetic("fixed-mixer")
    assert fixed.input_limits == "fixed"
    x = np.array([0.6, -0.5, 0.4, 5.0, -5.0, 4.0])
    at_thrust, at_hover = (MMPC(fixed).step(x, np.zeros(3), T).u for T in (0.4 * fixed.hover_thrust, None))
    assert not np.allclose(at_thrust, at_hover)  # the guard binds at 0.4 m g


def test_single_precision_within_its_documented_tolerance():
    bank = load_bank(eq.ROOT / "banks" / "tuned.h5")
    t = eq.compare(bank, 4000, seed=3, settings={"mode": "moves"}, precision="single")
    assert t.mismatch == {}, t.examples[:3]
    assert 0 < t.max_du <= eq.TOLERANCE["single"]  # > 0: it really is another arithmetic


def test_same_api_and_step_result_as_the_python_runtime():
    bank = load_bank(eq.ROOT / "banks" / "tuned.h5")
    py, c = MMPC(bank, mode="moves"), MMPC(bank, backend="c", mode="moves")
    assert isinstance(c, MMPC) and type(c).__name__ == "CMMPC" and c.horizon == py.horizon
    x, ref = np.array([0.05, -0.03, 0.1, 0.2, 0.0, -0.1]), [0.0, 0.0, 0.0]
    for args in ((x, ref), (list(x), np.zeros(6)), (x, np.zeros(3), 5.0), (x, np.zeros(3), 7)):
        a, b = py.step(*args), c.step(*args)
        assert type(b) is StepResult and type(b.status) is Status
        assert b.u.dtype == np.float64 and b.u.shape == (3,)
        assert [type(v) for v in b] == [type(v) for v in a]
        assert b[1:] == a[1:]
        np.testing.assert_allclose(b.u, a.u, rtol=0, atol=1e-9)
    assert c.steps == py.steps == 4 and c.active_controller == py.active_controller
    c.reset()
    py.reset()
    assert c.steps == 0 and c.active_controller == -1
    assert c.step(x, ref)[1:] == py.step(x, ref)[1:]
    assert c.step([math.nan] * 6, ref).status is Status.INVALID_INPUT
    with pytest.raises(ShapeError, match="expected 6 instead of 5"):
        c.step(np.zeros(5), ref)
    with pytest.raises(BankcTypeError):
        c.step(["a"] * 6, ref)
    with pytest.raises(BankcTypeError, match="thrust"):
        c.step(x, ref, "hover")
    with pytest.raises(ValueError, match="bankc's solver only"):
        MMPC(bank, backend="c", solver="clarabel", mode="moves")
    with pytest.raises(TypeError, match="unknown bankc QP settings"):
        MMPC(bank, backend="c", mode="moves", solver_settings={"iter_limt": 3})
    with pytest.raises(ValueError, match="--mode moves"):  # the bank's "models": Python only
        MMPC(bank, backend="c")
    with pytest.raises(ValueError, match="unknown backend"):
        MMPC(bank, backend="fortran")
    with pytest.raises(RuntimeError, match="fault_injection"):
        c.inject_fault(-1)


def test_solver_settings_reach_the_c_solver():
    """iter_limit = 1: real solver failures (not injected), the same as Python's."""
    bank = load_bank(eq.ROOT / "banks" / "tuned.h5")
    py = MMPC(bank, mode="moves", solver_settings={"iter_limit": 1})
    c = MMPC(bank, backend="c", mode="moves", fault_injection=True, solver_settings={"iter_limit": 1})
    gen = eq.Inputs(bank, 11)
    seen = set()
    for _ in range(300):
        _, x, ref, thrust, _ = gen.draw()
        a, b = py.step(x, ref, thrust), c.step(x, ref, thrust)
        assert b[1:] == a[1:]
        seen.add(a.solver_status)
    assert "EXIT_ITERLIMIT" in seen
