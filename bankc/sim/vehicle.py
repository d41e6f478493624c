"""The simulated vehicle: mass, inertia, rotor coefficients and rotor speed limits.

The defaults are the paper's vehicle (section IV) with the rotor limits of the embedded
build config ``bankc/data/paper.toml``, so the plant and the bank describe one vehicle:

=====================  ==================  ===================================================
quantity               value               source / reason
=====================  ==================  ===================================================
m                      0.65 kg             paper
J                      diag(0.021, 0.023,  paper
                       0.032) kg m^2
l                      0.225 m             paper
kT                     1.22e-5 N s^2       paper
kQ                     6.89e-5 N m s^2     paper as printed (kQ/kT = 5.6 m, see below)
Omega_min              0 rad/s             not in the paper; rotors may stop (paper.toml)
Omega_max              700 rad/s           not in the paper; thrust-to-weight 3.75 (paper.toml)
motor time constant    0 s (ideal)         paper models no motor lag
=====================  ==================  ===================================================

The printed kQ makes yaw torque almost free: at hover one rotor pair can move by
Omega_h^2 = 1.31e5 rad^2/s^2, i.e. 4 kQ Omega_h^2 = 36 N m of yaw torque against 0.72 N m
of roll torque. Typical quadrotors have kQ/kT between 0.01 and 0.06 m.
:meth:`Vehicle.realistic_yaw` keeps everything else and sets kQ = 0.016 m * kT
(1.95e-7 N m s^2, a 10-inch propeller), which limits yaw torque to 0.10 N m at hover; use it
to see what the motors really allow in yaw.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from bankc.errors import BankcValueError, ShapeError
from bankc.quadrotor import GRAVITY, Multirotor, Rotors

__all__ = ["GRAVITY", "REALISTIC_YAW_ARM", "Vehicle"]

#: kQ/kT in m used by :meth:`Vehicle.realistic_yaw`.
REALISTIC_YAW_ARM = 0.016


@dataclass(frozen=True)
class Vehicle:
    """Physical parameters of the quadrotor.

    Attributes
    ----------
    mass : float
        m in kg.
    inertia : ndarray, shape (3, 3)
        J in kg*m^2, symmetric positive definite (the paper's is diagonal).
    arm_length : float
        l in m.
    k_thrust : float
        kT in N*s^2/rad^2, T_i = kT Omega_i^2.
    k_torque : float
        kQ in N*m*s^2/rad^2 (eq. 3).
    rotor_speed_min, rotor_speed_max : float
        Omega_min, Omega_max in rad/s.
    motor_time_constant : float
        First-order rotor speed lag in s; 0 means the rotors follow the command at once.
    gravity : float
        g in m/s^2; 0 gives a free rigid body (tests of the conservation laws).
    rotor_positions, rotor_moment_ratios : ndarray, shapes (n, 2), (n,), or None
        Any other rotor layout (:class:`bankc.quadrotor.Multirotor`: [px, py] in m, km in
        m); None: the "+" rotors of eq. 3.
    """

    mass: float = 0.65
    inertia: np.ndarray = field(default_factory=lambda: np.diag([0.021, 0.023, 0.032]))
    arm_length: float = 0.225
    k_thrust: float = 1.22e-5
    k_torque: float = 6.89e-5
    rotor_speed_min: float = 0.0
    rotor_speed_max: float = 700.0
    motor_time_constant: float = 0.0
    gravity: float = GRAVITY
    rotor_positions: np.ndarray | None = None
    rotor_moment_ratios: np.ndarray | None = None

    def __post_init__(self):
        J = np.array(self.inertia, dtype=float)
        if J.shape == (3,):
            J = np.diag(J)
        if J.shape != (3, 3):
            raise ShapeError(f"Vehicle.inertia: expected shape (3, 3) or (3,), got {J.shape}")
        if not np.allclose(J, J.T) or np.any(np.linalg.eigvalsh(J) <= 0):
            raise BankcValueError("Vehicle.inertia must be symmetric positive definite")
        J.setflags(write=False)
        object.__setattr__(self, "inertia", J)
        if (self.rotor_positions is None) != (self.rotor_moment_ratios is None):
            raise BankcValueError("Vehicle: rotor_positions and rotor_moment_ratios come together")
        if self.rotor_positions is not None:
            pos = np.array(self.rotor_positions, dtype=float)
            km = np.array(self.rotor_moment_ratios, dtype=float)
            if pos.ndim != 2 or pos.shape[1] != 2 or pos.shape[0] < 4 or km.shape != (pos.shape[0],):
                raise ShapeError(f"Vehicle: expected rotor_positions (n >= 4, 2) and rotor_moment_ratios "
                                 f"(n,), got {pos.shape} and {km.shape}")
            for name, a in (("rotor_positions", pos), ("rotor_moment_ratios", km)):
                a.setflags(write=False)
                object.__setattr__(self, name, a)
        for name in ("mass", "arm_length", "k_thrust", "k_torque", "rotor_speed_max"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise BankcValueError(f"Vehicle.{name} must be finite and > 0, got {value!r}")
        if not (0.0 <= self.rotor_speed_min < self.rotor_speed_max):
            raise BankcValueError(
                f"Vehicle: need 0 <= rotor_speed_min < rotor_speed_max, got "
                f"{self.rotor_speed_min!r} and {self.rotor_speed_max!r}"
            )
        if not (self.motor_time_constant >= 0 and np.isfinite(self.motor_time_constant)):
            raise BankcValueError(
                f"Vehicle.motor_time_constant must be >= 0 s, got {self.motor_time_constant!r}"
            )
        if not (self.gravity >= 0 and np.isfinite(self.gravity)):
            raise BankcValueError(f"Vehicle.gravity must be >= 0 m/s^2, got {self.gravity!r}")
        h = self.hover_rotor_speed_sq
        if self.gravity > 0 and not (self.rotor_speed_min**2 < h < self.rotor_speed_max**2):
            raise BankcValueError(
                f"Vehicle: the rotors cannot hover: hover speed {np.sqrt(h):.1f} rad/s must lie "
                f"strictly between {self.rotor_speed_min:g} and {self.rotor_speed_max:g} rad/s"
            )

    @classmethod
    def paper(cls) -> Vehicle:
        """The paper's vehicle with kQ as printed and the rotor limits of ``paper.toml``."""
        return cls()

    @classmethod
    def realistic_yaw(cls, **changes) -> Vehicle:
        """The paper's vehicle with kQ = 0.016 m * kT (realistic yaw authority)."""
        base = cls(**changes)
        return replace(base, k_torque=REALISTIC_YAW_ARM * base.k_thrust)

    @classmethod
    def from_config(cls, config, **changes) -> Vehicle:
        """Build from any object with the attributes of ``bankc.compile.config.VehicleConfig``.

        Parameters
        ----------
        config : object
            Has ``mass``, ``inertia``, ``arm_length``, ``k_thrust``, ``k_torque``,
            ``rotor_speed_min``, ``rotor_speed_max`` and optionally ``rotor_positions``,
            ``rotor_moment_ratios`` (a ``VehicleConfig``, or the vehicle
            group of a bank read by ``bankc.runtime``).
        **changes
            Extra fields, e.g. ``motor_time_constant``.
        """
        names = ("mass", "inertia", "arm_length", "k_thrust", "k_torque",
                 "rotor_speed_min", "rotor_speed_max")
        values = {n: getattr(config, n) for n in names}
        for name in ("rotor_positions", "rotor_moment_ratios"):  # absent: the "+" rotors
            values[name] = getattr(config, name, None)
        values.update(changes)
        return cls(**values)

    def with_inertia_scale(self, scale) -> Vehicle:
        """A copy with J scaled per axis (robustness runs: plant vs controller mismatch).

        Parameters
        ----------
        scale : float or array_like, shape (3,)
            Factor on each principal axis, J' = S J S with S = diag(sqrt(scale)).
        """
        s = np.sqrt(np.broadcast_to(np.asarray(scale, float), (3,)))
        return replace(self, inertia=np.diag(s) @ self.inertia @ np.diag(s))

    @property
    def rotors(self) -> Rotors | Multirotor:
        """The rotors with their speed limits (mixing, polytope, allocation)."""
        return Rotors.of(self)

    @property
    def hover_thrust(self) -> float:
        """m g in N."""
        return self.mass * self.gravity

    @property
    def hover_rotor_speed_sq(self) -> float:
        """Omega_h^2 in rad^2/s^2: each of the n rotors carrying m g / n."""
        return self.rotors.level(self.hover_thrust)

    @property
    def rotor_speed_sq_bounds(self) -> tuple[float, float]:
        """(Omega_min^2, Omega_max^2) in rad^2/s^2."""
        return self.rotors.speed_sq_bounds

    def torque_limits(self) -> np.ndarray:
        """Per-axis torque box one axis at a time at hover thrust, N*m, shape (3,).

        The "box" rule of :meth:`bankc.quadrotor.Rotors.box_rule` (the config's
        ``torque_limits = "box"``): the baselines' default saturation box, used together
        with the rotor polytope at the commanded thrust.
        """
        return self.rotors.box_rule(self.hover_thrust)
