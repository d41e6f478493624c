"""The runtime's torque against eq. 8-9 solved independently (cvxpy + Clarabel).

The reference problem is built from A, B, Q, R, P with explicit state variables (never
from the bank's H, F), the controller is found by brute force over the operating points,
and e0 is wrapped here with complex exponentials, not with the runtime's arithmetic.
"""

from __future__ import annotations

import warnings

import cvxpy as cp
import numpy as np
import pytest

from bankc.runtime import MMPC, Status

from helpers.banks import MIXER_VEHICLE, N, make_bank, mixer_matrix

TOL_U = 1e-6  # N m, acceptance 1
CLARABEL_OPTS = dict(tol_gap_abs=1e-13, tol_gap_rel=1e-13, tol_feas=1e-13, tol_ktratio=1e-12,
                     max_iter=500)
ROTOR_OPTS = dict(tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12, tol_ktratio=1e-10)


def wrap(a):
    return np.angle(np.exp(1j * np.asarray(a)))


def error_state(x, x_ref):
    r = np.zeros(6)
    r[: len(x_ref)] = x_ref
    e = np.asarray(x, float) - r
    e[:3] = wrap(e[:3])
    return e


def nearest_controller(bank, roll, pitch):
    ops = bank.operating_points
    dr = wrap(wrap(roll) - ops[:, 0]) if bank.roll_periodic else wrap(roll) - ops[:, 0]
    return int(bank.assignment[np.argmin(dr**2 + (pitch - ops[:, 1]) ** 2)])


class Eq8:
    """min x_N' P x_N + sum_{i<N} x_i' Q_i x_i + u_i' R_i u_i, x_{i+1} = A_i x_i + B_i u_i.

    ``rotor``: a vehicle (``test_runtime_banks.MIXER_VEHICLE``) whose rotor speeds limit u
    instead of the box: Omega_i^2 = w0 (1 + z_i) per stage, w0 = 1e5 rad^2/s^2 (a unit for
    the solver's scaling), in [Omega_min^2, Omega_max^2], at hover thrust, u = eq. 3."""

    def __init__(self, A_seq, B_seq, Q_seq, R_seq, P, u_min, u_max, pitch_bounds=None,
                 rotor=None):
        self.e0 = cp.Parameter(6)
        self.pitch_ref = cp.Parameter()
        self.thrust = cp.Parameter(nonneg=True)  # collective thrust of the rotor form, N
        x = cp.Variable((6, N + 1))
        self.u = u = cp.Variable((3, N))
        cons = [x[:, 0] == self.e0]
        cost = 0
        if rotor is not None:
            w0, z = 1e5, cp.Variable((4, N))
            mix = mixer_matrix(rotor)
            omega_sq = w0 * (1.0 + z)
            cons += [mix[1:] @ omega_sq == u,
                     rotor["k_thrust"] * cp.sum(omega_sq, axis=0) == self.thrust,
                     omega_sq >= rotor["rotor_speed_min"]**2, omega_sq <= rotor["rotor_speed_max"]**2]
        for i in range(N):
            cons += [x[:, i + 1] == A_seq[i] @ x[:, i] + B_seq[i] @ u[:, i]]
            if rotor is None:
                cons += [u[:, i] >= u_min, u[:, i] <= u_max]
            cost += cp.quad_form(x[:, i], Q_seq[i]) + cp.quad_form(u[:, i], R_seq[i])
            if pitch_bounds is not None:  # absolute predicted pitch = x_ref + e
                cons += [x[1, i + 1] + self.pitch_ref >= pitch_bounds[0],
                         x[1, i + 1] + self.pitch_ref <= pitch_bounds[1]]
        cost += cp.quad_form(x[:, N], P)
        self.prob = cp.Problem(cp.Minimize(cost), cons)
        # the rotor form has more, and more differently scaled, rows: 1e-13 is out of reach
        self.opts = CLARABEL_OPTS if rotor is None else {**CLARABEL_OPTS, **ROTOR_OPTS}

    def first_move(self, e0, pitch_ref=0.0, thrust=None):
        self.e0.value = e0
        self.pitch_ref.value = pitch_ref
        self.thrust.value = MIXER_VEHICLE["mass"] * 9.81 if thrust is None else thrust
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "solution may be inaccurate"
                self.prob.solve(solver=cp.CLARABEL, **self.opts)
        except cp.error.SolverError:  # Clarabel gives up on some nearly infeasible problems
            return "unknown"
        if self.prob.status in (cp.OPTIMAL_INACCURATE, cp.INFEASIBLE_INACCURATE):
            return "unknown"
        if self.prob.status != cp.OPTIMAL:
            return None
        return self.u.value[:, 0]


