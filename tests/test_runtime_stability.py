"""Load-time closed-loop checks (issue 20, item 2): a controller whose unconstrained law does
not stabilize its model is refused, whatever the stored health figures say.

Truth is independent of the check's eigenvalues: with Q and P blind to the angles the cost
never sees them, so the first-move gain K0 has zero angle columns and a simulated linear
closed loop never corrects an angle error.
"""

from __future__ import annotations

import numpy as np
import pytest

from bankc.errors import BankFormatError
from bankc.runtime import Bank
from bankc.runtime.checks import MAX_CLOSED_LOOP_RADIUS

from helpers.banks import R_PAPER, N, bank_values, condense_reference, with_health

RATES_ONLY = np.diag([0.0, 0.0, 0.0, 150.0, 150.0, 150.0])


def _reweighted(vals: dict, c: int, Q: np.ndarray, P: np.ndarray) -> dict:
    """``vals`` with controller ``c`` re-weighted and re-condensed (a consistent forgery)."""
    A, B = vals["/controllers/A"][c], vals["/controllers/B"][c]
    Phi, Gamma, H, F = condense_reference(A, B, Q, R_PAPER, P, N)
    out = {k: (np.array(v, copy=True) if isinstance(v, np.ndarray) else v) for k, v in vals.items()}
    for name, value in (("Q", Q), ("P", P), ("Phi", Phi), ("Gamma", Gamma), ("H", H), ("F", F),
                        ("K0", -np.linalg.solve(H, F)[:3])):
        out[f"/controllers/{name}"][c] = value
    return with_health(out)


def test_rates_only_weights_leave_the_angles_uncorrected():
    """The truth the refusal rests on, by simulation: K0 ignores the angles, and a 0.1 rad
    roll error is still there after 2,000 steps of x+ = (A + B K0) x."""
    vals = _reweighted(bank_values(), 0, RATES_ONLY, RATES_ONLY)
    A, B, K0 = vals["/controllers/A"][0], vals["/controllers/B"][0], vals["/controllers/K0"][0]
    assert np.abs(K0[:, :3]).max() < 1e-9 * np.abs(K0).max()
    x = np.array([0.1, 0, 0, 0, 0, 0])
    for _ in range(2000):
        x = (A + B @ K0) @ x
    assert abs(x[0]) > 0.09


@pytest.mark.parametrize("c", [0, 3])
def test_weights_blind_to_the_angles_are_refused_naming_q(c):
    vals = _reweighted(bank_values(), c, RATES_ONLY, RATES_ONLY)
    with pytest.raises(BankFormatError, match=f"controller {c}'s weights Q [+] P leave a mode") as exc:
        Bank.from_values(vals)
    assert exc.value.key == "/controllers/Q"
    assert "roll" in str(exc.value) or "direction" in str(exc.value)


def test_a_mix_of_angle_and_rate_is_refused():
    """Q = P = v v' with v = angle - 0.2 rate on every axis (positive semidefinite, rank 1 per
    axis). Each axis is observable through v (so the weights pass detectability), but v = 0
    holds along theta growing as e^(5 t): the law keeps the cost low while the attitude
    diverges, and the stability check refuses it. Truth by simulation of the linear loop."""
    v = np.hstack([np.eye(3), -0.2 * np.eye(3)])  # rows: roll - 0.2 p, ...
    W = 150.0 * v.T @ v
    vals = _reweighted(bank_values(), 0, W, W)
    A, B, K0 = vals["/controllers/A"][0], vals["/controllers/B"][0], vals["/controllers/K0"][0]
    x = np.array([1e-3, 0, 0, 0, 0, 0])
    for _ in range(2000):
        x = (A + B @ K0) @ x
    assert abs(x[0]) > 1.0  # 1 mrad grew past 1 rad in 8 s
    with pytest.raises(BankFormatError, match="does not stabilize its own model") as exc:
        Bank.from_values(vals)
    assert exc.value.key == "/controllers/K0"


