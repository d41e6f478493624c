"""The rotor polytope at the step's thrust holds for every bank (issue 20, item 1): a bank with
``input_limits = "fixed"`` (formats 1.0/1.1, or a rotor bank edited to it) flown at thrust T
never returns a torque the rotors cannot make at T.

Truth: eq. 3 inverted with numpy on the helper's own mixer matrix (tests/helpers/banks.py,
written apart from bankc.quadrotor): the four squared rotor speeds of (T, u) must lie within
the speed limits.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from bankc.runtime import MMPC, Status, load_bank

from helpers.banks import MIXER_VEHICLE, make_bank, mixer_matrix

FIXTURES = Path(__file__).parent / "fixtures"
ROOT = Path(__file__).resolve().parents[1]


def _speeds_sq(vehicle: dict, thrust: float, u) -> np.ndarray:
    return np.linalg.solve(mixer_matrix(vehicle), np.array([thrust, *u]))


def _outside(vehicle: dict, thrust: float, u) -> float:
    """How far (rad^2/s^2, relative to w_max) the rotors of (T, u) leave their limits; <= 0 inside."""
    w = _speeds_sq(vehicle, thrust, u)
    w_min, w_max = vehicle["rotor_speed_min"] ** 2, vehicle["rotor_speed_max"] ** 2
    return float(max(w_min - w.min(), w.max() - w_max)) / w_max


def _vehicle(bank) -> dict:
    return {k: float(getattr(bank, k)) for k in ("mass", "arm_length", "k_thrust", "k_torque",
                                                 "rotor_speed_min", "rotor_speed_max")}


def _fly(ctl, vehicle, rng, n, t_lo, t_hi):
    """n steps with large attitude and rate errors at thrusts drawn in [t_lo, t_hi]; the worst
    excursion and the statuses."""
    worst, statuses = -np.inf, set()
    for _ in range(n):
        x = np.concatenate([rng.uniform(-0.8, 0.8, 3), rng.uniform(-6.0, 6.0, 3)])
        T = float(rng.uniform(t_lo, t_hi))
        r = ctl.step(x, np.zeros(3), T)
        worst = max(worst, _outside(vehicle, T, r.u))
        statuses.add(r.status)
    return worst, statuses


def test_a_fixed_bank_at_low_and_high_thrust_stays_in_the_polytope():
    """Stored rows are the hover polytope; at 0.3 m g .. 1.9 m g the polytope is smaller."""
    bank = make_bank(mixer=True)
    assert bank.input_limits == "fixed"
    hover = bank.hover_thrust
    worst, statuses = _fly(MMPC(bank), MIXER_VEHICLE, np.random.default_rng(3), 400, 0.3 * hover, 1.9 * hover)
    assert worst <= 1e-9, worst
    assert Status.OK in statuses


def test_without_the_guard_the_same_steps_would_leave_it():
    """The check above can fail: the stored hover rows alone admit torques the rotors cannot make
    at those thrusts (the QP's answer scaled only into the stored rows, as thrust=None does)."""
    bank = make_bank(mixer=True)
    rng, ctl = np.random.default_rng(3), MMPC(bank)
    hover, worst = bank.hover_thrust, -np.inf
    for _ in range(400):
        x = np.concatenate([rng.uniform(-0.8, 0.8, 3), rng.uniform(-6.0, 6.0, 3)])
        T = float(rng.uniform(0.3 * hover, 1.9 * hover))
        worst = max(worst, _outside(MIXER_VEHICLE, T, ctl.step(x, np.zeros(3)).u))
    assert worst > 1e-3


@pytest.mark.parametrize("name", ["bank-1.0.h5", "bank-1.1.h5"])
def test_the_format_fixtures_stay_in_the_polytope(name):
    bank = load_bank(FIXTURES / name)
    vehicle = _vehicle(bank)
    t_lo, t_hi = bank.rotors.thrust_range
    worst, _ = _fly(MMPC(bank), vehicle, np.random.default_rng(5), 300, t_lo + 0.05 * (t_hi - t_lo),
                    t_hi - 0.05 * (t_hi - t_lo))
    assert worst <= 1e-9, worst


def test_a_rotor_bank_edited_to_fixed_still_holds_the_polytope(tmp_path):
    """The attack of the issue: input_limits set to "fixed" and the digest recomputed."""
    from stress.signing import recompute_digest

    path = tmp_path / "edited.h5"
    path.write_bytes((ROOT / "banks" / "tuned.h5").read_bytes())
    with h5py.File(path, "r+") as f:
        f["/controllers"].attrs["input_limits"] = "fixed"
    recompute_digest(path)
    bank = load_bank(path)
    assert bank.input_limits == "fixed"
    vehicle = _vehicle(bank)
    hover = bank.hover_thrust
    worst, _ = _fly(MMPC(bank), vehicle, np.random.default_rng(7), 300, 0.4 * hover, 1.6 * hover)
    assert worst <= 1e-9, worst
