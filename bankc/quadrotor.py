"""The quadrotor's physics, written once: gravity, eq. 2, eq. 3 and what the rotors can do.

numpy only, importing nothing else of bankc: the compiler, the flight runtime, the
evaluation (plant, mixer, baselines) and the review tool all call these, so they agree on
one vehicle.

Eq. 3, with the squared rotor speeds w = [Omega_1^2, ..., Omega_4^2] (rad^2/s^2)::

    T     = kT (w1 + w2 + w3 + w4)
    tau_x = l kT (w2 - w4)
    tau_y = l kT (w3 - w1)
    tau_z = kQ (-w1 + w2 - w3 + w4)

Writing w_i = L + delta_i with the collective level L = T / (4 kT), the torque fixes
delta = D tau (sum(delta) = 0), with k = 1 / (2 l kT) and q = 1 / (4 kQ)::

    delta_1 = -k tau_y - q tau_z,   delta_2 = +k tau_x + q tau_z,
    delta_3 = +k tau_y - q tau_z,   delta_4 = -k tau_x + q tau_z.

**The rotor polytope.** The rotors realize a torque at collective thrust T exactly when
w_min <= L + delta_i <= w_max for every rotor (w_min, w_max the squared speed limits).
Dividing each row of D by its norm n = hypot(k, q) gives unit rows G (thrust-independent)
and the signed distances from tau = 0 to the faces, affine in T::

    lo_i(T) = (w_min - T / (4 kT)) / n  <=  G_i tau  <=  hi_i(T) = (w_max - T / (4 kT)) / n.

tau = 0 lies inside exactly when the rotors can produce T at all,
4 kT w_min <= T <= 4 kT w_max. This set is the MPC's input set (:meth:`Rotors.row_bounds`),
the runtime's final guard, the NMPC's constraint and what :meth:`Rotors.allocate` realizes
exactly.

**Outside the polytope** :meth:`Rotors.allocate` gives up authority in a fixed order, the
PX4 allocator's without airmode (field notes): thrust first (clipped to what the rotors can
produce, never raised to make room), then roll/pitch (scaled together, direction kept, to
what fits at that thrust), yaw last (clipped to the room the rotors have left). Every step
is a clip or a scale of a closed form, so the result is continuous in the demand and equal
to the exact inverse of eq. 3 whenever the demand lies in the polytope.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = [
    "GRAVITY",
    "wrap_angle",
    "euler_rates_matrix",
    "jacobians",
    "zoh",
    "attitude_distance",
    "scale_into_rows",
    "Rotors",
    "Multirotor",
    "LAYOUTS",
    "layout_geometry",
]

GRAVITY = 9.81  # m/s^2, as in the paper (eq. 4)
#: rad: a pitch within this of +-90 deg is near the singularity of H(eta) (eq. 2), whose
#: 1/cos(pitch) terms exceed 11.5 there (57 at 89 deg); the step reports
#: ``Status.NEAR_SINGULARITY`` for such a measured attitude.
SINGULARITY_MARGIN = math.radians(5.0)

_PI = math.pi
_TWO_PI = 2.0 * math.pi


def wrap_angle(a):
    """Wrap angles to (-pi, pi] rad, the paper's range for roll and yaw (section II).

    Parameters
    ----------
    a : float or array_like
        rad.

    Returns
    -------
    float or ndarray
        Same shape as ``a``.
    """
    if type(a) is float:
        return _PI - ((_PI - a) % _TWO_PI)
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), _TWO_PI)


def euler_rates_matrix(roll: float, pitch: float) -> np.ndarray:
    """H(eta) of eq. 2: eta_dot = H(eta) omega.

    Parameters
    ----------
    roll, pitch : float
        Euler angles phi, theta in rad; |pitch| < pi/2.

    Returns
    -------
    ndarray, shape (3, 3)
    """
    sr, cr = math.sin(roll), math.cos(roll)
    tp, cp = math.tan(pitch), math.cos(pitch)
    return np.array([[1.0, sr * tp, cr * tp], [0.0, cr, -sr], [0.0, sr / cp, cr / cp]])


def jacobians(roll0: float, pitch0: float, inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Analytic continuous Jacobians of eq. 5 at (roll0, pitch0, 0, 0, 0, 0), tau = 0.

    d(H(eta) omega)/d eta vanishes at omega = 0 (the term is linear in omega), and so does
    d(J^-1 (omega x J omega))/d omega (quadratic), so A_c = [[0, H(eta0)], [0, 0]],
    B_c = [[0], [J^-1]]; the yaw column of A_c is zero (the paper's remark).

    Returns
    -------
    A_c : ndarray, shape (6, 6)
    B_c : ndarray, shape (6, 3)
    """
    A = np.zeros((6, 6))
    A[:3, 3:] = euler_rates_matrix(roll0, pitch0)
    B = np.zeros((6, 3))
    B[3:, :] = np.linalg.inv(inertia)
    return A, B


