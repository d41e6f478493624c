"""RotorPy as an outside evaluation plant: bankc's attitude loop flown under RotorPy's own
position loop, mixer, motors, aerodynamics and wind.

RotorPy (PyPI ``rotorpy``, UPenn) is imported inside the functions only, so importing
this module needs nothing beyond bankc. A flight, as a RotorPy user would fly it::

    RotorPy trajectory -> SE3Control (position part) -> R_des, collective thrust T
        -> x_ref = ZYX Euler angles of R_des, x = ZYX Euler angles and body rates
        -> MMPC.step(x, x_ref, T) at the bank's rate (250 Hz), held between ticks
        -> cmd_ctbm {T, body moment} -> RotorPy's mixer -> rotor speeds -> Multirotor

One section per stage:

* vehicle: :func:`vehicle_facts` reads a RotorPy parameter dict into
  :class:`RotorPyVehicle` (the true rotor geometry, motor lag) and
  :meth:`RotorPyVehicle.build_config` writes a bankc build config for it. bankc's config
  knows the "+" layout of eq. 3 only; for an X frame it gets the "+" stand-in with arm
  d / sqrt(2), whose torque set lies inside the X frame's at zero yaw torque
  (:meth:`RotorPyVehicle.plus_stand_in`).
* frames: :func:`rotation_from_quat`, :func:`attitude_state`, :func:`EulerInputs`: RotorPy
  keeps q = [x, y, z, w] (scalar last), body to world, z up; bankc's Euler angles are
  those of :mod:`bankc.sim.plant`, R = Rz(yaw) Ry(pitch) Rx(roll), also z up, so the
  angles carry over without a sign change.
* wind: :func:`dryden_wind`, RotorPy's numpy Dryden gusts without torch, on a seeded
  random stream of their own.
* adapter: :class:`BankcAttitudeLoop`, a controller with RotorPy's interface
  (``update(t, state, flat_output) -> control dict``); :class:`HeldSE3` runs RotorPy's
  SE3Control itself at a chosen rate (the diagnostic of equal rates).
* runner: :func:`run_case` flies one trajectory with one controller and returns
  :class:`CaseResult` (errors, saturation, switching, step times, divergence).
"""

from __future__ import annotations

import ast
import enum
import functools
import importlib.util
import math
import time
import types
import warnings
from dataclasses import dataclass, field

import numpy as np

from bankc.errors import BankcValueError
from bankc.quadrotor import GRAVITY, Rotors
from bankc.sim.plant import euler_from_rotation, rotation_matrix

__all__ = [
    "DEFAULT_SIM_RATE",
    "RotorPyVehicle",
    "vehicle_facts",
    "rotation_from_quat",
    "euler_from_quat",
    "attitude_state",
    "rotation_angle",
    "EulerInputs",
    "ThrustDirectionInputs",
    "dryden_wind",
    "WindSpec",
    "TrajectorySpec",
    "trajectories",
    "BankcAttitudeLoop",
    "HeldSE3",
    "StepLog",
    "Stop",
    "CaseResult",
    "initial_state",
    "run_case",
]

#: Hz: RotorPy's simulation rate in the runner; a multiple of 250 Hz, and the rate its
#: Dryden gust model's ``dt`` defaults to (1/500 s).
DEFAULT_SIM_RATE = 500

_SQRT_HALF = math.sqrt(0.5)

# ---- vehicle --------------------------------------------------------------------------


