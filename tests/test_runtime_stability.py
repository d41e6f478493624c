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

from helpers.banks import R_PAPER, N, bank_values, condense_reference

RATES_ONLY = np.diag([0.0, 0.0, 0.0, 150.0, 150.0, 150.0])


def _reweighted(vals: dict, c: int, Q: np.ndarray, P: np.ndarray) -> dict:
    """``vals`` with controller ``c`` re-weighted and re-condensed (a consistent forgery)."""
    A, B = vals["/controllers/A"][c], vals["/controllers/B"][c]
    Phi, Gamma, H, F = condense_reference(A, B, Q, R_PAPER, P, N)
    out = {k: (np.array(v, copy=True) if isinstance(v, np.ndarray) else v) for k, v in vals.items()}
    for name, value in (("Q", Q), ("P", P), ("Phi", Phi), ("Gamma", Gamma), ("H", H), ("F", F),
                        ("K0", -np.linalg.solve(H, F)[:3])):
        out[f"/controllers/{name}"][c] = value
    return out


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
def test_a_controller_that_does_not_stabilize_its_model_is_refused(c):
    vals = _reweighted(bank_values(), c, RATES_ONLY, RATES_ONLY)
    with pytest.raises(BankFormatError, match=f"controller {c}'s unconstrained law does not stabilize") as exc:
        Bank.from_values(vals)
    assert exc.value.key == "/controllers/K0"


def test_the_stored_health_figures_do_not_vouch():
    """Health figures claiming a fast, stable loop do not make the forgery load."""
    vals = _reweighted(bank_values(), 0, RATES_ONLY, RATES_ONLY)
    vals["/controllers/health_spectral_radius"][0] = np.where(
        np.isnan(vals["/controllers/health_spectral_radius"][0]), np.nan, 0.5)
    vals["/controllers/health_own_time_constant"][0] = 0.01
    with pytest.raises(BankFormatError, match="does not stabilize"):
        Bank.from_values(vals)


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
