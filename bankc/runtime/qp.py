"""Flight stage 4: the condensed QP of eq. 8-9, one persistent solver workspace each.

QP (U = [u_0; ...; u_{N-1}], 3N variables)::

    min_U  1/2 U' H U + (F e_0)' U
    s.t.   u_min <= u_i <= u_max                                  (3N simple bounds)
           input_min <= input_rows u_i <= input_max               (ni N rows; bounds per thrust)
           state_min - c <= Gamma[state_rows] U <= state_max - c  (nc rows)
           c = Phi[state_rows] e_0 + x_ref[state_rows % 6]

i.e. ``state_min <= X[state_rows] + x_ref[state_rows % 6] <= state_max`` on the
predicted absolute states (angles: the branch nearest the reference, since e_0 is
wrapped). The input rows are the rotor limits (eq. 3), the same on every stage: the
block-diagonal kron(I_N, input_rows), built once; their bounds follow the commanded thrust
(:meth:`_QPBase.set_input_bounds`), which changes only the QP's bounds, never its matrices. Backends:
DAQP (``daqp.Model``: dual active set, warm-started from the previous active set) and
Clarabel (interior point; imported only when chosen).

One table per backend maps its native exit codes onto :class:`bankc.errors.Status`:
``Status.OK`` for a solution, ``Status.FALLBACK_PLAN`` for "no usable solution; the
controller falls back" (to the shifted plan, or to the gain when none is left).
Unknown codes also fall back.
"""

from __future__ import annotations

import numpy as np

from bankc.errors import Status
from bankc.format import NU