@dataclass(frozen=True)
class RotorPyVehicle:
    """What bankc needs from a RotorPy vehicle, the rotor geometry as it is.

    Attributes
    ----------
    mass : float
        kg.
    inertia : ndarray, shape (3, 3)
        kg*m^2, about the centre of mass, body axes.
    rotor_positions : ndarray, shape (n, 3)
        m, body frame (x forward, y left, z up), in the parameter file's rotor order.
    spin_directions : ndarray, shape (n,)
        +1 / -1: the sign of each rotor's yaw moment, ``k_m Omega^2`` about body z.
    k_eta : float
        Thrust coefficient, N*s^2/rad^2 (T_i = k_eta Omega_i^2).
    k_m : float
        Yaw moment coefficient, N*m*s^2/rad^2.
    rotor_speed_min, rotor_speed_max : float
        rad/s.
    tau_m : float
        Motor time constant, s (first-order rotor speed lag).
    layout : {"x", "+"}
        "x": every rotor on a diagonal (|x| = |y|); "+": every rotor on a body axis.
    arm_length : float
        d, m: the distance of every rotor from the centre of mass.
    """

    mass: float
    inertia: np.ndarray
    rotor_positions: np.ndarray
    spin_directions: np.ndarray
    k_eta: float
    k_m: float
    rotor_speed_min: float
    rotor_speed_max: float
    tau_m: float
    layout: str
    arm_length: float

    @property
    def plus_arm_length(self) -> float:
        """Arm of the "+" stand-in, m: d / sqrt(2) for an X frame, d for a "+" frame.

        An X frame's rotors sit at (+-c, +-c) with c = d / sqrt(2). At zero yaw torque its
        (tau_x, tau_y) set at a thrust is a square turned by 45 deg; the "+" frame's with
        arm c is the axis-aligned square whose corners touch its edges: the largest
        "+" set inside it. On one axis alone the stand-in has half the X frame's torque.
        """
        return self.arm_length * _SQRT_HALF if self.layout == "x" else self.arm_length

    def plus_stand_in(self) -> Rotors:
        """The "+" rotors of eq. 3 that bankc's config can describe (see
        :attr:`plus_arm_length`)."""
        return Rotors(self.plus_arm_length, self.k_eta, self.k_m, self.rotor_speed_min,
                      self.rotor_speed_max)

    def mixer_matrix(self) -> np.ndarray:
        """[T, tau_x, tau_y, tau_z] = M f for rotor thrusts f (N), the true geometry:
        tau = sum r_i x (0, 0, f_i) + spin_i (k_m / k_eta) f_i e3. Shape (4, n)."""
        r = self.rotor_positions
        ratio = self.k_m / self.k_eta
        return np.vstack([np.ones(len(r)), r[:, 1], -r[:, 0], ratio * self.spin_directions])

    def vehicle_config(self) -> dict:
        """The ``[vehicle]`` table of a bankc build config: the "+" stand-in."""
        J = self.inertia
        inertia = np.diag(J).tolist() if np.allclose(J, np.diag(np.diag(J))) else J.tolist()
        return {"mass": self.mass, "inertia": inertia, "arm_length": self.plus_arm_length,
                "k_thrust": self.k_eta, "k_torque": self.k_m,
                "rotor_speed_min": self.rotor_speed_min, "rotor_speed_max": self.rotor_speed_max,
                "torque_limits": "mixer"}

    def build_config(self, tuning: dict) -> dict:
        """A bankc build config (dict) for this vehicle.

        Parameters
        ----------
        tuning : dict
            Every table except ``vehicle`` (envelope, model, gap, reduction, mpc, switching),
            e.g. those of ``examples/flight.toml``; copied, not changed.

        Returns
        -------
        dict
            ``{"vehicle": self.vehicle_config(), **tuning}``.
        """
        if "vehicle" in tuning:
            raise BankcValueError("build_config: tuning must not hold a [vehicle] table")
        return {"vehicle": self.vehicle_config(),
                **{k: (dict(v) if isinstance(v, dict) else v) for k, v in tuning.items()}}


def vehicle_facts(quad_params: dict) -> RotorPyVehicle:
    """Read a RotorPy vehicle parameter dict (``rotorpy.vehicles.*_params.quad_params``).

    Parameters
    ----------
    quad_params : dict
        RotorPy's keys: mass, Ixx ... Iyz, num_rotors, rotor_pos (dict of 3-vectors),
        rotor_directions, k_eta, k_m, rotor_speed_min, rotor_speed_max, tau_m.

    Returns
    -------
    RotorPyVehicle

    Raises
    ------
    BankcValueError
        Not four rotors in one plane at one distance on the diagonals or the axes, or the
        spin directions do not alternate around the frame.
    """
    p = quad_params
    J = np.array([[p["Ixx"], p["Ixy"], p["Ixz"]], [p["Ixy"], p["Iyy"], p["Iyz"]],
                  [p["Ixz"], p["Iyz"], p["Izz"]]], dtype=float)
    r = np.array([np.asarray(v, dtype=float) for v in p["rotor_pos"].values()])
    spin = np.asarray(p["rotor_directions"], dtype=float)
    if int(p["num_rotors"]) != 4 or r.shape != (4, 3) or spin.shape != (4,):
        raise BankcValueError(f"vehicle_facts: bankc flies quadrotors; got {p['num_rotors']} rotors")
    d = np.hypot(r[:, 0], r[:, 1])
    scale = float(d.max())
    if not (np.allclose(d, scale, rtol=1e-6) and np.allclose(r[:, 2], 0.0, atol=1e-9 * scale)):
        raise BankcValueError(f"vehicle_facts: the rotors must lie in the body xy plane at one "
                              f"distance from the centre of mass; got distances {d.tolist()} m")
    ax, ay = np.abs(r[:, 0]), np.abs(r[:, 1])
    if np.allclose(ax, ay, rtol=1e-6):
        layout = "x"
    elif np.all(np.isclose(ax, 0.0, atol=1e-9 * scale) | np.isclose(ay, 0.0, atol=1e-9 * scale)):
        layout = "+"
    else:
        raise BankcValueError("vehicle_facts: the rotors are neither on the diagonals (X) nor on "
                              "the axes (+)")
    order = np.argsort(np.arctan2(r[:, 1], r[:, 0]))  # around the frame
    if not np.all(spin[order] * np.roll(spin[order], 1) < 0):
        raise BankcValueError(f"vehicle_facts: neighbouring rotors must spin opposite ways; got "
                              f"{spin.tolist()}")
    return RotorPyVehicle(
        mass=float(p["mass"]), inertia=J, rotor_positions=r, spin_directions=spin,
        k_eta=float(p["k_eta"]), k_m=float(p["k_m"]), rotor_speed_min=float(p["rotor_speed_min"]),
        rotor_speed_max=float(p["rotor_speed_max"]), tau_m=float(p["tau_m"]), layout=layout,
        arm_length=scale)


