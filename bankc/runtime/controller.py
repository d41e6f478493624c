"""Flight stage 5: ``MMPC.step(x, x_ref, thrust) -> StepResult`` (torque and status).

One step::

    thrust   -> the rotor rows' bounds at that thrust (bankc.quadrotor) on every block
    x, x_ref -> e0 = x - x_ref (angles wrapped to (-pi, pi])
             -> Selector: nearest operating point -> controller c      (selector.py)
             -> switch schedule while a switch is in progress          (softswitch.py)
             -> QP of c from its unconstrained plan V_free = K_c e0    (qp.py)
                (mode "moves": and of the controller switched from, first moves blended;
                 modes "weights"/"models": the blended QP)
             -> V, u = V[0:3]; fallback when the solver fails          (below)

Faults never raise (a wrong *shape* or *type* of x, x_ref is a programming error and
does): every returned ``u`` is finite, inside [u_min, u_max] and satisfies the bank's
input rows (the rotor limits, ``input_min <= input_rows u <= input_max``). Every torque
passes one last guard, whatever produced it: clipped into the box, then, if it violates a
row, scaled toward u = 0 (which satisfies every row, and lies in the box of any bank the
compiler writes) by the largest factor in [0, 1] that satisfies them all. Scaling, not
projection: it keeps the direction of the torque, costs a few multiplications, and for a
solved QP (rows violated at most by the solver's tolerance) changes u by that tolerance.

* non-finite x or x_ref (NaN, +-Inf), or a rate error beyond 1e6 rad/s: status
  ``INVALID_INPUT``, u = 0 clipped into [u_min, u_max] (zero torque: the equilibrium
  input of every model), no selection and no solve; the switch schedule and the
  stored plan keep their age (time still passes).
* attitude outside the envelope: the nearest controller is used; status
  ``OUTSIDE_ENVELOPE`` when the solve succeeds; ``StepResult.in_envelope`` tells in
  every case.
* measured pitch within ``bankc.quadrotor.SINGULARITY_MARGIN`` (5 deg) of +-90 deg (the
  pitch wrapped to (-180, 180] deg), where H(eta) of eq. 2 is singular: status
  ``NEAR_SINGULARITY`` when the solve succeeds (before THRUST_OUT_OF_RANGE and
  OUTSIDE_ENVELOPE, which it hides).
* thrust (N): the torques the rotors can make depend on the collective thrust they
  carry. With a bank whose ``input_limits`` is ``"rotor"`` (format 1.2) the input rows'
  bounds of every stage, and the guard's, are those of the rotor polytope at the given
  thrust (:meth:`bankc.quadrotor.Rotors.row_bounds`, any layout's rows with
  :class:`bankc.quadrotor.Multirotor`); only the QP's bounds change, so no
  solver refactorizes. Any other bank (``"fixed"``, formats 1.0/1.1) solves with its stored
  rows, and the final guard then scales the torque toward 0 into the rotor polytope of
  ``/vehicle`` at the given thrust as well, so no bank returns a torque the rotors cannot
  make at the thrust the step was told (the status is that of the solve). ``thrust=None``
  is the caller's statement that the thrust is hover: the stored (hover) bounds. A thrust the rotors cannot produce (outside ``Rotors.thrust_range``, or
  not finite) is replaced by the nearest producible one (hover for a non-finite one),
  status ``THRUST_OUT_OF_RANGE`` when the solve succeeds.
* solver failure (any code the tables in :mod:`bankc.runtime.qp` map to a fallback, the
  iteration cap included; in a switch of mode "moves", a failure of either QP):
  the remaining moves of the last solved plan, shifted (the move of stage j at j steps
  after the solve, j = 1..N-1: at most N-1 steps), status ``FALLBACK_PLAN``; after that the
  unconstrained gain of the active controller, ``clip(K0 e0)`` scaled toward 0 into the
  input rows (the guard above), status ``FALLBACK_GAIN``. A warm-started backend's failed
  workspace is reset before its next solve, so a failure does not poison later steps
  (bankc's own solver keeps nothing from one solve to the next).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from bankc.errors import BankcTypeError, ShapeError, Status
from bankc.format import NU, NX
from bankc.quadrotor import SINGULARITY_MARGIN, wrap_angle
from bankc.runtime.bank import Bank
from bankc.runtime.read import as_bank
from bankc.runtime.selector import Selector
from bankc.runtime.softswitch import FirstMoveSwitch, SoftSwitch
from bankc.runtime.workspace import (
    BlendWorkspace,
    ControllerWorkspace,
    Settings,
    StepState,
    check_options,
)

__all__ = ["MMPC", "LMPC", "StepResult", "hover_controller"]

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_HALF_PI = 0.5 * math.pi
_SING = SINGULARITY_MARGIN
_EMAX = 1e6  # largest accepted |x - x_ref| entry (rad/s): beyond it the input is absurd
_ND = np.ndarray
_F8 = np.dtype(np.float64)
_S6, _S3 = (NX,), (NU,)
_ZERO3 = (0.0, 0.0, 0.0)
_new_result = tuple.__new__


class StepResult(NamedTuple):
    """Outcome of one control step.

    Attributes
    ----------
    u : ndarray, shape (3,)
        Torques [tau_x, tau_y, tau_z] in N*m; finite, inside [u_min, u_max] and the
        input rows (the rotor limits).
    controller : int
        Active controller (the one representing the selected operating point; -1 when
        no valid state was ever seen).
    switching : bool
        A soft switch is in progress (two controllers blend).
    status : Status
        See :class:`bankc.errors.Status`.
    iterations : int
        Solver iterations (both QPs' in a switch of mode "moves"; 0 when no solve ran or
        the unconstrained plan was feasible).
    grid_point : int
        Selected operating point (-1 as for ``controller``).
    in_envelope : bool
        The attitude lies inside the bank's envelope.
    solver_status : str
        The backend's native status name (``"EXIT_OPTIMAL"``, ``"Solved"``, ...), or
        ``"not solved"``.
    """

    u: np.ndarray
    controller: int
    switching: bool
    status: Status
    iterations: int
    grid_point: int
    in_envelope: bool
    solver_status: str


def hover_controller(bank: Bank) -> int:
    """The controller whose model is linearized nearest hover (roll = pitch = 0).

    The paper's LMPC is the hover model's MPC: when hover is a representative (a bank
    built with ``reduction.pinned_deg = [[0, 0]]``), this is that controller exactly.
    Otherwise it is the representative nearest hover in roll/pitch (roll on the circle),
    which need not be the controller serving hover in flight: that one is the nearest
    representative *allowed* to serve hover (its gap to the hover model below the
    threshold, and any distance or slowdown rule met). On ``banks/tuned-odd.h5`` hover is
    served by the model of (-12, 0) deg.
    """
    points = bank.operating_points[bank.representatives]
    d = np.hypot(wrap_angle(points[:, 0]), points[:, 1])
    return int(np.argmin(d))


class MMPC:
    """Multi-model predictive attitude controller (the paper's MMPC).

    Parameters
    ----------
    bank : Bank or str or os.PathLike
        A :class:`Bank`, or the path of a bank file (loaded with :func:`load_bank`).
    solver : {"bankc", "daqp", "clarabel"}
        QP backend: bankc's own dual active-set solver (what the exported C runs), DAQP or
        Clarabel. One workspace per controller (plus one for the paper's blended QPs).
    lam : float, optional
        Soft-switching lambda in [0, 1]; default: the bank's.
    mode : {"weights", "models", "moves"}, optional
        Soft-switching mode; default: the bank's.
    hysteresis : float, optional
        Selection hysteresis in rad; default: the bank's.
    solver_settings : dict, optional
        Backend settings (bankc: ``primal_tol``, ``zero_tol``, ``iter_limit``; DAQP:
        ``daqp.Model().settings`` keys; Clarabel: ``DefaultSettings`` attributes). Unknown
        keys raise.
    backend : {"python", "c"}
        ``"c"``: the same step compiled from ``bankc export`` (needs cffi and a C
        compiler; see :class:`bankc.export.cbackend.CMMPC`). Backends other than
        ``"python"`` are found through the entry-point group ``bankc.backends`` (the full
        distribution registers ``"c"``), so the flight runtime imports no code generator.
    trust : optional
        With a path: the trusted public keys the bank must be signed by, as
        :func:`load_bank`'s ``trust`` (refused with a Bank already loaded).

    Notes
    -----
    Soft switching (:mod:`bankc.runtime.softswitch`): in mode "moves" a switch solves the
    QPs of both controllers and blends their first moves with the first stage of the
    paper's schedule. In the paper's modes the QP of the blended horizon is built and solved
    in its own workspace: in mode "weights" only P, Q, R are blended and the prediction model
    is the new controller's (when every controller has the same P, Q, R, that QP is the new
    controller's own, so its workspace is used directly); in mode "models" A, B are blended
    too. A switch that starts while another is in progress blends from the blend in use
    (see the module).

    Attributes ``bank``, ``solver``, ``lam``, ``mode``, ``hysteresis``, ``horizon`` and
    ``n_controllers`` hold the configuration.

    Examples
    --------
    >>> ctl = MMPC(load_bank("bank.h5"))                 # doctest: +SKIP
    >>> res = ctl.step(x, [roll_d, pitch_d, yaw_d])      # doctest: +SKIP
    >>> res.u                                            # doctest: +SKIP
    """

    def __new__(cls, *args, backend: str = "python", **kwargs):
        if backend != "python" and cls is MMPC:  # a registered backend (module docstring)
            cls = _backend(backend)
        return super().__new__(cls)

    def __init__(self, bank, *, solver: str = "bankc", lam: float | None = None,
                 mode: str | None = None, hysteresis: float | None = None,
                 solver_settings: dict | None = None, backend: str = "python", trust=None):
        if backend != "python":
            raise ValueError(f"backend {backend!r} is MMPC's only (LMPC and subclasses run in Python)")
        self.bank = bank = as_bank(bank, trust)
        lam, mode, hysteresis = check_options(bank, lam, mode, hysteresis)
        self.settings = st = Settings.of(bank, solver=solver, lam=lam, mode=mode, hysteresis=hysteresis)
        self._selector = Selector(bank, hysteresis)
        if mode == "moves":
            self._switch = FirstMoveSwitch(st.horizon, lam)
        else:
            self._switch = SoftSwitch(st.n_controllers, st.horizon, lam)
            self._switch.compute_weights = st.blend
        opts = dict(solver_settings or {})
        self.workspaces = [ControllerWorkspace.build(bank, c, st, opts) for c in range(st.n_controllers)]
        self.blend = BlendWorkspace(bank, st, self._switch.weights, opts) if st.blend else None
        self.state = StepState.new(st)

    # --- configuration (the settings' values) ----------------------------------------------
    solver = property(lambda self: self.settings.solver, doc="QP backend.")
    lam = property(lambda self: self.settings.lam, doc="Soft-switching lambda.")
    mode = property(lambda self: self.settings.mode, doc="Soft-switching mode.")
    hysteresis = property(lambda self: self.settings.hysteresis, doc="Selection hysteresis, rad.")
    horizon = property(lambda self: self.settings.horizon, doc="N.")
    n_controllers = property(lambda self: self.settings.n_controllers, doc="Mr.")

    @property
    def steps(self) -> int:
        """Number of :meth:`step` calls since construction or :meth:`reset`."""
        return self.state.k + 1

    @property
    def active_controller(self) -> int:
        """Controller chosen last (-1 before the first valid state)."""
        return self._switch.active

    def reset(self) -> None:
        """Forget the past: no switch in progress, no plan, cold solver workspaces."""
        self.state.k = -1
        self.state.plan = None
        self._restore_input_bounds()
        self._selector.reset()
        self._switch.reset()
        for w in self.workspaces:
            w.qp.dirty = True
        if self.blend is not None:
            self.blend.qp.dirty = True

    def step(self, x, x_ref, thrust=None) -> StepResult:
        """One control step.

        Parameters
        ----------
        x : array_like, shape (6,)
            [roll, pitch, yaw (rad), p, q, r (rad/s)].
        x_ref : array_like, shape (3,) or (6,)
            Desired [roll, pitch, yaw] in rad, optionally followed by desired
            [p, q, r] in rad/s (default 0).
        thrust : float, optional
            Collective thrust (N) the torque will be mixed with; None: hover (m g) with the
            stored bounds (module docstring).

        Returns
        -------
        StepResult

        Raises
        ------
        ShapeError
            x or x_ref has the wrong length.
        BankcTypeError
            x or x_ref is not a sequence of numbers, or thrust is not a number.
        """
        st, ss = self.settings, self.state
        k = ss.k = ss.k + 1
        if (type(x) is _ND and type(x_ref) is _ND and x.dtype is _F8 and x_ref.dtype is _F8
                and x.shape == _S6 and (x_ref.shape == _S3 or x_ref.shape == _S6)):
            xl = x.tolist()
            rl = x_ref.tolist()
            if len(rl) == 3:
                rl += _ZERO3
        else:
            xl, rl = self._inputs(x, x_ref)
        # e0 = x - x_ref, angle errors wrapped to (-pi, pi]
        e0 = _PI - ((_PI - (xl[0] - rl[0])) % _TWO_PI)
        e1 = _PI - ((_PI - (xl[1] - rl[1])) % _TWO_PI)
        e2 = _PI - ((_PI - (xl[2] - rl[2])) % _TWO_PI)
        e3, e4, e5 = xl[3] - rl[3], xl[4] - rl[4], xl[5] - rl[5]
        if not (-_EMAX <= e3 <= _EMAX and -_EMAX <= e4 <= _EMAX and -_EMAX <= e5 <= _EMAX
                and -_EMAX <= e0 + e1 + e2 <= _EMAX):  # False for NaN; angles are wrapped
            return self._invalid()
        e = ss.e
        e[0], e[1], e[2], e[3], e[4], e[5] = e0, e1, e2, e3, e4, e5

        # select (roll wrapped, pitch as given) and advance the switch schedule
        m, c, inside = self._selector.select(_PI - ((_PI - xl[0]) % _TWO_PI), xl[1])
        switching = self._switch.update(k, c)
        thrust_bad = False
        if thrust is None:
            if ss.thrust is not None:
                self._restore_input_bounds()
            guard = st.guard_stored
        else:
            t_lo, t_hi = st.thrust_range
            if type(thrust) is float and t_lo <= thrust <= t_hi:
                T = thrust
            else:
                T, thrust_bad = self._thrust(thrust)
            if T != ss.thrust:  # Rotors.bound_rule at T, inlined: (a - T s) k on every rotor row
                bounds = [((a_lo - T * slope) * k_row, (a_hi - T * slope) * k_row)
                          for a_lo, a_hi, slope, k_row in st.thrust_rule]
                if st.thrust_aware:  # the QP's input rows are the rotor rows: their bounds at T
                    in_lo, in_hi = self._in_bounds
                    ni = len(bounds)
                    in_lo.reshape(-1, ni)[:] = [b[0] for b in bounds]  # every block alike
                    in_hi.reshape(-1, ni)[:] = [b[1] for b in bounds]
                    ss.guard_at_thrust = tuple((*g, lo, hi) for g, (lo, hi) in zip(st.in_rows, bounds))
                else:  # the guard: the stored rows and the rotor polytope at T
                    ss.guard_at_thrust = st.guard_stored + tuple(
                        (*g, lo, hi) for g, (lo, hi) in zip(st.rotor_rows, bounds))
                ss.thrust = T
            guard = ss.guard_at_thrust

        if switching and st.first_moves:  # blended first moves (softswitch.FirstMoveSwitch)
            V, status, name, iters = self._solve(self.workspaces[c], rl)
            if status is Status.OK:
                a = self._switch.alpha
                Vs, status, name, its = self._solve(self.workspaces[self._switch.source], rl)
                iters += its
                if status is Status.OK:
                    V = a * Vs + (1.0 - a) * V
        elif switching and st.blend:
            qp, K, Phi_rows = self.blend.build_qp(c)
            V, status, name, iters = self._solve_qp(qp, K, Phi_rows, rl)
        else:
            V, status, name, iters = self._solve(self.workspaces[c], rl)

        if status is Status.OK:
            u0, u1, u2 = V[:3].tolist()
            if math.isfinite(u0 + u1 + u2):
                ss.plan, ss.plan_k = V, k
            else:  # a backend that reports success with NaN: its workspace starts afresh
                status, name = Status.FALLBACK_PLAN, name + " (non-finite)"
                self.workspaces[c].qp.dirty = True
                if self.blend is not None:
                    self.blend.qp.dirty = True
        if status is not Status.OK:
            u0, u1, u2, status = self._fallback(c, k)
        elif -_SING < abs(_PI - ((_PI - xl[1]) % _TWO_PI)) - _HALF_PI < _SING:  # |pitch| near 90 deg
            status = Status.NEAR_SINGULARITY
        elif thrust_bad:
            status = Status.THRUST_OUT_OF_RANGE
        elif not inside:
            status = Status.OUTSIDE_ENVELOPE
        # the last guard (module docstring): into the box, then scaled into the input rows (and, for
        # a bank that is not thrust-aware flown at a thrust, into the rotor rows at that thrust)
        lo0, lo1, lo2, hi0, hi1, hi2 = st.u_box
        u0 = u0 if lo0 <= u0 <= hi0 else (lo0 if u0 < lo0 else hi0)
        u1 = u1 if lo1 <= u1 <= hi1 else (lo1 if u1 < lo1 else hi1)
        u2 = u2 if lo2 <= u2 <= hi2 else (lo2 if u2 < lo2 else hi2)
        if guard:  # (): a box-only bank without a thrust
            s = 1.0
            for g0, g1, g2, rlo, rhi in guard:
                v = g0 * u0 + g1 * u1 + g2 * u2
                if v > rhi:  # then v > 0, as rhi >= 0
                    t = rhi / v
                    if t < s:
                        s = t
                elif v < rlo:  # then v < 0
                    t = rlo / v
                    if t < s:
                        s = t
            if s < 1.0:
                u0 *= s
                u1 *= s
                u2 *= s
        u = np.array((u0, u1, u2))
        return _new_result(StepResult, (u, c, switching, status, iters, m, inside, name))

    # --- internals ----------------------------------------------------------------------------
    @property
    def _in_bounds(self):
        return self.state.input_bounds(self.settings)

    def _restore_input_bounds(self) -> None:
        """The input rows back at their stored (hover) bounds."""
        st, ss = self.settings, self.state
        in_lo, in_hi = ss.input_bounds(st)
        nb = st.n_blocks
        in_lo[:] = np.tile(st.in_stored[0], nb)
        in_hi[:] = np.tile(st.in_stored[1], nb)
        ss.thrust = None

    def _solve(self, w, rl):
        return self._solve_qp(w.qp, w.K, w.Phi_rows, rl)

    def _solve_qp(self, qp, K, Phi_rows, rl):
        """Solve one controller's QP from its unconstrained plan K e0 (and the state rows'
        bounds for this step's e0 and reference: ``state_min - c <= X[rows] <= state_max - c``,
        c = Phi[rows] e0 + x_ref[rows % 6])."""
        st, ss = self.settings, self.state
        if st.nc:
            xr = ss.xref
            xr[0], xr[1], xr[2], xr[3], xr[4], xr[5] = rl[0], rl[1], rl[2], rl[3], rl[4], rl[5]
            crow = Phi_rows @ ss.e + xr[st.state_comp]
            s_lo, s_hi = ss.state_bounds(st)
            np.subtract(st.state_max, crow, out=s_hi)
            np.subtract(st.state_min, crow, out=s_lo)
            np.clip(s_hi, -1e30, 1e30, out=s_hi)
            np.clip(s_lo, -1e30, 1e30, out=s_lo)
        return qp.solve(K @ ss.e, ss.lower, ss.upper)

    def _fallback(self, c: int, k: int):
        """(u0, u1, u2, status) of a failed solve: the shifted previous plan for at most
        N - 1 steps, else the unconstrained first move K0 e0 of controller ``c``."""
        st, ss = self.settings, self.state
        j = k - ss.plan_k
        if ss.plan is not None and 1 <= j < st.horizon:
            b = st.stage_block[j]
            u0, u1, u2 = ss.plan[NU * b:NU * b + NU].tolist()
            status = Status.FALLBACK_PLAN
        else:
            u0, u1, u2 = (self.workspaces[c].K0 @ ss.e).tolist()
            status = Status.FALLBACK_GAIN
        if not math.isfinite(u0 + u1 + u2):  # cannot happen with a valid bank; be sure
            u0, u1, u2 = st.u_safe
        return u0, u1, u2, status

    def _inputs(self, x, x_ref):
        try:
            nx, nr = len(x), len(x_ref)
        except TypeError:
            raise BankcTypeError(
                f"x and x_ref must be sequences of numbers, got {type(x).__name__}, "
                f"{type(x_ref).__name__}") from None
        if nx != NX:
            raise ShapeError(f"x: wrong length; expected 6 instead of {nx}")
        if nr != 3 and nr != NX:
            raise ShapeError(f"x_ref: wrong length; expected 3 or 6 instead of {nr}")
        try:
            if type(x) is np.ndarray:
                if x.ndim != 1 or x.dtype.kind not in "fiu":
                    raise TypeError
                xl = x.tolist()
            else:
                xl = [float(v) for v in x]
            if type(x_ref) is np.ndarray:
                if x_ref.ndim != 1 or x_ref.dtype.kind not in "fiu":
                    raise TypeError
                rl = x_ref.tolist()
            else:
                rl = [float(v) for v in x_ref]
        except (TypeError, ValueError):
            raise BankcTypeError("x and x_ref must be 1-D sequences of real numbers") from None
        if nr == 3:
            rl += _ZERO3
        return xl, rl

    def _thrust(self, thrust) -> tuple[float, bool]:
        """(the producible thrust used, whether ``thrust`` had to be replaced)."""
        try:
            T = float(thrust)
        except (TypeError, ValueError):
            raise BankcTypeError(f"thrust must be a real number or None, got {type(thrust).__name__}") from None
        t_lo, t_hi = self.settings.thrust_range
        if t_lo <= T <= t_hi:
            return T, False
        if T != T or T in (math.inf, -math.inf):
            return self.settings.hover_thrust, True
        return (t_lo if T < t_lo else t_hi), True

    def _invalid(self) -> StepResult:
        return StepResult(np.array(self.settings.u_safe), self._switch.active, False, Status.INVALID_INPUT, 0,
                          self._selector.grid_point, False, "not solved")


#: The entry-point group where other distributions register MMPC backends (name -> class).
BACKEND_GROUP = "bankc.backends"


def _backend(name: str):
    """The MMPC subclass registered as backend ``name`` (raises ValueError if none is)."""
    from importlib.metadata import entry_points

    found = [ep for ep in entry_points(group=BACKEND_GROUP) if ep.name == name]
    if not found:
        known = sorted({"python"} | {ep.name for ep in entry_points(group=BACKEND_GROUP)})
        raise ValueError(f"unknown backend {name!r}; choose one of {', '.join(map(repr, known))} "
                         "(\"c\" comes with the full bankc distribution)")
    return found[0].load()


class LMPC(MMPC):
    """The paper's LMPC baseline: one controller for the whole envelope.

    Parameters
    ----------
    bank : Bank or str or os.PathLike
        Any bank; only one of its controllers is used.
    controller : int, optional
        Which one; default :func:`hover_controller` (the representative linearized nearest
        hover: the hover model itself when hover is pinned in the bank).
    trust : optional
        As for :class:`MMPC`.
    **kwargs
        As for :class:`MMPC`.
    """

    def __init__(self, bank, *, controller: int | None = None, trust=None, **kwargs):
        bank = as_bank(bank, trust)
        c = hover_controller(bank) if controller is None else int(controller)
        self.source_controller = c
        super().__init__(bank.single(c), **kwargs)
