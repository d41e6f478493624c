"""What :class:`bankc.runtime.MMPC` holds, kept apart as TinyMPC's ``types.hpp`` keeps it:

* :class:`Settings` - derived once from the bank and the options, never written again;
* :class:`ControllerWorkspace` - one per controller: its QP solver workspace and the
  matrices of its step (the unconstrained plan's gain K, the state rows' free response);
* :class:`BlendWorkspace` - the buffers of the blended QP of the paper's soft switch
  (modes "weights" and "models", section III-D), one for the whole controller;
* :class:`StepState` - what changes from step to step (the error, the rows' bounds, the
  last plan).

The C library of ``bankc export`` mirrors this split (``PREFIX_settings``, the bank's
``const`` data, ``PREFIX_workspace``). Shapes: N horizon, NB free moves (n = 3 NB QP
variables), Mr controllers, nc bounded predicted states, ni rows on each input,
m = n + ni NB + nc QP rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bankc.errors import BankFormatError
from bankc.format import LAM_RANGE, NU, NX
from bankc.mpc import Condenser, full_gain, stage_blocks
from bankc.quadrotor import scale_into_rows
from bankc.runtime.bank import SWITCHING_MODES
from bankc.runtime.qp import SOLVERS, make_qp

__all__ = ["Settings", "ControllerWorkspace", "BlendWorkspace", "StepState", "check_options"]

_INF = 1e30  # the solvers' infinity


def check_options(bank, lam, mode, hysteresis) -> tuple[float, str, float]:
    """The soft-switching options, defaulted to the bank's and checked (raises ValueError)."""
    lam = bank.lam if lam is None else float(lam)
    mode = bank.mode if mode is None else str(mode)
    hysteresis = bank.hysteresis if hysteresis is None else float(hysteresis)
    if not LAM_RANGE[0] <= lam <= LAM_RANGE[1]:
        raise ValueError(f"lam must lie in [0, 1], got {lam}")
    if mode not in SWITCHING_MODES:
        raise ValueError(f"mode must be one of {', '.join(SWITCHING_MODES)}, got {mode!r}")
    if not (hysteresis >= 0.0 and math.isfinite(hysteresis)):
        raise ValueError(f"hysteresis must be a finite angle >= 0 rad, got {hysteresis}")
    return lam, mode, hysteresis


