"""bankc's QP solver: a dual active-set method (Goldfarb-Idnani) on the least-distance form.

The exported C library runs the same algorithm, statement for statement
(``bankc/export/c/bkc.c``), so the Python runtime and the flight computer take the same
decisions; this module is its reference.

Problem (U: n = 3 nb free moves, nb input blocks)::

    min_U  1/2 U' H U + f' U    s.t.   lo_i <= a_i' U <= hi_i,   i = 0..m-1

with rows a_i in a fixed order: the n simple bounds on U, then the ni input rows of each
block (block-major: a_i' U = g_r' u_b), then the nc state rows. With H = R' R (R upper
triangular) and the unconstrained optimum U_free = -H^-1 f, the substitution
U = U_free + R^-1 z turns the QP into the least-distance problem (LDP)::

    min_z  1/2 |z|^2    s.t.   s_i (lo_i - a_i' U_free) <= c_i' z <= s_i (hi_i - a_i' U_free)

with unit rows c_i = s_i R^-T a_i (s_i = 1 / |R^-T a_i|). The caller hands in U_free
(for a controller, U_free = K e0 with K = -H^-1 F precomputed), so no step needs f.

The dual method (Goldfarb and Idnani 1983, here with an identity Hessian) starts at the
unconstrained optimum z = 0 and keeps the active constraints' multipliers >= 0 while it
adds the most violated constraint p (signed unit normal c, violation v in the scaled
units of the LDP)::

    r = G C_A c,  d = c - C_A' r,  delta = d' d        G = (C_A C_A')^-1
    full step     t1 = v / delta                 (delta > zero_tol)
    partial step  t2 = min_{r_j > zero_tol} lambda_j / r_j
    t = min(t1, t2):  z -= t d,  lambda_A -= t r,  lambda_p += t

a partial step drops the blocking constraint and tries p again; a full step adds p. At
the optimum z is recomputed as the least-norm point of the active equalities,
z = C_A' (C_A C_A')^-1 b_A = Q R^-T b_A by a fresh QR factorization C_A' = Q R, so the
result does not carry the rounding of the path. When U_free is
feasible (the median step of a flight) the answer is U_free after one scan of the rows and
no iteration. (This module keeps ``G`` as an explicit inverse, bordered when a row joins and
formed afresh when one leaves, and refines r and d once per iteration, r += G C_A d; the C
library keeps a QR factorization of C_A' updated by Givens rotations. Both give the same r
and d up to rounding: without the refinement, steps with rates of 1e5 rad/s drifted
into a false EXIT_INFEASIBLE.)

**The last active set, checked first.** Consecutive steps of a flight mostly share their
active set (a saturated torque stays saturated). Before the method runs, the active set
of this QP's last solve is checked: with C_A its normals and b_A their bounds, the
multipliers lambda = -(C_A C_A')^-1 b_A and the point z = -C_A' lambda satisfy the KKT
conditions of the LDP when every lambda >= 0, the active rows hold to ``primal_tol`` times
(1 + |b_A|) (relative: in single precision a full active set misses bounds of ~20 by ~1e-4)
and no other row is violated by more than ``primal_tol``; then z is the optimum and no
iteration runs. (The C library keeps the factorization of the last two controllers' active
sets, so a steady step does not refactorize.) Otherwise the method starts
from z = 0 as above, so a step's result and worst case never depend on that guess being
right. A failed solve forgets its active set.

Iterations: every add and every drop counts one; ``iter_limit`` bounds them (and so the
step's worst case, with the check's one factorization); reaching it is
:data:`EXIT_ITERLIMIT`, which the runtime's fallback chain catches like any failure.
"""

from __future__ import annotations

import math

import numpy as np

from bankc.errors import Status

__all__ = ["ActiveSetQP", "ACTIVESET_STATUS", "DEFAULT_SETTINGS", "SINGLE_SETTINGS",
           "EXIT_OPTIMAL", "EXIT_INFEASIBLE", "EXIT_ITERLIMIT", "EXIT_NUMERICAL"]

EXIT_OPTIMAL = 1
EXIT_INFEASIBLE = -1
EXIT_ITERLIMIT = -4
EXIT_NUMERICAL = -9

#: Exit flag -> (name, Status); any failure falls back (:mod:`bankc.runtime.controller`).
ACTIVESET_STATUS: dict[int, tuple[str, Status]] = {
    EXIT_OPTIMAL: ("EXIT_OPTIMAL", Status.OK),
    EXIT_INFEASIBLE: ("EXIT_INFEASIBLE", Status.FALLBACK_PLAN),
    EXIT_ITERLIMIT: ("EXIT_ITERLIMIT", Status.FALLBACK_PLAN),
    EXIT_NUMERICAL: ("EXIT_NUMERICAL", Status.FALLBACK_PLAN),
}

