"""Faults: every solver exit code injected, the fallback chain, recovery, invalid inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bankc.errors import BankcTypeError, ShapeError
from bankc.runtime import ACTIVESET_STATUS, CLARABEL_STATUS, DAQP_STATUS, MMPC, Status, load_bank

from helpers.banks import N, make_bank
from helpers.solvers import FlakyBankc, FlakyClarabel, FlakyDaqp

BANK = make_bank()
REF = np.array([0.05, 0.02, 0.0])


def x_at(k):
    """A slow trajectory inside one cell (no switching), torques partly saturated."""
    return np.array([0.02 * math.sin(0.1 * k), 0.03, 0.0, 0.3 * math.cos(0.2 * k), 0.05, -0.02])


def inject(ctl, codes):
    for qp in (w.qp for w in ctl.workspaces):
        if ctl.solver == "daqp":
            qp.model = FlakyDaqp(qp.model, codes)
        elif ctl.solver == "bankc":
            qp.solver = FlakyBankc(qp.solver, codes)
        else:
            qp._solver = FlakyClarabel(qp._solver, codes)


def clip(u):
    return np.clip(u, BANK.u_min, BANK.u_max)


def error_state(x, ref):
    e = np.array(x, float)
    e[:3] -= ref
    e[:3] = np.angle(np.exp(1j * e[:3]))
    return e


BANKC_FAILURES = [code for code, (_, st_) in ACTIVESET_STATUS.items() if st_ is not Status.OK] + [-99]
DAQP_FAILURES = [code for code, (_, st_) in DAQP_STATUS.items() if st_ is not Status.OK] + [-99]
CLARABEL_FAILURES = [n for n, st_ in CLARABEL_STATUS.items() if st_ is not Status.OK] + ["Weird"]


@pytest.mark.parametrize("solver,code", [("bankc", c) for c in BANKC_FAILURES]
                         + [("daqp", c) for c in DAQP_FAILURES]
                         + [("clarabel", n) for n in CLARABEL_FAILURES])
def test_every_exit_code_falls_back_to_the_plan_and_the_next_solve_recovers(solver, code):
    ctl, truth = MMPC(BANK, solver=solver), MMPC(BANK, solver=solver)
    r0 = ctl.step(x_at(0), REF)
    truth.step(x_at(0), REF)
    assert r0.status is Status.OK
    plan = ctl.state.plan.copy()
    inject(ctl, [code])
    r1 = ctl.step(x_at(1), REF)
    t1 = truth.step(x_at(1), REF)
    assert r1.status is Status.FALLBACK_PLAN
    np.testing.assert_array_equal(r1.u, clip(plan[3:6]))  # the shifted previous plan
    if solver in ("bankc", "daqp"):
        table = ACTIVESET_STATUS if solver == "bankc" else DAQP_STATUS
        assert r1.solver_status == (table[code][0] if code in table else f"EXIT_UNKNOWN({code})")
    else:
        assert r1.solver_status == code
    tol = 1e-7 if solver == "clarabel" else 1e-9  # an interior point stops near the optimum
    for k in range(2, 6):  # recovered: the same torques as a controller that never failed
        r, t = ctl.step(x_at(k), REF), truth.step(x_at(k), REF)
        assert r.status is Status.OK
        np.testing.assert_allclose(r.u, t.u, rtol=0, atol=tol)
    assert not np.allclose(t1.u, r1.u)  # the fallback really was another torque


def test_plan_for_n_minus_1_steps_then_the_clipped_gain_then_recovery():
    ctl, truth = MMPC(BANK), MMPC(BANK)
    ctl.step(x_at(0), REF)
    truth.step(x_at(0), REF)
    plan = ctl.state.plan.copy()
    inject(ctl, [-4] * (N + 2))
    for j in range(1, N + 3):
        x = x_at(j)
        r = ctl.step(x, REF)
        truth.step(x, REF)
        if j < N:
            assert r.status is Status.FALLBACK_PLAN
            np.testing.assert_array_equal(r.u, clip(plan[3 * j:3 * j + 3]))
        else:
            assert r.status is Status.FALLBACK_GAIN
            c = r.controller
            np.testing.assert_allclose(r.u, clip(BANK.K0[c] @ error_state(x, REF)), atol=1e-15)
        assert np.all(np.isfinite(r.u)) and np.all((r.u >= BANK.u_min) & (r.u <= BANK.u_max))
    r, t = ctl.step(x_at(N + 3), REF), truth.step(x_at(N + 3), REF)
    assert r.status is Status.OK
    np.testing.assert_allclose(r.u, t.u, atol=1e-9)


def test_failure_on_the_first_step_uses_the_gain():
    ctl = MMPC(BANK)
    inject(ctl, [-1])
    r = ctl.step(x_at(0), REF)
    assert r.status is Status.FALLBACK_GAIN
    np.testing.assert_allclose(r.u, clip(BANK.K0[r.controller] @ error_state(x_at(0), REF)))


def test_failure_during_a_blended_switch_recovers_too():
    bank = make_bank(mode="models")
    ctl, truth = MMPC(bank), MMPC(bank)
    xa = np.array([0.0, 0.0, 0.0, 0.1, 0.0, 0.0])
    xb = np.array([math.radians(-65.0), 0.0, 0.0, 0.1, 0.0, 0.0])
    for x in (xa, xa):
        ctl.step(x, REF)
        truth.step(x, REF)
    ctl.blend.qp.solver = FlakyBankc(ctl.blend.qp.solver, [-9])
    r = ctl.step(xb, REF)
    truth.step(xb, REF)
    assert r.switching and r.status is Status.FALLBACK_PLAN
    for _ in range(N + 1):
        r, t = ctl.step(xb, REF), truth.step(xb, REF)
        assert r.status is Status.OK and r.switching == t.switching
        np.testing.assert_allclose(r.u, t.u, atol=1e-9)


def test_real_iteration_limit_falls_back():
    ctl = MMPC(BANK, solver_settings={"iter_limit": 1})
    res = [ctl.step(x_at(0) * 20.0, REF) for _ in range(3)]
    assert res[0].status is Status.FALLBACK_GAIN and res[0].solver_status == "EXIT_ITERLIMIT"
    assert all(np.all(np.abs(r.u) <= BANK.u_max) for r in res)


def test_real_infeasible_state_bound_falls_back_and_a_feasible_state_recovers():
    bank = make_bank(pitch_bounds=(-0.9, 0.9))
    ctl, truth = MMPC(bank), MMPC(bank)
    ok = np.array([0.0, 0.5, 0.0, 0.0, 0.1, 0.0])
    ctl.step(ok, REF)
    bad = np.array([0.0, 0.899, 0.0, 0.0, 3.0, 0.0])  # cannot stop before +0.9 rad
    r = ctl.step(bad, REF)
    assert r.status is Status.FALLBACK_PLAN and r.solver_status == "EXIT_INFEASIBLE"
    r, t = ctl.step(ok, REF), truth.step(ok, REF)
    assert r.status is Status.OK
    np.testing.assert_allclose(r.u, t.u, atol=1e-9)


def test_unknown_settings_are_errors():
    with pytest.raises(TypeError, match="unknown bankc QP settings"):
        MMPC(BANK, solver_settings={"iter_limt": 3})
    with pytest.raises(TypeError, match="unknown DAQP settings"):
        MMPC(BANK, solver="daqp", solver_settings={"iter_limt": 3})
    with pytest.raises(TypeError, match="unknown Clarabel setting"):
        MMPC(BANK, solver="clarabel", solver_settings={"max_itr": 3})
    with pytest.raises(ValueError, match="unknown solver"):
        MMPC(BANK, solver="osqp")
    with pytest.raises(TypeError):
        MMPC(BANK, lamda=0.3)


@pytest.mark.parametrize("x,ref", [
    ([math.nan, 0, 0, 0, 0, 0], [0, 0, 0]),
    ([0, 0, 0, 0, math.inf, 0], [0, 0, 0]),
    ([0, 0, 0, 0, 0, 0], [0, -math.inf, 0]),
    ([0, 0, 0, 0, 0, 0], [0, 0, 0, math.nan, 0, 0]),
    ([0, 0, 0, 2e6, 0, 0], [0, 0, 0]),  # finite, but an absurd rate (> 1e6 rad/s)
])
def test_non_finite_input_gives_invalid_input_and_zero_torque(x, ref):
    ctl = MMPC(BANK)
    ctl.step(x_at(0), REF)
    r = ctl.step(np.array(x, float), np.array(ref, float))
    assert r.status is Status.INVALID_INPUT and r.iterations == 0 and not r.in_envelope
    np.testing.assert_array_equal(r.u, np.zeros(3))
    assert ctl.step(x_at(2), REF).status is Status.OK


def test_absurd_but_finite_angles_are_outside_the_envelope():
    r = MMPC(BANK).step([1e300, 1e308, -1e308, 0, 0, 0], [0, 0, 0])
    assert r.status is Status.OUTSIDE_ENVELOPE and r.in_envelope is False
    assert np.all(np.isfinite(r.u)) and np.all(np.abs(r.u) <= BANK.u_max)


def test_a_box_without_zero_torque_is_refused():
    """The final guard scales toward u = 0, so a bank whose box excludes 0 cannot be flown
    (it was flown in sessions 1-2, returning torques outside the box on every step)."""
    from dataclasses import replace

    from bankc.errors import BankFormatError

    bank = make_bank()
    with pytest.raises(BankFormatError, match="contain u = 0") as info:
        replace(bank, u_min=np.array([0.1, -0.6, -0.2]))
    assert info.value.key == "/controllers/u_min"


finite_or_not = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-10, 10))


@settings(max_examples=200, deadline=None)
@given(x=st.lists(finite_or_not, min_size=6, max_size=6),
       ref=st.lists(finite_or_not, min_size=3, max_size=3))
def test_step_never_raises_and_u_is_always_finite_and_bounded(x, ref):
    ctl = MMPC(BANK) if not hasattr(test_step_never_raises_and_u_is_always_finite_and_bounded, "c") \
        else test_step_never_raises_and_u_is_always_finite_and_bounded.c
    test_step_never_raises_and_u_is_always_finite_and_bounded.c = ctl
    r = ctl.step(x, ref)
    assert np.all(np.isfinite(r.u)) and np.all((r.u >= BANK.u_min) & (r.u <= BANK.u_max))
    vals = np.array(x + ref)
    if not np.all(np.isfinite(vals)):
        assert r.status is Status.INVALID_INPUT
    elif np.all(np.abs(vals) < 4e5):
        assert r.status is not Status.INVALID_INPUT


def test_shape_and_type_errors_raise():
    ctl = MMPC(BANK)
    with pytest.raises(ShapeError, match="expected 6 instead of 5"):
        ctl.step(np.zeros(5), REF)
    with pytest.raises(ShapeError, match="expected 3 or 6 instead of 2"):
        ctl.step(np.zeros(6), [0.0, 0.0])
    with pytest.raises(BankcTypeError):
        ctl.step(np.zeros((6, 1)), REF)
    with pytest.raises(BankcTypeError):
        ctl.step(["a"] * 6, REF)
    with pytest.raises(BankcTypeError):
        ctl.step(3.0, REF)
    assert ctl.step(list(x_at(0)), [0.05, 0.02, 0.0]).status is Status.OK  # lists are fine


# --- rotor limits: every torque, from every path, inside the input rows ------------------------

MIXER = make_bank(mixer=True)


def rows_hold(bank, u, tol=1e-9):
    g = bank.input_rows @ u
    return bool(np.all(g <= bank.input_max + tol) and np.all(g >= bank.input_min - tol))


def is_largest_scaling_into_rows(bank, u, v):
    """u = s v with s in [0, 1] the largest factor that keeps every row (a row is tight if s < 1)."""
    scale = float(u @ v / (v @ v)) if np.any(v) else 1.0
    np.testing.assert_allclose(u, scale * v, rtol=0, atol=1e-15)
    assert 0.0 <= scale <= 1.0 and rows_hold(bank, u)
    if scale < 1.0:
        g = bank.input_rows @ u
        assert np.any(np.isclose(g, bank.input_max, rtol=0, atol=1e-12)
                      | np.isclose(g, bank.input_min, rtol=0, atol=1e-12))
    return scale


def _big(k):
    """Large errors: the torques lie on the polytope's faces."""
    return np.array([0.4 * math.sin(0.1 * k), 0.03, 0.5, 2.0 - 0.3 * k, -1.5, 1.0 + 0.2 * k])