@dataclass(frozen=True, slots=True)
class Settings:
    """The controller's configuration (read-only after :meth:`of`).

    Attributes
    ----------
    solver, mode : str
    lam, hysteresis : float
        Soft-switching lambda; selection hysteresis in rad.
    horizon, n_blocks, n_controllers : int
        N, NB, Mr.
    stage_block : tuple of int
        Block of every stage 0..N-1: move j of a plan is ``V[3 b : 3 b + 3]``, b = stage_block[j].
    u_box : tuple of 6 float
        (u_min, u_max) in N*m.
    in_rows : tuple of ni (g0, g1, g2)
        Unit input rows (the rotor rows of eq. 3).
    in_stored : (tuple of ni float, tuple of ni float)
        Their stored (hover) bounds, N*m.
    guard_stored : tuple of ni (g0, g1, g2, lo, hi)
        Rows and stored bounds together, as the step's final guard reads them.
    u_safe : tuple of 3 float
        The torque of an invalid input: 0 clipped into the box, scaled into the rows.
    thrust_aware : bool
        The rows' bounds follow the commanded thrust (``Bank.input_limits == "rotor"``).
    rotor_rows : tuple of (g0, g1, g2), one per rotor row
        The unit rotor rows of ``/vehicle`` (:meth:`bankc.quadrotor.Rotors.rows`, 4 for eq. 3):
        with a thrust given, the final guard holds them at that thrust whatever
        ``input_limits`` says (a "fixed" bank's stored rows are only the hover polytope).
    thrust_range : (float, float)
        What the rotors can produce, N.
    hover_thrust : float
        m g in N.
    thrust_rule : tuple of (float, float, float, float), one per rotor row
        (a_lo, a_hi, s, k) of :meth:`bankc.quadrotor.Rotors.bound_rule`: the row's bounds at
        thrust T are (a_lo - T s) k and (a_hi - T s) k (eq. 3's "+": a = Omega_min^2,
        Omega_max^2, s = 1 / (4 kT), k = 1 / n on every row).
    state_rows, state_comp : ndarray of int, shape (nc,)
        Bounded rows of X and the state each bounds (rows % 6).
    state_min, state_max : ndarray, shape (nc,)
        Their bounds, clipped to the solvers' +-1e30.
    blend : bool
        A switch solves the paper's blended QP (mode "models", or "weights" with
        per-controller weights).
    blend_weights : bool
        The controllers' P, Q, R differ (blended too).
    first_moves : bool
        Mode "moves" with more than one controller: a switch blends two first moves.
    """

    solver: str
    lam: float
    mode: str
    hysteresis: float
    horizon: int
    n_blocks: int
    n_controllers: int
    stage_block: tuple
    u_box: tuple
    in_rows: tuple
    in_stored: tuple
    guard_stored: tuple
    u_safe: tuple
    thrust_aware: bool
    rotor_rows: tuple
    thrust_range: tuple
    hover_thrust: float
    thrust_rule: tuple
    state_rows: np.ndarray
    state_comp: np.ndarray
    state_min: np.ndarray
    state_max: np.ndarray
    blend: bool
    blend_weights: bool
    first_moves: bool

    @property
    def nc(self) -> int:
        """Bounded predicted states."""
        return self.state_rows.size

    @property
    def n_rows(self) -> int:
        """m: the QP's rows (simple bounds, input rows, state rows)."""
        return (NU + len(self.in_rows)) * self.n_blocks + self.nc

    @classmethod
    def of(cls, bank, *, solver: str, lam: float, mode: str, hysteresis: float) -> Settings:
        """Derive the settings of ``bank`` with checked options (:func:`check_options`)."""
        if solver not in SOLVERS:
            raise ValueError(f"unknown solver {solver!r}; choose one of {', '.join(sorted(SOLVERS))}")
        u_min, u_max = [float(v) for v in bank.u_min], [float(v) for v in bank.u_max]
        in_rows = tuple((float(g[0]), float(g[1]), float(g[2])) for g in bank.input_rows)
        in_stored = (tuple(float(v) for v in bank.input_min), tuple(float(v) for v in bank.input_max))
        zero = [min(max(0.0, lo), hi) for lo, hi in zip(u_min, u_max)]
        u_safe = tuple(scale_into_rows(zero, np.reshape(in_rows, (-1, NU)), *in_stored).tolist())
        rotors = bank.rotors
        rows = np.asarray(bank.state_rows, dtype=np.intp)
        same = all(np.array_equal(getattr(bank, w)[c], getattr(bank, w)[0])
                   for w in ("Q", "R", "P") for c in range(bank.n_controllers))
        many = bank.n_controllers > 1
        return cls(
            solver=solver, lam=lam, mode=mode, hysteresis=hysteresis, horizon=bank.horizon,
            n_blocks=bank.n_blocks, n_controllers=bank.n_controllers,
            stage_block=tuple(int(b) for b in stage_blocks(bank.blocks)),
            u_box=tuple(u_min + u_max), in_rows=in_rows,
            in_stored=in_stored, guard_stored=tuple((*g, lo, hi) for g, lo, hi in zip(in_rows, *in_stored)),
            u_safe=u_safe, thrust_aware=bank.input_limits == "rotor",
            rotor_rows=tuple((float(g[0]), float(g[1]), float(g[2])) for g in rotors.rows()),
            thrust_range=rotors.thrust_range, hover_thrust=bank.hover_thrust,
            thrust_rule=tuple(zip(*(a.tolist() for a in rotors.bound_rule()))),
            state_rows=rows, state_comp=rows % NX,
            state_min=np.clip(bank.state_min, -_INF, _INF), state_max=np.clip(bank.state_max, -_INF, _INF),
            blend=many and (mode == "models" or (mode == "weights" and not same)),
            blend_weights=not same, first_moves=many and mode == "moves")


