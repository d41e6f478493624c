"""Export stage 1: the numbers the C step reads, from the bank and from bankc.runtime itself.

What the Python runtime derives from a bank when ``MMPC`` is built (each controller's
unconstrained-plan gain K = -H^-1 F, the solver's R^-1 and row scales, the state rows'
unit normals, the selector's grid constants, the thrust rule) is taken here from the
runtime's own objects (an ``MMPC`` of the bank with bankc's solver,
:class:`bankc.runtime.selector.Selector`), not computed a second time: the C library then
starts from the very numbers the Python runtime holds.

:func:`bank_constants` returns a :class:`Constants`: arrays (name -> C element type and
numpy array, written as ``const`` arrays, each covered by the CRC-32 ``bkc_init`` checks)
and scalars (name -> C literal, written as ``#define``), plus the sizes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from bankc.format import NX
from bankc.quadrotor import SINGULARITY_MARGIN
from bankc.runtime.activeset import DEFAULT_SETTINGS
from bankc.runtime.read import Bank
from bankc.runtime.selector import Selector

__all__ = ["Constants", "bank_constants", "same_weights", "exportable_modes", "real_literal"]

_INF = 1e30  # the runtime's infinity


@dataclass
class Constants:
    """Everything of one bank that goes into the C library.

    Attributes
    ----------
    sizes : dict
        ``N``, ``NB``, ``MR``, ``M``, ``NI``, ``NC`` (see ``bkc.h``).
    arrays : dict
        name -> (``"real"`` or ``"int"``, ndarray); shapes are the C declarations'.
    scalars : dict
        name -> C literal (macros of ``bkc_data.h``).
    axes : dict
        ``"roll"``/``"pitch"`` -> the fields of ``bkc_axis`` (only when the grid selector
        is not the O(1) path).
    header : dict
        Placeholders of ``bkc.h`` (the thrust range, ...) -> C literal.
    """

    sizes: dict
    header: dict = field(default_factory=dict)
    arrays: dict = field(default_factory=dict)
    scalars: dict = field(default_factory=dict)
    axes: dict = field(default_factory=dict)


def same_weights(bank: Bank) -> bool:
    """Every controller has controller 0's Q, R and P (then mode "weights" blends nothing)."""
    return all(np.array_equal(getattr(bank, w)[c], getattr(bank, w)[0])
               for w in ("Q", "R", "P") for c in range(bank.n_controllers))


def exportable_modes(bank: Bank) -> tuple[str, ...]:
    """The switching modes the C library runs for ``bank``: "moves" always, "weights" when
    it blends nothing (every controller has the same P, Q, R: the step is the target's own
    QP). "models", and "weights" with per-controller weights, re-condense and refactorize the
    QP at every switch step (14-20x a steady step): the Python runtime only."""
    return ("weights", "moves") if same_weights(bank) else ("moves",)


def real_literal(v: float) -> str:
    """A C literal that reads back as exactly ``v`` (a double; shortest round trip)."""
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"non-finite constant {v}")
    return repr(v)


def _packed_upper(M: np.ndarray) -> np.ndarray:
    """The upper triangle of a square matrix, row by row (R^-1[i, i:] for i = 0..n-1)."""
    n = M.shape[0]
    return np.concatenate([M[i, i:] for i in range(n)])


def _runtime(bank: Bank):
    """``MMPC(bank)`` with bankc's solver: the runtime's own derived numbers."""
    from bankc.runtime.controller import MMPC

    return MMPC(bank, solver="bankc", mode="moves")


def _qp_constants(bank: Bank, ctl, out: Constants) -> None:
    """Every controller's K (V_free = K e0), K0, R^-1 (packed), row scales, state rows."""
    ws = ctl.workspaces
    out.arrays["bkc_K"] = ("real", np.array([w.K.ravel() for w in ws]))
    out.arrays["bkc_K0"] = ("real", np.array([w.K0.ravel() for w in ws]))
    out.arrays["bkc_rinv"] = ("real", np.array([_packed_upper(w.qp.solver.Rinv) for w in ws]))
    out.arrays["bkc_scale"] = ("real", np.array([w.qp.solver.scale for w in ws]))
    rows = np.asarray(bank.state_rows, dtype=np.intp)
    nc = rows.size
    if nc:
        m = ws[0].qp.solver.m
        out.arrays["bkc_Phi_rows"] = ("real", np.array([w.Phi_rows.ravel() for w in ws]))
        out.arrays["bkc_state_A"] = ("real", np.array([w.qp.solver.rows[m - nc:].ravel() for w in ws]))
        out.arrays["bkc_state_unit"] = ("real", np.array([w.qp.solver.unit_rows[m - nc:].ravel() for w in ws]))
        out.arrays["bkc_state_min"] = ("real", np.clip(bank.state_min, -_INF, _INF))
        out.arrays["bkc_state_max"] = ("real", np.clip(bank.state_max, -_INF, _INF))
        out.arrays["bkc_state_comp"] = ("int", rows % NX)
    out.arrays["bkc_stage_block"] = ("int", np.array(ctl.settings.stage_block, dtype=np.int64))


