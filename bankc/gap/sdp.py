"""LMIs in cvxpy + Clarabel: the H-infinity norm by the bounded real lemma
(``solver="sdp"``) and the full-information synthesis of the directed gap.

Each problem is modelled once per size with cvxpy Parameters (DPP) and cached
(:data:`_SDP_CACHE`); a query only sets the parameter values and re-solves with Clarabel.
The norm is computed on a balanced (and exactly truncated) realization.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from bankc.errors import NumericalError
from bankc.gap.hamiltonian import peak_at_level
from bankc.gap.realization import balance, minreal

__all__ = ["hinf_sdp", "fi_problem", "solve_lmi"]

#: Hankel singular values at or below this (absolute) are truncated before the SDP; the
#: norm changes by at most 2 * order * this (the graph-symbol product is a contraction).
_HSV_ATOL = 1e-11

_SDP_CACHE: dict = {}


def _clarabel_options(tol: float) -> dict:
    # presolve and chordal decomposition off so that cvxpy may update the cached
    # Clarabel workspace in place between re-solves (same sparsity pattern)
    return dict(
        tol_gap_abs=tol,
        tol_gap_rel=tol,
        tol_feas=tol,
        tol_ktratio=max(tol * 1e-2, 1e-10),
        max_iter=200,
        max_threads=1,
        presolve_enable=False,
        chordal_decomposition_enable=False,
    )


def _brl_problem(n: int, m: int):
    """Bounded real lemma in t = gamma^2 (eq. of the KYP lemma), DPP form:

        minimize t  s.t.  [[A'X + XA + C'C, XB + C'D], [B'X + D'C, D'D - t I]] <= 0,

    with C'C, C'D, D'D passed as parameters so the problem stays parameter-affine. For a
    stable A the (1, 1) block forces X >= 0, so no separate cone is needed. Size n + m.
    """
    key = ("brl", n, m)
    if key not in _SDP_CACHE:
        import cvxpy as cp

        A = cp.Parameter((n, n), name="A")
        B = cp.Parameter((n, m), name="B")
        CtC = cp.Parameter((n, n), name="CtC")
        CtD = cp.Parameter((n, m), name="CtD")
        DtD = cp.Parameter((m, m), name="DtD")
        X = cp.Variable((n, n), symmetric=True, name="X")
        t = cp.Variable(name="t")
        M12 = X @ B + CtD
        M = cp.bmat([[A.T @ X + X @ A + CtC, M12], [M12.T, DtD - t * np.eye(m)]])
        prob = cp.Problem(cp.Minimize(t), [(M + M.T) / 2 << 0])
        _SDP_CACHE[key] = (prob, (A, B, CtC, CtD, DtD), t)
    return _SDP_CACHE[key]


def fi_problem(N: int, m: int, q: int):
    """Full-information H_inf synthesis for z = G1 w - G2 u, u = K x + L w (Y = P^-1, W = K Y)."""
    key = ("fi", N, m, q)
    if key not in _SDP_CACHE:
        import cvxpy as cp

        A = cp.Parameter((N, N), name="A")
        Bw = cp.Parameter((N, m), name="Bw")
        Bu = cp.Parameter((N, m), name="Bu")
        Cz = cp.Parameter((q, N), name="Cz")
        Dzw = cp.Parameter((q, m), name="Dzw")
        Dzu = cp.Parameter((q, m), name="Dzu")
        Y = cp.Variable((N, N), symmetric=True, name="Y")
        W = cp.Variable((m, N), name="W")
        L = cp.Variable((m, m), name="L")
        g = cp.Variable(name="gamma")
        BuW = Bu @ W
        M12 = Bw + Bu @ L
        M13 = Y @ Cz.T + W.T @ Dzu.T
        M23 = (Dzw + Dzu @ L).T
        M = cp.bmat(
            [
                [A @ Y + Y @ A.T + BuW + BuW.T, M12, M13],
                [M12.T, -g * np.eye(m), M23],
                [M13.T, M23.T, -g * np.eye(q)],
            ]
        )
        prob = cp.Problem(cp.Minimize(g), [(M + M.T) / 2 << 0, Y >> 0])
        _SDP_CACHE[key] = (prob, (A, Bw, Bu, Cz, Dzw, Dzu), g)
    return _SDP_CACHE[key]


#: Clarabel's accuracy on each attempt, relative to the requested ``tol``: an interior-point
#: method may stall ("insufficient progress") just short of a tight tolerance on a
#: nearly degenerate LMI; a looser retry then converges, and the status names the tolerance
#: that was met. Callers bracket the value by exact numbers where they can
#: (:func:`bankc.gap.gapmetric.directed_gap`).
_RETRY_FACTORS = (1.0, 1e2, 1e4)


def solve_lmi(prob, gamma, values, params, tol: float, what: str):
    """Set ``params`` to ``values``, solve ``prob`` with Clarabel to accuracy ``tol``; return
    (optimal value of the variable ``gamma``, cvxpy status). ``what`` names the LMI in errors.

    When Clarabel fails or stops short at ``tol``, the solve is retried at 100 and 10,000
    times ``tol`` (at most 1e-4); the status then reads e.g. ``"optimal (tol 1e-06)"``.
    Raises :class:`NumericalError` naming every attempt when none converges.
    """
    import cvxpy as cp

    for par, val in zip(params, values):
        par.value = val
    tried = []
    ladder = [tol] + [t for t in (min(tol * f, 1e-4) for f in _RETRY_FACTORS[1:]) if t > tol]
    for t in ladder:
        with warnings.catch_warnings():
            # cvxpy warns "Solution may be inaccurate" on OPTIMAL_INACCURATE; we report the
            # status in NugapInfo instead
            warnings.filterwarnings(
                "ignore", message="Solution may be inaccurate", category=UserWarning
            )
            try:
                prob.solve(solver=cp.CLARABEL, warm_start=False, **_clarabel_options(t))
            except cp.error.SolverError as exc:
                tried.append(f"tol {t:g}: Clarabel failed ({exc})")
                continue
        if prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and gamma.value is not None:
            status = str(prob.status)
            return float(gamma.value), status if t == tol else f"{status} (tol {t:g})"
        tried.append(f"tol {t:g}: status {prob.status!r}")
    raise NumericalError(f"{what}: no Clarabel solve converged ({'; '.join(tried)})")


def hinf_sdp(A, B, C, D, tol: float):
    """||.||_inf by the bounded real lemma SDP on a balanced, truncated, normalized realization.

    Returns (value, peak frequency in rad/s, cvxpy status).
    """
    # exact cancellations (P1 = P2 makes G~2 G1 = 0) leave Gramians that are singular to
    # working precision, whose square roots are noise of size sqrt(eps): remove them first
    A, B, C = minreal(A, B, C)
    A, B, C, D, hsv = balance(A, B, C, D, atol=_HSV_ATOL, return_hsv=True)
    n = A.shape[0]
    dmax = np.linalg.norm(D, 2) if D.size else 0.0
    if n == 0:
        return dmax, math.inf, "static"
    # max(||D||, hsv_1) =: s <= ||F||_inf <= ||D|| + 2 sum(hsv) <= (2n + 1) s: scaling by s
    # puts the optimum t = (gamma / s)^2 in [1, (2n + 1)^2], where Clarabel's relative gap
    # tolerance governs, whatever the size of F
    s = max(dmax, float(hsv[0]))
    r = math.sqrt(s)
    Bs, Cs, Ds = B / r, C / r, D / s  # still balanced
    if Cs.shape[0] < Bs.shape[1]:  # the dual has the same norm and a smaller LMI
        A_, B_, C_, D_ = A.T, Cs.T, Bs.T, Ds.T
    else:
        A_, B_, C_, D_ = A, Bs, Cs, Ds
    prob, params, t = _brl_problem(n, B_.shape[1])
    values = (A_, B_, C_.T @ C_, C_.T @ D_, D_.T @ D_)
    t_opt, status = solve_lmi(prob, t, values, params, tol, "bounded real lemma SDP")
    value = max(s * math.sqrt(max(t_opt, 1.0)), dmax)
    return value, peak_at_level(A, B, C, D, value * (1.0 - 1e-6)), status
