"""The evaluation's mixer: squared rotor speeds for a (thrust, torque) demand, any layout.

The "+" rotors of eq. 3 have their closed form (:meth:`bankc.quadrotor.Rotors.allocate`).
For another layout (:class:`bankc.quadrotor.Multirotor`) the demand is first reduced to what
the rotors realize (:meth:`~bankc.quadrotor.Multirotor.realizable`: thrust, then
roll/pitch, then yaw, PX4's order without airmode), then w is any point of the box
[w_min, w_max]^n with M w = [T, tau] (M the mixer): the minimum-norm one,
w = L 1 + M^+ ([T, tau] - M L 1), when it lies in the box (the common case: continuous in
the demand), else the box point of least L1 distance from it, by a linear program (HiGHS).
Either realizes the reduced demand exactly (to the LP's tolerance).
"""

from __future__ import annotations

import numpy as np

from bankc.quadrotor import Multirotor

__all__ = ["allocate"]


def allocate(rotors, thrust: float, torque) -> np.ndarray:
    """Squared rotor speeds (rad^2/s^2, shape (n,)) in [w_min, w_max] for a demand.

    Parameters
    ----------
    rotors : bankc.quadrotor.Rotors or bankc.quadrotor.Multirotor
    thrust : float
        Demanded T in N.
    torque : array_like, shape (3,)
        Demanded [tau_x, tau_y, tau_z] in N*m.
    """
    if not isinstance(rotors, Multirotor):
        return rotors.allocate(thrust, torque)
    T, tau = rotors.realizable(thrust, torque)
    w_min, w_max = rotors.speed_sq_bounds
    M = rotors.mixer_matrix()
    d = np.concatenate([[T], tau])
    base = np.full(rotors.n_rotors, rotors.level(T))
    w = base + np.linalg.pinv(M) @ (d - M @ base)
    span = w_max - w_min
    if np.all(w >= w_min - 1e-12 * span) and np.all(w <= w_max + 1e-12 * span):
        return np.clip(w, w_min, w_max)
    return np.clip(_nearest_in_box(M, d, w, w_min, w_max), w_min, w_max)


def _nearest_in_box(M, d, w0, w_min, w_max) -> np.ndarray:
    """argmin sum |w_i - w0_i| over w_min <= w <= w_max, M w = d (variables [w, t], |w - w0| <= t)."""
    from scipy.optimize import linprog

    n = w0.size
    rs = np.abs(M).max(axis=1)  # rows scaled to O(1)
    eye = np.eye(n)
    res = linprog(np.concatenate([np.zeros(n), np.ones(n)]),
                  A_ub=np.block([[eye, -eye], [-eye, -eye]]), b_ub=np.concatenate([w0, -w0]),
                  A_eq=np.hstack([M / rs[:, None], np.zeros((4, n))]), b_eq=d / rs,
                  bounds=[(w_min, w_max)] * n + [(0.0, None)] * n, method="highs")
    if res.status != 0:  # the reduced demand lies in the polytope: only rounding can get here
        return w0
    return res.x[:n]
