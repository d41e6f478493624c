"""What a build config is: the validated dataclasses of stage 1, one per TOML table.

They are made by :func:`bankc.compile.config.parse_config` (through
:mod:`bankc.compile.config_parse`) and read by every later stage; a value in them has been
checked where it entered, so the stages trust it. :meth:`BuildConfig.to_toml`
(:mod:`bankc.compile.config_toml`) gives the complete text stored in a bank.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from bankc.compile import config_checks as checks
from bankc.compile import config_toml
from bankc.compile.reduce import METHODS
from bankc.quadrotor import GRAVITY, Multirotor, Rotors

__all__ = [
    "REDUCTION_METHODS",
    "VehicleConfig",
    "EnvelopeConfig",
    "GapConfig",
    "UncertaintyConfig",
    "MpcConfig",
    "ReductionConfig",
    "SwitchingConfig",
    "BuildConfig",
]


@dataclass(frozen=True)
class VehicleConfig:
    """Vehicle parameters (paper section IV).

    Attributes
    ----------
    mass : float
        m in kg.
    inertia : ndarray, shape (3, 3)
        J in kg*m^2 (symmetric positive definite).
    arm_length : float
        l in m.
    k_thrust, k_torque : float
        kT in N*s^2/rad^2 and kQ in N*m*s^2/rad^2 (eq. 3).
    rotor_speed_min, rotor_speed_max : float
        Rotor speed limits in rad/s.
    torque_bounds : ndarray, shape (3,) or None
        Explicit symmetric torque bounds in N*m; None derives them from the rotor limits.
    torque_limits_kind : {"mixer", "box"}
        Config key ``vehicle.torque_limits``: which box :meth:`torque_limits` gives beside
        the rotor rows of :meth:`torque_polytope`, which every bank carries (the exact set
        of torques the rotors make at the commanded thrust). "mixer": a box that never
        cuts the rows; "box": the smaller one-axis-at-a-time box. Always "box" with
        explicit ``torque_bounds``.
    layout : str
        ``vehicle.layout``: a preset of :data:`bankc.quadrotor.LAYOUTS` ("plus", eq. 3, by
        default), or "rotors" for the explicit ``vehicle.rotors``.
    rotor_positions : ndarray, shape (n, 2), or None
        [px, py] of each rotor in m (body x forward, y right); None for "plus".
    rotor_moment_ratios : ndarray, shape (n,), or None
        km of each rotor in m (yaw torque per thrust, > 0 counter-clockwise); None for "plus".
    """

    mass: float
    inertia: np.ndarray
    arm_length: float
    k_thrust: float
    k_torque: float
    rotor_speed_min: float = 0.0
    rotor_speed_max: float = 700.0
    torque_bounds: np.ndarray | None = None
    torque_limits_kind: str = "mixer"
    layout: str = "plus"
    rotor_positions: np.ndarray | None = None
    rotor_moment_ratios: np.ndarray | None = None

    @property
    def rotors(self) -> Rotors | Multirotor:
        """The rotors and their speed limits (:mod:`bankc.quadrotor`): eq. 3's "+"
        :class:`~bankc.quadrotor.Rotors`, or the layout's :class:`~bankc.quadrotor.Multirotor`."""
        return Rotors.of(self)

    @property
    def hover_thrust(self) -> float:
        """m g in N."""
        return self.mass * GRAVITY

    @property
    def hover_rotor_speed_sq(self) -> float:
        """Omega_h^2 in rad^2/s^2: each of the n rotors carrying m g / n."""
        return self.rotors.level(self.hover_thrust)

    def torque_limits(self) -> np.ndarray:
        """Symmetric per-axis torque bounds [tau_x, tau_y, tau_z]_max in N*m (the QP's box).

        Explicit ``torque_bounds`` if given. Otherwise through the rotors of eq. 3
        (:class:`bankc.quadrotor.Rotors`):

        * "mixer": the outer box of the rotor polytope over every thrust the rotors can
          produce (:meth:`~bankc.quadrotor.Rotors.torque_extent_any_thrust`), so the box
          never cuts the polytope at the commanded thrust: the rows alone decide;
        * "box": one axis at a time at hover thrust
          (:meth:`~bankc.quadrotor.Rotors.box_rule`), a smaller box inside the polytope.

        Every kind is used together with the rotor rows of :meth:`torque_polytope`.

        Returns
        -------
        ndarray, shape (3,)
        """
        if self.torque_bounds is not None:
            return np.asarray(self.torque_bounds, dtype=float)
        if self.torque_limits_kind == "box":
            return self.rotors.box_rule(self.hover_thrust)
        return self.rotors.torque_extent_any_thrust()

    def torque_polytope(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The rotor rows on one torque u = [tau_x, tau_y, tau_z] at hover: lo <= G u <= hi.

        G is thrust-independent; lo, hi are the signed distances (N*m) from u = 0 to the
        faces at hover thrust (:meth:`bankc.quadrotor.Rotors.row_bounds`). The runtime moves
        them with the commanded thrust.

        Returns
        -------
        G : ndarray, shape (ni, 3)
            Unit rows (4 for eq. 3; the facets of the layout's polytope otherwise).
        lo, hi : ndarray, shape (ni,)
            N*m.
        """
        rotors = self.rotors
        lo, hi = rotors.row_bounds(self.hover_thrust)
        return rotors.rows(), lo, hi


def _evenly(lo: float, hi: float, n: int) -> np.ndarray:
    """n values evenly spaced over the closed range [lo, hi]; one value: the midpoint."""
    return np.array([0.5 * (lo + hi)]) if n == 1 else np.linspace(lo, hi, n)


@dataclass(frozen=True)
class EnvelopeConfig:
    """Operating-point envelope.

    Attributes
    ----------
    roll_deg, pitch_deg : tuple of float
        Closed ranges in degrees (grid mode).
    roll_count, pitch_count : int
        Grid counts.
    points_deg : ndarray, shape (M, 2) or None
        Explicit [roll, pitch] list in degrees (list mode; the grid fields are unused).
    """

    roll_deg: tuple = (-60.0, 60.0)
    roll_count: int = 10
    pitch_deg: tuple = (-60.0, 60.0)
    pitch_count: int = 10
    points_deg: np.ndarray | None = None

    @property
    def roll_periodic(self) -> bool:
        """A grid whose roll range spans the full circle (it wraps)."""
        return self.points_deg is None and (self.roll_deg[1] - self.roll_deg[0]) >= 360.0

    def axes_deg(self) -> tuple[np.ndarray, np.ndarray]:
        """Grid roll and pitch values in degrees (grid mode).

        A periodic roll grid is ``-180 + 360 (k + 1) / n``, k = 0..n-1 (no duplicate at
        +-180); otherwise each axis is evenly spaced over its closed range (one value: the
        midpoint).
        """
        n = self.roll_count
        roll = -180.0 + 360.0 * (np.arange(n) + 1.0) / n if self.roll_periodic else _evenly(*self.roll_deg, n)
        return roll, _evenly(*self.pitch_deg, self.pitch_count)

    def operating_points_deg(self) -> np.ndarray:
        """[roll, pitch] of every operating point in degrees, shape (M, 2); a grid is roll-major."""
        if self.points_deg is not None:
            return np.asarray(self.points_deg, dtype=float)
        roll, pitch = self.axes_deg()
        rr, pp = np.meshgrid(roll, pitch, indexing="ij")
        return np.column_stack([rr.ravel(), pp.ravel()])


@dataclass(frozen=True)
class GapConfig:
    """Gap analysis: metric, solver, threshold delta_th."""

    metric: str = "nugap"
    solver: str = "sdp"
    threshold: float = 0.2
    #: Skip pairs the triangle inequality proves to be >= threshold (bounds stored instead).
    prune: bool = False
    #: Pivot models for the pruning bounds; 0 = automatic (about sqrt of the model count).
    pivots: int = 0


@dataclass(frozen=True)
class UncertaintyConfig:
    """Plant-parameter scenarios: scale factors of the inertia J and of the mass m.

    Every grid point gets ``inertia_count * mass_count`` scenario models; a controller
    must lie within the gap threshold of every scenario of each point it serves.
    Scale factors are spaced evenly over each closed range (count 1: the midpoint).
    The mass does not enter the attitude model of eq. 5; it moves the hover thrust and
    with it the rotor room, so the controllers keep the tightest torque limits over the
    mass scenarios.
    """

    inertia_scale: tuple = (1.0, 1.0)
    inertia_count: int = 1
    mass_scale: tuple = (1.0, 1.0)
    mass_count: int = 1

    @property
    def n_scenarios(self) -> int:
        """S."""
        return self.inertia_count * self.mass_count

    def scenarios(self) -> np.ndarray:
        """Scale factors, shape (S, 2): [inertia_scale, mass_scale], inertia-major."""
        ii, mm = np.meshgrid(_evenly(*self.inertia_scale, self.inertia_count),
                             _evenly(*self.mass_scale, self.mass_count), indexing="ij")
        return np.column_stack([ii.ravel(), mm.ravel()])


#: Values of ``reduction.method``: the methods of :mod:`bankc.compile.reduce`.
REDUCTION_METHODS = METHODS


@dataclass(frozen=True)
class ReductionConfig:
    """Stage 5, the reduction (``[reduction]``; :func:`bankc.compile.reduce.reduce_bank`).

    Attributes
    ----------
    method : {"exact", "greedy", "sequential", "none"}
        Minimum cover, greedy cover, the paper's rule in grid order, or no reduction.
    time_limit_s : float
        Seconds the exact method's set-cover MILP may take (0: until proven optimal).
    pinned_deg : tuple of (roll, pitch)
        Operating points (deg) that are always representatives, e.g. hover.
    max_distance_deg : float
        A point may be served only by a representative within this roll/pitch distance
        (deg, roll on the circle when it wraps); 0: no cap.
    max_slowdown : float
        A point may be served only by a representative whose first-move gain K0, on the
        point's own model, gives a slowest closed-loop time constant at most this factor
        above the one of the point's own controller; 0: no such rule.
    """

    method: str = "exact"
    time_limit_s: float = 0.0
    pinned_deg: tuple = ()
    max_distance_deg: float = 0.0
    max_slowdown: float = 0.0


@dataclass(frozen=True)
class MpcConfig:
    """MPC of eq. 8-9.

    Attributes
    ----------
    horizon : int
        N.
    Q, R : ndarray, shapes (6, 6), (3, 3)
        As written in the config (:attr:`Q_weighted` applies ``yaw_weight``).
    P : ndarray, shape (6, 6), or the string "dare" (infinite-horizon terminal cost)
    roll_bounds_deg, pitch_bounds_deg : tuple or None
        Optional bounds on predicted absolute roll / pitch, degrees.
    yaw_weight : float
        Tilt priority: the yaw-angle error is weighted by ``yaw_weight`` (its quadratic
        weight in Q and an explicit P by ``yaw_weight**2``), as PX4 scales the yaw error by
        MC_YAW_WEIGHT: yaw does not move the thrust vector. 1: the weights as written.
    move_blocks : tuple of int or None
        Lengths of the blocks over which the N moves are held constant (they add up to N;
        :mod:`bankc.mpc`); None: every move free.
    """

    horizon: int = 5
    Q: np.ndarray = field(default_factory=lambda: np.diag([10.0, 10, 10, 150, 150, 150]))
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    P: object = field(default_factory=lambda: np.diag([10.0, 10, 10, 150, 150, 150]))
    roll_bounds_deg: tuple | None = None
    pitch_bounds_deg: tuple | None = None
    yaw_weight: float = 1.0
    move_blocks: tuple | None = None

    @property
    def Q_weighted(self) -> np.ndarray:
        """Q with the yaw-angle row and column scaled by ``yaw_weight``, shape (6, 6)."""
        return _yaw_scaled(self.Q, self.yaw_weight)

    @property
    def P_weighted(self):
        """P likewise (``"dare"`` stays ``"dare"``: it follows the weighted Q)."""
        return self.P if isinstance(self.P, str) else _yaw_scaled(self.P, self.yaw_weight)


def _yaw_scaled(W: np.ndarray, w: float) -> np.ndarray:
    S = np.ones(6)
    S[2] = w
    return W * np.outer(S, S)


@dataclass(frozen=True)
class SwitchingConfig:
    """Soft switching (section III-D): lambda, blending mode, selection hysteresis (deg)."""

    lam: float = 0.5
    mode: str = "models"
    hysteresis_deg: float = 0.0


@dataclass(frozen=True)
class BuildConfig:
    """A validated build config."""

    vehicle: VehicleConfig
    envelope: EnvelopeConfig = EnvelopeConfig()
    sample_time: float = 0.004
    gap: GapConfig = GapConfig()
    reduction: ReductionConfig = ReductionConfig()
    mpc: MpcConfig = MpcConfig()
    switching: SwitchingConfig = SwitchingConfig()
    uncertainty: UncertaintyConfig | None = None
    source: str = "<embedded paper config>"

    def vehicle_scenarios(self) -> list:
        """The vehicle of every uncertainty scenario (the nominal vehicle alone without one)."""
        if self.uncertainty is None:
            return [self.vehicle]
        v = self.vehicle
        return [replace(v, inertia=v.inertia * si, mass=v.mass * sm)
                for si, sm in self.uncertainty.scenarios()]

    def with_overrides(self, *, solver=None, threshold=None, metric=None, method=None, prune=None):
        """A copy with CLI-level overrides applied (and validated)."""
        cfg = self
        if prune is not None:
            cfg = replace(cfg, gap=replace(cfg.gap, prune=bool(prune)))
        if solver is not None:
            checks.enum("gap.solver", solver, ("sdp", "hamiltonian"))
            cfg = replace(cfg, gap=replace(cfg.gap, solver=solver))
        if metric is not None:
            checks.enum("gap.metric", metric, ("nugap", "gap"))
            cfg = replace(cfg, gap=replace(cfg.gap, metric=metric))
        if threshold is not None:
            checks.open_unit("gap.threshold", threshold)
            cfg = replace(cfg, gap=replace(cfg.gap, threshold=float(threshold)))
        if method is not None:
            checks.enum("reduction.method", method, REDUCTION_METHODS)
            cfg = replace(cfg, reduction=replace(cfg.reduction, method=method))
        return cfg

    def to_dict(self) -> dict:
        """The complete config (defaults filled in) as plain TOML-able data."""
        return config_toml.config_tables(self)

    def to_toml(self) -> str:
        """The complete config as canonical TOML text (stable key order, repr floats)."""
        return config_toml.dump_toml(self.to_dict())

