"""Flight stage 4: the condensed QP of eq. 8-9, one solver workspace per controller.

QP (V = the NB free moves, n = 3 NB variables; without move blocking V = U)::

    min_V  1/2 V' H V + (F e_0)' V
    s.t.   u_min <= v_b <= u_max                                  (n simple bounds)
           input_min <= input_rows v_b <= input_max               (ni NB rows; bounds per thrust)
           state_min - c <= Gamma[state_rows] V <= state_max - c  (nc rows)
           c = Phi[state_rows] e_0 + x_ref[state_rows % 6]

The caller hands every backend the unconstrained plan V_free = K e_0 (K = -H^-1 F, per
controller) and the bounds of the rows in one order: the n simple bounds, the input rows
block by block, the state rows. The input rows are the rotor limits (eq. 3), the same on
every block; their bounds follow the commanded thrust, which changes only the bounds.

Backends:

* ``"bankc"`` (default): :class:`bankc.runtime.activeset.ActiveSetQP`, a dual active-set
  method that starts from the unconstrained plan after checking whether its last active
  set is still the optimum; the exported C library runs the same algorithm.
* ``"daqp"``: DAQP (``daqp.Model``, dual active set, warm-started from the previous active
  set), a second, independent solver.
* ``"clarabel"``: Clarabel (interior point; imported only when chosen).

One table per backend maps its native exit codes onto :class:`bankc.errors.Status`:
``Status.OK`` for a solution, ``Status.FALLBACK_PLAN`` for "no usable solution; the
controller falls back" (to the shifted plan, or to the gain when none is left).
Unknown codes also fall back.
"""

from __future__ import annotations

import numpy as np

from bankc.errors import Status
from bankc.format import NU
from bankc.runtime.activeset import ACTIVESET_STATUS, ActiveSetQP

__all__ = [
    "ACTIVESET_STATUS",
    "DAQP_STATUS",
    "CLARABEL_STATUS",
    "BankcQP",
    "DaqpQP",
    "ClarabelQP",
    "make_qp",
    "SOLVERS",
]

_FAIL = Status.FALLBACK_PLAN

#: DAQP exit flag (``include/constants.h``) -> (name, Status).
DAQP_STATUS: dict[int, tuple[str, Status]] = {
    1: ("EXIT_OPTIMAL", Status.OK),
    # soft-constraint optimum: we declare no soft constraints, so a hard one was violated
    2: ("EXIT_SOFT_OPTIMAL", _FAIL),
    # hierarchical QPs only (not used here): stopped early at a point of the levels solved
    3: ("EXIT_CONSTRAINED_POINT", _FAIL),
    # optimal after cycling, but violating a constraint by more than primal_tol
    4: ("EXIT_OPTIMAL_INEXACT", _FAIL),
    # branch and bound only (not used here): feasible, optimality not proven
    5: ("EXIT_FEASIBLE", _FAIL),
    -1: ("EXIT_INFEASIBLE", _FAIL),
    -2: ("EXIT_CYCLE", _FAIL),
    -3: ("EXIT_UNBOUNDED", _FAIL),
    -4: ("EXIT_ITERLIMIT", _FAIL),
    -5: ("EXIT_NONCONVEX", _FAIL),
    -6: ("EXIT_OVERDETERMINED_INITIAL", _FAIL),
    -7: ("EXIT_TIMELIMIT", _FAIL),
    -8: ("EXIT_UNSUPPORTED", _FAIL),
}

#: Clarabel ``SolverStatus`` name -> Status. "Almost" (reduced-accuracy) results fall back:
#: the runtime promises torques equal to the QP optimum, not near it.
CLARABEL_STATUS: dict[str, Status] = {
    "Solved": Status.OK,
    "AlmostSolved": _FAIL,
    "PrimalInfeasible": _FAIL,
    "DualInfeasible": _FAIL,
    "AlmostPrimalInfeasible": _FAIL,
    "AlmostDualInfeasible": _FAIL,
    "MaxIterations": _FAIL,
    "MaxTime": _FAIL,
    "NumericalError": _FAIL,
    "InsufficientProgress": _FAIL,
    "CallbackTerminated": _FAIL,
    "Unsolved": _FAIL,
}

_DAQP_INF = 1e30  # DAQP's infinity


def qp_rows(n_blocks: int, input_rows, A_rows) -> tuple[np.ndarray, np.ndarray]:
    """The general rows in the backends' order and their scales: ``(A, scale)`` with
    A = [kron(I_NB, G) ; D A_rows] (ni NB + nc, 3 NB) and scale = the diagonal of D, which
    takes every state row to unit norm (a predicted angle moves by ~1e-4 rad per N*m, so a
    solver's feasibility tolerance must not be read in rad). The input rows have unit norm."""
    G = np.zeros((0, NU)) if input_rows is None else np.asarray(input_rows, float).reshape(-1, NU)
    S = np.zeros((0, NU * n_blocks)) if A_rows is None else np.asarray(A_rows, float).reshape(-1, NU * n_blocks)
    scale = 1.0 / np.maximum(np.sqrt(np.sum(S * S, axis=1)), 1e-12)
    return np.vstack([np.kron(np.eye(n_blocks), G), S * scale[:, None]]), scale


