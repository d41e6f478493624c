"""The condensed MPC of eq. 8-9, written once: prediction, QP matrices, first move, health.

numpy only, for the compiler (every controller of a bank), the flight runtime (the
blended QP of a soft switch, and the reader's check that a bank's matrices are the
condensation of its models and weights) and the review tool.

Error state e = x - x_ref (angles wrapped); every zero-rate attitude is an equilibrium
with zero torque, so e obeys the model. With stage models (A_i, B_i), i = 0..N-1 (the
same model on every stage for one controller), X = [e_1; ...; e_N] (6N) and
U = [u_0; ...; u_{N-1}] (3N)::

    e_{i+1} = A_i e_i + B_i u_i,    X = Phi e_0 + Gamma U

and eq. 8 becomes, up to the constant e_0' Q e_0 and a factor 2,

    min_U  1/2 U' H U + (F e_0)' U,   H = Gamma' Qbar Gamma + Rbar,   F = Gamma' Qbar Phi

with Qbar = blkdiag(Q_1, ..., Q_{N-1}, P) (the last block is the terminal weight) and
Rbar = blkdiag(R_0, ..., R_{N-1}). The unconstrained first move is u_0 = K0 e_0 with
K0 = -(H^-1 F)[:3]; the closed loop of that law on a model (A, B) is A + B K0.

**Move blocking** (MATLAB MPC's blocked control horizon): the N moves are held constant
over nb blocks of lengths l_0 + ... + l_{nb-1} = N, U = T V with V = [v_0; ...; v_{nb-1}]
(3 nb) and T = :func:`blocking_matrix` (3N, 3nb) repeating v_b over its block. The
prediction keeps all N stages (Gamma T), the QP has 3 nb variables, and every constraint on
u_i is one constraint on the v_b that holds it::

    H = T' (Gamma' Qbar Gamma + Rbar) T,   F = T' Gamma' Qbar Phi.

The first block starts at stage 0, so u_0 = v_0 and K0 = -(H^-1 F)[:3] as above. No
blocking (every l_b = 1) is T = I.
"""

from __future__ import annotations

import math

import numpy as np

from bankc.format import NU, NX

__all__ = ["Condenser", "blocking_matrix", "stage_blocks", "check_blocks", "condense_lti",
           "first_move_gain", "full_gain", "closed_loop_health", "time_constant"]


def _diagonal_blocks(M: np.ndarray, b: int) -> np.ndarray:
    """View of the N diagonal (b, b) blocks of a C-contiguous (N b, N b) matrix: (N, b, b)."""
    rs, cs = M.strides
    n = M.shape[0] // b
    return np.lib.stride_tricks.as_strided(M, shape=(n, b, b), strides=(b * (rs + cs), rs, cs))


def check_blocks(blocks, horizon: int) -> tuple[int, ...]:
    """The move blocks as a tuple of ints >= 1 summing to ``horizon`` (None: every move free).

    Raises
    ------
    ValueError
        Blocks that are not positive integers or do not add up to the horizon.
    """
    N = int(horizon)
    if blocks is None:
        return (1,) * N
    out = tuple(int(b) for b in blocks)
    if not out or any(b < 1 or b != v for b, v in zip(out, blocks)) or sum(out) != N:
        raise ValueError(f"move blocks must be integers >= 1 adding up to the horizon {N}, "
                         f"got {list(blocks)}")
    return out


def stage_blocks(blocks) -> np.ndarray:
    """Block index of every stage i = 0..N-1, shape (N,) int."""
    return np.repeat(np.arange(len(blocks)), blocks)


def blocking_matrix(blocks) -> np.ndarray:
    """T of U = T V: stage i's move is block ``stage_blocks(blocks)[i]``'s, shape (3N, 3nb)."""
    S = np.zeros((sum(blocks), len(blocks)))
    S[np.arange(S.shape[0]), stage_blocks(blocks)] = 1.0
    return np.kron(S, np.eye(NU))


