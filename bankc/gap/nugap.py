"""The Vinnicombe nu-gap of two plants (definition in :mod:`bankc.gap`).

The winding condition on det(G2^~ G1) is counted algebraically (:func:`_winding`), then
|| G~2 G1 ||_inf comes from :mod:`bankc.gap.hamiltonian` or :mod:`bankc.gap.sdp`.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from bankc.gap.hamiltonian import hinf_hamiltonian
from bankc.gap.realization import adjoint, series
from bankc.gap.sdp import hinf_sdp
from bankc.gap.symbols import GraphSymbol, pair_symbols

__all__ = ["NugapInfo", "nugap", "nugap_info", "check_options", "SOLVERS"]

SOLVERS = ("sdp", "hamiltonian")

#: A zero of det(G2^~ G1) this close (relative) to the imaginary axis may be a
#: cancellation with a pole.
_BOUNDARY_RTOL = 1e-8
#: A zero within this relative distance of a pole of G2^~ G1 is a cancellation.
_CANCEL_RTOL = 1e-5


@dataclass(frozen=True)
class NugapInfo:
    """The nu-gap of a pair with how it was obtained.

    Attributes
    ----------
    value : float
        The nu-gap, in [0, 1].
    peak_frequency : float
        Frequency where the chordal distance peaks: rad/s (continuous, ``inf`` for a peak
        at infinity) or rad/sample in [0, pi] (discrete). ``nan`` when the value is 1 by
        the winding condition.
    winding_ok : bool
        True when det(G2^~ G1) has no zero on the boundary and winding number 0.
    reason : str
        Empty when ``winding_ok``; otherwise why the condition failed.
    solver : str
        ``"sdp"`` or ``"hamiltonian"``.
    status : str
        ``"optimal"`` / ``"optimal_inaccurate"`` (cvxpy status of the SDP; followed by
        ``" (tol T)"`` when Clarabel only converged at a looser tolerance T on a retry),
        ``"converged"`` (Hamiltonian), ``"static"`` (no states: closed form) or
        ``"winding"`` (value fixed at 1 by the winding condition).
    """

    value: float
    peak_frequency: float
    winding_ok: bool
    reason: str
    solver: str
    status: str


def check_options(solver, tol):
    """Refuse an unknown ``solver`` or a relative accuracy ``tol`` outside (0, 1e-2) (ValueError)."""
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
    if not isinstance(tol, numbers.Real) or not (0.0 < float(tol) < 1e-2):
        raise ValueError(f"tol must be a relative accuracy in (0, 1e-2), got {tol!r}")


def _winding(g1: GraphSymbol, g2: GraphSymbol):
    """Vinnicombe's condition on det(G2^~ G1), counted algebraically: (ok, reason).

    Zeros exactly on the boundary are left to the caller: they make || G~2 G1 ||_inf = 1
    (sigma_min(G2^* G1)^2 = 1 - sigma_max(G~2 G1)^2 on the boundary), which
    :func:`nugap_info` tests on the computed norm. Here a zero is classed by the sign of
    its real part, except one within a relative 1e-8 of the axis that sits on a pole of
    G2^~ G1, which is a cancellation and takes the side of that pole.
    """
    A, B, C, D = series(g1.right_s, adjoint(g2.right_s))  # Theta = G2^~ G1, m x m
    n2 = g2.right_s[0].shape[0]
    sv = np.linalg.svd(D, compute_uv=False)
    if sv.min() <= _BOUNDARY_RTOL * max(sv.max(), 1.0):
        where = "z = -1 (theta = pi)" if g1.is_discrete else "omega = infinity"
        return False, (
            f"det(G2^~ G1) vanishes at {where}: I + D2'D1 (boundary value of the factors) "
            f"is singular, sigma_min = {sv.min():.3g}"
        )
    if A.shape[0] == 0:
        return True, ""
    zeros = np.linalg.eigvals(A - B @ np.linalg.solve(D, C))
    poles = np.concatenate([np.linalg.eigvals(g1.right_s[0]), -np.linalg.eigvals(g2.right_s[0])])
    unstable_zeros = 0
    for z in zeros:
        side = z.real
        if abs(z.real) <= _BOUNDARY_RTOL * abs(z):
            d = np.abs(poles - z)
            j = int(np.argmin(d))
            if d[j] <= _CANCEL_RTOL * abs(poles[j]):
                side = poles[j].real
        unstable_zeros += side > 0
    wno = int(unstable_zeros) - n2
    if wno != 0:
        return False, (
            f"winding number of det(G2^~ G1) is {wno}, expected 0 ({int(unstable_zeros)} "
            f"unstable zeros against {n2} unstable poles)"
        )
    return True, ""


def nugap_info(P1, P2, *, solver: str = "sdp", tol: float = 1e-8, dt=None) -> NugapInfo:
    """The Vinnicombe nu-gap of two plants, with the details of its computation.

    Parameters
    ----------
    P1, P2 : control.StateSpace, control.TransferFunction, tuple (A, B, C, D), array or GraphSymbol
        Plants of the same shape (p outputs, m inputs), both continuous or both discrete
        with the same sample time. Static gains, improper-free non-strictly-proper
        systems, unstable systems and poles on the stability boundary are allowed.
    solver : {"sdp", "hamiltonian"}
        How ||G~2 G1||_inf is computed: bounded-real-lemma LMI (cvxpy + Clarabel) or the
        Hamiltonian iteration.
    tol : float
        Relative accuracy of the H_inf norm.
    dt : None or float, optional
        Sample time in s for tuple / array inputs (None or 0: continuous).

    Returns
    -------
    NugapInfo

    Raises
    ------
    ShapeError, SampleTimeError, NonFiniteError, BankcTypeError
        Invalid or incompatible inputs (the message says what was expected).
    NumericalError
        A Riccati equation or the SDP failed.
    """
    check_options(solver, tol)
    g1, g2 = pair_symbols(P1, P2, dt)
    ok, reason = _winding(g1, g2)
    if not ok:
        return NugapInfo(1.0, math.nan, False, reason, solver, "winding")
    F = series(g1.right_s, g2.left_s)  # G~2 G1, p x m
    if solver == "hamiltonian":
        value, peak = hinf_hamiltonian(*F, tol)
        status = "converged" if F[0].shape[0] else "static"
    else:
        value, peak, status = hinf_sdp(*F, tol)
    if g1.is_discrete:
        peak = 2.0 * math.atan(peak) if math.isfinite(peak) else math.pi
    if value >= 1.0 - 2.0 * tol:
        # sigma_min(G2^* G1)^2 = 1 - value^2 on the boundary: singular to the accuracy asked
        unit = "rad/sample" if g1.is_discrete else "rad/s"
        return NugapInfo(
            1.0,
            math.nan,
            False,
            f"det(G2^~ G1) vanishes on the stability boundary near {peak:.6g} {unit} to the "
            f"accuracy asked (|| G~2 G1 ||_inf >= 1 - 2 tol, tol = {tol:g})",
            solver,
            status,
        )
    return NugapInfo(float(min(max(value, 0.0), 1.0)), float(peak), True, "", solver, status)


def nugap(P1, P2, *, solver: str = "sdp", tol: float = 1e-8, dt=None) -> float:
    """The Vinnicombe nu-gap delta_nu(P1, P2) in [0, 1].

    See :func:`nugap_info` for the parameters; this returns only ``value``.
    """
    return nugap_info(P1, P2, solver=solver, tol=tol, dt=dt).value
