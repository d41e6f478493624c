"""What :class:`bankc.runtime.MMPC` holds, kept apart as TinyMPC's ``types.hpp`` keeps it:

* :class:`Settings` - derived once from the bank and the options, never written again;
* :class:`ControllerWorkspace` - one per controller: its QP solver workspace (warm start)
  and the matrices of its step;
* :class:`BlendWorkspace` - the buffers of the blended QP of a soft switch (section III-D),
  one for the whole controller;
* :class:`StepState` - what changes from step to step (the error, the last plan).

The C library of ``bankc export`` mirrors this split (``PREFIX_settings``, ``PREFIX_qp``,
``PREFIX_blend``, ``PREFIX_workspace``). Shapes: N horizon, Mr controllers, nc bounded
predicted states, ni rows on each input.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bankc.errors import BankFormatError
from bankc.format import LAM_RANGE, NU, NX
from bankc.mpc import Condenser
from bankc.quadrotor import scale_into_rows
from bankc.runtime.bank import SWITCHING_MODES
from bankc.runtime.qp import SOLVERS, make_qp

__all__ = ["Settings", "ControllerWorkspace", "BlendWorkspace", "StepState", "check_options"]

_INF = 1e30  # DAQP's infinity


def check_options(bank, lam, mode, hysteresis) -> tuple[float, str, float]:
    """The soft-switching options, defaulted to the bank's and checked (raises ValueError)."""
    lam = bank.lam if lam is None else float(lam)
    mode = bank.mode if mode is None else str(mode)
    hysteresis = bank.hysteresis if hysteresis is None else float(hysteresis)
    if not LAM_RANGE[0] <= lam <= LAM_RANGE[1]:
        raise ValueError(f"lam must lie in [0, 1], got {lam}")
    if mode not in SWITCHING_MODES:
        raise ValueError(f"mode must be one of {SWITCHING_MODES}, got {mode!r}")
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
    horizon, n_controllers : int
        N, Mr.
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
    w_min, w_max, level_per_thrust, inv_row_norm : float
        Omega_min^2, Omega_max^2, 1 / (4 kT), 1 / n: bounds (w - T / (4 kT)) / n.
    thrust_range : (float, float)
        What the rotors can produce, N.
    hover_thrust : float
        m g in N.
    thrust_rule : (float, float, float, float)
        (level_per_thrust, w_min, w_max, inv_row_norm), the same four as one tuple: the
        step's thrust path unpacks it at once.
    state_rows, state_comp : ndarray of int, shape (nc,)
        Bounded rows of X and the state each bounds (rows % 6).
    state_min, state_max : ndarray, shape (nc,)
        Their bounds, clipped to DAQP's +-1e30.
    blend : bool
        A switch solves a blended QP (mode "models", or per-controller weights).
    blend_weights : bool
        The controllers' P, Q, R differ (blended too).
    """

    solver: str
    lam: float
    mode: str
    hysteresis: float
    horizon: int
    n_controllers: int
    u_box: tuple
    in_rows: tuple
    in_stored: tuple
    guard_stored: tuple
    u_safe: tuple
    thrust_aware: bool
    w_min: float
    w_max: float
    level_per_thrust: float
    inv_row_norm: float
    thrust_range: tuple
    hover_thrust: float
    thrust_rule: tuple
    state_rows: np.ndarray
    state_comp: np.ndarray
    state_min: np.ndarray
    state_max: np.ndarray
    blend: bool
    blend_weights: bool

    @property
    def nc(self) -> int:
        """Bounded predicted states."""
        return self.state_rows.size

    @classmethod
    def of(cls, bank, *, solver: str, lam: float, mode: str, hysteresis: float) -> Settings:
        """Derive the settings of ``bank`` with checked options (:func:`check_options`)."""
        if solver not in SOLVERS:
            raise ValueError(f"unknown solver {solver!r}; choose one of {sorted(SOLVERS)}")
        u_min, u_max = [float(v) for v in bank.u_min], [float(v) for v in bank.u_max]
        in_rows = tuple((float(g[0]), float(g[1]), float(g[2])) for g in bank.input_rows)
        in_stored = (tuple(float(v) for v in bank.input_min), tuple(float(v) for v in bank.input_max))
        zero = [min(max(0.0, lo), hi) for lo, hi in zip(u_min, u_max)]
        u_safe = tuple(scale_into_rows(zero, np.reshape(in_rows, (-1, NU)), *in_stored).tolist())
        rotors = bank.rotors
        rows = np.asarray(bank.state_rows, dtype=np.intp)
        same = all(np.array_equal(getattr(bank, w)[c], getattr(bank, w)[0])
                   for w in ("Q", "R", "P") for c in range(bank.n_controllers))
        return cls(
            solver=solver, lam=lam, mode=mode, hysteresis=hysteresis, horizon=bank.horizon,
            n_controllers=bank.n_controllers, u_box=tuple(u_min + u_max), in_rows=in_rows,
            in_stored=in_stored, guard_stored=tuple((*g, lo, hi) for g, lo, hi in zip(in_rows, *in_stored)),
            u_safe=u_safe, thrust_aware=bank.input_limits == "rotor",
            w_min=rotors.speed_sq_bounds[0], w_max=rotors.speed_sq_bounds[1],
            level_per_thrust=1.0 / (4.0 * rotors.k_thrust), inv_row_norm=1.0 / rotors.row_norm,
            thrust_range=rotors.thrust_range, hover_thrust=bank.hover_thrust,
            thrust_rule=(1.0 / (4.0 * rotors.k_thrust), rotors.speed_sq_bounds[0], rotors.speed_sq_bounds[1],
                         1.0 / rotors.row_norm),
            state_rows=rows, state_comp=rows % NX,
            state_min=np.clip(bank.state_min, -_INF, _INF), state_max=np.clip(bank.state_max, -_INF, _INF),
            blend=bank.n_controllers > 1 and (mode == "models" or not same), blend_weights=not same)


def _qp(bank, c: int, settings: Settings, solver_settings: dict, what: str):
    """The QP workspace of controller ``c``'s matrices; a solver that refuses its setup is a
    BankFormatError now, not an exception in a later step."""
    rows = settings.state_rows
    qp = make_qp(settings.solver, bank.H[c], bank.Gamma[c][rows] if rows.size else None, bank.u_min,
                 bank.u_max, settings.horizon, solver_settings, input_rows=bank.input_rows,
                 input_min=bank.input_min, input_max=bank.input_max)
    if qp.setup_flag < 0:
        raise BankFormatError(bank.file, f"the {settings.solver} setup of {what} failed (exit flag "
                              f"{qp.setup_flag}): the QP cannot be solved", key="/controllers/H")
    return qp


@dataclass(slots=True)
class ControllerWorkspace:
    """One controller's step: its QP workspace and matrices.

    Attributes
    ----------
    qp : DaqpQP or ClarabelQP
        The persistent solver workspace (its warm start).
    F : ndarray, shape (3N, 6)
        q = F e0.
    Phi_rows : ndarray, shape (nc, 6)
        Phi[state_rows]: the free response of the bounded states.
    K0 : ndarray, shape (3, 6)
        The unconstrained first move (the last fallback).
    """

    qp: object
    F: np.ndarray
    Phi_rows: np.ndarray
    K0: np.ndarray

    @classmethod
    def build(cls, bank, c: int, settings: Settings, solver_settings: dict) -> ControllerWorkspace:
        return cls(_qp(bank, c, settings, solver_settings, f"controller {c}"),
                   np.ascontiguousarray(bank.F[c]), np.ascontiguousarray(bank.Phi[c][settings.state_rows]),
                   np.ascontiguousarray(bank.K0[c]))


class BlendWorkspace:
    """The blended QP of a soft switch, built into preallocated buffers.

    Stage i of the horizon blends the controllers with the weights W[i] of the switch
    schedule (:class:`bankc.runtime.softswitch.SoftSwitch`): A_i = sum_c W[i, c] A_c (mode
    "models"), and Q, R, P likewise when they differ. Flat copies of the controllers'
    matrices (Mr, 36) make each blend one matrix product.

    Parameters
    ----------
    bank : Bank
    settings : Settings
    weights : ndarray, shape (N + 1, Mr)
        The switch schedule's weights (a view: updated by the schedule in place).
    solver_settings : dict
    """

    __slots__ = ("models", "weights_differ", "cond", "flat", "A_seq", "B_seq", "Q_seq", "R_seq", "seq2",
                 "W_stages", "W_q", "W_p", "Q_head", "Q_tail", "Phi", "Gamma", "Phi_rows", "S_rows", "qp", "nc")

    def __init__(self, bank, settings: Settings, weights: np.ndarray, solver_settings: dict):
        N, Mr, rows = settings.horizon, settings.n_controllers, settings.state_rows
        self.models, self.weights_differ, self.nc = settings.mode == "models", settings.blend_weights, rows.size
        self.cond = Condenser(N)
        self.flat = {k: np.ascontiguousarray(getattr(bank, k).reshape(Mr, -1)) for k in "ABQRP"}
        self.A_seq, self.B_seq = np.zeros((N, NX, NX)), np.zeros((N, NX, NU))
        self.Q_seq, self.R_seq = np.zeros((N, NX, NX)), np.zeros((N, NU, NU))  # Q_seq: e_1..e_N (last: P)
        self.Q_seq[:], self.R_seq[:] = bank.Q[0], bank.R[0]
        self.Q_seq[-1] = bank.P[0]
        self.seq2 = {k: getattr(self, f"{k}_seq").reshape(N, -1) for k in "ABQR"}
        self.W_stages, self.W_q, self.W_p = weights[:N], weights[1:N], weights[N]
        self.Q_head, self.Q_tail = self.seq2["Q"][:N - 1], self.seq2["Q"][N - 1]
        self.Phi, self.Gamma = list(bank.Phi), list(bank.Gamma)
        self.Phi_rows = np.zeros((rows.size, NX))
        self.S_rows = np.zeros((rows.size, NX * N))  # row selector: S @ M == M[rows]
        self.S_rows[np.arange(rows.size), rows] = 1.0
        self.qp = _qp(bank, 0, settings, solver_settings, "the blended QP")

    def build_qp(self, c: int):
        """The QP of the blended horizon towards controller ``c``: (qp, F, Phi_rows)."""
        cond, flat = self.cond, self.flat
        if self.models:
            np.dot(self.W_stages, flat["A"], out=self.seq2["A"])  # A_i = sum_c W[i, c] A_c
            np.dot(self.W_stages, flat["B"], out=self.seq2["B"])
            cond.models(self.A_seq, self.B_seq)
            Phi, Gamma = cond.Phi, cond.Gamma
        else:
            Phi, Gamma = self.Phi[c], self.Gamma[c]
        if self.weights_differ:
            np.dot(self.W_q, flat["Q"], out=self.Q_head)  # Q_i, i = 1..N-1
            np.dot(self.W_p, flat["P"], out=self.Q_tail)  # P with alpha(N)
            np.dot(self.W_stages, flat["R"], out=self.seq2["R"])  # R_i, i = 0..N-1
        cond.weights(self.Q_seq, self.R_seq, Phi, Gamma)
        qp = self.qp
        np.copyto(qp.H, cond.H)
        if self.nc:
            np.dot(self.S_rows, Gamma, out=qp.A_rows)  # Gamma[rows], without a take buffer
            np.dot(self.S_rows, Phi, out=self.Phi_rows)
        qp.refresh()
        return qp, cond.F, self.Phi_rows


@dataclass(slots=True)
class StepState:
    """What changes from step to step.

    Attributes
    ----------
    e : ndarray, shape (6,)
        The error state e0 = x - x_ref of the last step (angles wrapped).
    xref : ndarray, shape (6,)
        The last reference (for the state rows).
    crow, xref_rows : ndarray, shape (nc,)
        Buffers of the state rows' bounds.
    k : int
        Index of the last step (-1 before the first).
    plan : ndarray, shape (3N,), or None
        The last solved plan U.
    plan_k : int
        Step at which it was solved.
    """

    e: np.ndarray
    xref: np.ndarray
    crow: np.ndarray
    xref_rows: np.ndarray
    k: int = -1
    plan: np.ndarray | None = None
    plan_k: int = 0

    @classmethod
    def new(cls, nc: int) -> StepState:
        return cls(np.zeros(NX), np.zeros(NX), np.zeros(nc), np.zeros(nc))