class BankcQP:
    """bankc's own solver (:mod:`bankc.runtime.activeset`) behind the backend interface.

    Parameters
    ----------
    H : ndarray, shape (n, n)
    n_blocks : int
        NB (n = 3 NB).
    input_rows : ndarray, shape (ni, 3), optional
    A_rows : ndarray, shape (nc, n), optional
        The state rows Gamma[state_rows].
    settings : dict, optional
        :data:`bankc.runtime.activeset.DEFAULT_SETTINGS` keys.
    """

    name = "bankc"
    status_table = ACTIVESET_STATUS

    def __init__(self, H, n_blocks, input_rows=None, A_rows=None, settings=None):
        self.solver = ActiveSetQP(H, n_blocks, input_rows, A_rows, settings)
        self.setup_flag = 0
        self.dirty = False

    def refresh(self, H, A_rows=None) -> None:
        """A new Hessian (and state rows) of the same sizes."""
        if A_rows is not None and self.solver.n_state:
            self.solver.rows[self.solver.m - self.solver.n_state:] = A_rows
        self.solver.set_hessian(H)

    def reset(self) -> None:
        """Forget the last active set (the next solve starts from the unconstrained plan)."""
        self.solver.forget()
        self.dirty = False

    def solve(self, V_free, lower, upper):
        """Solve from the unconstrained plan ``V_free`` (n,) with the rows' bounds (m,).

        Returns
        -------
        V : ndarray, shape (n,), or None
            The plan, None when not solved.
        status : Status
        name : str
            Native exit flag name.
        iterations : int
        """
        if self.dirty:
            self.reset()
        V, flag, it = self.solver.solve(V_free, lower, upper)
        name, status = ACTIVESET_STATUS.get(flag, (f"EXIT_UNKNOWN({flag})", _FAIL))
        if status is not Status.OK:
            self.dirty = True
            return None, status, name, it
        return V, Status.OK, name, it


class _External:
    """DAQP and Clarabel: the QP in their form, f = -H V_free, scaled state rows."""

    def __init__(self, H, n_blocks, input_rows, A_rows):
        self.n = NU * int(n_blocks)
        self.n_blocks = int(n_blocks)
        self._input_rows = input_rows
        self.H = np.array(H, dtype=float, order="C")
        self.A, self.row_scale = qp_rows(self.n_blocks, input_rows, A_rows)
        self.m = self.n + self.A.shape[0]
        self.nc = self.row_scale.size
        self.f = np.zeros(self.n)
        self.upper = np.zeros(self.m)
        self.lower = np.zeros(self.m)
        self.dirty = False
        self.setup_flag = 0

    def _load(self, V_free, lower, upper) -> None:
        np.dot(self.H, V_free, out=self.f)
        np.negative(self.f, out=self.f)
        np.copyto(self.upper, upper)
        np.copyto(self.lower, lower)
        if self.nc:
            self.upper[self.m - self.nc:] *= self.row_scale
            self.lower[self.m - self.nc:] *= self.row_scale
        np.clip(self.upper, -_DAQP_INF, _DAQP_INF, out=self.upper)
        np.clip(self.lower, -_DAQP_INF, _DAQP_INF, out=self.lower)

    def _rows(self, H, A_rows) -> None:
        np.copyto(self.H, H)
        if A_rows is not None and self.nc:
            self.A, self.row_scale = qp_rows(self.n_blocks, self._input_rows, A_rows)


class DaqpQP(_External):
    """One persistent DAQP workspace (``daqp.Model``), warm-started from its last active set.

    Parameters as :class:`BankcQP`; ``settings``: ``daqp.Model().settings`` keys.
    """

    name = "daqp"
    status_table = DAQP_STATUS

    def __init__(self, H, n_blocks, input_rows=None, A_rows=None, settings=None):
        import daqp

        super().__init__(H, n_blocks, input_rows, A_rows)
        self._settings = dict(settings or {})
        self.model = daqp.Model()
        unknown = sorted(set(self._settings) - set(self.model.settings))
        if unknown:
            raise TypeError(f"unknown DAQP settings {unknown}; known: {sorted(self.model.settings)}")
        self._sense = np.zeros(self.m, dtype=np.intc)  # DAQP's working set: the warm start
        self.setup_flag = self._setup()

    def _setup(self) -> int:
        self._sense.fill(0)
        self.model.settings = self._settings
        flag, _ = self.model.setup(self.H, self.f, self.A, self.upper, self.lower, self._sense)
        self.model.settings = self._settings
        return flag

    def refresh(self, H, A_rows=None) -> None:
        """Push a new ``H`` (and state rows) into the workspace (warm start kept)."""
        self._rows(H, A_rows)
        if self.nc:
            self.model.update(H=self.H, A=self.A)
        else:
            self.model.update(H=self.H)

    def reset(self) -> None:
        """Cold start: refresh every datum and clear the active set."""
        self._sense.fill(0)
        if self.model.update(H=self.H, f=self.f, A=self.A if self.A.shape[0] else None,
                             bupper=self.upper, blower=self.lower, sense=self._sense) < 0:
            self._setup()
        self.dirty = False

    def solve(self, V_free, lower, upper):
        """As :meth:`BankcQP.solve`."""
        self._load(V_free, lower, upper)
        if self.dirty:
            self.reset()
        else:
            self.model.update(f=self.f, bupper=self.upper, blower=self.lower)
        x, _, flag, info = self.model.solve()
        name, status = DAQP_STATUS.get(flag, (f"EXIT_UNKNOWN({flag})", _FAIL))
        if status is not Status.OK:
            self.dirty = True
            return None, status, name, info["iterations"]
        return x, Status.OK, name, info["iterations"]


