"""Stage 6: condense the MPC of eq. 8-9 for every representative, and check its health.

The condensation itself (Phi, Gamma, H, F, K0 and the closed-loop health) is
:mod:`bankc.mpc`, shared with the runtime. Constraints (eq. 9), on every stage
i = 0..N-1:

* the torque box u_min <= u_i <= u_max;
* the rotor limits input_min <= input_rows u_i <= input_max (the 4 rows of the rotor
  polytope of eq. 3, :meth:`bankc.compile.config.VehicleConfig.torque_polytope`, bounds at
  hover thrust; the runtime moves them with the commanded thrust), so the runtime QP has
  the block-diagonal rows kron(I_N, input_rows);
* optionally ``state_min <= X[state_rows] + x_ref[state_rows % 6] <= state_max`` on
  predicted absolute roll/pitch.
"""

from __future__ import annotations

from dataclasses import make_dataclass

import numpy as np

from bankc.errors import BankcValueError, NumericalError
from bankc.format import LAYOUT, NU, NX, field_specs
from bankc.mpc import closed_loop_health, condense_lti, first_move_gain, time_constant

__all__ = ["Controllers", "condense", "terminal_weight", "slowdown_mask"]


_CONTROLLERS_DOC = """The condensed MPC of every representative (shapes: Mr controllers, horizon N).

    Its fields are the ``/controllers`` items of :data:`bankc.format.LAYOUT` the compiler
    computes (``input_limits`` is the writer's, from the vehicle's rule).

    Attributes
    ----------
    A, B : (Mr, 6, 6), (Mr, 6, 3)
    Q, R, P : (Mr, 6, 6), (Mr, 3, 3), (Mr, 6, 6)
    Phi : (Mr, 6N, 6)
    Gamma : (Mr, 6N, 3NB), the forced response of the free moves
    H : (Mr, 3NB, 3NB), symmetric positive definite
    F : (Mr, 3NB, 6)
    K0 : (Mr, 3, 6)
    move_blocks : (NB,) int, or None (every move free)
    u_min, u_max : (3,) N*m
    input_rows : (ni, 3), unit rows
    input_min, input_max : (ni,) N*m
    state_rows : (nc,) int, indices into X
    state_min, state_max : (nc,) rad
    horizon : int
    health_spectral_radius, health_time_constant : (Mr, M); NaN where j is not served by c
    health_own_time_constant : (Mr,) s
    """


def _n_controllers(self) -> int:
    """Mr."""
    return self.A.shape[0]


#: The fields are the ``/controllers`` items of the layout (one list, in bankc.format).
Controllers = make_dataclass(
    "Controllers",
    field_specs(it for it in LAYOUT if it.path.startswith("/controllers") and it.field != "input_limits"),
    frozen=True,
    namespace={"__doc__": _CONTROLLERS_DOC, "__module__": __name__, "__len__": _n_controllers})


def terminal_weight(A, B, Q, R, P) -> np.ndarray:
    """P itself, or the DARE solution for ``P == "dare"`` (infinite-horizon cost)."""
    if isinstance(P, str):
        from scipy.linalg import solve_discrete_are

        try:
            S = solve_discrete_are(A, B, Q, R)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise NumericalError(f"condense: DARE for the terminal weight failed: {exc}") from None
        return 0.5 * (S + S.T)
    return np.asarray(P, dtype=float)


def _qp(A, B, Q, R, P, N, blocks=None):
    """Phi, Gamma, H, F (:func:`bankc.mpc.condense_lti`) and K0 of one controller."""
    Phi, Gamma, H, F = condense_lti(A, B, Q, R, P, N, blocks)
    try:
        np.linalg.cholesky(H)
    except np.linalg.LinAlgError:
        raise NumericalError("condense: the QP Hessian is not positive definite") from None
    return Phi, Gamma, H, F, first_move_gain(H, F)


