"""Scores of a closed-loop log, and the open-loop prediction error of a linear model.

:func:`evaluate` gives, for one :class:`bankc.sim.harness.SimLog`:

* ``rms_error_deg`` (3,): RMS of the wrapped roll, pitch, yaw errors x - x_ref over the
  whole run, deg (Table I, rows phi, theta, psi);
* ``rms_torque`` (3,): RMS of the commanded torques, N*m (Table I, rows tau);
  ``rms_torque_applied`` (3,): of the torques the rotors realised;
* ``compute_ms_median``, ``compute_ms_p99``: per-step controller wall time, ms;
* scenario 1: ``segments``, one dict per set point (:func:`segment_metrics`), and
  ``settling_time_max`` (s, NaN if any set point never settles);
* ``rms_error_norm_deg``, ``rms_torque_norm``: Euclidean norms of the two (the "error
  norm" and "torque norm" of the comparisons);
* runs of a bank (the log has the runtime's ``controller`` per step): ``controller_changes``
  and ``controller_changes_per_s`` (:func:`controller_switches`) and
  ``chattering_episodes`` (:func:`chattering_episodes`, counted);
* scenario 2: ``rms_position_error`` (3,), m, ``rms_position_error_norm``, m, and
  ``rms_position_error_norm_late``, m, the same over t >= :data:`TRANSIENT_S` (the helix
  starts 5 m from its reference, and the whole-run RMS is mostly that transient).

:func:`prediction_error` compares an N-step prediction of a linear model (A, B) of the
attitude error dynamics with the nonlinear plant started from the same state and driven
by the same torques.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bankc.errors import ShapeError
from bankc.sim.controllers import wrap_angle
from bankc.sim.plant import (
    PLANT_DT,
    euler_from_quat,
    quat_from_euler,
    rigid_body_derivative,
    rk4_step,
)

__all__ = [
    "SETTLING_BAND_DEG",
    "TRANSIENT_S",
    "CHATTER_WINDOW_S",
    "CHATTER_MIN_SWITCHES",
    "evaluate",
    "controller_switches",
    "chattering_episodes",
    "segment_metrics",
    "format_table",
    "PredictionError",
    "prediction_error",
    "prediction_errors_along",
]

SETTLING_BAND_DEG = 2.0
#: Scenario 2 is also scored from this time on, s (after the initial 5 m transient).
TRANSIENT_S = 5.0
#: Chattering: a pair of controllers alternating, each switch within this time of the
#: previous one, s ...
CHATTER_WINDOW_S = 0.1
#: ... for more than 3 switches (issue 12's definition).
CHATTER_MIN_SWITCHES = 4


def evaluate(log, band_deg: float = SETTLING_BAND_DEG) -> dict:
    """Metrics of one closed-loop run (see the module docstring).

    Parameters
    ----------
    log : SimLog
    band_deg : float
        Settling band, deg.

    Returns
    -------
    dict
    """
    err = np.degrees(wrap_angle(log.x[:, :3] - log.x_ref[:, :3]))
    ms = 1e3 * np.asarray(log.compute_time)
    rms_err, rms_tau = _rms(err), _rms(log.tau_cmd)
    out = {
        "controller": log.controller,
        "scenario": log.scenario,
        "rms_error_deg": rms_err,
        "rms_error_norm_deg": float(np.linalg.norm(rms_err)),
        "rms_torque": rms_tau,
        "rms_torque_norm": float(np.linalg.norm(rms_tau)),
        "rms_torque_applied": _rms(log.tau),
        "compute_ms_median": float(np.median(ms)),
        "compute_ms_p99": float(np.percentile(ms, 99)),
    }
    active = log.info.get("controller")
    if active is not None and active.dtype != object and np.all(np.isfinite(active)):
        switches = controller_switches(active)
        out["controller_changes"] = int(switches.size)
        out["controller_changes_per_s"] = float(switches.size / (len(log.t) * log.sample_time))
        out["chattering_episodes"] = len(chattering_episodes(log.t, active))
    if log.segments:
        segs = [segment_metrics(log, t0, t1, sp, band_deg) for t0, t1, sp in log.segments]
        out["segments"] = segs
        settle = [s["settling_time"] for s in segs]
        out["settling_time_max"] = float("nan") if np.any(np.isnan(settle)) else float(np.max(settle))
    if log.position_ref is not None:
        e = log.position - log.position_ref
        out["rms_position_error"] = _rms(e)
        out["rms_position_error_norm"] = float(np.sqrt(np.mean(np.sum(e**2, axis=1))))
        late = log.t >= TRANSIENT_S - 1e-12
        out["rms_position_error_norm_late"] = (float(np.sqrt(np.mean(np.sum(e[late] ** 2, axis=1))))
                                               if late.any() else float("nan"))
    return out


def controller_switches(controller) -> np.ndarray:
    """Samples k >= 1 at which the active controller differs from the one at k - 1.

    Parameters
    ----------
    controller : array_like, shape (K,)
        Active controller index per sample.

    Returns
    -------
    ndarray of int, shape (n_switches,)
    """
    c = np.asarray(controller)
    return np.flatnonzero(c[1:] != c[:-1]) + 1


def chattering_episodes(t, controller, window: float = CHATTER_WINDOW_S,
                        min_switches: int = CHATTER_MIN_SWITCHES) -> list[dict]:
    """Episodes of two controllers alternating quickly.

    The switches of a run are cut into maximal chains in which every switch goes between
    the same two controllers as the one before it (so they alternate a -> b -> a ...) and
    comes at most ``window`` after it. A chain of at least ``min_switches`` switches is an
    episode.

    Parameters
    ----------
    t : array_like, shape (K,)
        Sample times, s.
    controller : array_like, shape (K,)
        Active controller per sample.
    window : float
        s.
    min_switches : int

    Returns
    -------
    list of dict
        ``t_start``, ``t_end`` (times of the first and last switch, s), ``pair`` (the two
        controllers, ascending), ``switches``.
    """
    t, c = np.asarray(t, dtype=float), np.asarray(controller)
    k = controller_switches(c)
    pairs = [tuple(sorted((c[i - 1].item(), c[i].item()))) for i in k]
    out = []
    i = 0
    while i < k.size:
        j = i + 1
        while j < k.size and pairs[j] == pairs[i] and t[k[j]] - t[k[j - 1]] <= window + 1e-12:
            j += 1
        if j - i >= min_switches:
            out.append({"t_start": float(t[k[i]]), "t_end": float(t[k[j - 1]]), "pair": pairs[i],
                        "switches": int(j - i)})
        i = j
    return out


def segment_metrics(log, t_start: float, t_end: float, setpoint: np.ndarray,
                    band_deg: float = SETTLING_BAND_DEG) -> dict:
    """Step-response scores of one held set point.

    Parameters
    ----------
    log : SimLog
    t_start, t_end : float
        The set point is active for t_start <= t < t_end, s.
    setpoint : ndarray, shape (3,)
        [roll, pitch, yaw] in rad.
    band_deg : float

    Returns
    -------
    dict
        ``setpoint_deg`` (3,); ``settling_time_axis`` (3,) and ``settling_time`` (all axes
        within the band), s after t_start, from when on the error stays inside the band
        until the set point ends (0 if it never leaves; NaN if it is outside at the end);
        ``step_deg`` (3,), the wrapped change asked of each axis; ``overshoot_deg`` (3,),
        the largest excursion beyond the set point in the direction of the step (axes
        with a step larger than the band; NaN otherwise) and ``overshoot_pct`` (3,) of the
        step; ``peak_error_deg`` (3,), the largest |error| over the set point (the
        cross-coupling on axes without a step shows here);
        ``residual_deg`` (3,), the signed error at the last sample.
    """
    t = log.t
    idx = np.flatnonzero((t >= t_start - 1e-12) & (t < t_end - 1e-12))
    sp = np.asarray(setpoint, dtype=float)
    err = np.degrees(wrap_angle(log.x[idx, :3] - sp))
    step = np.degrees(wrap_angle(sp - log.x[idx[0], :3]))
    settle_axis = np.array([_settling(t[idx], np.abs(err[:, a]), band_deg) - t_start for a in range(3)])
    settle = _settling(t[idx], np.max(np.abs(err), axis=1), band_deg) - t_start
    has_step = np.abs(step) > band_deg
    over = np.where(has_step, np.maximum(0.0, np.max(np.sign(step) * err, axis=0)), np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        pct = np.where(has_step, 100.0 * over / np.abs(step), np.nan)
    return {
        "t_start": float(t_start),
        "setpoint_deg": np.degrees(sp),
        "step_deg": step,
        "settling_time_axis": settle_axis,
        "settling_time": float(settle),
        "overshoot_deg": over,
        "overshoot_pct": pct,
        "peak_error_deg": np.max(np.abs(err), axis=0),
        "residual_deg": err[-1],
    }


def format_table(metrics: dict) -> str:
    """Table I layout: rows phi, theta, psi (RMS error, deg), tau_x..tau_z (RMS, N*m),
    then settling time and compute time, one column per controller; ``-`` where a value is
    missing (:func:`format_cell`)."""
    names = list(metrics)
    rows = [("phi [deg]", lambda m: m["rms_error_deg"][0]),
            ("theta [deg]", lambda m: m["rms_error_deg"][1]),
            ("psi [deg]", lambda m: m["rms_error_deg"][2]),
            ("error norm [deg]", lambda m: m["rms_error_norm_deg"]),
            ("tau_x [N m]", lambda m: m["rms_torque"][0]),
            ("tau_y [N m]", lambda m: m["rms_torque"][1]),
            ("tau_z [N m]", lambda m: m["rms_torque"][2]),
            ("torque norm [N m]", lambda m: m["rms_torque_norm"])]
    optional = [("settling_time_max", "settle max [s]"), ("rms_position_error_norm", "pos err [m]"),
                ("rms_position_error_norm_late", f"pos t>={TRANSIENT_S:g}s [m]"),
                ("controller_changes_per_s", "changes [1/s]"), ("chattering_episodes", "chattering")]
    for key, label in optional:
        if any(key in m for m in metrics.values()):
            rows.append((label, lambda m, key=key: m.get(key, float("nan"))))
    rows += [("step median [us]", lambda m: 1e3 * m["compute_ms_median"]),  # the docs' unit
             ("step p99 [us]", lambda m: 1e3 * m["compute_ms_p99"])]
    width = max(10, *(len(n) for n in names))
    lines = ["".join([f"{'':<18}"] + [f"{n:>{width + 2}}" for n in names])]
    for label, get in rows:
        lines.append("".join([f"{label:<18}"] + [f"{format_cell(get(metrics[n])):>{width + 2}}" for n in names]))
    return "\n".join(lines)


def format_cell(value, spec: str = ".4g") -> str:
    """One table cell: ``value`` formatted with ``spec``, or ``-`` for None, NaN and inf
    (not settled, no axis stepped, nothing predicted)."""
    if value is None or (isinstance(value, (float, np.floating)) and not np.isfinite(value)):
        return "-"
    return format(value, spec)


@dataclass(frozen=True)
class PredictionError:
    """An N-step linear prediction against the nonlinear plant.

    Attributes
    ----------
    linear : ndarray, shape (N + 1, 6)
        x_{k+1} = A x_k + B u_k from x_0.
    nonlinear : ndarray, shape (N + 1, 6)
        The plant's attitude state at the same samples (eq. 1-5, RK4, torques held).
    error : ndarray, shape (N + 1, 6)
        linear - nonlinear, angles wrapped (rad, rad/s).
    """

    linear: np.ndarray
    nonlinear: np.ndarray
    error: np.ndarray


def prediction_error(A: np.ndarray, B: np.ndarray, x0: np.ndarray, U: np.ndarray, vehicle,
                     sample_time: float, plant_dt: float = PLANT_DT) -> PredictionError:
    """Open-loop prediction error of a linear attitude model over len(U) steps.

    The bank's models are linearized at (roll0, pitch0, omega = 0, tau = 0), where
    f(x_op, 0) = 0 and A_c x_op = 0, so they propagate the absolute state (and the error
    to a set point with zero rates) as x_{k+1} = A x_k + B u_k.

    Parameters
    ----------
    A : ndarray, shape (6, 6)
    B : ndarray, shape (6, 3)
    x0 : ndarray, shape (6,)
        [roll, pitch, yaw, p, q, r], rad, rad/s.
    U : ndarray, shape (N, 3)
        Torques, N*m, each held one sample.
    vehicle : Vehicle
        The plant's vehicle (its J).
    sample_time : float
        Ts of the model, s.
    plant_dt : float
        RK4 step of the plant, s.

    Returns
    -------
    PredictionError
    """
    A, B = np.asarray(A, float), np.asarray(B, float)
    x0, U = np.asarray(x0, float), np.atleast_2d(np.asarray(U, float))
    if A.shape != (6, 6) or B.shape != (6, 3) or x0.shape != (6,) or U.shape[1:] != (3,):
        raise ShapeError(
            f"prediction_error: expected A (6, 6), B (6, 3), x0 (6,), U (N, 3); got "
            f"{A.shape}, {B.shape}, {x0.shape}, {U.shape}"
        )
    sub = round(sample_time / plant_dt)
    lin = [x0]
    for u in U:
        lin.append(A @ lin[-1] + B @ u)
    lin = np.array(lin)
    J_inv = np.linalg.inv(vehicle.inertia)
    s = np.zeros(13)
    s[6:10] = quat_from_euler(*x0[:3])
    s[10:13] = x0[3:]
    nl = [x0]
    for u in U:
        def f(y, u=u):
            return rigid_body_derivative(y, 0.0, u, vehicle, J_inv)

        for _ in range(sub):
            s = rk4_step(f, s, sample_time / sub)
            s[6:10] /= np.linalg.norm(s[6:10])
        nl.append(np.concatenate([euler_from_quat(s[6:10]), s[10:13]]))
    nl = np.array(nl)
    err = lin - nl
    err[:, :3] = wrap_angle(err[:, :3])
    return PredictionError(lin, nl, err)


def prediction_errors_along(log, model, vehicle, horizon: int, stride: int = 1,
                            plant_dt: float = PLANT_DT) -> np.ndarray:
    """:func:`prediction_error` from every ``stride``-th sample of a closed-loop log.

    Parameters
    ----------
    log : SimLog
        Uses the true states ``x`` and the realised torques ``tau``.
    model : tuple (A, B) or callable
        A fixed model, or ``model(x) -> (A, B)`` (e.g. the bank's nearest model).
    vehicle : Vehicle
    horizon : int
        N.
    stride : int

    Returns
    -------
    ndarray, shape (n_starts, N + 1, 6)
        The error of each prediction (linear - nonlinear, angles wrapped).
    """
    out = []
    for k in range(0, len(log.t) - horizon, stride):
        A, B = model(log.x[k]) if callable(model) else model
        out.append(prediction_error(A, B, log.x[k], log.tau[k:k + horizon], vehicle,
                                    log.sample_time, plant_dt).error)
    return np.array(out)


def _settling(t: np.ndarray, abs_err: np.ndarray, band: float) -> float:
    outside = np.flatnonzero(abs_err > band)
    if outside.size == 0:
        return float(t[0])
    if outside[-1] == len(t) - 1:
        return float("nan")
    return float(t[outside[-1] + 1])


def _rms(a: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(np.asarray(a, float) ** 2, axis=0))