def zoh(A_c: np.ndarray, B_c: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization for nilpotent A_c (A_c^2 = 0).

    Parameters
    ----------
    A_c : ndarray, shape (n, n)
    B_c : ndarray, shape (n, m)
    Ts : float
        Sample time in s.

    Returns
    -------
    A_d : ndarray, shape (n, n)
    B_d : ndarray, shape (n, m)
    """
    n = A_c.shape[0]
    if not np.allclose(A_c @ A_c, 0.0, atol=1e-14):
        raise ValueError("zoh: A_c is not nilpotent of index 2; use scipy.linalg.expm")
    A_d = np.eye(n) + A_c * Ts
    B_d = (np.eye(n) * Ts + A_c * (Ts**2 / 2.0)) @ B_c
    return A_d, B_d


def attitude_distance(a, b, roll_periodic: bool = False) -> np.ndarray:
    """Distances between attitudes in (roll, pitch): Euclidean, the roll difference taken
    on the circle when the roll axis wraps. The runtime's nearest-point selection and the
    reduction's distance rules use this metric.

    Parameters
    ----------
    a, b : array_like, shapes (n, 2), (m, 2)
        [roll, pitch] in rad (or both in deg with ``roll_periodic=False``).
    roll_periodic : bool
        Take roll differences modulo 2 pi (rad).

    Returns
    -------
    ndarray, shape (n, m)
    """
    a = np.asarray(a, dtype=float).reshape(-1, 2)
    b = np.asarray(b, dtype=float).reshape(-1, 2)
    dr = a[:, None, 0] - b[None, :, 0]
    if roll_periodic:
        dr = wrap_angle(dr)
    return np.hypot(dr, a[:, None, 1] - b[None, :, 1])


def scale_into_rows(u, rows, lo, hi) -> np.ndarray:
    """u scaled toward 0 by the largest factor in [0, 1] that satisfies lo <= rows u <= hi.

    The rows must hold u = 0 (lo <= 0 <= hi), as every rotor polytope of a producible
    thrust does. Scaling keeps the torque's direction; the flight runtime's final guard is
    the same rule written out on floats.

    Parameters
    ----------
    u : array_like, shape (3,)
        N*m.
    rows : array_like, shape (ni, 3)
    lo, hi : array_like, shape (ni,)
        N*m.

    Returns
    -------
    ndarray, shape (3,)
    """
    u = np.asarray(u, dtype=float)
    v = np.asarray(rows, dtype=float) @ u
    s = 1.0
    for vi, l, h in zip(v.tolist(), np.asarray(lo, float).tolist(), np.asarray(hi, float).tolist()):
        if vi > h:
            s = min(s, h / vi)
        elif vi < l:
            s = min(s, l / vi)
    return u * max(s, 0.0)


@dataclass(frozen=True)
class Rotors:
    """The four rotors of eq. 3 and their speed limits.

    Attributes
    ----------
    arm_length : float
        l in m.
    k_thrust : float
        kT in N*s^2/rad^2 (T_i = kT Omega_i^2).
    k_torque : float
        kQ in N*m*s^2/rad^2.
    speed_min, speed_max : float
        Rotor speed limits Omega_min < Omega_max in rad/s.
    """

    arm_length: float
    k_thrust: float
    k_torque: float
    speed_min: float
    speed_max: float

    n_rotors = 4

    @classmethod
    def of(cls, vehicle) -> Rotors | Multirotor:
        """From any object with ``arm_length``, ``k_thrust``, ``k_torque``,
        ``rotor_speed_min``, ``rotor_speed_max`` (a config, a bank, a simulated vehicle):
        the paper's "+" :class:`Rotors`, or a :class:`Multirotor` when its
        ``rotor_positions`` (and ``rotor_moment_ratios``) are not None."""
        positions = getattr(vehicle, "rotor_positions", None)
        if positions is not None:
            return Multirotor.of(vehicle)
        return cls(float(vehicle.arm_length), float(vehicle.k_thrust), float(vehicle.k_torque),
                   float(vehicle.rotor_speed_min), float(vehicle.rotor_speed_max))

    # --- eq. 3 ------------------------------------------------------------------------
    @property
    def speed_sq_bounds(self) -> tuple[float, float]:
        """(w_min, w_max) = (Omega_min^2, Omega_max^2) in rad^2/s^2."""
        return self.speed_min**2, self.speed_max**2

    @property
    def thrust_range(self) -> tuple[float, float]:
        """(T_min, T_max) in N: the collective thrust the rotors can produce, 4 kT w."""
        w_min, w_max = self.speed_sq_bounds
        return 4.0 * self.k_thrust * w_min, 4.0 * self.k_thrust * w_max

    def level(self, thrust: float) -> float:
        """Collective level L = T / (4 kT) in rad^2/s^2 (every rotor's w at zero torque)."""
        return thrust / (4.0 * self.k_thrust)

    def mixer_matrix(self) -> np.ndarray:
        """M of eq. 3: [T, tau_x, tau_y, tau_z] = M w, shape (4, 4)."""
        kT, kQ, l = self.k_thrust, self.k_torque, self.arm_length
        return np.array([[kT, kT, kT, kT], [0.0, l * kT, 0.0, -l * kT], [-l * kT, 0.0, l * kT, 0.0],
                         [-kQ, kQ, -kQ, kQ]])

    def wrench(self, w) -> tuple[float, np.ndarray]:
        """Thrust (N) and body torque (N*m, shape (3,)) of eq. 3 for w, shape (4,)."""
        kT, kQ, l = self.k_thrust, self.k_torque, self.arm_length
        w1, w2, w3, w4 = (float(v) for v in w)
        return (kT * (w1 + w2 + w3 + w4),
                np.array([l * kT * (w2 - w4), l * kT * (w3 - w1), kQ * (-w1 + w2 - w3 + w4)]))

    def speeds_sq(self, thrust: float, torque) -> np.ndarray:
        """Exact inverse of eq. 3 (w may leave the speed limits), rad^2/s^2, shape (4,)."""
        tx, ty, tz = (float(v) for v in torque)
        L = self.level(thrust)
        k, q = self._kq()
        a, b, d = k * tx, k * ty, q * tz
        return np.array([L - b - d, L + a + d, L + b - d, L - a + d])

    # --- the rotor polytope ---------------------------------------------------------------
    def _kq(self) -> tuple[float, float]:
        return 1.0 / (2.0 * self.arm_length * self.k_thrust), 1.0 / (4.0 * self.k_torque)

    def row_directions(self) -> np.ndarray:
        """D of delta = D tau (rad^2/s^2 per N*m), shape (4, 3) (module docstring)."""
        k, q = self._kq()
        return np.array([[0.0, -k, -q], [k, 0.0, q], [0.0, k, -q], [-k, 0.0, q]])

    @property
    def row_norm(self) -> float:
        """n = hypot(k, q): the norm of every row of D."""
        return math.hypot(*self._kq())

    def rows(self) -> np.ndarray:
        """Unit rows G = D / n, shape (4, 3), independent of the thrust."""
        return self.row_directions() / self.row_norm

    def row_bounds(self, thrust: float) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of lo <= G tau <= hi at collective thrust T (N), each shape (4,), N*m.

        lo <= 0 <= hi when T lies in :attr:`thrust_range`.
        """
        lo, hi = self.row_bound_values(thrust)
        return np.full(4, lo), np.full(4, hi)

    def row_bound_values(self, thrust: float) -> tuple[float, float]:
        """(lo, hi) of :meth:`row_bounds`, the same for all four rows, as floats."""
        w_min, w_max = self.speed_sq_bounds
        L, n = self.level(thrust), self.row_norm
        return (w_min - L) / n, (w_max - L) / n

    def bound_rule(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The rows' bounds as ``lo = (a_lo - T s) k``, ``hi = (a_hi - T s) k`` per row, the
        form the runtime and the C step evaluate at the commanded thrust T (N): here
        a = w_min, w_max, s = 1 / (4 kT), k = 1 / n on every row. Each shape (4,)."""
        w_min, w_max = self.speed_sq_bounds
        one = np.ones(4)
        return w_min * one, w_max * one, one / (4.0 * self.k_thrust), one / self.row_norm

    def torque_extent(self, thrust: float) -> np.ndarray:
        """Largest |tau| on each axis alone inside the polytope at thrust T, N*m, shape (3,).

        Roll (pitch alike): rotors 2/4 carry +-a around their common level v, rotors 1/3
        the rest of the thrust, u = 2 L - v, so a = min(v - w_min, w_max - v) at the v
        nearest mid-range that keeps u within the limits. Yaw: d = min(w_max - L, L - w_min).
        """
        w_min, w_max = self.speed_sq_bounds
        L = self.level(thrust)
        v = min(max(0.5 * (w_min + w_max), 2.0 * L - w_max), 2.0 * L - w_min)
        a = max(0.0, min(v - w_min, w_max - v))
        d = max(0.0, min(w_max - L, L - w_min))
        txy = 2.0 * self.arm_length * self.k_thrust * a
        return np.array([txy, txy, 4.0 * self.k_torque * d])

    def torque_extent_any_thrust(self) -> np.ndarray:
        """Largest |tau| on each axis alone at any producible thrust, N*m, shape (3,):
        the outer box of every polytope (reached at mid-range level)."""
        w_min, w_max = self.speed_sq_bounds
        return self.torque_extent(4.0 * self.k_thrust * 0.5 * (w_min + w_max))

    def box_rule(self, thrust: float) -> np.ndarray:
        """The per-axis box of one axis at a time around level L, N*m, shape (3,).

        The rotors that make the torque move by +-d in w, d = min(w_max - L, L - w_min),
        thrust unchanged: roll/pitch 2 l kT d, yaw 4 kQ d. It lies inside the polytope
        one axis at a time but not jointly (a corner with full roll and full yaw is not
        realizable): it is the config's ``torque_limits = "box"``, always used together
        with the rows.
        """
        w_min, w_max = self.speed_sq_bounds
        L = self.level(thrust)
        d = max(0.0, min(w_max - L, L - w_min))
        txy = 2.0 * self.arm_length * self.k_thrust * d
        return np.array([txy, txy, 4.0 * self.k_torque * d])

    def contains(self, thrust: float, torque, tol: float = 1e-9) -> bool:
        """tau lies in the polytope at thrust T, to ``tol`` N*m on every row."""
        lo, hi = self.row_bound_values(thrust)
        g = self.rows() @ np.asarray(torque, dtype=float)
        return bool(np.all(g >= lo - tol) and np.all(g <= hi + tol))

    # --- allocation --------------------------------------------------------------------------
    def allocate(self, thrust: float, torque) -> np.ndarray:
        """Squared rotor speeds for a (thrust, torque) demand, inside the speed limits.

        Exact (the inverse of eq. 3) for every demand inside the polytope at the
        demanded thrust; outside it, thrust > roll/pitch > yaw (module docstring).

        Parameters
        ----------
        thrust : float
            Demanded T in N.
        torque : array_like, shape (3,)
            Demanded [tau_x, tau_y, tau_z] in N*m.

        Returns
        -------
        ndarray, shape (4,)
            w in [w_min, w_max], rad^2/s^2.
        """
        w_min, w_max = self.speed_sq_bounds
        k, q = self._kq()
        tx, ty, tz = (float(v) for v in torque)
        # 1. thrust: what the rotors can produce
        L = min(max(self.level(float(thrust)), w_min), w_max)
        # 2. roll/pitch offsets a (rotors 2/4), b (rotors 3/1), scaled to fit at L: with
        #    u = L - d and v = L + d the common levels of rotors 1/3 and 2/4, they fit for
        #    some yaw d iff max(|a|, |b|) <= (w_max - w_min)/2 and |a| + |b| <= 2 min(L - w_min, w_max - L)
        a, b = k * tx, k * ty
        m, s1 = max(abs(a), abs(b)), abs(a) + abs(b)
        s = 1.0
        if m > 0.5 * (w_max - w_min):
            s = 0.5 * (w_max - w_min) / m
        room = 2.0 * min(L - w_min, w_max - L)
        if s * s1 > room:
            s = room / s1
        a, b = s * a, s * b
        # 3. yaw along its null direction, clipped to what is left: u in [w_min+|b|, w_max-|b|],
        #    v in [w_min+|a|, w_max-|a|]
        d_lo = max(L - (w_max - abs(b)), w_min + abs(a) - L)
        d_hi = min(L - (w_min + abs(b)), w_max - abs(a) - L)
        d = min(max(q * tz, d_lo), max(d_lo, d_hi))
        w = np.array([L - b - d, L + a + d, L + b - d, L - a + d])
        return np.clip(w, w_min, w_max)  # removes rounding only


# --- any rotor layout ----------------------------------------------------------------------------

#: Layout presets: name -> (rotor count, azimuth of the first rotor in deg). "plus" is eq. 3
#: itself (:class:`Rotors`); the others put n rotors at the arm length l, azimuths
#: psi_k = psi_0 + 360 k / n deg clockwise from forward seen from above, spins alternating
#: from counter-clockwise (PX4's spin pattern for quad_x, hexa_x and octo_x).
LAYOUTS = {"plus": (4, None), "x": (4, 45.0), "hexa_x": (6, 30.0), "hexa_plus": (6, 0.0),
           "octo_x": (8, 22.5), "octo_plus": (8, 0.0)}


def layout_geometry(layout: str, arm_length: float, k_thrust: float, k_torque: float):
    """Rotor positions and moment ratios of a preset (:data:`LAYOUTS`), or None for "plus".

    Parameters
    ----------
    layout : str
        A key of :data:`LAYOUTS`.
    arm_length : float
        l in m.
    k_thrust, k_torque : float
        kT (N*s^2/rad^2) and kQ (N*m*s^2/rad^2): every rotor's moment ratio is +-kQ / kT.

    Returns
    -------
    (positions, moment_ratios) : ndarray, shapes (n, 2), (n,), or None
        [px, py] in m (body x forward, y right, PX4's CA_ROTORn_PX / PY) and km in m
        (PX4's CA_ROTORn_KM: yaw torque per thrust, > 0 for a counter-clockwise rotor).
    """
    n, psi0 = LAYOUTS[layout]
    if psi0 is None:
        return None
    psi = np.radians(psi0 + 360.0 * np.arange(n) / n)
    positions = arm_length * np.column_stack([np.cos(psi), np.sin(psi)])
    km = (k_torque / k_thrust) * np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    return positions, km


def _faces(gens: np.ndarray) -> np.ndarray:
    """Facet normals of the zonotope sum_i [w_min, w_max] g_i in R^d, d = 1 + k (the first
    coordinate the thrust), one per pair of opposite facets: each normal is orthogonal to
    d - 1 generators of rank d - 1, scaled to a unit torque part (its first nonzero torque
    component positive), duplicates removed. Shape (ni, d)."""
    n, d = gens.shape
    out: list[np.ndarray] = []
    scale = float(np.abs(gens).max())
    for idx in itertools.combinations(range(n), d - 1):
        sub = gens[list(idx)] / scale
        _, sv, vt = np.linalg.svd(sub)
        if sv[-1] < 1e-9 * sv[0]:
            continue  # dependent generators span no facet
        c = vt[-1]
        norm = float(np.linalg.norm(c[1:]))
        if norm < 1e-12:
            continue  # a pure thrust face: the thrust range, not a torque row
        c = c / norm
        lead = c[1:][np.abs(c[1:]) > 1e-12][0]
        c = c if lead > 0 else -c
        if not any(np.allclose(c, o, rtol=0, atol=1e-9) for o in out):
            out.append(c)
    return np.array(out)


@dataclass(frozen=True, eq=False)
class Multirotor:
    """n >= 4 rotors anywhere in the body's x-y plane, with one thrust coefficient and
    their speed limits; the :class:`Rotors` interface for any layout.

    With the mixer M (4 x n) of ``[T, tau] = M w``, column i
    ``kT [1, -py_i, px_i, km_i]`` (rotor i's thrust kT w_i acts at (px_i, py_i) along -z in
    body x forward, y right, z down; km_i its yaw torque per thrust), the wrenches the rotors
    make are the zonotope Z = M [w_min, w_max]^n, and the torques at thrust T are its slice
    P(T) = {tau : (T, tau) in Z}. A facet of Z has a normal c orthogonal to three columns
    of M; with h(c) = sum_i max(c.M_i w_min, c.M_i w_max) its support, the slice is::

        sum_i min(p_i w_min, p_i w_max) - c_T T <= G tau <= sum_i max(p_i w_min, p_i w_max) - c_T T

    with p = M^T c and G = c[1:] unit rows, independent of T, the bounds affine in T (the
    "+" rows of eq. 3 are the case n = 4, c the rows of M^-1). Support of P(T) in a
    direction u, the greedy LP max {u.A w : sum w = T / kT, w in the box} (A the torque rows
    of M): raise the rotors of largest u.A_i to w_max first.

    Attributes
    ----------
    positions : ndarray, shape (n, 2)
        [px, py] in m.
    moment_ratios : ndarray, shape (n,)
        km in m (> 0: counter-clockwise seen from above).
    k_thrust : float
        kT in N*s^2/rad^2.
    speed_min, speed_max : float
        rad/s.
    """

    positions: np.ndarray
    moment_ratios: np.ndarray
    k_thrust: float
    speed_min: float
    speed_max: float

    def __post_init__(self):
        for name in ("positions", "moment_ratios"):
            a = np.array(getattr(self, name), dtype=float)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @classmethod
    def of(cls, vehicle) -> Multirotor:
        """From an object with ``rotor_positions``, ``rotor_moment_ratios``, ``k_thrust``,
        ``rotor_speed_min``, ``rotor_speed_max``."""
        return cls(vehicle.rotor_positions, vehicle.rotor_moment_ratios, float(vehicle.k_thrust),
                   float(vehicle.rotor_speed_min), float(vehicle.rotor_speed_max))

    @property
    def n_rotors(self) -> int:
        return int(self.moment_ratios.size)

    @property
    def speed_sq_bounds(self) -> tuple[float, float]:
        """(w_min, w_max) in rad^2/s^2."""
        return self.speed_min**2, self.speed_max**2

    @cached_property
    def _mixer(self) -> np.ndarray:
        px, py = self.positions[:, 0], self.positions[:, 1]
        M = self.k_thrust * np.vstack([np.ones_like(px), -py, px, self.moment_ratios])
        M.setflags(write=False)
        return M

    def mixer_matrix(self) -> np.ndarray:
        """M: [T, tau_x, tau_y, tau_z] = M w, shape (4, n)."""
        return self._mixer.copy()

    def wrench(self, w) -> tuple[float, np.ndarray]:
        """Thrust (N) and body torque (N*m, shape (3,)) for w, shape (n,)."""
        v = self._mixer @ np.asarray(w, dtype=float)
        return float(v[0]), v[1:]

    def level(self, thrust: float) -> float:
        """T / (n kT) in rad^2/s^2: the common w of the rotors at thrust T."""
        return thrust / (self.n_rotors * self.k_thrust)

    @cached_property
    def _rule(self):
        C = _faces(self._mixer.T)
        w_min, w_max = self.speed_sq_bounds
        p = C @ self._mixer  # (ni, n): each row's c . M_i
        a_lo = np.minimum(p * w_min, p * w_max).sum(axis=1)
        a_hi = np.maximum(p * w_min, p * w_max).sum(axis=1)
        G = np.ascontiguousarray(C[:, 1:])
        for a in (G, a_lo, a_hi):
            a.setflags(write=False)
        return G, a_lo, a_hi, C[:, 0].copy()

    def rows(self) -> np.ndarray:
        """Unit rows G, shape (ni, 3), independent of the thrust."""
        return self._rule[0].copy()

    def bound_rule(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(a_lo, a_hi, s, k) of ``lo = (a_lo - T s) k``, ``hi = (a_hi - T s) k`` (k = 1)."""
        _, a_lo, a_hi, s = self._rule
        return a_lo.copy(), a_hi.copy(), s.copy(), np.ones_like(s)

    def row_bounds(self, thrust: float) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of lo <= G tau <= hi at collective thrust T (N), each shape (ni,), N*m."""
        _, a_lo, a_hi, s = self._rule
        return a_lo - thrust * s, a_hi - thrust * s

    @cached_property
    def thrust_range(self) -> tuple[float, float]:
        """(T_min, T_max) in N: the thrusts at which the rotors make zero torque
        (lo(T) <= 0 <= hi(T) on every row)."""
        w_min, w_max = self.speed_sq_bounds
        n, kT = self.n_rotors, self.k_thrust
        t_lo, t_hi = n * kT * w_min, n * kT * w_max
        _, a_lo, a_hi, s = self._rule
        for lo, hi, si in zip(a_lo.tolist(), a_hi.tolist(), s.tolist()):
            if abs(si) < 1e-15:
                if lo > 0 or hi < 0:
                    return (math.nan, math.nan)
                continue
            a, b = sorted((lo / si, hi / si))  # a_lo <= s T <= a_hi
            t_lo, t_hi = max(t_lo, a), min(t_hi, b)
        return (t_lo, t_hi)

    def support(self, thrust: float, direction) -> float:
        """max u . tau over P(T) (N*m for a unit u); -inf when T is out of reach."""
        w_min, w_max = self.speed_sq_bounds
        c = np.asarray(direction, dtype=float) @ self._mixer[1:]
        return self._greedy(c, thrust / self.k_thrust, w_min, w_max)

    @staticmethod
    def _greedy(c: np.ndarray, total: float, w_min: float, w_max: float) -> float:
        n = c.size
        room = total - n * w_min
        if room < -1e-9 * max(1.0, abs(total)) or total > n * w_max * (1 + 1e-12):
            return -math.inf
        value = w_min * float(c.sum())
        for ci in np.sort(c)[::-1].tolist():
            step = min(max(room, 0.0), w_max - w_min)
            value += ci * step
            room -= step
        return value

    def torque_extent(self, thrust: float) -> np.ndarray:
        """Largest |tau| on each axis alone inside P(T), N*m, shape (3,)
        (min of the supports along +e and -e, 0 when negative)."""
        E = np.eye(3)
        return np.array([max(0.0, min(self.support(thrust, E[i]), self.support(thrust, -E[i])))
                         for i in range(3)])

    def torque_extent_any_thrust(self) -> np.ndarray:
        """Largest |tau| on each axis alone at any producible thrust, N*m, shape (3,).

        Both supports are linear in T between the thrusts kT (k w_max + (n - k) w_min) (the
        greedy fills whole rotors there), so their minimum peaks at one of those or where
        the two cross inside a segment."""
        w_min, w_max = self.speed_sq_bounds
        n, kT = self.n_rotors, self.k_thrust
        knots = [kT * (k * w_max + (n - k) * w_min) for k in range(n + 1)]
        t_lo, t_hi = self.thrust_range
        E = np.eye(3)
        out = np.zeros(3)
        for i in range(3):
            def f(T, i=i):
                return self.support(T, E[i]), self.support(T, -E[i])
            cands = [t for t in knots if t_lo <= t <= t_hi] + [t_lo, t_hi]
            for a, b in zip(knots[:-1], knots[1:]):
                (pa, ma), (pb, mb) = f(a), f(b)
                da, db = pa - ma, pb - mb
                if da * db < 0:
                    cands.append(a + (b - a) * da / (da - db))
            out[i] = max(max(0.0, min(*f(T))) for T in cands)
        return out

    def box_rule(self, thrust: float) -> np.ndarray:
        """The per-axis box one axis at a time, N*m, shape (3,): each rotor moves by at most
        d = min(w_max - L, L - w_min) around the common level L, the thrust unchanged
        (:meth:`Rotors.box_rule` for any layout)."""
        w_min, w_max = self.speed_sq_bounds
        L = self.level(thrust)
        d = max(0.0, min(w_max - L, L - w_min))
        E, total = np.eye(3), self.n_rotors * L
        return np.array([max(0.0, min(self._greedy(s * E[i] @ self._mixer[1:], total, L - d, L + d)
                                      for s in (1.0, -1.0))) for i in range(3)])

    def contains(self, thrust: float, torque, tol: float = 1e-9) -> bool:
        """tau lies in P(T), to ``tol`` N*m on every row."""
        lo, hi = self.row_bounds(thrust)
        g = self._rule[0] @ np.asarray(torque, dtype=float)
        return bool(np.all(g >= lo - tol) and np.all(g <= hi + tol))

    # --- what the mixer realizes (PX4's order without airmode, as Rotors.allocate) -------------
    @cached_property
    def _xy_rule(self):
        """Rows and bounds (a_lo, a_hi, s) of the roll/pitch torques some yaw completes:
        the slice at T of the zonotope of (T, tau_x, tau_y)."""
        M3 = self._mixer[:3]
        C = _faces(M3.T)
        w_min, w_max = self.speed_sq_bounds
        p = C @ M3
        return (C[:, 1:], np.minimum(p * w_min, p * w_max).sum(axis=1),
                np.maximum(p * w_min, p * w_max).sum(axis=1), C[:, 0])

    def realizable(self, thrust: float, torque) -> tuple[float, np.ndarray]:
        """The (thrust, torque) the rotors realize for a demand: thrust clipped to
        :attr:`thrust_range`, roll/pitch scaled together (direction kept) to what some yaw
        completes at that thrust, yaw clipped to what is left. Equal to the demand inside
        P(T). Returns T (N) and tau (N*m, shape (3,))."""
        t_lo, t_hi = self.thrust_range
        T = min(max(float(thrust), t_lo), t_hi)
        tau = np.asarray(torque, dtype=float).copy()
        Gxy, a_lo, a_hi, s = self._xy_rule
        tau[:2] = scale_into_rows(tau[:2], Gxy, a_lo - T * s, a_hi - T * s)
        G, b_lo, b_hi, t = self._rule
        lo, hi = b_lo - T * t, b_hi - T * t
        rest = G[:, :2] @ tau[:2]
        z_lo, z_hi = -math.inf, math.inf
        for gz, r, l, h in zip(G[:, 2].tolist(), rest.tolist(), lo.tolist(), hi.tolist()):
            if abs(gz) > 1e-12:
                a, b = sorted(((l - r) / gz, (h - r) / gz))
                z_lo, z_hi = max(z_lo, a), min(z_hi, b)
        tau[2] = min(max(tau[2], z_lo), max(z_lo, z_hi))
        return T, tau