def _qp(bank, H, A_rows, settings: Settings, solver_settings: dict, what: str):
    """A QP workspace of the settings' backend; a solver that refuses its setup is a
    BankFormatError now, not an exception in a later step."""
    qp = make_qp(settings.solver, H, settings.n_blocks, input_rows=bank.input_rows,
                 A_rows=A_rows if settings.nc else None, settings=solver_settings)
    if qp.setup_flag < 0:
        raise BankFormatError(bank.file, f"the {settings.solver} setup of {what} failed (exit flag "
                              f"{qp.setup_flag}): the QP cannot be solved", key="/controllers/H")
    return qp


@dataclass(slots=True)
class ControllerWorkspace:
    """One controller's step: its QP workspace and matrices.

    Attributes
    ----------
    qp : BankcQP, DaqpQP or ClarabelQP
    K : ndarray, shape (3NB, 6)
        The unconstrained plan V_free = K e0 (K = -H^-1 F).
    Phi_rows : ndarray, shape (nc, 6)
        Phi[state_rows]: the free response of the bounded states.
    K0 : ndarray, shape (3, 6)
        The unconstrained first move (the last fallback); K[:3].
    """

    qp: object
    K: np.ndarray
    Phi_rows: np.ndarray
    K0: np.ndarray

    @classmethod
    def build(cls, bank, c: int, settings: Settings, solver_settings: dict) -> ControllerWorkspace:
        rows = settings.state_rows
        qp = _qp(bank, bank.H[c], bank.Gamma[c][rows], settings, solver_settings, f"controller {c}")
        return cls(qp, np.ascontiguousarray(full_gain(bank.H[c], bank.F[c])),
                   np.ascontiguousarray(bank.Phi[c][rows]), np.ascontiguousarray(bank.K0[c]))


class BlendWorkspace:
    """The paper's blended QP of a soft switch (modes "weights", "models"), built into buffers.

    Stage i of the horizon blends the controllers with the weights W[i] of the switch
    schedule (:class:`bankc.runtime.softswitch.SoftSwitch`): A_i = sum_c W[i, c] A_c (mode
    "models"), and Q, R, P likewise when they differ. The blend is condensed in the bank's
    move blocks and its QP refactorized (Cholesky, R^-1) on every step of the switch.

    Parameters
    ----------
    bank : Bank
    settings : Settings
    weights : ndarray, shape (N + 1, Mr)
        The switch schedule's weights (a view: updated by the schedule in place).
    solver_settings : dict
    """

    __slots__ = ("models", "weights_differ", "cond", "flat", "A_seq", "B_seq", "Q_seq", "R_seq", "seq2",
                 "W_stages", "W_q", "W_p", "Q_head", "Q_tail", "Phi", "Gamma", "rows", "qp", "nc")

    def __init__(self, bank, settings: Settings, weights: np.ndarray, solver_settings: dict):
        N, Mr, rows = settings.horizon, settings.n_controllers, settings.state_rows
        self.models, self.weights_differ, self.nc = settings.mode == "models", settings.blend_weights, rows.size
        self.rows = rows
        self.cond = Condenser(N, bank.blocks)
        self.flat = {k: np.ascontiguousarray(getattr(bank, k).reshape(Mr, -1)) for k in "ABQRP"}
        self.A_seq, self.B_seq = np.zeros((N, NX, NX)), np.zeros((N, NX, NU))
        self.Q_seq, self.R_seq = np.zeros((N, NX, NX)), np.zeros((N, NU, NU))  # Q_seq: e_1..e_N (last: P)
        self.Q_seq[:], self.R_seq[:] = bank.Q[0], bank.R[0]
        self.Q_seq[-1] = bank.P[0]
        self.seq2 = {k: getattr(self, f"{k}_seq").reshape(N, -1) for k in "ABQR"}
        self.W_stages, self.W_q, self.W_p = weights[:N], weights[1:N], weights[N]
        self.Q_head, self.Q_tail = self.seq2["Q"][:N - 1], self.seq2["Q"][N - 1]
        self.Phi, self.Gamma = list(bank.Phi), list(bank.Gamma)
        self.qp = _qp(bank, bank.H[0], bank.Gamma[0][rows], settings, solver_settings, "the blended QP")

    def build_qp(self, c: int):
        """The QP of the blended horizon towards controller ``c``: (qp, K, Phi_rows)."""
        cond, flat = self.cond, self.flat
        if self.models:
            np.dot(self.W_stages, flat["A"], out=self.seq2["A"])  # A_i = sum_c W[i, c] A_c
            np.dot(self.W_stages, flat["B"], out=self.seq2["B"])
            cond.models(self.A_seq, self.B_seq)
            Phi, Gamma = cond.Phi, cond.Gamma
        else:
            Phi, Gamma = self.Phi[c], None  # the target's prediction (its blocked Gamma is stored)
        if self.weights_differ:
            np.dot(self.W_q, flat["Q"], out=self.Q_head)  # Q_i, i = 1..N-1
            np.dot(self.W_p, flat["P"], out=self.Q_tail)  # P with alpha(N)
            np.dot(self.W_stages, flat["R"], out=self.seq2["R"])  # R_i, i = 0..N-1
        if Gamma is None:  # condense the target's own prediction model (unblocked Gamma)
            cond.models(np.broadcast_to(self.flat["A"][c].reshape(NX, NX), self.A_seq.shape),
                        np.broadcast_to(self.flat["B"][c].reshape(NX, NU), self.B_seq.shape))
            Phi, Gamma = cond.Phi, cond.Gamma
        cond.weights(self.Q_seq, self.R_seq, Phi, Gamma)
        H = 0.5 * (cond.H + cond.H.T)
        A_rows = cond.blocked_gamma(Gamma)[self.rows] if self.nc else None
        self.qp.refresh(H, A_rows)
        return self.qp, full_gain(H, cond.F), Phi[self.rows]