#: primal_tol: largest violation accepted, in the LDP's scaled units (distance in z);
#: zero_tol: below it a step length's denominator or a multiplier's rate counts as 0;
#: iter_limit: adds + drops per solve (0: 4 m, the bank's default).
DEFAULT_SETTINGS = {"primal_tol": 1e-6, "zero_tol": 1e-11, "iter_limit": 0}
#: The same for a single-precision build (float's epsilon is 1.2e-7).
SINGLE_SETTINGS = {"primal_tol": 1e-4, "zero_tol": 1e-6, "iter_limit": 0}


def _triangular_inverse(Rq: np.ndarray, zero: float):
    """R^-1 of a QR factor, or None when a diagonal entry is not above ``zero`` (dependent
    rows). Raises LinAlgError for a singular R."""
    if not (np.abs(np.diagonal(Rq)) > zero).all():
        return None
    return np.linalg.inv(Rq)


def _upper_inverse(H: np.ndarray) -> np.ndarray:
    """R^-1 of the upper Cholesky factor R of H (H = R' R), upper triangular."""
    L = np.linalg.cholesky(H)  # H = L L', R = L'
    return np.linalg.solve(L.T, np.eye(H.shape[0]))


class ActiveSetQP:
    """One QP's constant data (R^-1, unit rows and their scales) and its solve.

    Parameters
    ----------
    H : ndarray, shape (n, n)
        Symmetric positive definite.
    n_blocks : int
        nb; n = 3 nb.
    input_rows : ndarray, shape (ni, 3)
        Rows g_r on every block's move u_b (may be empty).
    state_rows : ndarray, shape (nc, n), optional
        General rows on U (the bounded predicted states).
    settings : dict, optional
        Keys of :data:`DEFAULT_SETTINGS`; unknown keys raise TypeError.

    Attributes
    ----------
    Rinv : ndarray, shape (n, n)
    rows : ndarray, shape (m, n)
        The rows a_i (simple bounds first).
    unit_rows : ndarray, shape (m, n)
        c_i = s_i R^-T a_i.
    scale : ndarray, shape (m,)
        s_i.
    """

    name = "bankc"

    def __init__(self, H, n_blocks: int, input_rows=None, state_rows=None, settings=None):
        self.settings = dict(DEFAULT_SETTINGS)
        unknown = sorted(set(settings or {}) - set(DEFAULT_SETTINGS))
        if unknown:
            raise TypeError(f"unknown bankc QP settings {unknown}; known: {sorted(DEFAULT_SETTINGS)}")
        self.settings.update(settings or {})
        self.nb = nb = int(n_blocks)
        self.n = n = 3 * nb
        G = np.zeros((0, 3)) if input_rows is None else np.asarray(input_rows, float).reshape(-1, 3)
        self.G = G
        self.ni = G.shape[0]
        S = np.zeros((0, n)) if state_rows is None else np.asarray(state_rows, float).reshape(-1, n)
        rows = [np.eye(n)]
        if self.ni:
            rows.append(np.kron(np.eye(nb), G))
        rows.append(S)
        self.rows = np.ascontiguousarray(np.vstack(rows))
        self.m = self.rows.shape[0]
        self.n_state = S.shape[0]
        # buffers of a solve (the active set holds at most n linearly independent rows)
        self._act = np.zeros(n, dtype=np.intp)
        self._sides = np.zeros(n)
        self._C_A = np.zeros((n, n))
        self._G = np.zeros((n, n))
        self._outer = np.zeros((n, n))
        self._Q = np.zeros((n, n))
        self._Rq = np.zeros((n, n))
        self._Ri = np.zeros((n, n))  # R^-1 of that QR (two products instead of two solves)
        self._Ri_ok = False
        self._lam = np.zeros(n)
        self._z = np.zeros(n)
        self._w = np.zeros(self.m)
        self._v = np.zeros(self.m)
        self._v_lo = np.zeros(self.m)
        self._b_up = np.zeros(self.m)
        self._b_lo = np.zeros(self.m)
        self.set_hessian(H)

    def set_hessian(self, H) -> None:
        """R^-1, the unit rows and their scales for a new Hessian (and state rows)."""
        self.H = np.array(H, dtype=float)
        self.Rinv = _upper_inverse(self.H)
        C = self.rows @ self.Rinv  # rows of C are a_i' R^-1, i.e. (R^-T a_i)'
        norms = np.sqrt(np.einsum("ij,ij->i", C, C))
        self.scale = 1.0 / np.maximum(norms, 1e-300)
        self.unit_rows = C * self.scale[:, None]
        lim = int(self.settings["iter_limit"])
        self.iter_limit = lim if lim > 0 else 4 * self.m
        self.forget()

    def forget(self) -> None:
        """Drop the last active set (the next solve starts from z = 0)."""
        self.n_last = 0  # the last optimum's active set is _act[:n_last], _sides[:n_last]

    def set_state_rows(self, S) -> None:
        """Replace the state rows (same count) and refresh the derived data."""
        self.rows[self.m - self.n_state:] = S
        self.set_hessian(self.H)

    def row_values(self, U: np.ndarray) -> np.ndarray:
        """a_i' U for every row i, shape (m,)."""
        return self.rows @ U

    def solve(self, U_free: np.ndarray, lower: np.ndarray, upper: np.ndarray):
        """Minimize over the rows' bounds from the unconstrained optimum ``U_free``.

        Parameters
        ----------
        U_free : ndarray, shape (n,)
            -H^-1 f.
        lower, upper : ndarray, shape (m,)
            Bounds of a_i' U, in the row order of the class docstring.

        Returns
        -------
        U : ndarray, shape (n,)
            The solution (U_free when no row binds), valid when the flag is optimal.
        flag : int
            :data:`EXIT_OPTIMAL` or a failure code (:data:`ACTIVESET_STATUS`).
        iterations : int
            Adds + drops.
        """
        if not np.all(np.isfinite(U_free)):
            return U_free, EXIT_NUMERICAL, 0
        st = self.settings
        tol, zero = float(st["primal_tol"]), float(st["zero_tol"])
        scale, Cn, rows, n = self.scale, self.unit_rows, self.rows, self.n
        # LDP bounds of every row in z: b_up = s (hi - a' U_free), b_lo = s (lo - a' U_free)
        b_up, b_lo, base = self._b_up, self._b_lo, self._v
        np.dot(rows, U_free, out=base)
        np.subtract(upper, base, out=b_up)
        np.subtract(lower, base, out=b_lo)
        b_up *= scale
        b_lo *= scale
        # the unconstrained plan holds every row (the median step): the optimum, at once
        if np.maximum(-b_up, b_lo).max() <= tol:  # False for NaN
            self.forget()
            return U_free.copy(), EXIT_OPTIMAL, 0
        state, k, it = self._warm_start(b_up, b_lo, tol, zero)
        z, w, v, v_lo = self._z, self._w, self._v, self._v_lo
        if state == "optimal":
            return U_free + self.Rinv @ z, EXIT_OPTIMAL, it
        act, sides, C_A, G, lam = self._act, self._sides, self._C_A, self._G, self._lam
        if state == "cold":
            z.fill(0.0)
            w.fill(0.0)  # c_i' z of every row
            k = 0  # active rows act[:k] (signed unit normals C_A[:k]), in the order they joined
        pending = False
        while True:
            if not pending:
                np.subtract(w, b_up, out=v)
                np.subtract(b_lo, w, out=v_lo)
                up = v >= v_lo
                np.maximum(v, v_lo, out=v)
                p = int(np.argmax(v))
                viol = float(v[p])
                if not viol > tol:
                    if viol != viol:
                        return U_free, EXIT_NUMERICAL, it
                    break
                side = 1.0 if up[p] else -1.0
                c = side * Cn[p]
                lam_p = 0.0
            it += 1
            if it > self.iter_limit:
                return U_free, EXIT_ITERLIMIT, it - 1
            if k:  # r = (C_A C_A')^-1 C_A c, the step d = c - C_A' r (c off the active normals)
                CA = C_A[:k]
                r = G[:k, :k] @ (CA @ c)
                d = c - r @ CA
                e = G[:k, :k] @ (CA @ d)  # one refinement: d off the normals to rounding
                r += e
                d -= e @ CA
                pos = r > zero
                if pos.any():
                    ratios = np.where(pos, lam[:k] / np.where(pos, r, 1.0), math.inf)
                    j_block = int(np.argmin(ratios))
                    t2 = float(ratios[j_block])
                else:
                    t2, j_block = math.inf, -1
            else:
                r, d, t2, j_block = None, c, math.inf, -1
            delta = float(d @ d) if k < n else 0.0  # n active rows span every direction
            t1 = viol / delta if delta > zero else math.inf
            if t1 == math.inf and t2 == math.inf:
                return U_free, EXIT_INFEASIBLE, it
            t = t2 if t2 < t1 else t1
            z -= t * d
            if k:
                lam[:k] -= t * r
            lam_p += t
            if t2 < t1:  # partial step: the blocking constraint leaves, p is tried again
                last = k - 1
                act[j_block:last] = act[j_block + 1:k]
                sides[j_block:last] = sides[j_block + 1:k]
                lam[j_block:last] = lam[j_block + 1:k]
                C_A[j_block:last] = C_A[j_block + 1:k]
                k = last
                if k:
                    CA = C_A[:k]
                    try:
                        G[:k, :k] = np.linalg.inv(CA @ CA.T)
                    except np.linalg.LinAlgError:
                        return U_free, EXIT_NUMERICAL, it
                viol -= t * delta
                pending = True
            else:  # full step: p joins the active set (G bordered by the Schur complement)
                if k:
                    np.multiply.outer(r, r / delta, out=self._outer[:k, :k])
                    G[:k, :k] += self._outer[:k, :k]
                    np.divide(r, -delta, out=G[:k, k])
                    G[k, :k] = G[:k, k]
                G[k, k] = 1.0 / delta
                act[k], sides[k], lam[k] = p, side, lam_p
                C_A[k] = c
                k += 1
                pending = False
                np.dot(Cn, z, out=w)
        if k:  # the least-norm point of the active equalities, z = C_A' (C_A C_A')^-1 b_A
            a = act[:k]
            b_A = np.where(sides[:k] > 0, b_up[a], -b_lo[a])
            try:  # by a QR factorization C_A' = Q R (the Gram matrix would square its condition)
                Q, Rq = np.linalg.qr(C_A[:k].T)
                z = Q @ np.linalg.solve(Rq.T, b_A)
                Ri = _triangular_inverse(Rq, zero)
            except np.linalg.LinAlgError:
                return U_free, EXIT_NUMERICAL, it
            self._Ri_ok = Ri is not None
            if Ri is not None:
                self._Ri[:k, :k] = Ri
            self._Q[:, :k] = Q  # the next solve's check reads them
            self._Rq[:k, :k] = Rq
        U = U_free + self.Rinv @ z
        if not np.all(np.isfinite(U)):
            return U_free, EXIT_NUMERICAL, it
        self.n_last = k
        return U, EXIT_OPTIMAL, it

    def _warm_start(self, b_up, b_lo, tol: float, zero: float):
        """The last active set as the start (module docstring, "checked first").

        Returns (state, k, drops): state "optimal" (z in self._z is the optimum), "warm" (z,
        w, the active set's k rows, their multipliers and G are a dual-feasible start) or
        "cold" (start from z = 0); drops: active rows dropped for a negative multiplier.
        """
        k = self.n_last
        if not k:
            return "cold", 0, 0
        self.forget()
        # _act, _sides, C_A[:k] hold the rows and Q[:, :k] R[:k, :k] their QR, C_A' = Q R
        act, sides, C_A = self._act, self._sides, self._C_A
        Q, Rq, Ri = self._Q[:, :k], self._Rq[:k, :k], (self._Ri[:k, :k] if self._Ri_ok else None)
        drops = 0
        while True:
            if Ri is None:  # dependent rows (_triangular_inverse)
                return "cold", 0, drops
            a = act[:k]
            b_A = np.where(sides[:k] > 0, b_up[a], -b_lo[a])
            y = b_A @ Ri  # R' y = b_A
            lam = Ri @ y  # -lambda = (C_A C_A')^-1 b_A
            if not np.isfinite(lam).all():
                return "cold", 0, drops
            j = int(np.argmax(lam))
            if lam[j] <= zero:  # every lambda >= 0
                break
            last = k - 1  # the most negative multiplier's row leaves
            act[j:last] = act[j + 1:k]
            sides[j:last] = sides[j + 1:k]
            C_A[j:last] = C_A[j + 1:k]
            k = last
            drops += 1
            if not k:
                return "cold", 0, drops
            Q, Rq = np.linalg.qr(C_A[:k].T)
            try:
                Ri = _triangular_inverse(Rq, zero)
            except np.linalg.LinAlgError:
                return "cold", 0, drops
        z = self._z
        np.dot(Q, y, out=z)  # z = -C_A' lambda
        CA = C_A[:k]
        # the active rows hold with equality, to primal_tol relative to their bounds
        if not (np.abs(CA @ z - b_A) <= tol * (1.0 + np.abs(b_A))).all():
            return "cold", 0, drops
        w, v = self._w, self._v_lo
        np.dot(self.unit_rows, z, out=w)
        w[a] = np.where(sides[:k] > 0, b_up[a], b_lo[a])  # checked just above
        np.subtract(w, b_up, out=v)
        worst = float(v.max())
        np.subtract(b_lo, w, out=v)
        self._lam[:k] = -lam
        worst = max(worst, float(v.max()))
        if worst != worst:
            return "cold", 0, drops
        if worst <= tol:
            self._Q[:, :k], self._Rq[:k, :k], self._Ri[:k, :k] = Q, Rq, Ri
            self._Ri_ok = True
            self.n_last = k
            return "optimal", k, drops
        try:
            self._G[:k, :k] = np.linalg.inv(CA @ CA.T)
        except np.linalg.LinAlgError:
            return "cold", 0, drops
        return "warm", k, drops