def test_the_detectability_test_against_the_observability_matrix():
    """Independent truth for the PBH test: on the models of a genuine bank, Q + P of full
    rank see everything, and a weight on one axis' rate alone leaves that axis' angle (a
    mode of eigenvalue 1) unseen, which the observability matrix confirms by its rank."""
    from bankc.runtime.checks import undetected_mode

    vals = bank_values()
    A = vals["/controllers/A"][0]
    assert undetected_mode(A, vals["/controllers/Q"][0] + vals["/controllers/P"][0]) is None
    W = np.diag([10.0, 10.0, 10.0, 150.0, 150.0, 0.0])  # yaw rate unweighted: seen through the angle
    obs = np.vstack([np.sqrt(W) @ np.linalg.matrix_power(A, k) for k in range(6)])
    assert np.linalg.matrix_rank(obs) == 6
    assert undetected_mode(A, W) is None
    W = np.diag([10.0, 10.0, 0.0, 150.0, 150.0, 150.0])  # yaw angle unweighted: the rate cannot tell it
    obs = np.vstack([np.sqrt(W) @ np.linalg.matrix_power(A, k) for k in range(6)])
    assert np.linalg.matrix_rank(obs) == 5
    lam, direction = undetected_mode(A, W)
    assert abs(lam - 1.0) < 1e-6 and np.abs(direction[[0, 1, 3, 4, 5]]).max() < 1e-6


def test_the_stability_check_refuses_a_gain_that_does_not_stabilize_its_own_model():
    """The branch behind detectability: a genuine bank whose K0 is then zeroed (no law at
    all: the double integrators keep eigenvalue 1)."""
    from bankc.runtime import checks

    bank = Bank.from_values(bank_values())
    K0 = np.array(bank.K0, copy=True)
    K0[1] = 0.0
    object.__setattr__(bank, "K0", K0)
    with pytest.raises(BankFormatError, match="controller 1's unconstrained law does not stabilize") as exc:
        checks._stability(bank, {"S": bank.n_scenarios if hasattr(bank, "n_scenarios") else 1}, False)
    assert exc.value.key == "/controllers/K0"


def test_the_stored_health_figures_do_not_vouch():
    """Health figures claiming a fast, stable loop do not make the forgery load."""
    vals = _reweighted(bank_values(), 0, RATES_ONLY, RATES_ONLY)
    vals["/controllers/health_spectral_radius"][0] = np.where(
        np.isnan(vals["/controllers/health_spectral_radius"][0]), np.nan, 0.5)
    vals["/controllers/health_own_time_constant"][0] = 0.01
    with pytest.raises(BankFormatError, match="unweighted"):
        Bank.from_values(vals)


@pytest.mark.parametrize("key, edit", [
    ("/controllers/health_spectral_radius", lambda a: np.where(np.isnan(a), a, a * (1 - 1e-4))),
    ("/controllers/health_time_constant", lambda a: np.where(np.isnan(a), a, 0.01)),
    ("/controllers/health_own_time_constant", lambda a: np.full_like(a, 0.01)),
])
def test_health_figures_that_disagree_with_the_controllers_are_refused_at_load(key, edit):
    """The stored figures must be what the bank's own models and K0 give: load_bank refuses
    what inspect --validate refuses, with the same key."""
    vals = bank_values()
    vals[key] = edit(np.array(vals[key], copy=True))
    with pytest.raises(BankFormatError, match="recomputed") as exc:
        Bank.from_values(vals)
    assert exc.value.key == key


def test_health_figures_of_a_rebuild_elsewhere_still_load():
    """Round-off of another machine: K0 1e-12 relative apart moves the time constants of the
    nearly defective closed loops far more than the radii; the figures stand (radii compared)."""
    vals = bank_values()
    rng = np.random.default_rng(5)
    vals["/controllers/health_time_constant"] = vals["/controllers/health_time_constant"] * 1.001
    vals["/controllers/health_own_time_constant"] = vals["/controllers/health_own_time_constant"] * 1.001
    rho = vals["/controllers/health_spectral_radius"]
    vals["/controllers/health_spectral_radius"] = rho + np.where(np.isnan(rho), 0.0, rng.uniform(-1e-8, 1e-8, rho.shape))
    Bank.from_values(vals)


def test_a_health_figure_where_a_controller_does_not_serve_is_refused():
    vals = bank_values()
    rho = np.array(vals["/controllers/health_spectral_radius"], copy=True)
    c, j = map(int, np.argwhere(np.isnan(rho))[0])
    rho[c, j] = 0.5
    vals["/controllers/health_spectral_radius"] = rho
    with pytest.raises(BankFormatError, match="does not serve") as exc:
        Bank.from_values(vals)
    assert exc.value.key == "/controllers/health_spectral_radius"


