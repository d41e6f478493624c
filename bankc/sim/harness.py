"""Closed-loop runs: plant + mixer + attitude controller (+ position controller).

One run, at each controller sample t_k = k Ts:

1. measure x = [roll, pitch, yaw, p, q, r] (+ optional sensor noise);
2. scenario 1: x_ref from the set-point schedule, thrust m g;
   scenario 2: every position sample, the position SMC gives thrust and roll/pitch set
   points from the measured position, velocity and attitude; yaw from the schedule;
3. ``tau = controller.step(t_k, x, x_ref, thrust)``, timed with ``time.perf_counter``: the
   controller knows the thrust its torque will be mixed with, so it can keep the torque
   inside the rotor polytope at that thrust;
4. the mixer (:func:`bankc.sim.mixer.allocate`: :meth:`bankc.quadrotor.Rotors.allocate` for
   eq. 3's "+", the same priorities for any layout) turns (thrust, tau) into rotor speeds
   inside the rotor limits, exactly for every torque in that polytope (thrust > roll/pitch >
   yaw outside it); the plant integrates Ts with them held (RK4 at 1 kHz).

Before every step after the first, ``controller.observe(tau)`` (if it exists) gets the
torque the rotors produced over the last interval: the mixer's output for ideal rotors,
the torque of the measured rotor speeds with motor lag.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from bankc.errors import BankcValueError
from bankc.sim.mixer import allocate
from bankc.sim.plant import PLANT_DT, Plant
from bankc.sim.scenarios import AttitudeScenario, PositionScenario, get_scenario
from bankc.sim.vehicle import Vehicle

__all__ = ["SensorNoise", "SimLog", "Results", "simulate", "run", "baseline_controllers"]


@dataclass(frozen=True)
class SensorNoise:
    """White Gaussian noise on the measured attitude state.

    Attributes
    ----------
    angle_std : float
        rad, on roll, pitch, yaw.
    rate_std : float
        rad/s, on p, q, r.
    seed : int
    """

    angle_std: float = 0.0
    rate_std: float = 0.0
    seed: int = 0


@dataclass
class SimLog:
    """Everything one closed-loop run recorded, one row per controller sample.

    Attributes
    ----------
    controller, scenario : str
    t : ndarray, shape (K,)
        s.
    x : ndarray, shape (K, 6)
        True [roll, pitch, yaw, p, q, r] (rad, rad/s) at t.
    x_meas : ndarray, shape (K, 6)
        What the controller saw.
    x_ref : ndarray, shape (K, 6)
    tau_cmd : ndarray, shape (K, 3)
        Controller output, N*m.
    tau : ndarray, shape (K, 3)
        Torque the mixer realised (ideal rotors: over the whole interval), N*m.
    thrust_cmd, thrust : ndarray, shape (K,)
        Demanded and realised thrust, N.
    rotor_speeds : ndarray, shape (K, n)
        Commanded |Omega_i|, rad/s.
    position, velocity : ndarray, shape (K, 3)
        m, m/s.
    position_ref : ndarray, shape (K, 3) or None
        Scenario 2 only.
    compute_time : ndarray, shape (K,)
        Wall time of each ``controller.step``, s.
    info : dict of ndarray
        The controller's ``last_info`` values per step (missing values NaN).
    segments : list of (t_start, t_end, setpoint)
        Scenario 1 only.
    sample_time : float
    """

    controller: str
    scenario: str
    t: np.ndarray
    x: np.ndarray
    x_meas: np.ndarray
    x_ref: np.ndarray
    tau_cmd: np.ndarray
    tau: np.ndarray
    thrust_cmd: np.ndarray
    thrust: np.ndarray
    rotor_speeds: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    position_ref: np.ndarray | None
    compute_time: np.ndarray
    info: dict = field(default_factory=dict)
    segments: list = field(default_factory=list)
    sample_time: float = 0.004


@dataclass
class Results:
    """Output of :func:`run`: one log and one metrics dict per controller.

    Attributes
    ----------
    scenario : AttitudeScenario or PositionScenario
    logs : dict[str, SimLog]
    metrics : dict[str, dict]
        :func:`bankc.sim.metrics.evaluate` of each log.
    """

    scenario: object
    logs: dict
    metrics: dict

    def table(self) -> str:
        """Table I of the paper for these runs (RMS errors in deg, torques in N*m)."""
        from bankc.sim.metrics import format_table

        return format_table(self.metrics)


def simulate(scenario, controller, *, vehicle: Vehicle | None = None, position_controller=None,
             noise: SensorNoise | None = None, plant_dt: float = PLANT_DT) -> SimLog:
    """Run one controller through one scenario.

    Parameters
    ----------
    scenario : AttitudeScenario, PositionScenario or str
    controller : AttitudeController
    vehicle : Vehicle, optional
        The plant's vehicle (default the paper's). Controllers carry their own model, so
        building them from a different Vehicle is an inertia-mismatch run.
    position_controller : SlidingModePositionController, optional
        Scenario 2; default one built on ``vehicle``.
    noise : SensorNoise, optional
    plant_dt : float
        RK4 step, s.

    Returns
    -------
    SimLog
    """
    if isinstance(scenario, str):
        scenario = get_scenario(scenario)
    vehicle = vehicle if vehicle is not None else Vehicle()
    Ts = float(controller.sample_time)
    _whole(Ts, plant_dt, f"controller {controller.name!r}: sample time {Ts!r} s", f"plant steps of {plant_dt!r} s")
    position_controller, pos_every = _position_loop(scenario, vehicle, position_controller, Ts)
    K = int(round(scenario.duration / Ts))
    rng = np.random.default_rng(noise.seed) if noise is not None else None
    plant = Plant(vehicle, plant_dt)
    controller.reset()
    observe = getattr(controller, "observe", None)
    lagged = vehicle.motor_time_constant > 0
    rotors = vehicle.rotors
    rec = _Record(K, rotors.n_rotors)
    thrust, roll_d, pitch_d = vehicle.hover_thrust, 0.0, 0.0
    tau_last = None
    for k in range(K):
        t = k * Ts
        x = plant.attitude_state
        x_meas = x.copy()
        if rng is not None:
            x_meas[:3] += rng.normal(0.0, noise.angle_std, 3)
            x_meas[3:] += rng.normal(0.0, noise.rate_std, 3)
        if position_controller is not None:
            p_ref, v_ref, a_ref = scenario.position_reference(t)
            if k % pos_every == 0:
                thrust, roll_d, pitch_d = position_controller.step(
                    t, plant.position, plant.velocity, x_meas[:3], p_ref, v_ref, a_ref)
            x_ref = np.array([roll_d, pitch_d, scenario.yaw_reference(t), 0.0, 0.0, 0.0])
            rec.arrays["position_ref"][k] = p_ref
        else:
            x_ref = scenario.reference(t)
        if observe is not None and tau_last is not None:
            observe(tau_last)
        t0 = time.perf_counter()
        tau_cmd = np.asarray(controller.step(t, x_meas, x_ref, thrust), dtype=float)
        rec.compute[k] = time.perf_counter() - t0
        w = allocate(rotors, thrust, tau_cmd)
        T_real, tau_real = rotors.wrench(w)
        rec.put(k, x=x, x_meas=x_meas, x_ref=x_ref, tau_cmd=tau_cmd, tau=tau_real, rotor_speeds=np.sqrt(w),
                position=plant.position, velocity=plant.velocity)
        rec.thrust_cmd[k], rec.thrust[k] = thrust, T_real
        rec.infos.append(dict(getattr(controller, "last_info", {}) or {}))
        plant.advance(w, Ts)
        tau_last = plant.wrench()[1] if lagged else tau_real
    return rec.log(controller.name, scenario, Ts, position_controller is not None)


def _whole(step: float, unit: float, what: str, units: str) -> int:
    """step / unit as a whole number >= 1, else BankcValueError ("what ... is not a whole number of units")."""
    n = round(step / unit)
    if n < 1 or abs(n * unit - step) > 1e-9:
        raise BankcValueError(f"{what} is not a whole number of {units}")
    return n


def _position_loop(scenario, vehicle, position_controller, Ts: float):
    """(position controller or None, attitude samples per position sample) of a scenario."""
    if isinstance(scenario, AttitudeScenario):
        return None, 1
    if not isinstance(scenario, PositionScenario):
        raise BankcValueError(f"unknown scenario type {type(scenario).__name__}")
    if position_controller is None:
        from bankc.sim.position import SlidingModePositionController

        position_controller = SlidingModePositionController(vehicle)
    every = _whole(position_controller.sample_time, Ts, f"position sample time "
                   f"{position_controller.sample_time!r} s", f"attitude samples of {Ts!r} s")
    position_controller.reset()
    return position_controller, every


class _Record:
    """The arrays of one run, one row per controller sample (see :class:`SimLog`)."""

    SHAPES = (("x", 6), ("x_meas", 6), ("x_ref", 6), ("tau_cmd", 3), ("tau", 3), ("rotor_speeds", 4),
              ("position", 3), ("velocity", 3), ("position_ref", 3))

    def __init__(self, K: int, n_rotors: int = 4):
        self.arrays = {k: np.zeros((K, n_rotors if k == "rotor_speeds" else n)) for k, n in self.SHAPES}
        self.thrust_cmd, self.thrust, self.compute = np.zeros(K), np.zeros(K), np.zeros(K)
        self.infos: list = []

    def put(self, k: int, **rows) -> None:
        for name, value in rows.items():
            self.arrays[name][k] = value

    def log(self, name: str, scenario, Ts: float, is_position: bool) -> SimLog:
        a = self.arrays
        return SimLog(
            controller=name, scenario=scenario.name, t=np.arange(self.compute.size) * Ts,
            x=a["x"], x_meas=a["x_meas"], x_ref=a["x_ref"], tau_cmd=a["tau_cmd"], tau=a["tau"],
            thrust_cmd=self.thrust_cmd, thrust=self.thrust, rotor_speeds=a["rotor_speeds"],
            position=a["position"], velocity=a["velocity"],
            position_ref=a["position_ref"] if is_position else None, compute_time=self.compute,
            info=_stack_info(self.infos), segments=[] if is_position else scenario.segments(),
            sample_time=Ts)


def run(scenario, controllers, *, vehicle: Vehicle | None = None, position_controller=None,
        noise: SensorNoise | None = None, plant_dt: float = PLANT_DT) -> Results:
    """Run every controller through the same scenario and score each run.

    Parameters
    ----------
    scenario : AttitudeScenario, PositionScenario or str
        ``"attitude"``, ``"attitude-wide"`` or ``"position"`` by name.
    controllers : iterable of AttitudeController
        Distinct ``name`` attributes.
    vehicle, position_controller, noise, plant_dt
        As in :func:`simulate`.

    Returns
    -------
    Results
    """
    from bankc.sim.metrics import evaluate

    if isinstance(scenario, str):
        scenario = get_scenario(scenario)
    controllers = list(controllers)
    names = [c.name for c in controllers]
    if len(set(names)) != len(names):
        raise BankcValueError(f"controller names must be distinct, got {names}")
    logs, metrics = {}, {}
    for c in controllers:
        log = simulate(scenario, c, vehicle=vehicle, position_controller=position_controller,
                       noise=noise, plant_dt=plant_dt)
        logs[c.name] = log
        metrics[c.name] = evaluate(log)
    return Results(scenario=scenario, logs=logs, metrics=metrics)


def baseline_controllers(vehicle: Vehicle | None = None, settings=None,
                         include=("NMPC", "INDI", "SMC")) -> list:
    """The baseline attitude controllers with their default tunings.

    Parameters
    ----------
    vehicle : Vehicle, optional
        Controllers' model (default the paper's).
    settings : MPCSettings, optional
        For the NMPC (default: paper weights, the vehicle's torque box) and the torque box
        and sample time of INDI and SMC.
    include : iterable of str
        Any of ``"NMPC"``, ``"INDI"``, ``"SMC"``.

    Returns
    -------
    list of AttitudeController
    """
    from bankc.sim.controllers import MPCSettings

    vehicle = vehicle if vehicle is not None else Vehicle()
    settings = settings if settings is not None else MPCSettings.for_vehicle(vehicle)
    box = {"u_min": settings.u_min, "u_max": settings.u_max}
    out = []
    for name in include:
        if name == "NMPC":
            from bankc.sim.nmpc import NMPC

            out.append(NMPC(vehicle, settings))
        elif name == "INDI":
            from bankc.sim.indi import INDI

            out.append(INDI(vehicle, settings.sample_time, **box))
        elif name == "SMC":
            from bankc.sim.smc import SMC

            out.append(SMC(vehicle, settings.sample_time, **box))
        else:
            raise BankcValueError(f"unknown baseline {name!r}; expected NMPC, INDI or SMC")
    return out


def _stack_info(infos: list) -> dict:
    keys = sorted({k for d in infos for k in d})
    out = {}
    for key in keys:
        values = [d.get(key) for d in infos]
        if all(isinstance(v, (bool, int, float, np.integer, np.floating)) or v is None for v in values):
            out[key] = np.array([np.nan if v is None else float(v) for v in values])
        else:
            out[key] = np.array([str(v) for v in values], dtype=object)
    return out