@dataclass(slots=True)
class StepState:
    """What changes from step to step.

    Attributes
    ----------
    e : ndarray, shape (6,)
        The error state e0 = x - x_ref of the last step (angles wrapped).
    xref : ndarray, shape (6,)
        The last reference (for the state rows).
    lower, upper : ndarray, shape (m,)
        The QP rows' bounds: the box (fixed), the input rows (at the step's thrust), the
        state rows (per controller and step).
    thrust : float or None
        The thrust whose rotor-row bounds ``guard_at_thrust`` holds (None: none given), the
        input rows' too for a thrust-aware bank.
    guard_at_thrust : tuple of (g0, g1, g2, lo, hi)
        All the final guard holds at that thrust: the input rows at their bounds there (a
        thrust-aware bank), or the stored rows and bounds and the rotor rows at that thrust.
    k : int
        Index of the last step (-1 before the first).
    plan : ndarray, shape (3NB,), or None
        The last solved plan V.
    plan_k : int
        Step at which it was solved.
    """

    e: np.ndarray
    xref: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    thrust: float | None = None
    guard_at_thrust: tuple = ()
    k: int = -1
    plan: np.ndarray | None = None
    plan_k: int = 0

    @classmethod
    def new(cls, settings: Settings) -> StepState:
        nb = settings.n_blocks
        lo0, lo1, lo2, hi0, hi1, hi2 = settings.u_box
        lower = np.concatenate([np.tile([lo0, lo1, lo2], nb), np.tile(settings.in_stored[0], nb),
                                np.zeros(settings.nc)])
        upper = np.concatenate([np.tile([hi0, hi1, hi2], nb), np.tile(settings.in_stored[1], nb),
                                np.zeros(settings.nc)])
        return cls(np.zeros(NX), np.zeros(NX), lower, upper)

    def input_bounds(self, settings: Settings):
        """Views of the input rows' bounds in ``lower``, ``upper`` (ni NB each)."""
        n, ni = NU * settings.n_blocks, len(settings.in_rows) * settings.n_blocks
        return self.lower[n:n + ni], self.upper[n:n + ni]

    def state_bounds(self, settings: Settings):
        """Views of the state rows' bounds in ``lower``, ``upper`` (nc each)."""
        m = self.lower.size
        return self.lower[m - settings.nc:], self.upper[m - settings.nc:]