def eq8_of(bank, c, **kw):
    return Eq8([bank.A[c]] * N, [bank.B[c]] * N, [bank.Q[c]] * N, [bank.R[c]] * N, bank.P[c],
               bank.u_min, bank.u_max, **kw)


def random_case(rng):
    """Random attitude anywhere; errors from tiny (torques inside the bounds) to large."""
    scale = rng.choice([0.002, 0.05, 1.0])
    x = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-1.45, 1.45), rng.uniform(-np.pi, np.pi),
                  *rng.normal(0.0, 0.3 * scale, 3)])
    ref = x[:3] + rng.normal(0.0, np.pi * scale, 3)
    ref[1] = np.clip(ref[1], -0.8, 0.8)
    if rng.random() < 0.5:
        ref = np.concatenate([ref, rng.normal(0.0, 0.3 * scale, 3)])
    return x, ref


def test_u_equals_first_move_of_eq8_for_1000_random_states():
    bank = make_bank()
    ctl = MMPC(bank)  # paper weights: blending P, Q, R changes nothing, so every step is eq. 8
    probs = {}
    rng = np.random.default_rng(2024)
    saturated = interior = switches = outside = 0
    for _ in range(1000):
        x, ref = random_case(rng)
        res = ctl.step(x, ref)
        c = nearest_controller(bank, x[0], x[1])
        assert res.controller == c
        want = probs.setdefault(c, eq8_of(bank, c)).first_move(error_state(x, ref))
        assert res.status in (Status.OK, Status.OUTSIDE_ENVELOPE)
        np.testing.assert_allclose(res.u, want, rtol=0, atol=TOL_U)
        at_bound = np.isclose(np.abs(res.u), bank.u_max, rtol=0, atol=1e-9)
        saturated += at_bound.any()
        interior += not at_bound.any()
        switches += res.switching
        outside += res.status is Status.OUTSIDE_ENVELOPE
    # the sample exercises both regimes, switching and the envelope flag
    assert saturated > 100 and interior > 100 and switches > 100 and outside > 50


def test_state_constrained_qp_equals_eq8():
    bounds = (-0.9, 0.9)
    bank = make_bank(pitch_bounds=bounds)
    ctl = MMPC(bank)
    probs, free = {}, {}
    rng = np.random.default_rng(7)
    active = infeasible = unknown = 0
    for _ in range(200):
        # within a hair of a pitch bound and rotating towards it: the bound shapes the torque
        # (the horizon is 20 ms) or cannot be held
        side = rng.choice([-1.0, 1.0])
        q = rng.uniform(0.02, 0.14)
        x = np.array([rng.uniform(-0.5, 0.5), side * (0.9 - q * rng.uniform(0.0, 0.008)), 0.0,
                      rng.normal(0.0, 0.02), side * q, rng.normal(0.0, 0.02)])
        ref = np.array([rng.uniform(-np.pi, np.pi), side * rng.uniform(0.7, 1.2), 0.0])
        res = ctl.step(x, ref)
        c = nearest_controller(bank, x[0], x[1])
        e0 = error_state(x, ref)
        want = probs.setdefault(c, eq8_of(bank, c, pitch_bounds=bounds)).first_move(e0, ref[1])
        if isinstance(want, str):  # the reference solver could not decide
            unknown += 1
            continue
        if want is None:  # infeasible: the runtime must have fallen back
            assert res.status in (Status.FALLBACK_PLAN, Status.FALLBACK_GAIN)
            infeasible += 1
            continue
        assert res.status in (Status.OK, Status.OUTSIDE_ENVELOPE)
        np.testing.assert_allclose(res.u, want, rtol=0, atol=TOL_U)
        unconstrained = free.setdefault(c, eq8_of(bank, c)).first_move(e0)
        active += not np.allclose(unconstrained, want, atol=1e-6)
    # the pitch bounds shaped torques, and could not be held in some cases
    assert active > 20 and infeasible > 5 and unknown < 40