@pytest.mark.parametrize("solver", ["bankc", "daqp", "clarabel"])
def test_fallbacks_keep_the_rotor_rows(solver):
    """The shifted plan, and the gain clip(K0 e0) scaled toward 0 into the rows."""
    bank = MIXER
    code = {"bankc": BANKC_FAILURES, "daqp": DAQP_FAILURES, "clarabel": CLARABEL_FAILURES}[solver][0]
    ctl = MMPC(bank, solver=solver)
    r0 = ctl.step(_big(0), REF)
    assert r0.status is Status.OK and rows_hold(bank, r0.u)
    plan = ctl.state.plan.copy()
    inject(ctl, [code])
    r1 = ctl.step(_big(1), REF)
    assert r1.status is Status.FALLBACK_PLAN and rows_hold(bank, r1.u)
    np.testing.assert_allclose(r1.u, plan[3:6], rtol=0, atol=1e-6)
    scaled = 0
    for k in range(8):  # a failure on the first step: no plan, the gain
        ctl = MMPC(bank, solver=solver)
        inject(ctl, [code])
        x = _big(k)
        r = ctl.step(x, REF)
        assert r.status is Status.FALLBACK_GAIN
        assert np.all((r.u >= bank.u_min) & (r.u <= bank.u_max))
        gain = np.clip(bank.K0[r.controller] @ error_state(x, REF), bank.u_min, bank.u_max)
        scaled += is_largest_scaling_into_rows(bank, r.u, gain) < 1.0
    assert scaled >= 4  # the gain asked for torques the rotors cannot make