def slowdown_mask(models_A: np.ndarray, models_B: np.ndarray, n_scenarios: int, factor: float, *,
                  horizon: int, Q: np.ndarray, R: np.ndarray, P, sample_time: float,
                  move_blocks=None) -> np.ndarray:
    """Which model's controller may serve which grid point, by closed-loop quality.

    For every model j, K0_j is the first-move gain of its own MPC. Model j may serve grid
    point i when, on each of the point's scenario models (A_k, B_k), the closed loop
    A_k + B_k K0_j is stable with a slowest time constant at most ``factor`` times that
    of the point's own controller, A_k + B_k K0_k (:func:`closed_loop_health`).

    Parameters
    ----------
    models_A, models_B : ndarray, shapes (K, 6, 6), (K, 6, 3)
        K = M * S.
    n_scenarios : int
        S.
    factor : float
        >= 1.
    horizon, Q, R, P, sample_time, move_blocks
        As in :func:`condense`.

    Returns
    -------
    ndarray of bool, shape (M, K)
    """
    K = models_A.shape[0]
    S = int(n_scenarios)
    K0 = np.array([_qp(A, B, Q, R, terminal_weight(A, B, Q, R, P), horizon, move_blocks)[4]
                   for A, B in zip(models_A, models_B)])
    # closed loops of every model k under every gain j, eigenvalues batched over blocks of k
    rho = np.empty((K, K))
    for a in range(0, K, 64):
        cl = models_A[a:a + 64, None] + np.einsum("kab,jbc->kjac", models_B[a:a + 64], K0)
        rho[a:a + 64] = np.abs(np.linalg.eigvals(cl)).max(axis=-1)
    tau = np.vectorize(time_constant, otypes=[float])(rho, sample_time)
    own = np.diag(tau)
    ok = (rho < 1.0) & (tau <= factor * own[:, None] * (1 + 1e-12))
    return ok.reshape(K // S, S, K).all(axis=1)


def _input_rows(rows, lo, hi) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Checked copies of the input rows: (ni, 3) unit rows, (ni,) bounds with lo <= 0 <= hi."""
    if rows is None:
        if lo is not None or hi is not None:
            raise BankcValueError("condense: input_min/input_max given without input_rows")
        return np.zeros((0, NU)), np.zeros(0), np.zeros(0)
    G = np.array(rows, dtype=float).reshape(-1, NU) if np.size(rows) else np.zeros((0, NU))
    ni = G.shape[0]
    if lo is None or hi is None:
        raise BankcValueError("condense: input_rows need input_min and input_max")
    g_lo, g_hi = np.array(lo, dtype=float).ravel(), np.array(hi, dtype=float).ravel()
    if g_lo.shape != (ni,) or g_hi.shape != (ni,):
        raise BankcValueError(f"condense: wrong input bound length; expected {ni} instead of "
                              f"{g_lo.size} and {g_hi.size}")
    if not (np.all(np.isfinite(G)) and np.all(np.isfinite(g_lo)) and np.all(np.isfinite(g_hi))):
        raise BankcValueError("condense: input rows and bounds must be finite")
    if ni and np.abs(np.linalg.norm(G, axis=1) - 1.0).max() > 1e-12:
        raise BankcValueError("condense: input rows must have unit norm")
    if np.any(g_lo > 0.0) or np.any(g_hi < 0.0):
        raise BankcValueError("condense: the input rows must hold u = 0 (input_min <= 0 <= input_max)")
    return G, g_lo, g_hi


def condense(models_A: np.ndarray, models_B: np.ndarray, representatives: np.ndarray,
             assignment: np.ndarray, *, horizon: int, Q: np.ndarray, R: np.ndarray, P,
             u_max: np.ndarray, sample_time: float, roll_bounds: tuple | None = None,
             pitch_bounds: tuple | None = None, input_rows: np.ndarray | None = None,
             input_min: np.ndarray | None = None, input_max: np.ndarray | None = None,
             n_scenarios: int = 1, move_blocks=None) -> Controllers:
    """Condensed QP matrices and health figures of every representative.

    Parameters
    ----------
    models_A, models_B : ndarray, shapes (K, 6, 6), (K, 6, 3)
        All models, K = M * S (model k = point * S + scenario).
    representatives : ndarray of int, shape (Mr,)
        Model index of each controller's model.
    assignment : ndarray of int, shape (M,)
        Controller serving each grid point; its health figure there is the worst over the
        point's S scenario models.
    horizon : int
        N.
    Q, R, P : ndarray, shapes (6, 6), (3, 3), (6, 6); P may be "dare"
    u_max : ndarray, shape (3,)
        Symmetric torque bound in N*m (with input rows: their per-axis extent, an outer box).
    sample_time : float
        s.
    roll_bounds, pitch_bounds : (lo, hi) in rad, optional
        Bounds on predicted absolute roll / pitch.
    input_rows : ndarray, shape (ni, 3), optional
        Rows G of ``input_min <= G u_i <= input_max`` on every u_i, unit norm (the rotor
        polytope of :meth:`bankc.compile.config.VehicleConfig.torque_polytope`). None: none.
    input_min, input_max : ndarray, shape (ni,), optional
        N*m; required with ``input_rows``. u = 0 must satisfy them (the runtime's fallbacks
        scale a torque toward 0 to enter the polytope).
    n_scenarios : int
        S.
    move_blocks : sequence of int, optional
        Lengths of the blocks of constant moves, adding up to N (:mod:`bankc.mpc`); None:
        every move free.

    Returns
    -------
    Controllers

    Raises
    ------
    BankcValueError
        Input rows of the wrong shape, not unit norm, or bounds that exclude u = 0.
    NumericalError
        A Hessian that is not positive definite, or a DARE that fails.
    """
    G, g_lo, g_hi = _input_rows(input_rows, input_min, input_max)
    reps = np.asarray(representatives)
    mats = _controller_matrices(models_A, models_B, reps, horizon, Q, R, P, move_blocks)
    rho, tau, own = _health(models_A, models_B, reps, assignment, mats["K0"], sample_time,
                            int(n_scenarios))
    rows, lo, hi = _state_bounds(horizon, roll_bounds, pitch_bounds)
    u_max = np.asarray(u_max, dtype=float)
    return Controllers(**mats, u_min=-u_max, u_max=u_max.copy(), input_rows=G, input_min=g_lo,
                       input_max=g_hi, state_rows=rows, state_min=lo, state_max=hi,
                       horizon=int(horizon), health_spectral_radius=rho, health_time_constant=tau,
                       health_own_time_constant=own,
                       move_blocks=None if move_blocks is None else np.array(move_blocks, dtype=np.int64))


def _controller_matrices(models_A, models_B, reps, N: int, Q, R, P, blocks=None) -> dict:
    """A, B, Q, R, P (the DARE's for "dare"), Phi, Gamma, H, F, K0 of every controller,
    stacked: ``{name: ndarray (Mr, ...)}``."""
    out = {k: [] for k in ("A", "B", "Q", "R", "P", "Phi", "Gamma", "H", "F", "K0")}
    for j in reps:
        A, B = models_A[j], models_B[j]
        Pc = terminal_weight(A, B, Q, R, P)
        Phi, Gamma, H, F, K0 = _qp(A, B, Q, R, Pc, N, blocks)
        for k, v in zip(out, (A, B, Q, R, Pc, Phi, Gamma, H, F, K0)):
            out[k].append(v)
    return {k: np.array(v) for k, v in out.items()}


def _health(models_A, models_B, reps, assignment, K0, sample_time: float, S: int):
    """Closed-loop health (:func:`bankc.mpc.closed_loop_health`) of each controller c: on its
    own model, and on each grid point i it serves, the worst over the point's S scenario
    models. Returns rho, tau of shape (Mr, M) (NaN where c does not serve i), own (Mr,) s."""
    Mr, M = reps.size, assignment.shape[0]
    rho = np.full((Mr, M), np.nan)
    tau = np.full((Mr, M), np.nan)
    own = np.empty(Mr)
    for c, j in enumerate(reps):
        own[c] = closed_loop_health(models_A[j], models_B[j], K0[c], sample_time)[1]
        for i in np.flatnonzero(assignment == c):
            worst = [closed_loop_health(models_A[k], models_B[k], K0[c], sample_time)
                     for k in range(i * S, (i + 1) * S)]
            rho[c, i], tau[c, i] = max(w[0] for w in worst), max(w[1] for w in worst)
    return rho, tau, own


def _state_bounds(N: int, roll_bounds, pitch_bounds):
    """Rows of X (6N) bounded on every predicted stage i = 0..N-1 and their bounds (rad):
    roll rows first, then pitch, each in stage order."""
    rows, lo, hi = [], [], []
    for axis, bounds in ((0, roll_bounds), (1, pitch_bounds)):
        if bounds is not None:
            for i in range(N):
                rows.append(i * NX + axis)
                lo.append(bounds[0])
                hi.append(bounds[1])
    return np.array(rows, dtype=np.int64), np.array(lo, dtype=float), np.array(hi, dtype=float)