__all__ = [
    "DAQP_STATUS",
    "CLARABEL_STATUS",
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
_BOUNDS_IN_PLACE = None  # see daqp_reads_bounds_in_place


def daqp_reads_bounds_in_place() -> bool:
    """Whether the installed DAQP reads the bound arrays it was given in place.

    daqp's Python ``Model`` keeps the (already contiguous float64) arrays passed to
    ``setup`` and points its C problem at them; every ``update(f=...)`` recomputes the
    bounds it solves with (its d) from those pointers. Then bounds written into the same
    arrays need no ``bupper=, blower=`` in the next update, which costs 0.6 us of Python a
    step when the thrust moves the rotor rows. That is how daqp 0.11 works, not a promise
    of its documentation, so it is probed once per process on a one-variable QP
    (min x^2/2 - 10 x, x <= 1, then the bound raised to 2 in place: the answer must move to
    2); where the probe fails, the bounds are passed as documented. Tests run both ways.
    """
    global _BOUNDS_IN_PLACE
    if _BOUNDS_IN_PLACE is None:
        import daqp

        H, f = np.eye(1), np.array([-10.0])
        upper, lower = np.array([1.0]), np.array([-_DAQP_INF])
        m = daqp.Model()
        ok = m.setup(H, f, np.zeros((0, 1)), upper, lower, np.zeros(1, dtype=np.intc))[0] >= 0
        x1 = m.solve()[0]
        upper[0] = 2.0
        m.update(f=f)
        x2 = m.solve()[0]
        _BOUNDS_IN_PLACE = bool(ok and abs(x1[0] - 1.0) < 1e-9 and abs(x2[0] - 2.0) < 1e-9)
    return _BOUNDS_IN_PLACE


class _QPBase:
    """Buffers shared by the backends. The caller writes ``f`` (3N,), and when nc > 0
    ``upper_rows`` / ``lower_rows`` (nc,), then calls :meth:`solve`. To change the
    Hessian or the state-row matrix, write ``H`` / ``A_rows`` and call :meth:`refresh`.

    General rows, in the solver's order: the ni N input rows (constant, scaled once),
    then the nc state rows (rescaled on every :meth:`refresh`). ``m = ni N + nc``."""

    name = "?"

    def __init__(self, H, A_rows, u_min, u_max, horizon, input_rows=None, input_min=None,
                 input_max=None):
        N = int(horizon)
        self.n = n = NU * N
        self.nc = 0 if A_rows is None else A_rows.shape[0]
        G = (np.zeros((0, NU)) if input_rows is None or np.size(input_rows) == 0
             else np.array(input_rows, dtype=float).reshape(-1, NU))
        ni = G.shape[0]
        self.n_input_rows = niN = ni * N
        self.m = m = niN + self.nc
        self.H = np.array(H, dtype=float, order="C")
        self.A_rows = (np.zeros((0, n)) if A_rows is None
                       else np.array(A_rows, dtype=float, order="C"))
        self.f = np.zeros(n)
        # input rows to unit norm (the bank's already are) with their bounds, on every stage
        g_scale = 1.0 / np.maximum(np.sqrt(np.sum(G * G, axis=1)), 1e-300)
        g_hi = np.zeros(ni) if input_max is None else np.asarray(input_max, float) * g_scale
        g_lo = np.zeros(ni) if input_min is None else np.asarray(input_min, float) * g_scale
        self.upper = np.concatenate([np.tile(np.asarray(u_max, float), N), np.tile(g_hi, N),
                                     np.zeros(self.nc)])
        self.lower = np.concatenate([np.tile(np.asarray(u_min, float), N), np.tile(g_lo, N),
                                     np.zeros(self.nc)])
        self.upper_rows = self.upper[n + niN:]
        self.lower_rows = self.lower[n + niN:]
        # the input rows' bounds on every stage (views into upper / lower): the caller moves them
        # with the thrust (MMPC.step writes them in place, :meth:`set_input_bounds` too) and sets
        # bounds_changed so that the next solve pushes the bounds to the solver
        self.in_upper, self.in_lower = self.upper[n:n + niN], self.lower[n:n + niN]
        self._in_stored = (self.in_upper.copy(), self.in_lower.copy())
        self.thrust = None  # the thrust whose bounds the input rows hold (None: the stored ones)
        self.guard_rows = None  # the caller's guard: (lo, hi) of every input row at that thrust
        self.bounds_changed = False
        # state rows are scaled to unit norm inside the solver: a predicted angle moves by ~1e-4
        # rad per N*m, so the solver's feasibility tolerance (1e-6) must not be read in rad
        self.row_scale = np.ones(self.nc)
        self._A_scaled = np.zeros((m, n))  # [kron(I_N, G scaled); D A_rows]
        for i in range(N):
            self._A_scaled[ni * i:ni * (i + 1), NU * i:NU * (i + 1)] = G * g_scale[:, None]
        self._A_state = self._A_scaled[niN:]  # contiguous rows: products write into it
        self._A_sq = self.A_rows.copy()
        self._ones = np.ones(n)
        self._D = np.zeros((self.nc, self.nc))  # diag(row_scale): a product, not a broadcast
        self._D_diag = self._D.reshape(-1)[:: self.nc + 1]
        self._scale_rows()
        self.dirty = False  # set after a failure: the next solve starts from scratch
        self.setup_flag = 0  # the backend's setup result (< 0: it refused the data)

    def _scale_rows(self) -> None:
        if self.nc:
            sc = self.row_scale
            np.multiply(self.A_rows, self.A_rows, out=self._A_sq)
            np.dot(self._A_sq, self._ones, out=sc)  # row sums without a reduction buffer
            np.sqrt(sc, out=sc)
            np.maximum(sc, 1e-12, out=sc)
            np.divide(1.0, sc, out=sc)
            np.copyto(self._D_diag, sc)
            np.dot(self._D, self.A_rows, out=self._A_state)

    def set_input_bounds(self, thrust, lo: float = 0.0, hi: float = 0.0) -> None:
        """Bounds lo <= row <= hi (N*m) on every input row of every stage, for ``thrust``
        (N); ``thrust=None`` restores the stored bounds. The caller skips the call when
        :attr:`thrust` already is that thrust. The rows must have unit norm (a bank's do)."""
        if thrust is None:
            np.copyto(self.in_upper, self._in_stored[0])
            np.copyto(self.in_lower, self._in_stored[1])
        else:
            self.in_upper.fill(hi)
            self.in_lower.fill(lo)
            self.guard_rows = (lo, hi)
        self.thrust = thrust
        self.bounds_changed = True

    def _scale_bounds(self) -> None:
        self.upper_rows *= self.row_scale
        self.lower_rows *= self.row_scale


class DaqpQP(_QPBase):
    """One persistent DAQP workspace (``daqp.Model``), warm-started from its last active set.

    Parameters
    ----------
    H : ndarray, shape (3N, 3N)
    A_rows : ndarray, shape (nc, 3N), or None
        State rows Gamma[state_rows].
    u_min, u_max : ndarray, shape (3,)
        N*m.
    horizon : int
    settings : dict, optional
        DAQP settings (``daqp.Model().settings`` keys), e.g. ``{"iter_limit": 200}``.
    input_rows : ndarray, shape (ni, 3), optional
        Rows G of ``input_min <= G u_i <= input_max`` on every stage (the rotor limits).
    input_min, input_max : ndarray, shape (ni,), optional
        N*m.
    """

    name = "daqp"
    status_table = DAQP_STATUS

    def __init__(self, H, A_rows, u_min, u_max, horizon, settings=None, *, input_rows=None,
                 input_min=None, input_max=None):
        import daqp

        super().__init__(H, A_rows, u_min, u_max, horizon, input_rows, input_min, input_max)
        self._settings = dict(settings or {})
        self.model = daqp.Model()
        known = set(self.model.settings)
        unknown = sorted(set(self._settings) - known)
        if unknown:
            raise TypeError(f"unknown DAQP settings {unknown}; known: {sorted(known)}")
        # DAQP keeps its working set in this array: it is the warm start
        self._sense = np.zeros(self.n + self.m, dtype=np.intc)
        self.setup_flag = self._setup()
        self.push_bounds = not daqp_reads_bounds_in_place()  # pass bounds that changed in place

    def _setup(self) -> int:
        np.clip(self.upper, -_DAQP_INF, _DAQP_INF, out=self.upper)
        np.clip(self.lower, -_DAQP_INF, _DAQP_INF, out=self.lower)
        self._sense.fill(0)
        self.model.settings = self._settings
        flag, _ = self.model.setup(self.H, self.f, self._A_scaled, self.upper, self.lower,
                                   self._sense)
        self.model.settings = self._settings
        return flag

    def refresh(self) -> None:
        """Push the changed ``H`` (and ``A_rows``) into the workspace (warm start kept)."""
        if self.nc:
            self._scale_rows()
            self.model.update(H=self.H, A=self._A_scaled)
        else:
            self.model.update(H=self.H)

    def reset(self) -> None:
        """Cold start: refresh every datum and clear the active set."""
        self._sense.fill(0)
        if self.model.update(H=self.H, f=self.f, A=self._A_scaled if self.m else None,
                             bupper=self.upper, blower=self.lower, sense=self._sense) < 0:
            self._setup()
        self.dirty = False

    def solve(self):
        """Solve with the current data.

        Returns
        -------
        U : ndarray, shape (3N,), or None
            The plan (a fresh array), None when not solved.
        status : Status
            From :data:`DAQP_STATUS`.
        name : str
            Native exit flag name.
        iterations : int
        """
        model = self.model
        if self.nc:  # the caller keeps the row bounds within +-1e30 (DAQP's infinity)
            self._scale_bounds()
        if self.dirty:
            self.reset()
        elif self.nc or (self.bounds_changed and self.push_bounds):
            model.update(f=self.f, bupper=self.upper, blower=self.lower)
        else:
            model.update(f=self.f)
        self.bounds_changed = False
        x, _, flag, info = model.solve()
        entry = DAQP_STATUS.get(flag)
        if entry is None:
            entry = (f"EXIT_UNKNOWN({flag})", _FAIL)
        if entry[1] is not Status.OK:
            self.dirty = True
            return None, entry[1], entry[0], info["iterations"]
        return x, Status.OK, entry[0], info["iterations"]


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


class ClarabelQP(_QPBase):
    """One persistent Clarabel solver (interior point; no warm start).

    Same interface as :class:`DaqpQP`. ``settings``: attributes of
    ``clarabel.DefaultSettings``. Defaults tighten the tolerances to 1e-10 so both
    backends agree on the torques to 1e-6.
    """

    name = "clarabel"
    status_table = CLARABEL_STATUS

    def __init__(self, H, A_rows, u_min, u_max, horizon, settings=None, *, input_rows=None,
                 input_min=None, input_max=None):
        import clarabel

        super().__init__(H, A_rows, u_min, u_max, horizon, input_rows, input_min, input_max)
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
        n = self.n
        eye = np.eye(n)
        self._G = np.vstack([eye, -eye, self._A_scaled, -self._A_scaled])  # G U <= b
        self._b = np.zeros(2 * (n + self.m))
        self._Pcsc = _Csc(self.H, upper=True)
        self._Gcsc = _Csc(self._G)
        try:
            self._setup()
        except (ValueError, RuntimeError, TypeError, OverflowError):  # Clarabel refused the data
            self.setup_flag = -1

    def _fill_b(self) -> None:
        n, m, b = self.n, self.m, self._b
        b[:n] = self.upper[:n]
        b[n:2 * n] = -self.lower[:n]
        b[2 * n:2 * n + m] = self.upper[n:]
        b[2 * n + m:] = -self.lower[n:]

    def _setup(self) -> None:
        self._fill_b()
        self._Pcsc.data = self._Pcsc.values(self.H)
        self._G[2 * self.n:2 * self.n + self.m] = self._A_scaled
        self._G[2 * self.n + self.m:] = -self._A_scaled
        self._Gcsc.data = self._Gcsc.values(self._G)
        cones = [self._cl.NonnegativeConeT(self._b.size)]
        self._solver = self._cl.DefaultSolver(self._Pcsc, self.f, self._Gcsc, self._b, cones,
                                              self._cl_settings)

    def refresh(self) -> None:
        """Push the changed ``H`` (and ``A_rows``) into the solver."""
        if self.nc:
            self._scale_rows()
            self._G[2 * self.n:2 * self.n + self.m] = self._A_scaled
            self._G[2 * self.n + self.m:] = -self._A_scaled
            self._solver.update(P=self._Pcsc.values(self.H), A=self._Gcsc.values(self._G))
        else:
            self._solver.update(P=self._Pcsc.values(self.H))

    def reset(self) -> None:
        """Rebuild the solver from the current data."""
        self._setup()
        self.dirty = False

    def solve(self):
        """Solve with the current data; returns ``(U or None, Status, name, iterations)``."""
        if self.nc:
            self._scale_bounds()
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
SOLVERS = {"daqp": DaqpQP, "clarabel": ClarabelQP}


def make_qp(solver: str, H, A_rows, u_min, u_max, horizon, settings=None, *, input_rows=None,
            input_min=None, input_max=None):
    """A QP workspace of the named backend (``"daqp"`` or ``"clarabel"``); arguments as
    :class:`DaqpQP`."""
    try:
        cls = SOLVERS[solver]
    except KeyError:
        raise ValueError(f"unknown solver {solver!r}; choose one of {sorted(SOLVERS)}") from None
    return cls(H, A_rows, u_min, u_max, horizon, settings, input_rows=input_rows,
               input_min=input_min, input_max=input_max)