def test_plan_then_gain_chain_keeps_the_rotor_rows():
    bank = MIXER
    ctl = MMPC(bank)
    ctl.step(_big(0), REF)
    plan = ctl.state.plan.copy()
    inject(ctl, [-4] * (N + 2))
    for j in range(1, N + 3):
        r = ctl.step(_big(j), REF)
        assert rows_hold(bank, r.u)
        if j < N:
            assert r.status is Status.FALLBACK_PLAN
            np.testing.assert_allclose(r.u, plan[3 * j:3 * j + 3], rtol=0, atol=1e-6)
        else:
            assert r.status is Status.FALLBACK_GAIN
            gain = np.clip(bank.K0[r.controller] @ error_state(_big(j), REF), bank.u_min, bank.u_max)
            is_largest_scaling_into_rows(bank, r.u, gain)


def test_invalid_input_and_random_states_keep_the_rotor_rows():
    ctl = MMPC(MIXER)
    assert ctl.step([math.nan] * 6, [0, 0, 0]).status is Status.INVALID_INPUT
    rng = np.random.default_rng(8)
    for k in range(300):
        x = np.concatenate([rng.uniform(-3, 3, 3), rng.normal(0, 3.0, 3)])
        r = ctl.step(x, rng.uniform(-1, 1, 3))
        assert rows_hold(MIXER, r.u), (k, MIXER.input_rows @ r.u)
    ctl = MMPC(MIXER, solver_settings={"iter_limit": 1})  # real solver failures: the gain
    gains = 0
    for k in range(50):
        x = np.concatenate([rng.uniform(-3, 3, 3), rng.normal(0, 3.0, 3)])
        r = ctl.step(x, [0.0, 0.0, 0.0])
        assert rows_hold(MIXER, r.u)
        gains += r.status is Status.FALLBACK_GAIN
    assert gains > 10