class Condenser:
    """Condensed QP of a time-varying horizon, into preallocated buffers.

    With stage models (A_i, B_i), i = 0..N-1, stage weights Q_i on e_i (i = 1..N-1),
    terminal P on e_N and R_i on u_i::

        e_{i+1} = A_i e_i + B_i u_i,   X = [e_1..e_N] = Phi e_0 + Gamma U
        H = Gamma' Qbar Gamma + Rbar,  F = Gamma' Qbar Phi

    Parameters
    ----------
    horizon : int
        N.

    Attributes
    ----------
    blocks : tuple of int, optional
        Move blocks (:func:`check_blocks`); None: every move free.

    Attributes
    ----------
    Phi : ndarray, shape (6N, 6)
    Gamma : ndarray, shape (6N, 3N)
        Of the N moves (unblocked); :meth:`blocked_gamma` is Gamma T.
    H : ndarray, shape (3nb, 3nb)
    F : ndarray, shape (3nb, 6)
    """

    def __init__(self, horizon: int, blocks=None):
        N = self.N = int(horizon)
        self.blocks = check_blocks(blocks, N)
        self.T = None if len(self.blocks) == N else blocking_matrix(self.blocks)
        nv = NU * len(self.blocks)
        self.Phi = np.zeros((NX * N, NX))
        self.Gamma = np.zeros((NX * N, NU * N))
        # block views, made once (contiguous rows: products write into them directly)
        self._Phi_rows = [self.Phi[NX * i:NX * (i + 1)] for i in range(N)]
        self._Gamma_rows = [self.Gamma[NX * i:NX * (i + 1)] for i in range(N)]
        self._B_blocks = [self.Gamma[NX * i:NX * (i + 1), NU * i:NU * (i + 1)] for i in range(N)]
        self.Qbar = np.zeros((NX * N, NX * N))
        self.QG = np.zeros((NX * N, NU * N))
        self.H = np.zeros((nv, nv))
        self.F = np.zeros((nv, NX))
        self.Rbar = np.zeros((NU * N, NU * N))
        # the diagonal blocks as (N, n, n) views: written in place, nothing allocated per call
        self._Qbar_diag = _diagonal_blocks(self.Qbar, NX)
        self._Rbar_diag = _diagonal_blocks(self.Rbar, NU)

    def models(self, A_seq: np.ndarray, B_seq: np.ndarray) -> None:
        """Fill Phi, Gamma from stage models.

        Parameters
        ----------
        A_seq : ndarray, shape (N, 6, 6)
        B_seq : ndarray, shape (N, 6, 3)
        """
        P, G, Bb = self._Phi_rows, self._Gamma_rows, self._B_blocks
        np.copyto(P[0], A_seq[0])
        np.copyto(Bb[0], B_seq[0])
        for i in range(1, self.N):
            A = A_seq[i]
            A.dot(P[i - 1], out=P[i])  # e_{i+1} = A_i e_i + B_i u_i
            A.dot(G[i - 1], out=G[i])
            np.copyto(Bb[i], B_seq[i])

    def weights(self, Q_seq: np.ndarray, R_seq: np.ndarray,
                Phi: np.ndarray | None = None, Gamma: np.ndarray | None = None) -> None:
        """Fill H, F from stage weights (and Phi, Gamma: the buffers unless given).

        Parameters
        ----------
        Q_seq : ndarray, shape (N, 6, 6)
            Weights of e_1..e_N; the last one is the terminal weight P.
        R_seq : ndarray, shape (N, 3, 3)
            Weights of u_0..u_{N-1}.
        Phi, Gamma : ndarray, optional
            Shapes (6N, 6), (6N, 3N).
        """
        Phi = self.Phi if Phi is None else Phi
        Gamma = self.Gamma if Gamma is None else Gamma
        np.copyto(self._Qbar_diag, Q_seq)
        np.copyto(self._Rbar_diag, R_seq)
        np.dot(self.Qbar, Gamma, out=self.QG)
        if self.T is None:
            np.dot(Gamma.T, self.QG, out=self.H)
            np.add(self.H, self.Rbar, out=self.H)
            np.dot(self.QG.T, Phi, out=self.F)
        else:  # H = T' (Gamma' Qbar Gamma + Rbar) T, F = T' Gamma' Qbar Phi
            T = self.T
            self.H[...] = T.T @ (Gamma.T @ self.QG + self.Rbar) @ T
            self.F[...] = T.T @ (self.QG.T @ Phi)

    def blocked_gamma(self, Gamma: np.ndarray | None = None) -> np.ndarray:
        """Gamma T, shape (6N, 3nb): the forced response of the blocked moves."""
        Gamma = self.Gamma if Gamma is None else Gamma
        return Gamma if self.T is None else Gamma @ self.T


def condense_lti(A, B, Q, R, P, horizon: int, blocks=None):
    """Condensed matrices of one time-invariant controller (fresh arrays; H symmetrized).

    Parameters
    ----------
    A, B : ndarray, shapes (6, 6), (6, 3)
    Q, R, P : ndarray, shapes (6, 6), (3, 3), (6, 6)
    horizon : int
    blocks : sequence of int, optional
        Move blocks (:func:`check_blocks`); None: every move free (nb = N).

    Returns
    -------
    Phi, Gamma, H, F : ndarray
        Shapes (6N, 6), (6N, 3nb) (the blocked Gamma T), (3nb, 3nb), (3nb, 6).
    """
    N = int(horizon)
    c = Condenser(N, blocks)
    c.models(np.broadcast_to(A, (N, NX, NX)), np.broadcast_to(B, (N, NX, NU)))
    Qs = np.empty((N, NX, NX))
    Qs[:] = Q
    Qs[-1] = P
    c.weights(Qs, np.broadcast_to(R, (N, NU, NU)))
    return c.Phi.copy(), c.blocked_gamma().copy(), 0.5 * (c.H + c.H.T), c.F.copy()


def first_move_gain(H: np.ndarray, F: np.ndarray) -> np.ndarray:
    """K0 = -(H^-1 F)[:3] of the unconstrained first move u_0 = K0 e_0, shape (3, 6).

    Raises
    ------
    numpy.linalg.LinAlgError
        H is singular.
    """
    return -np.linalg.solve(H, F)[:NU]


def full_gain(H: np.ndarray, F: np.ndarray) -> np.ndarray:
    """K = -H^-1 F of the unconstrained plan U_free = K e_0, shape (3nb, 6) (K0 = K[:3]).

    Raises
    ------
    numpy.linalg.LinAlgError
        H is singular.
    """
    return -np.linalg.solve(H, F)


def time_constant(rho: float, Ts: float) -> float:
    """Slowest closed-loop time constant -Ts / ln(rho) in s: inf if rho >= 1, 0 if rho == 0."""
    if rho >= 1.0:
        return math.inf
    return 0.0 if rho == 0.0 else -Ts / math.log(rho)


def closed_loop_health(A: np.ndarray, B: np.ndarray, K0: np.ndarray, Ts: float) -> tuple[float, float]:
    """Spectral radius of A + B K0 and its slowest time constant (:func:`time_constant`), s."""
    rho = float(np.max(np.abs(np.linalg.eigvals(A + B @ K0))))
    return rho, time_constant(rho, Ts)