# ---- frames ---------------------------------------------------------------------------


def rotation_from_quat(q) -> np.ndarray:
    """Body-to-world rotation matrix of a RotorPy quaternion [x, y, z, w] (scalar last).

    Returns
    -------
    ndarray, shape (3, 3)
    """
    x, y, z, w = (float(v) for v in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return rotation_matrix(np.array([w, x, y, z]) / n)


def euler_from_quat(q) -> np.ndarray:
    """bankc's [roll, pitch, yaw] (rad, R = Rz(yaw) Ry(pitch) Rx(roll)) of a RotorPy
    quaternion [x, y, z, w]."""
    return euler_from_rotation(rotation_from_quat(q))


def attitude_state(state: dict) -> np.ndarray:
    """bankc's x = [roll, pitch, yaw, p, q, r] of a RotorPy state dict (``q``, ``w``: body
    rates in body axes, as bankc's). Shape (6,), rad and rad/s."""
    return np.concatenate([euler_from_quat(state["q"]), np.asarray(state["w"], dtype=float)])


def rotation_angle(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle of the rotation R_a^T R_b, rad in [0, pi]: the attitude error of R_b from R_a
    in any coordinates."""
    c = 0.5 * (float(np.trace(R_a.T @ R_b)) - 1.0)
    return math.acos(max(-1.0, min(1.0, c)))


class EulerInputs:
    """How the adapter turns an attitude and its set point into the runtime's (x, x_ref):
    the ZYX Euler angles the banks are linearized in (eq. 5), body rates.

    This is the seam for other attitude coordinates. A rotation-error form (Lee et al.;
    RotorPy's SE3Control and PX4 use e_R = vee(R_d^T R - R^T R_d) / 2, in which the
    linearized attitude dynamics are the same at every attitude) would return
    x = [e_R, omega - R^T R_d omega_d] and x_ref = 0; the runtime would then need the
    selection attitude (roll, pitch) apart from the error, which ``MMPC.step`` today reads
    from x[0:2], and banks linearized in e_R.
    """

    def __call__(self, R: np.ndarray, omega: np.ndarray, R_des: np.ndarray,
                 omega_des: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x, x_ref), each shape (6,): [roll, pitch, yaw] of R, R_des and the body rates."""
        x = np.concatenate([euler_from_rotation(R), omega])
        x_ref = np.concatenate([euler_from_rotation(R_des), omega_des])
        return x, x_ref


class ThrustDirectionInputs(EulerInputs):
    """Another Euler reference for the same desired thrust direction: bankc's own position
    loop's (:mod:`bankc.sim.position`). The desired body z axis b3_d = R_d e3 is kept;
    roll_d, pitch_d are its ZYX angles in the frame turned by the *measured* yaw, and
    yaw_d is the heading SE3Control was given (c1 = b2_d x e3 normalized, as its b2_d is
    normal to c1). SE3Control's R_d expressed in ZYX angles instead carries a yaw that
    swings with the tilt direction (its heading rule is not eq. 1's).
    """

    def __call__(self, R, omega, R_des, omega_des):
        x = np.concatenate([euler_from_rotation(R), omega])
        b3, b2 = R_des[:, 2], R_des[:, 1]
        yaw = x[2]
        cy, sy = math.cos(yaw), math.sin(yaw)
        fx, fy = cy * b3[0] + sy * b3[1], -sy * b3[0] + cy * b3[1]
        pitch_des = math.atan2(fx, b3[2])
        roll_des = math.atan2(-fy, math.hypot(fx, b3[2]))
        yaw_des = math.atan2(-b2[0], b2[1])
        return x, np.array([roll_des, pitch_des, yaw_des, *omega_des])


# ---- wind -----------------------------------------------------------------------------


@functools.lru_cache(maxsize=1)
def _dryden_code():
    """RotorPy's numpy Dryden classes, compiled from its installed source.

    ``rotorpy/wind/dryden_utils.py`` imports torch at module level (for its batched
    classes) and ``dryden_winds.py`` builds torch tensors in default arguments, so neither
    imports without torch. Its numpy classes ``GustModelBase`` and ``DrydenWind`` use
    numpy only: their class definitions are taken from the module's syntax tree and
    compiled under the module's file name, nothing else of the file runs.
    """
    spec = importlib.util.find_spec("rotorpy.wind.dryden_utils")
    if spec is None or spec.origin is None:
        raise ModuleNotFoundError("rotorpy is not installed", name="rotorpy")
    with open(spec.origin, encoding="utf-8") as f:
        source = f.read()
    with warnings.catch_warnings():  # its plotting demo has an invalid escape sequence
        warnings.simplefilter("ignore", SyntaxWarning)
        warnings.simplefilter("ignore", DeprecationWarning)
        tree = ast.parse(source, filename=spec.origin)
    wanted = {"GustModelBase", "DrydenWind"}
    body = [n for n in tree.body if isinstance(n, ast.ClassDef) and n.name in wanted]
    if {n.name for n in body} != wanted:
        raise ImportError(f"{spec.origin} no longer defines {sorted(wanted)}")
    return compile(ast.Module(body=body, type_ignores=[]), spec.origin, "exec")


class _SeededNumpy(types.ModuleType):
    """numpy, except that ``random`` is a RandomState of its own: the gust filters draw
    ``np.random.uniform`` each step, and RotorPy's IMU and motion-capture models draw from
    the global stream too; this way the wind depends on its seed only."""

    def __init__(self, seed: int):
        super().__init__("numpy")
        self.random = np.random.RandomState(seed)

    def __getattr__(self, name):
        return getattr(np, name)


@dataclass(frozen=True)
class WindSpec:
    """RotorPy's Dryden gust model (``rotorpy.wind.dryden_winds.DrydenGust``'s arguments).

    Attributes
    ----------
    avg_wind : tuple of 3 floats
        Mean wind, m/s, world frame.
    sig_wind : tuple of 3 floats
        RotorPy's turbulence intensity parameter per axis (m/s in its docstring; the
        gust velocity's standard deviation it gives is far smaller, measure it).
    altitude : float
        m.
    seed : int
        Seed of the gusts' random stream.
    """

    avg_wind: tuple = (0.0, 0.0, 0.0)
    sig_wind: tuple = (1.0, 1.0, 1.0)
    altitude: float = 2.0
    seed: int = 0


def dryden_wind(spec: WindSpec, dt: float):
    """A RotorPy wind profile (``update(t, position) -> wind``, m/s, world frame) of
    RotorPy's own numpy ``DrydenWind``, advanced by ``dt`` per call as its
    ``DrydenGust`` does, without importing torch (see :func:`_dryden_code`).

    Parameters
    ----------
    spec : WindSpec
    dt : float
        s: the simulation step (RotorPy calls the profile once per step).
    """
    namespace = {"np": _SeededNumpy(int(spec.seed)), "__name__": "rotorpy.wind.dryden_utils"}
    exec(_dryden_code(), namespace)  # the class definitions only
    a, s = spec.avg_wind, spec.sig_wind
    wind = namespace["DrydenWind"](a[0], a[1], a[2], s[0], s[1], s[2], spec.altitude)

    class DrydenGustProfile:
        def update(self, t, position):
            return wind.getWind(dt)

    return DrydenGustProfile()


# ---- trajectories -----------------------------------------------------------------------


@dataclass(frozen=True)
class TrajectorySpec:
    """A RotorPy trajectory of the campaign.

    Attributes
    ----------
    name : str
    description : str
    duration : float
        s flown.
    make : callable
        () -> a RotorPy trajectory (``update(t) -> flat outputs``).
    """

    name: str
    description: str
    duration: float
    make: object


def _circle(radius, freq):
    from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
    return ThreeDCircularTraj(center=np.zeros(3), radius=np.asarray(radius, float),
                              freq=np.asarray(freq, float))


def _lissajous():
    from rotorpy.trajectories.lissajous_traj import TwoDLissajous
    return TwoDLissajous(A=1.0, B=1.0, a=2.0, b=1.0, height=0.0)


#: Waypoints of the minimum-snap flight, m.
MINSNAP_WAYPOINTS = ((0.0, 0.0, 0.0), (1.5, 0.0, 0.5), (1.5, 1.5, 1.0), (0.0, 1.5, 0.5),
                     (0.0, 0.0, 0.0))


def _minsnap():
    from rotorpy.trajectories.minsnap import MinSnap
    return MinSnap(points=np.array(MINSNAP_WAYPOINTS), v_avg=2.0, verbose=False)


def trajectories(quick: bool = False) -> dict:
    """The campaign's trajectories, name -> :class:`TrajectorySpec`.

    ``circle``: RotorPy's ``ThreeDCircularTraj`` as it comes (radius 1 m on x, y and z,
    0.2 Hz); ``lissajous``: ``TwoDLissajous(A=1, B=1, a=2, b=1)``, a figure eight;
    ``minsnap``: ``MinSnap`` through :data:`MINSNAP_WAYPOINTS` at 2 m/s average;
    ``fast-circle``: a level circle of 1 m at 0.5 Hz (9.9 m/s^2 centripetal, ~45 deg of
    tilt from the feed-forward alone). ``quick`` flies 0.5 s of each.
    """
    specs = [
        TrajectorySpec("circle", "ThreeDCircularTraj, r = (1, 1, 1) m, 0.2 Hz", 10.0,
                       functools.partial(_circle, (1.0, 1.0, 1.0), (0.2, 0.2, 0.2))),
        TrajectorySpec("lissajous", "TwoDLissajous A = B = 1 m, a = 2, b = 1 rad/s", 2 * math.pi,
                       _lissajous),
        TrajectorySpec("minsnap", "MinSnap through 5 waypoints, v_avg = 2 m/s", 4.5, _minsnap),
        TrajectorySpec("fast-circle", "level circle r = 1 m at 0.5 Hz", 6.0,
                       functools.partial(_circle, (1.0, 1.0, 0.0), (0.5, 0.5, 0.0))),
    ]
    out = {}
    for s in specs:
        if quick:
            s = TrajectorySpec(s.name, s.description, 0.5, s.make)
        out[s.name] = s
    return out


# ---- adapter ----------------------------------------------------------------------------


class _Held:
    """A controller with RotorPy's interface that computes at ticks of ``sample_time`` and
    holds its command in between (zero-order hold; RotorPy calls ``update`` every
    simulation step)."""

    def __init__(self, sample_time: float):
        self.sample_time = float(sample_time)
        self.ticks = 0
        self._held = None

    def update(self, t, state, flat_output) -> dict:
        """RotorPy's controller call: the command for time t (s)."""
        if self._held is None or t >= self.ticks * self.sample_time - 1e-9:
            self._held = self._compute(t, state, flat_output)
            self.ticks += 1
        return self._held

    def _compute(self, t, state, flat_output) -> dict:
        raise NotImplementedError


class HeldSE3(_Held):
    """RotorPy's SE3Control, run at ``sample_time`` and held (the same rate as bankc's loop).

    Parameters
    ----------
    quad_params : dict
    sample_time : float
        s.
    """

    name = "SE3"

    def __init__(self, quad_params: dict, sample_time: float):
        from rotorpy.controllers.quadrotor_control import SE3Control
        super().__init__(sample_time)
        self.se3 = SE3Control(quad_params)

    def _compute(self, t, state, flat_output) -> dict:
        return self.se3.update(t, state, flat_output)


@dataclass
class StepLog:
    """What the adapter records at every tick (lists, one entry per bankc step).

    Attributes
    ----------
    t : list of float
        s.
    thrust : list of float
        N, the collective thrust the step was given (SE3's).
    x, x_ref : list of ndarray
        The runtime's inputs, shape (6,) each.
    u : list of ndarray
        N*m, the torque commanded.
    controller : list of int
    status : list of str
        ``Status`` names.
    iterations : list of int
        Solver iterations of the step.
    cpu_ns, wall_ns : list of int
        Thread CPU time and wall time of the ``step`` call alone, ns.
    position_cpu_ns : list of int
        Thread CPU time of the SE3Control update of the same tick, ns (a yardstick
        measured in the same run).
    """

    t: list = field(default_factory=list)
    thrust: list = field(default_factory=list)
    x: list = field(default_factory=list)
    x_ref: list = field(default_factory=list)
    u: list = field(default_factory=list)
    controller: list = field(default_factory=list)
    status: list = field(default_factory=list)
    iterations: list = field(default_factory=list)
    cpu_ns: list = field(default_factory=list)
    wall_ns: list = field(default_factory=list)
    position_cpu_ns: list = field(default_factory=list)


class BankcAttitudeLoop(_Held):
    """bankc's attitude controller under RotorPy's SE3 position loop, as a RotorPy controller.

    At every tick of the bank's sample time: SE3Control's update gives the desired
    rotation R_d (``cmd_q``) and the collective thrust T (``cmd_thrust``, the desired force
    on the current body z axis); ``inputs`` turns (R, omega, R_d, omega_d) into the
    runtime's (x, x_ref), omega_d = (0, 0, yaw rate of the trajectory) as SE3Control uses;
    ``controller.step(x, x_ref, T)`` gives the torque. The returned command is RotorPy's
    ``cmd_ctbm`` (``cmd_thrust``, ``cmd_moment``; ``cmd_q`` for the record), so
    RotorPy's mixer allocates the rotors. Fly it with ``Multirotor(...,
    control_abstraction="cmd_ctbm")``.

    Parameters
    ----------
    quad_params : dict
        The RotorPy vehicle (SE3Control's model).
    controller : MMPC or LMPC
        A bankc runtime controller; its bank's sample time is the loop's.
    name : str
    inputs : callable, optional
        (R, omega, R_d, omega_d) -> (x, x_ref); default :class:`EulerInputs`.

    Attributes
    ----------
    log : StepLog
    """

    def __init__(self, quad_params: dict, controller, name: str = "bankc", inputs=None):
        from rotorpy.controllers.quadrotor_control import SE3Control
        super().__init__(float(controller.bank.sample_time))
        self.position = SE3Control(quad_params)
        self.controller = controller
        self.name = name
        self.inputs = EulerInputs() if inputs is None else inputs
        self.log = StepLog()

    def _compute(self, t, state, flat_output) -> dict:
        p0 = time.thread_time_ns()
        se3 = self.position.update(t, state, flat_output)
        p1 = time.thread_time_ns()
        thrust = float(se3["cmd_thrust"])
        R, R_des = rotation_from_quat(state["q"]), rotation_from_quat(se3["cmd_q"])
        omega = np.asarray(state["w"], dtype=float)
        omega_des = np.array([0.0, 0.0, float(flat_output["yaw_dot"])])
        x, x_ref = self.inputs(R, omega, R_des, omega_des)
        c0, w0 = time.thread_time_ns(), time.perf_counter_ns()
        res = self.controller.step(x, x_ref, thrust)
        w1, c1 = time.perf_counter_ns(), time.thread_time_ns()
        log = self.log
        log.t.append(float(t))
        log.thrust.append(thrust)
        log.x.append(x)
        log.x_ref.append(x_ref)
        log.u.append(res.u)
        log.controller.append(int(res.controller))
        log.status.append(res.status.name)
        log.iterations.append(int(res.iterations))
        log.cpu_ns.append(c1 - c0)
        log.wall_ns.append(w1 - w0)
        log.position_cpu_ns.append(p1 - p0)
        return {"cmd_thrust": thrust, "cmd_moment": res.u, "cmd_q": np.asarray(se3["cmd_q"], float)}


# ---- runner -------------------------------------------------------------------------------


class Stop(str, enum.Enum):
    """Why the runner stopped a flight early (RotorPy's own safety stops are its
    ``ExitStatus``)."""

    NON_FINITE = "non-finite state"
    TILT = "tilt beyond 90 deg"


def _stop_rule(t, state):
    """RotorPy ``terminate`` function: never end early, except on divergence."""
    for key in ("x", "v", "q", "w"):
        if not np.all(np.isfinite(state[key])):
            return Stop.NON_FINITE
    qx, qy = float(state["q"][0]), float(state["q"][1])
    if 1.0 - 2.0 * (qx * qx + qy * qy) < 0.0:  # body z below the horizon
        return Stop.TILT
    return None


def initial_state(quad_params: dict, flat0: dict, at_rest: bool = False) -> dict:
    """A RotorPy initial state on the trajectory: its position and velocity at t = 0, the
    attitude SE3Control would command for its feed-forward acceleration and yaw, no body
    rates, every rotor at the speed that carries that thrust.

    Parameters
    ----------
    quad_params : dict
    flat0 : dict
        The trajectory's flat outputs at t = 0.
    at_rest : bool
        Instead: at the trajectory's first position, at rest, level, at the trajectory's
        yaw, rotors at hover speed (RotorPy's examples start so).
    """
    m, k_eta = float(quad_params["mass"]), float(quad_params["k_eta"])
    if at_rest:
        flat0 = dict(flat0, x_dot=np.zeros(3), x_ddot=np.zeros(3))
    f = m * (np.asarray(flat0["x_ddot"], float) + np.array([0.0, 0.0, GRAVITY]))
    b3 = f / np.linalg.norm(f)
    yaw = float(flat0["yaw"])
    b2 = np.cross(b3, [math.cos(yaw), math.sin(yaw), 0.0])
    b2 /= np.linalg.norm(b2)
    R = np.column_stack([np.cross(b2, b3), b2, b3])
    w, x, y, z = _quat_of(R)
    speed = math.sqrt(float(np.linalg.norm(f)) / (4.0 * k_eta))
    return {"x": np.asarray(flat0["x"], float).copy(), "v": np.asarray(flat0["x_dot"], float).copy(),
            "q": np.array([x, y, z, w]), "w": np.zeros(3), "wind": np.zeros(3),
            "rotor_speeds": np.full(int(quad_params["num_rotors"]), speed)}


def _quat_of(R: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's branch choice)."""
    tr = float(np.trace(R))
    i = int(np.argmax([tr, R[0, 0], R[1, 1], R[2, 2]]))
    if i == 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = (0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s)
    elif i == 1:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = ((R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s)
    elif i == 2:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = ((R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = ((R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s)
    w = q[0]
    sign = -1.0 if w < 0 else 1.0
    return tuple(sign * float(v) for v in q)


@dataclass(frozen=True)
class CaseResult:
    """One flight's scores.

    Attributes
    ----------
    trajectory, controller : str
    wind_seed : int or None
        None: no wind.
    duration_s : float
        s flown (less than asked when the flight diverged).
    position_rms_m : float
        RMS of |x - x_d| over every simulation step, m.
    position_rms_settled_m : float
        The same from ``settle_s`` on (NaN for a shorter flight), m.
    attitude_rms_deg : float
        RMS of the angle between the commanded rotation (SE3Control's R_d) and the
        attitude, deg.
    thrust_direction_rms_deg : float
        RMS of the angle between the desired body z axis R_d e3 and the body z axis, deg:
        the part of the attitude error that moves the vehicle (the heading about it does
        not).
    max_tilt_deg : float
        Largest angle of body z from the vertical, deg.
    at_bank_limit : float
        Fraction of controller steps whose torque lies on the bank's torque limit (the
        "+" stand-in's rotor rows at the step's thrust, or its box), to 1e-6 relative; for
        SE3: whose torque lies *beyond* that limit (what the bank's limit would have cut).
    mixer_clipped : float
        Fraction of simulation steps at which RotorPy's mixer had to clip a rotor speed
        for the commanded thrust and moment (the true X geometry).
    controller_changes : int
        Changes of the active bankc controller (0 for one controller, -1 for SE3).
    step_cpu_us : tuple or None
        (median, p99) thread CPU time of one bankc ``step``, us.
    step_wall_us : tuple or None
        (median, p99) wall time of one bankc ``step``, us.
    position_cpu_us : float or None
        Median thread CPU time of the SE3Control update at the same ticks, us: the
        yardstick of the same run for the step times.
    iterations : tuple or None
        (mean, max) solver iterations per bankc step.
    statuses : dict
        bankc status name -> count.
    exit : str
        RotorPy's exit status or the runner's :class:`Stop` reason.
    diverged : bool
        The flight did not reach its end (a safety stop, a non-finite state, tilt > 90
        deg, or an exception from the integrator).
    wind_speed_mean, wind_gust_std : tuple of 3 floats or None
        m/s: the wind the flight met, its mean and standard deviation per world axis.
    wall_s : float
        Wall time of the whole flight, s.
    """

    trajectory: str
    controller: str
    wind_seed: int | None
    duration_s: float
    position_rms_m: float
    position_rms_settled_m: float
    attitude_rms_deg: float
    thrust_direction_rms_deg: float
    max_tilt_deg: float
    at_bank_limit: float
    mixer_clipped: float
    controller_changes: int
    step_cpu_us: tuple | None
    step_wall_us: tuple | None
    position_cpu_us: float | None
    iterations: tuple | None
    statuses: dict
    exit: str
    diverged: bool
    wind_speed_mean: tuple | None
    wind_gust_std: tuple | None
    wall_s: float


def _on_limit(rotors: Rotors, box, thrust: float, u, beyond: bool) -> bool:
    """u on (``beyond``: outside) the bank's limit at thrust T: rows lo <= G u <= hi, box."""
    lo, hi = rotors.row_bound_values(min(max(thrust, 0.0), rotors.thrust_range[1]))
    g = rotors.rows() @ np.asarray(u, float)
    tol = 1e-6
    ratio = max(float(np.max(np.where(g > 0, g / max(hi, 1e-300), g / min(lo, -1e-300)))),
                float(np.max(np.abs(u) / box)))
    return ratio > 1.0 + tol if beyond else ratio >= 1.0 - tol


def run_case(quad_params: dict, trajectory: TrajectorySpec, controller, *, wind: WindSpec | None = None,
             sim_rate: int = DEFAULT_SIM_RATE, start_at_rest: bool = False, settle_s: float = 2.0,
             limit_rotors: Rotors | None = None, limit_box=None) -> tuple[CaseResult, dict]:
    """Fly one trajectory in RotorPy with one controller.

    Parameters
    ----------
    quad_params : dict
        The RotorPy vehicle (``Multirotor(quad_params, control_abstraction="cmd_ctbm")``,
        rotor drag and the other aerodynamics on, RotorPy's defaults).
    trajectory : TrajectorySpec
    controller : object
        RotorPy controller: ``SE3Control``, :class:`HeldSE3` or :class:`BankcAttitudeLoop`
        (whose log gives the bankc columns). It must return ``cmd_thrust`` and
        ``cmd_moment``.
    wind : WindSpec, optional
        Dryden gusts (:func:`dryden_wind`); None: no wind.
    sim_rate : int
        RotorPy's simulation rate, Hz; a controller's sample time must be a whole number
        of its steps.
    start_at_rest : bool
        Start at rest at the trajectory's first point (:func:`initial_state`); default: on
        the trajectory, moving with it.
    settle_s : float
        s: :attr:`CaseResult.position_rms_settled_m` counts from here.
    limit_rotors, limit_box : optional
        The bank's rotor rows (:class:`bankc.quadrotor.Rotors`) and torque box (N*m,
        shape (3,)) for :attr:`CaseResult.at_bank_limit`; default: the "+" stand-in of
        :func:`vehicle_facts` and its per-axis extent at any thrust.

    Returns
    -------
    result : CaseResult
    series : dict
        Time series: ``t`` (s), ``x``, ``x_des`` (m), ``tilt_deg``, ``att_err_deg``, and for
        a bankc controller ``tick_t`` (s), ``u`` (N*m), ``controller``, ``tick_x``,
        ``tick_x_ref`` (the runtime's inputs) and ``tick_thrust`` (N).
    """
    from rotorpy.estimators.nullestimator import NullEstimator
    from rotorpy.sensors.external_mocap import MotionCapture
    from rotorpy.sensors.imu import Imu
    from rotorpy.simulate import ExitStatus, simulate
    from rotorpy.vehicles.multirotor import Multirotor
    from rotorpy.wind.default_winds import NoWind
    from rotorpy.world import World

    dt = 1.0 / sim_rate
    Ts = getattr(controller, "sample_time", dt)
    if abs(Ts / dt - round(Ts / dt)) > 1e-9:
        raise BankcValueError(f"run_case: the controller's {Ts} s is not a whole number of "
                              f"{dt} s simulation steps")
    facts = vehicle_facts(quad_params)
    rotors = limit_rotors or facts.plus_stand_in()
    box = np.asarray(limit_box if limit_box is not None else rotors.torque_extent_any_thrust(), float)
    traj = trajectory.make()
    x0 = initial_state(quad_params, traj.update(0.0), at_rest=start_at_rest)
    vehicle = Multirotor(quad_params, initial_state=x0, control_abstraction="cmd_ctbm")
    wind_profile = NoWind() if wind is None else dryden_wind(wind, dt)
    zeros = np.zeros(3)
    mocap_params = {"pos_noise_density": zeros, "vel_noise_density": zeros,
                    "att_noise_density": zeros, "rate_noise_density": zeros,
                    "vel_artifact_max": 0.0, "vel_artifact_prob": 0.0,
                    "rate_artifact_max": 0.0, "rate_artifact_prob": 0.0}
    wall0 = time.perf_counter()
    try:
        out = simulate(World.empty((-20, 20, -20, 20, -20, 20)), x0, vehicle, controller, traj,
                       wind_profile, Imu(p_BS=np.zeros(3), R_BS=np.eye(3), sampling_rate=sim_rate),
                       MotionCapture(sampling_rate=sim_rate, mocap_params=mocap_params,
                                     with_artifacts=False),
                       NullEstimator(), trajectory.duration, dt, 0.25, False, terminate=_stop_rule)
    except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
        out, exit_name = None, f"integrator failed: {exc}"
    wall = time.perf_counter() - wall0
    log = getattr(controller, "log", None)
    name = getattr(controller, "name", "SE3")
    if out is None:
        nan = float("nan")
        return (CaseResult(trajectory.name, name, None if wind is None else wind.seed, nan, nan, nan,
                           nan, nan, nan, nan, nan, -1, None, None, None, None, {}, exit_name, True, None,
                           None, wall), {})
    t, state, control, flat, exit_status = out[0], out[1], out[2], out[3], out[8]
    exit_name = exit_status.name if isinstance(exit_status, (ExitStatus, Stop)) else str(exit_status)
    diverged = exit_status is not ExitStatus.TIMEOUT
    finite = np.all(np.isfinite(state["x"]), axis=1) & np.all(np.isfinite(state["q"]), axis=1)
    t, xs, xd = t[finite], state["x"][finite], flat["x"][finite]
    qs, qd = state["q"][finite], control["cmd_q"][finite]
    pos_err = np.linalg.norm(xs - xd, axis=1)
    R_des = [rotation_from_quat(a) for a in qd]
    R_act = [rotation_from_quat(b) for b in qs]
    att_err = np.degrees([rotation_angle(a, b) for a, b in zip(R_des, R_act)])
    b3_err = np.degrees([math.acos(max(-1.0, min(1.0, float(a[:, 2] @ b[:, 2]))))
                         for a, b in zip(R_des, R_act)])
    tilt = np.degrees(np.arccos(np.clip(1.0 - 2.0 * (qs[:, 0] ** 2 + qs[:, 1] ** 2), -1.0, 1.0)))
    # RotorPy's mixer: rotor thrusts of the commanded (T, M), clipped to the speed limits
    TM = np.column_stack([control["cmd_thrust"], control["cmd_moment"]])[finite]
    f = TM @ vehicle.TM_to_f.T
    f_lo, f_hi = facts.k_eta * facts.rotor_speed_min**2, facts.k_eta * facts.rotor_speed_max**2
    clipped = np.any((f < f_lo - 1e-9) | (f > f_hi * (1 + 1e-9)), axis=1)
    series = {"t": t, "x": xs, "x_des": xd, "tilt_deg": tilt, "att_err_deg": att_err}
    if log is not None and log.t:
        u = np.array(log.u)
        at_limit = float(np.mean([_on_limit(rotors, box, T, ui, beyond=False)
                                  for T, ui in zip(log.thrust, u)]))
        ctl = np.array(log.controller)
        changes = int(np.count_nonzero(np.diff(ctl)))
        cpu, wallns = np.array(log.cpu_ns) / 1e3, np.array(log.wall_ns) / 1e3
        step_cpu = (float(np.median(cpu)), float(np.percentile(cpu, 99)))
        step_wall = (float(np.median(wallns)), float(np.percentile(wallns, 99)))
        position_cpu = float(np.median(log.position_cpu_ns)) / 1e3
        iterations = (float(np.mean(log.iterations)), int(np.max(log.iterations)))
        statuses = {s: log.status.count(s) for s in sorted(set(log.status))}
        series.update(tick_t=np.array(log.t), u=u, controller=ctl, tick_x=np.array(log.x),
                      tick_x_ref=np.array(log.x_ref), tick_thrust=np.array(log.thrust))
    else:
        every = max(1, int(round(Ts / dt)))
        idx = np.arange(0, len(TM), every)
        at_limit = float(np.mean([_on_limit(rotors, box, TM[i, 0], TM[i, 1:], beyond=True)
                                  for i in idx]))
        changes, step_cpu, step_wall, statuses = -1, None, None, {}
        position_cpu, iterations = None, None
    w = state["wind"][finite]
    result = CaseResult(
        trajectory=trajectory.name, controller=name, wind_seed=None if wind is None else wind.seed,
        duration_s=float(t[-1]), position_rms_m=float(np.sqrt(np.mean(pos_err**2))),
        position_rms_settled_m=(float(np.sqrt(np.mean(pos_err[t >= settle_s] ** 2)))
                                if np.any(t >= settle_s) else float("nan")),
        attitude_rms_deg=float(np.sqrt(np.mean(att_err**2))),
        thrust_direction_rms_deg=float(np.sqrt(np.mean(b3_err**2))), max_tilt_deg=float(tilt.max()),
        at_bank_limit=at_limit, mixer_clipped=float(np.mean(clipped)), controller_changes=changes,
        step_cpu_us=step_cpu, step_wall_us=step_wall, position_cpu_us=position_cpu,
        iterations=iterations, statuses=statuses, exit=exit_name,
        diverged=bool(diverged), wind_speed_mean=None if wind is None else tuple(w.mean(0).tolist()),
        wind_gust_std=None if wind is None else tuple(w.std(0).tolist()), wall_s=wall)
    return result, series