@settings(max_examples=150, deadline=None)
@given(x=st.lists(finite_or_not, min_size=6, max_size=6),
       ref=st.lists(finite_or_not, min_size=3, max_size=3))
def test_u_always_keeps_the_rotor_rows(x, ref):
    fn = test_u_always_keeps_the_rotor_rows
    ctl = fn.c if hasattr(fn, "c") else MMPC(MIXER)
    fn.c = ctl
    r = ctl.step(x, ref)
    assert np.all(np.isfinite(r.u)) and rows_hold(MIXER, r.u)


@pytest.mark.parametrize("pitch", [1.5687832071922936e308, -1.7e308, 1e20, -4.0])
def test_huge_finite_pitch_selects_an_edge_controller_without_raising(pitch, tmp_path):
    """Found by hypothesis: a finite pitch of 1.57e308 overflowed the grid index arithmetic.
    Grid and list envelopes alike must answer OUTSIDE_ENVELOPE with a bounded torque."""
    from pathlib import Path

    from bankc.compile.pipeline import build_bank

    from helpers.configs import default_config, dump_toml, with_overrides

    listed = dump_toml(with_overrides(default_config(), {
        "envelope": {"points_deg": [[0.0, 0.0], [20.0, 10.0], [-30.0, 40.0]]}, "gap.solver": "hamiltonian"}))
    paths = [Path(__file__).resolve().parents[1] / "banks" / "tuned.h5",
             build_bank(listed, tmp_path / "list.h5", progress=False).path]
    for path in paths:
        bank = load_bank(path)
        res = MMPC(bank).step([0.1, pitch, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        assert res.status == Status.OUTSIDE_ENVELOPE and not res.in_envelope
        assert np.all(np.isfinite(res.u))
        assert np.all(res.u <= bank.u_max + 1e-9) and np.all(res.u >= bank.u_min - 1e-9)


@pytest.mark.parametrize("solver", ["daqp", "clarabel"])
def test_a_solver_that_refuses_its_setup_is_a_bank_error_at_construction(solver, monkeypatch):
    """Every setup flag is checked: a refusal is a BankError naming /controllers/H when the
    controller is built, never an exception in a later step (sessions 1-2 ignored DAQP's flag,
    and every step of a bank with a non-symmetric P then raised)."""
    from bankc.errors import BankError
    from bankc.runtime import qp as qp_module

    if solver == "daqp":
        monkeypatch.setattr(qp_module.DaqpQP, "_setup", lambda self: -5)
    else:
        def refuse(self):
            raise ValueError("P is not positive semidefinite")
        monkeypatch.setattr(qp_module.ClarabelQP, "_setup", refuse)
    with pytest.raises(BankError, match="setup of controller 0 failed") as info:
        MMPC(make_bank(mode="models"), solver=solver)
    assert info.value.key == "/controllers/H"