def test_genuine_weights_load_and_sit_below_the_bound():
    bank = Bank.from_values(bank_values())
    rho = max(float(np.max(np.abs(np.linalg.eigvals(bank.A[c] + bank.B[c] @ bank.K0[c]))))
              for c in range(bank.n_controllers))
    assert rho < MAX_CLOSED_LOOP_RADIUS < 1.0


def _power(M: np.ndarray, doublings: int) -> np.ndarray:
    """M ** (2 ** doublings) by repeated squaring (no eigenvalues)."""
    for _ in range(doublings):
        M = M @ M
    return M


def test_a_served_model_the_law_does_not_stabilize_is_refused():
    """Point 15 (roll 180 deg) handed to the hover controller: after 2^21 steps of the linear
    closed loop its state has grown (it decays on the point's own controller)."""
    vals = bank_values()
    hover, j = 4, 15
    A, B = vals["/models/A"][j], vals["/models/B"][j]
    assert np.linalg.norm(_power(A + B @ vals["/controllers/K0"][hover], 21), 2) > 10.0
    own = vals["/reduction/assignment"][j]
    assert np.linalg.norm(_power(A + B @ vals["/controllers/K0"][own], 21), 2) < 1.0 + 1e-6
    vals = dict(vals)
    vals["/reduction/assignment"] = np.array(vals["/reduction/assignment"], copy=True)
    vals["/reduction/assignment"][j] = hover
    with pytest.raises(BankFormatError, match=f"controller {hover} does not stabilize model {j} of point {j}"):
        Bank.from_values(vals)


# --- the torque set's authority around u = 0 ---------------------------------------------------

def test_authority_equals_a_linear_program():
    """The reach from u = 0 along +-e_i of {box, rows}: scipy's LP (max t with t e_i inside)."""
    from scipy.optimize import linprog

    from bankc.runtime.checks import authority

    from helpers.banks import rotor_rows

    G, lo, hi, extent = rotor_rows()
    u_min, u_max = -0.8 * extent, 0.6 * extent
    got = authority(u_min, u_max, G, lo, hi)
    for i in range(3):
        for s, sign in enumerate((1.0, -1.0)):
            d = sign * np.eye(3)[i]
            A_ub = np.concatenate([G @ d, -(G @ d), d, -d])[:, None]
            b_ub = np.concatenate([hi, -lo, u_max, -u_min])
            res = linprog([-1.0], A_ub=A_ub, b_ub=b_ub, bounds=[(0, None)], method="highs")
            assert res.status == 0
            assert got[i, s] == pytest.approx(res.x[0], rel=1e-9, abs=1e-12)


def test_a_zero_torque_box_is_refused_naming_it():
    vals = bank_values()
    vals["/controllers/u_max"] = np.zeros(3)
    with pytest.raises(BankFormatError, match=r"0 N\*m along \+roll.*below the 0.1 rad/s\^2") as exc:
        Bank.from_values(vals)
    assert exc.value.key == "/controllers/u_max"


def test_rows_that_admit_only_u_zero_are_refused_naming_them():
    vals = bank_values(mixer=True)
    vals["/controllers/input_min"] = np.zeros_like(vals["/controllers/input_min"])
    with pytest.raises(BankFormatError, match="below the 0.1 rad/s") as exc:
        Bank.from_values(vals)
    assert exc.value.key == "/controllers/input_min"


def test_a_weak_but_real_yaw_authority_loads():
    """Just above the floor: 0.2 rad/s^2 about yaw (a tenth of a real vehicle's weakest)."""
    vals = bank_values()
    J = np.diag(vals["/vehicle/inertia"])
    u_max = np.array(vals["/controllers/u_max"], dtype=float)
    u_min = np.array(vals["/controllers/u_min"], dtype=float)
    u_max[2], u_min[2] = 0.2 * J[2], -0.2 * J[2]
    vals["/controllers/u_max"], vals["/controllers/u_min"] = u_max, u_min
    Bank.from_values(vals)  # loads (the QPs are re-checked against the box only through H, F)


def test_the_health_messages_print_numbers_not_numpy_reprs():
    vals = bank_values()
    vals["/controllers/health_own_time_constant"] = np.full_like(vals["/controllers/health_own_time_constant"], 0.01)
    with pytest.raises(BankFormatError) as exc:
        Bank.from_values(vals)
    assert "np." not in str(exc.value) and "float64" not in str(exc.value)