class _Csc:
    """Minimal CSC matrix (what Clarabel reads), so the runtime needs no scipy."""

    has_canonical_format = True
    has_sorted_indices = True

    def __init__(self, dense: np.ndarray, upper: bool = False):
        m, n = dense.shape
        rows, ptr = [], [0]
        for j in range(n):
            r = range(j + 1) if upper else range(m)
            rows.extend(r)
            ptr.append(len(rows))
        self.indices = np.asarray(rows, dtype=np.int64)
        self.indptr = np.asarray(ptr, dtype=np.int64)
        self.cols = np.repeat(np.arange(n), np.diff(self.indptr))
        self.shape = (m, n)
        self.data = np.ascontiguousarray(dense[self.indices, self.cols], dtype=float)
        self.nnz = self.data.size

    def values(self, dense: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(dense[self.indices, self.cols])


class ClarabelQP(_External):
    """One Clarabel solver (interior point; no warm start). Parameters as :class:`BankcQP`;
    ``settings``: attributes of ``clarabel.DefaultSettings``. Defaults tighten the
    tolerances to 1e-10 so that the backends agree on the torques to 1e-6."""

    name = "clarabel"
    status_table = CLARABEL_STATUS

    def __init__(self, H, n_blocks, input_rows=None, A_rows=None, settings=None):
        import clarabel

        super().__init__(H, n_blocks, input_rows, A_rows)
        self._cl = clarabel
        s = clarabel.DefaultSettings()
        s.verbose = False
        s.presolve_enable = False
        for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_ktratio"):
            setattr(s, key, 1e-10)
        for key, value in (settings or {}).items():
            if not hasattr(s, key):
                raise TypeError(f"unknown Clarabel setting {key!r}")
            setattr(s, key, value)
        self._cl_settings = s
        self._b = np.zeros(2 * self.m)
        try:
            self._setup()
        except (ValueError, RuntimeError, TypeError, OverflowError):  # Clarabel refused the data
            self.setup_flag = -1

    def _G(self) -> np.ndarray:
        rows = np.vstack([np.eye(self.n), self.A])  # every row in the bounds' order
        return np.vstack([rows, -rows])  # G V <= b

    def _fill_b(self) -> None:
        self._b[:self.m] = self.upper
        self._b[self.m:] = -self.lower

    def _setup(self) -> None:
        self._fill_b()
        self._Pcsc = _Csc(self.H, upper=True)
        self._Gcsc = _Csc(self._G())
        cones = [self._cl.NonnegativeConeT(self._b.size)]
        self._solver = self._cl.DefaultSolver(self._Pcsc, self.f, self._Gcsc, self._b, cones,
                                              self._cl_settings)

    def refresh(self, H, A_rows=None) -> None:
        """Push a new ``H`` (and state rows) into the solver."""
        self._rows(H, A_rows)
        if self.nc:
            self._solver.update(P=self._Pcsc.values(self.H), A=self._Gcsc.values(self._G()))
        else:
            self._solver.update(P=self._Pcsc.values(self.H))

    def reset(self) -> None:
        """Rebuild the solver from the current data."""
        self._setup()
        self.dirty = False

    def solve(self, V_free, lower, upper):
        """As :meth:`BankcQP.solve`."""
        self._load(V_free, lower, upper)
        if self.dirty:
            self.reset()
        self._fill_b()
        self._solver.update(q=self.f, b=self._b)
        sol = self._solver.solve()
        name = str(sol.status)
        status = CLARABEL_STATUS.get(name, _FAIL)
        if status is not Status.OK:
            self.dirty = True
            return None, status, name, int(sol.iterations)
        return np.array(sol.x), Status.OK, name, int(sol.iterations)


#: Backend name -> class.
SOLVERS = {"bankc": BankcQP, "daqp": DaqpQP, "clarabel": ClarabelQP}


def make_qp(solver: str, H, n_blocks, *, input_rows=None, A_rows=None, settings=None):
    """A QP workspace of the named backend (``"bankc"``, ``"daqp"`` or ``"clarabel"``);
    arguments as :class:`BankcQP`."""
    try:
        cls = SOLVERS[solver]
    except KeyError:
        raise ValueError(f"unknown solver {solver!r}; choose one of {', '.join(sorted(SOLVERS))}") from None
    return cls(H, n_blocks, input_rows, A_rows, settings)
