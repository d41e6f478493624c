"""The attitude-controller interface of the evaluation, the MPC settings shared by the
MPC-type controllers, and the adapter that plugs ``bankc.runtime`` into the harness.

Every attitude controller of the comparison (MMPC, LMPC, NMPC, INDI, SMC) looks the same
to :func:`bankc.sim.harness.simulate`:

* ``name`` (str) and ``sample_time`` (s) attributes;
* ``reset()`` before a run;
* ``step(t, x, x_ref, thrust) -> tau``: x = [roll, pitch, yaw, p, q, r] (rad, rad/s) as
  measured, x_ref the same layout (the set point), thrust the collective thrust (N) the
  mixer will be asked for with tau, tau the commanded body torque, shape (3,), N*m. The
  torques the rotors can make depend on that thrust (:mod:`bankc.quadrotor`).

Two optional hooks, used when present:

* ``observe(tau_applied)``: before each step after the first, the harness passes the
  torque the rotors actually produced over the last interval (after the mixer and its
  limits, and the motor lag if any). INDI needs it; the others do not define it.
* ``last_info``: a dict of scalars describing the last step (solver status, model index,
  iterations); the harness logs it.

The harness measures the wall time of every ``step`` call itself, so compute time is
measured the same way for all controllers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from bankc.errors import BankcValueError, ShapeError
from bankc.quadrotor import Rotors, wrap_angle
from bankc.sim.vehicle import Vehicle

__all__ = [
    "AttitudeController",
    "MPCSettings",
    "RuntimeController",
    "tuning_kind",
    "wrap_angle",
]


def tuning_kind(u_max) -> str:
    """Which gain table of the INDI / SMC baselines fits a torque box.

    ``"realistic-yaw"`` when the yaw bound is below the roll bound (a realistic kQ),
    ``"paper"`` otherwise (the printed kQ makes yaw torque nearly unbounded).

    Parameters
    ----------
    u_max : array_like, shape (3,)
        Upper torque bounds, N*m.
    """
    u_max = np.asarray(u_max, dtype=float)
    return "realistic-yaw" if u_max[2] < u_max[0] else "paper"


@runtime_checkable
class AttitudeController(Protocol):
    """What the harness needs from an attitude controller (see the module docstring)."""

    name: str
    sample_time: float

    def reset(self) -> None:
        """Forget all internal state (previous solution, filters)."""

    def step(self, t: float, x: np.ndarray, x_ref: np.ndarray, thrust: float) -> np.ndarray:
        """Torque command in N*m, shape (3,), for state x and set point x_ref, shape (6,), at
        collective thrust ``thrust`` (N)."""


def _default_q():
    return np.diag([10.0, 10.0, 10.0, 150.0, 150.0, 150.0])


@dataclass(frozen=True)
class MPCSettings:
    """Horizon, sample time, weights and input set of the MPC of eq. 8-9.

    The NMPC baseline uses exactly these, so it differs from the linear MPC only in its
    prediction model. Defaults are the paper's (section IV) with the torque box of the
    vehicle (:meth:`bankc.sim.vehicle.Vehicle.torque_limits`).

    Attributes
    ----------
    horizon : int
        N.
    sample_time : float
        Ts in s.
    Q, P : ndarray, shape (6, 6)
        Stage and terminal state weights on e = x - x_ref (angles wrapped).
    R : ndarray, shape (3, 3)
        Input weight on tau (N*m).
    u_min, u_max : ndarray, shape (3,)
        Torque bounds in N*m.
    roll_bounds, pitch_bounds : tuple of float or None
        Optional bounds (rad) on the predicted absolute roll / pitch, steps 1..N.
    input_rows : ndarray, shape (ni, 3)
        Rotor-limit rows on every u_i: ``input_min <= input_rows @ u_i <= input_max``
        (the bank's ``/controllers/input_rows``; ni = 0 for a torque box only).
    input_min, input_max : ndarray, shape (ni,)
        N*m, the bounds when no thrust is given (hover).
    rotors : Rotors or None
        When set, ``input_rows`` are ``rotors.rows()`` and :meth:`input_bounds` moves their
        bounds with the commanded thrust (the bank's ``/controllers@input_limits = "rotor"``).
    """

    horizon: int = 5
    sample_time: float = 0.004
    Q: np.ndarray = field(default_factory=_default_q)
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    P: np.ndarray = field(default_factory=_default_q)
    u_min: np.ndarray = field(default_factory=lambda: -Vehicle().torque_limits())
    u_max: np.ndarray = field(default_factory=lambda: Vehicle().torque_limits())
    roll_bounds: tuple | None = None
    pitch_bounds: tuple | None = None
    input_rows: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    input_min: np.ndarray = field(default_factory=lambda: np.zeros(0))
    input_max: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rotors: Rotors | None = None

    def __post_init__(self):
        for name, shape in (("Q", (6, 6)), ("P", (6, 6)), ("R", (3, 3)),
                            ("u_min", (3,)), ("u_max", (3,))):
            a = np.array(getattr(self, name), dtype=float)
            if a.shape != shape:
                raise ShapeError(f"MPCSettings.{name}: expected shape {shape}, got {a.shape}")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        rows = np.array(self.input_rows, dtype=float).reshape(-1, 3)
        ni = rows.shape[0]
        for name in ("input_min", "input_max"):
            a = np.array(getattr(self, name), dtype=float).reshape(-1)
            if a.shape != (ni,):
                raise ShapeError(f"MPCSettings.{name}: expected shape ({ni},), got {a.shape}")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        rows.setflags(write=False)
        object.__setattr__(self, "input_rows", rows)
        if int(self.horizon) != self.horizon or self.horizon < 1:
            raise BankcValueError(f"MPCSettings.horizon must be an integer >= 1, got {self.horizon!r}")
        if not self.sample_time > 0:
            raise BankcValueError(f"MPCSettings.sample_time must be > 0 s, got {self.sample_time!r}")
        if np.any(self.u_min >= self.u_max):
            raise BankcValueError(
                f"MPCSettings: need u_min < u_max on every axis, got {self.u_min} and {self.u_max}"
            )
        if self.rotors is not None and (rows.shape != self.rotors.rows().shape
                                        or not np.allclose(rows, self.rotors.rows())):
            raise BankcValueError("MPCSettings: with rotors, input_rows must be rotors.rows()")

    def input_bounds(self, thrust: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the input rows at collective thrust ``thrust`` (N), each shape (ni,).

        The stored (hover) bounds without a thrust or without :attr:`rotors`; otherwise the
        rotor polytope at the thrust, clamped to what the rotors can produce.
        """
        if thrust is None or self.rotors is None:
            return self.input_min, self.input_max
        t_lo, t_hi = self.rotors.thrust_range
        return self.rotors.row_bounds(min(max(float(thrust), t_lo), t_hi))

    @classmethod
    def for_vehicle(cls, vehicle, **changes) -> MPCSettings:
        """The paper's settings with the torque box of ``vehicle`` (at hover thrust) and its
        rotor polytope (thrust-aware)."""
        t = vehicle.torque_limits()
        rotors = vehicle.rotors
        lo, hi = rotors.row_bounds(vehicle.hover_thrust)
        return cls(**{"u_min": -t, "u_max": t, "input_rows": rotors.rows(), "input_min": lo,
                      "input_max": hi, "rotors": rotors, **changes})

    @classmethod
    def from_bank(cls, bank, controller: int | None = None) -> MPCSettings:
        """Settings of one controller of a loaded bank (``bankc.runtime.Bank``).

        Parameters
        ----------
        bank : Bank
        controller : int, optional
            Controller index; default: the LMPC's (:func:`bankc.runtime.hover_controller`).
        """
        from bankc.runtime import hover_controller

        c = hover_controller(bank) if controller is None else int(controller)
        bounds = {}
        rows = np.asarray(bank.state_rows, dtype=int)
        for axis, name in ((0, "roll_bounds"), (1, "pitch_bounds")):
            sel = rows % 6 == axis
            if np.any(sel):  # absolute bounds on predicted roll / pitch (eq. 9's set X)
                bounds[name] = (float(np.max(bank.state_min[sel])), float(np.min(bank.state_max[sel])))
        return cls(
            horizon=bank.horizon, sample_time=bank.sample_time, Q=bank.Q[c], R=bank.R[c], P=bank.P[c],
            u_min=bank.u_min, u_max=bank.u_max, input_rows=bank.input_rows, input_min=bank.input_min,
            input_max=bank.input_max, rotors=bank.rotors if bank.input_limits == "rotor" else None,
            **bounds,
        )


class RuntimeController:
    """Adapter from a ``bankc.runtime`` controller (MMPC or LMPC) to the harness interface.

    Parameters
    ----------
    runtime : object
        Has ``step(x, x_ref, thrust)`` returning a result with ``.u`` (torque, shape (3,), N*m),
        ``.status`` and ``.controller``; ``reset()`` is called if it exists.
    name : str
        Label in results and plots, e.g. ``"MMPC"``.
    sample_time : float, optional
        Ts in s; default ``runtime.bank.sample_time``.
    """

    def __init__(self, runtime, name: str, sample_time: float | None = None):
        self.runtime = runtime
        self.name = name
        if sample_time is None:
            bank = getattr(runtime, "bank", None)
            if bank is None:
                raise BankcValueError(
                    f"RuntimeController {name!r}: sample_time not given and the runtime has no bank"
                )
            sample_time = bank.sample_time
        self.sample_time = float(sample_time)
        self.last_info: dict = {}

    def reset(self) -> None:
        reset = getattr(self.runtime, "reset", None)
        if callable(reset):
            reset()
        self.last_info = {}

    def step(self, t: float, x: np.ndarray, x_ref: np.ndarray, thrust: float | None = None) -> np.ndarray:
        result = self.runtime.step(x, x_ref, thrust)
        self.last_info = {
            "status": int(getattr(result, "status", -1)),
            "controller": int(getattr(result, "controller", -1)),
        }
        return np.asarray(result.u, dtype=float)