def _rotor_constants(bank: Bank, ctl, out: Constants) -> None:
    """The input rows of the QP and the final guard, their stored bounds, the rotor rows (the
    guard's polytope at a thrust for a bank that is not thrust-aware) and the thrust rule."""
    st = ctl.settings
    ni = bank.input_rows.shape[0]
    out.arrays["bkc_in_rows"] = ("real", np.asarray(bank.input_rows, float) if ni else np.zeros((1, 3)))
    out.arrays["bkc_in_lo"] = ("real", np.asarray(bank.input_min, float) if ni else np.zeros(1))
    out.arrays["bkc_in_hi"] = ("real", np.asarray(bank.input_max, float) if ni else np.zeros(1))
    out.arrays["bkc_rotor_rows"] = ("real", np.array(st.rotor_rows))  # the guard at a thrust, "fixed" banks
    # the thrust rule of every rotor row, (a_lo - T s) k and (a_hi - T s) k: the runtime's own numbers
    rule = np.array(st.thrust_rule, dtype=float)
    if st.thrust_aware and rule.shape[0] != ni:
        raise ValueError(f"a thrust-aware bank's {ni} input rows are not its {rule.shape[0]} rotor rows")
    for j, name in enumerate(("a_lo", "a_hi", "slope", "scale")):
        out.arrays[f"bkc_rotor_{name}"] = ("real", np.ascontiguousarray(rule[:, j]))
    out.header["THRUST_AWARE"] = "1" if st.thrust_aware else "0"
    out.header["THRUST_MIN"] = real_literal(st.thrust_range[0])
    out.header["THRUST_MAX"] = real_literal(st.thrust_range[1])
    out.header["HOVER_THRUST"] = real_literal(st.hover_thrust)


def _status_constants(out: Constants) -> None:
    """What the step's statuses compare with: the pitch margin of NEAR_SINGULARITY."""
    out.scalars["BKC_SINGULARITY_MARGIN"] = f"BKC_R({real_literal(SINGULARITY_MARGIN)})"


def _selector_constants(bank: Bank, out: Constants) -> None:
    """The selector's grid constants (or a list's box), from the runtime's Selector."""
    sel = Selector(bank, 0.0)
    s = out.scalars
    s["BKC_ENVELOPE_GRID"] = "1" if sel.kind == "grid" else "0"
    s["BKC_ROLL_PERIODIC"] = "1" if sel.periodic else "0"
    out.arrays["bkc_assignment"] = ("int", np.asarray(sel.assignment))
    out.arrays["bkc_points"] = ("real", np.asarray(sel.points, dtype=float))
    fast = sel.kind == "grid" and sel.fast
    s["BKC_SELECT_FAST"] = "1" if fast else "0"
    if sel.kind == "grid":
        out.arrays["bkc_table"] = ("int", np.asarray(sel.table, dtype=np.int64).ravel())
    if fast:
        for name, v in (("R0", sel._r0), ("RINV", sel._rinv), ("P0", sel._p0), ("PINV", sel._pinv),
                        ("RLO", sel._rlo), ("RHI", sel._rhi), ("PLO", sel._plo), ("PHI", sel._phi)):
            s[f"BKC_FAST_{name}"] = (f"BKC_R({real_literal(v)})" if math.isfinite(v)
                                     else ("BKC_R(HUGE_VAL)" if v > 0 else "BKC_R(-HUGE_VAL)"))
        s["BKC_FAST_NR"], s["BKC_FAST_NP"] = str(sel._nr), str(sel._np)
        s["BKC_FAST_ROLL_PERIODIC"] = "1" if sel._rper else "0"
    elif sel.kind == "grid":
        for name, ax in (("roll", sel.roll), ("pitch", sel.pitch)):
            out.arrays[f"bkc_{name}_values"] = ("real", np.asarray(ax.values, dtype=float))
            out.axes[name] = dict(n=ax.n, periodic=int(ax.periodic), uniform=int(ax.uniform),
                                  step=ax.step, v0=ax.v0, lo=ax.lo, hi=ax.hi)
    else:
        for name, v in zip(("R0", "R1", "P0", "P1"), sel.box):
            s[f"BKC_BOX_{name}"] = (f"BKC_R({real_literal(v)})" if math.isfinite(v)
                                    else ("BKC_R(HUGE_VAL)" if v > 0 else "BKC_R(-HUGE_VAL)"))


def bank_constants(bank: Bank, *, settings: dict | None = None) -> Constants:
    """The constants of ``bank`` for the C library.

    Parameters
    ----------
    bank : Bank
    settings : dict, optional
        The solver's default tolerances (``primal_tol``, ``zero_tol``): the runtime's
        :data:`bankc.runtime.activeset.DEFAULT_SETTINGS` unless given.

    Returns
    -------
    Constants
    """
    Mr, nb = bank.n_controllers, bank.n_blocks
    ni, nc = bank.input_rows.shape[0], bank.state_rows.size
    out = Constants(sizes=dict(N=bank.horizon, NB=nb, MR=Mr, M=bank.n_points, NI=ni, NC=nc,
                               NR=bank.rotors.rows().shape[0]))
    out.arrays["bkc_u_min"] = ("real", np.asarray(bank.u_min, float))
    out.arrays["bkc_u_max"] = ("real", np.asarray(bank.u_max, float))
    ctl = _runtime(bank)
    _qp_constants(bank, ctl, out)
    _rotor_constants(bank, ctl, out)
    _selector_constants(bank, out)
    _status_constants(out)
    tol = dict(DEFAULT_SETTINGS, **(settings or {}))
    s = out.scalars
    s["BKC_SAME_WEIGHTS"] = "1" if same_weights(bank) else "0"
    s["BKC_BANK_LAM"] = f"BKC_R({real_literal(bank.lam)})"
    s["BKC_BANK_HYSTERESIS"] = f"BKC_R({real_literal(bank.hysteresis)})"
    s["BKC_DEFAULT_PRIMAL_TOL"] = real_literal(tol["primal_tol"])
    s["BKC_DEFAULT_ZERO_TOL"] = real_literal(tol["zero_tol"])
    return out