def test_rotor_limited_u_equals_eq8_in_rotor_speeds_and_keeps_the_rows():
    """A bank with the rotor rows: the runtime's torque is the first move of eq. 8-9 written in
    the rotor speeds (no torque box), and it satisfies the rows within 1e-9."""
    bank = make_bank(mixer=True)
    G, lo, hi = bank.input_rows, bank.input_min, bank.input_max
    ctl = MMPC(bank)
    probs = {}
    rng = np.random.default_rng(2025)
    row_active = interior = unknown = 0
    for _ in range(300):
        x, ref = random_case(rng)
        res = ctl.step(x, ref)
        assert res.status in (Status.OK, Status.OUTSIDE_ENVELOPE)
        g = G @ res.u
        assert np.all(g <= hi + 1e-9) and np.all(g >= lo - 1e-9), (g - hi, lo - g)
        c = nearest_controller(bank, x[0], x[1])
        want = probs.setdefault(c, eq8_of(bank, c, rotor=MIXER_VEHICLE)).first_move(error_state(x, ref))
        if isinstance(want, str):
            unknown += 1
            continue
        np.testing.assert_allclose(res.u, want, rtol=0, atol=TOL_U)
        tight = np.isclose(g, hi, rtol=0, atol=1e-7) | np.isclose(g, lo, rtol=0, atol=1e-7)
        row_active += tight.any()
        interior += not tight.any()
    # (the reference reaches 1e-12 on most cases; "inaccurate" ones are skipped, ~1 in 5)
    assert row_active > 50 and interior > 50 and unknown < 100


@pytest.mark.parametrize("solver", ["bankc", "daqp"])
def test_thrust_aware_u_equals_eq8_at_the_commanded_thrust(solver):
    """A format 1.2 bank ("rotor" input limits): for a thrust drawn anew every step, the
    runtime's torque is the first move of eq. 8-9 written in the rotor speeds at that
    thrust (cvxpy + Clarabel, the thrust an equality on the rotor speeds), with bankc's
    solver and with DAQP."""
    from bankc.quadrotor import Rotors

    bank = make_bank(mixer=True, thrust_aware=True)
    assert bank.input_limits == "rotor"
    ctl = MMPC(bank, solver=solver)
    rotors = Rotors.of(bank)
    probs = {}
    rng = np.random.default_rng(2026)
    compared = 0
    for _ in range(120):
        x, ref = random_case(rng)
        T = float(rng.uniform(2.0, 12.0))
        res = ctl.step(x, ref, T)
        assert res.status in (Status.OK, Status.OUTSIDE_ENVELOPE)
        assert rotors.contains(T, res.u, 1e-9)
        c = nearest_controller(bank, x[0], x[1])
        want = probs.setdefault(c, eq8_of(bank, c, rotor=MIXER_VEHICLE)).first_move(error_state(x, ref), thrust=T)
        if isinstance(want, str):
            continue
        np.testing.assert_allclose(res.u, want, rtol=0, atol=TOL_U)
        compared += 1
    assert compared > 60


def paper_alpha(k, k_s, lam):
    """Section III-D, written out independently of bankc.runtime.softswitch."""
    a = [lam ** (k - k_s + i) if k + i < N + k_s else 0.0 for i in range(N)]
    return np.array(a + [a[N - 1]])


def blended_eq8(bank, W, mode, c_new, rotor=None):
    """Eq. 8 with stage parameters sum_c W[i, c] theta_c (models too in mode 'models')."""
    mix = lambda arr, i: np.tensordot(W[i], arr, axes=1)  # noqa: E731
    if mode == "models":
        A_seq = [mix(bank.A, i) for i in range(N)]
        B_seq = [mix(bank.B, i) for i in range(N)]
    else:
        A_seq, B_seq = [bank.A[c_new]] * N, [bank.B[c_new]] * N
    Q_seq = [mix(bank.Q, i) for i in range(N)]
    R_seq = [mix(bank.R, i) for i in range(N)]
    return Eq8(A_seq, B_seq, Q_seq, R_seq, mix(bank.P, N), bank.u_min, bank.u_max, rotor=rotor)


def cell_state(bank, c, rng):
    """A state near the representative of controller c."""
    r0, p0 = bank.operating_points[bank.representatives[c]]
    return np.array([r0 + 0.01, p0 - 0.01, 0.3, *rng.normal(0.0, 0.2, 3)])


@pytest.mark.parametrize("mode", ["weights", "models"])
@pytest.mark.parametrize("lam", [0.0, 0.5, 1.0])
def test_switch_steps_equal_blended_eq8(mode, lam):
    # different weights per controller, so "weights" mode blends something too
    bank = make_bank(Q_scale=[1.0, 3.0, 0.5, 2.0, 1.0, 4.0, 1.5, 0.7, 2.5], lam=lam, mode=mode)
    ctl = MMPC(bank)
    rng = np.random.default_rng(3)
    a, b = 0, 4
    ref = np.array([0.2, -0.1, 0.0])
    for _ in range(3):
        ctl.step(cell_state(bank, a, rng), ref)
    k_s = ctl.steps
    for k in range(k_s, k_s + N + 1):
        x = cell_state(bank, b, rng)
        res = ctl.step(x, ref)
        alpha = paper_alpha(k, k_s, lam)
        W = np.zeros((N + 1, bank.n_controllers))
        W[:, a] += alpha
        W[:, b] += 1.0 - alpha
        assert res.controller == b
        assert res.switching == bool(alpha.any())
        want = blended_eq8(bank, W, mode, b).first_move(error_state(x, ref))
        np.testing.assert_allclose(res.u, want, rtol=0, atol=TOL_U)


@pytest.mark.parametrize("mode", ["weights", "models"])
def test_switch_steps_with_rotor_rows_equal_blended_eq8_in_rotor_speeds(mode):
    bank = make_bank(Q_scale=[1.0, 3.0, 0.5, 2.0, 1.0, 4.0, 1.5, 0.7, 2.5], lam=0.5, mode=mode,
                     mixer=True)
    ctl = MMPC(bank)
    rng = np.random.default_rng(6)
    a, b = 0, 4
    ref = np.array([0.6, -0.4, 0.3])  # large errors: the rotor rows bind
    for _ in range(3):
        ctl.step(cell_state(bank, a, rng), ref)
    k_s = ctl.steps
    checked = 0
    for k in range(k_s, k_s + N + 1):
        x = cell_state(bank, b, rng)
        res = ctl.step(x, ref)
        assert res.switching == (k < k_s + N)
        g = bank.input_rows @ res.u
        assert np.all(g <= bank.input_max + 1e-9) and np.all(g >= bank.input_min - 1e-9)
        alpha = paper_alpha(k, k_s, 0.5)
        W = np.zeros((N + 1, bank.n_controllers))
        W[:, a] += alpha
        W[:, b] += 1.0 - alpha
        want = blended_eq8(bank, W, mode, b, rotor=MIXER_VEHICLE).first_move(error_state(x, ref))
        if isinstance(want, str):
            continue
        np.testing.assert_allclose(res.u, want, rtol=0, atol=TOL_U)
        checked += 1
    assert checked >= N - 1


@pytest.mark.parametrize("mode", ["weights", "models"])
def test_overlapping_switch_steps_equal_folded_blend(mode):
    """a -> b at k1, b -> c at k2 = k1 + 2: w = alpha2 (alpha1 e_a + beta1 e_b) + beta2 e_c."""
    bank = make_bank(Q_scale=[1.0, 3.0, 0.5, 2.0, 1.0, 4.0, 1.5, 0.7, 2.5], lam=0.5, mode=mode)
    ctl = MMPC(bank)
    rng = np.random.default_rng(4)
    a, b, c = 0, 4, 7
    ref = np.array([0.0, 0.1, 0.0])
    ctl.step(cell_state(bank, a, rng), ref)
    k1 = ctl.steps
    ctl.step(cell_state(bank, b, rng), ref)
    ctl.step(cell_state(bank, b, rng), ref)
    k2 = ctl.steps
    for k in range(k2, k2 + N + 1):
        x = cell_state(bank, c, rng)
        res = ctl.step(x, ref)
        a1, a2 = paper_alpha(k, k1, 0.5), paper_alpha(k, k2, 0.5)
        W = np.zeros((N + 1, bank.n_controllers))
        W[:, a] += a2 * a1
        W[:, b] += a2 * (1.0 - a1)
        W[:, c] += 1.0 - a2
        want = blended_eq8(bank, W, mode, c).first_move(error_state(x, ref))
        np.testing.assert_allclose(res.u, want, rtol=0, atol=TOL_U)


@pytest.mark.parametrize("mixer", [False, True], ids=["box", "mixer"])
@pytest.mark.parametrize("mode", ["weights", "models"])
def test_daqp_and_clarabel_agree_within_1e6(mode, mixer):
    bank = make_bank(Q_scale=[1.0, 3.0, 0.5, 2.0, 1.0, 4.0, 1.5, 0.7, 2.5], mode=mode,
                     pitch_bounds=(-0.9, 0.9), mixer=mixer)
    d, c = MMPC(bank, solver="daqp"), MMPC(bank, solver="clarabel")
    rng = np.random.default_rng(5)
    switching = 0
    for k in range(120):
        x = np.array([-np.pi + 0.06 * k, 0.3 * np.sin(0.05 * k), 0.0, *rng.normal(0.0, 0.4, 3)])
        ref = np.array([x[0] + 0.2, 0.1, 0.0])
        rd, rc = d.step(x, ref), c.step(x, ref)
        assert (rd.status, rd.controller, rd.switching) == (rc.status, rc.controller, rc.switching)
        np.testing.assert_allclose(rd.u, rc.u, rtol=0, atol=1e-6)
        switching += rd.switching
    assert switching > 10
