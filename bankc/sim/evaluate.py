"""A bank in closed loop against the paper's baselines: what ``bankc simulate`` computes.

One evaluation::

    bank.h5 -> Bank + its stored build config -> Vehicle (plant and baselines)
            -> controllers: MMPC (the bank), LMPC (the same runtime on a one-point bank at
               exact hover), NMPC / INDI / SMC (bankc.sim; NMPC with the bank's N, Ts,
               weights, torque bounds and rotor rows)
            -> bankc.sim.simulate(scenario) -> logs + metrics (Table I, settling, overshoot,
               residual, controller changes, chattering, compute time)
            -> open-loop prediction error of each MPC's model against the nonlinear plant
            -> a report dict (JSON-able with :func:`to_jsonable`) and figures

``bankc simulate`` (:mod:`bankc.cli.simulate`) parses options and prints this;
``benchmarks/bench_closed_loop.py``, ``examples/results.py`` and ``examples/study.py``
call the same functions, so they measure one thing one way.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

__all__ = [
    "CONTROLLERS",
    "EvaluationBank",
    "cut_scenario",
    "evaluate_runs",
    "evaluate_bank",
    "hover_bank",
    "linear_predictor",
    "load_evaluation_bank",
    "make_controllers",
    "prediction_summary",
    "to_jsonable",
    "write_figures",
]

#: Controller keys -> labels in tables and plots.
CONTROLLERS = {"mmpc": "MMPC", "lmpc": "LMPC", "nmpc": "NMPC", "indi": "INDI", "smc": "SMC"}
#: Open-loop predictions start every this many horizons along a log.
PREDICTION_STRIDE_HORIZONS = 1


@dataclass
class EvaluationBank:
    """A loaded bank with what the evaluation derives from its stored build config.

    Attributes
    ----------
    path : Path
    bank : bankc.runtime.Bank
    config : bankc.compile.config.BuildConfig
        Parsed from ``/provenance/config_toml``.
    vehicle : bankc.sim.Vehicle
        The plant and the baselines' model.
    settings : bankc.sim.MPCSettings
        N, Ts, Q, R, P (the LMPC controller's), torque bounds and rotor rows, for NMPC,
        INDI, SMC.
    """

    path: Path
    bank: object
    config: object
    vehicle: object
    settings: object


def load_evaluation_bank(path, trust=None) -> EvaluationBank:
    """Load a bank (``trust`` as :func:`bankc.runtime.load_bank`) and rebuild its vehicle and
    MPC settings from the stored config, as verified with the bank (the file is read once).

    Raises
    ------
    bankc.errors.BankError
        Missing, corrupt or foreign file, a signature refused, or no usable
        ``/provenance/config_toml``.
    """
    from bankc.compile.config import parse_config
    from bankc.errors import BankFormatError, ConfigError
    from bankc.runtime import load_bank
    from bankc.sim.controllers import MPCSettings
    from bankc.sim.vehicle import Vehicle

    path = Path(path)
    bank = load_bank(path, trust=trust)
    key = "/provenance/config_toml"
    text = bank.values.get(key)
    if text is None:
        raise BankFormatError(str(path), "the bank does not store its build config", key=key)
    text = text.decode() if isinstance(text, bytes) else str(text)
    try:
        config = parse_config(text, source=f"{path}:{key}")
    except ConfigError as exc:
        raise BankFormatError(str(path), f"stored build config is invalid: {exc}", key=key) from None
    vehicle = Vehicle.from_config(config.vehicle)
    return EvaluationBank(path, bank, config, vehicle, MPCSettings.from_bank(bank))


def hover_bank(config, directory):
    """The LMPC's bank: ``config`` with one operating point at exact hover, built and loaded.

    Same vehicle, Ts, horizon, weights (and yaw weight) and bounds as the bank the config
    came from; the envelope becomes ``points_deg = [[0.0, 0.0]]`` and the reduction rules
    that name grid points are dropped (one point has nothing to reduce). Written to
    ``directory/hover.h5``.

    Returns
    -------
    bankc.runtime.Bank
    """
    from bankc.compile.pipeline import build_bank
    from bankc.runtime import load_bank

    data = config.to_dict()
    data["envelope"] = {"points_deg": [[0.0, 0.0]]}
    data.get("reduction", {}).pop("pinned_deg", None)
    out = Path(directory) / "hover.h5"
    build_bank(data, out, jobs=1, progress=False, log=lambda msg: None)  # an internal build: silent
    return load_bank(out)


def make_controllers(keys, ev: EvaluationBank, *, hover=None, mode: str | None = None,
                     lam: float | None = None) -> list:
    """Attitude controllers for the harness, in the order of ``keys``.

    Parameters
    ----------
    keys : sequence of str
        Keys of :data:`CONTROLLERS`.
    ev : EvaluationBank
    hover : bankc.runtime.Bank, optional
        The one-point hover bank (:func:`hover_bank`); needed for ``"lmpc"``.
    mode, lam : optional
        MMPC soft-switching mode and lambda (default: the bank's).
    """
    from bankc.runtime import LMPC, MMPC
    from bankc.sim.controllers import RuntimeController
    from bankc.sim.harness import baseline_controllers

    out = []
    for key in keys:
        if key == "mmpc":
            out.append(RuntimeController(MMPC(ev.bank, mode=mode, lam=lam), "MMPC"))
        elif key == "lmpc":
            if hover is None:
                raise ValueError("lmpc needs the hover bank (see hover_bank)")
            out.append(RuntimeController(LMPC(hover), "LMPC"))
        else:
            out += baseline_controllers(ev.vehicle, ev.settings, include=(CONTROLLERS[key],))
    return out


def cut_scenario(scenario, duration: float | None):
    """The first ``duration`` s of a scenario (the whole of it for None or a longer time).

    Scenario 1: the set points are kept and the run ends at ``duration``; the set point
    active then is scored over the part that was run.
    """
    from bankc.sim.scenarios import AttitudeScenario

    if duration is None or duration >= scenario.duration:
        return scenario
    if isinstance(scenario, AttitudeScenario):
        return _cut_attitude(scenario, duration)
    return replace(scenario, duration=float(duration))


def _cut_attitude(scenario, cut: float):
    from bankc.sim.scenarios import AttitudeScenario

    @dataclass(frozen=True)
    class CutAttitudeScenario(AttitudeScenario):
        cut: float = math.inf

        @property
        def duration(self) -> float:
            return min(self.cut, self.hold * len(self.setpoints_deg))

        def segments(self):
            return [(t0, min(t1, self.cut), sp) for t0, t1, sp in super().segments() if t0 < self.cut]

    return CutAttitudeScenario(scenario.name, scenario.setpoints_deg, scenario.hold, cut=float(cut))


def prediction_summary(log, predict, vehicle, horizon: int, stride: int) -> dict:
    """Open-loop prediction error of a controller's model along a closed-loop log.

    From every ``stride``-th sample k, the model predicts N = ``horizon`` steps from the
    true state x_k under the torques the rotors realised, tau_k..tau_{k+N-1}; the
    nonlinear plant (eq. 1-5, RK4 1 kHz) is run from the same state with the same torques
    (:func:`bankc.sim.metrics.prediction_error`).

    Parameters
    ----------
    log : bankc.sim.SimLog
    predict : callable
        ``predict(k, x0, U) -> ndarray (N + 1, 6)``, the model's prediction from sample k.
    vehicle : bankc.sim.Vehicle
    horizon, stride : int

    Returns
    -------
    dict
        ``starts``; ``angle_rms_deg`` / ``angle_max_deg``: RMS / largest over the starts of
        the Euclidean norm of the (roll, pitch, yaw) error after N steps, deg;
        ``rate_rms_deg_s`` / ``rate_max_deg_s``: the same for (p, q, r), deg/s.
    """
    from bankc.quadrotor import wrap_angle
    from bankc.sim.metrics import prediction_error

    zeros_a, zeros_b = np.zeros((6, 6)), np.zeros((6, 3))
    ang, rate = [], []
    for k in range(0, len(log.t) - horizon, stride):
        U = log.tau[k:k + horizon]
        nonlinear = prediction_error(zeros_a, zeros_b, log.x[k], U, vehicle, log.sample_time).nonlinear
        err = predict(k, log.x[k], U)[horizon] - nonlinear[horizon]
        ang.append(np.linalg.norm(np.degrees(wrap_angle(err[:3]))))
        rate.append(np.linalg.norm(np.degrees(err[3:])))
    ang, rate = np.array(ang), np.array(rate)
    if ang.size == 0:
        nan = float("nan")
        return {"starts": 0, "angle_rms_deg": nan, "angle_max_deg": nan, "rate_rms_deg_s": nan,
                "rate_max_deg_s": nan}
    return {"starts": int(ang.size),
            "angle_rms_deg": float(np.sqrt(np.mean(ang**2))), "angle_max_deg": float(ang.max()),
            "rate_rms_deg_s": float(np.sqrt(np.mean(rate**2))), "rate_max_deg_s": float(rate.max())}


def linear_predictor(A_of_k):
    """``predict`` for :func:`prediction_summary` from ``A_of_k(k) -> (A, B)``."""

    def predict(k, x0, U):
        A, B = A_of_k(k)
        xs = [np.asarray(x0, float)]
        for u in U:
            xs.append(A @ xs[-1] + B @ u)
        return np.array(xs)

    return predict


def _predictor(controller, log):
    """(model description, predict) of an MPC-type controller, or None."""
    rt = getattr(controller, "runtime", None)
    if rt is not None:
        bank = rt.bank
        if bank.n_controllers == 1:
            return "hover", linear_predictor(lambda k: (bank.A[0], bank.B[0]))
        active = log.info["controller"].astype(int)
        return "selected", linear_predictor(lambda k: (bank.A[active[k]], bank.B[active[k]]))
    if hasattr(controller, "predict") and hasattr(controller, "plan"):  # NMPC
        return "nonlinear (RK4 over Ts)", lambda k, x0, U: controller.predict(x0, U)
    return None


def evaluate_runs(results, controllers, vehicle, horizon: int) -> dict:
    """Prediction errors of every MPC-type run in ``results`` (None for INDI, SMC).

    Returns
    -------
    dict
        Controller label -> ``{"model": str, **prediction_summary}`` or None.
    """
    out = {}
    stride = max(1, PREDICTION_STRIDE_HORIZONS * horizon)
    for c in controllers:
        log = results.logs[c.name]
        p = _predictor(c, log)
        if p is None:
            out[c.name] = None
        else:
            model, predict = p
            out[c.name] = {"model": model, **prediction_summary(log, predict, vehicle, horizon, stride)}
    return out


def to_jsonable(value):
    """Arrays to lists, NaN / inf to None, tuples to lists, recursively."""
    if isinstance(value, dict):
        return {k: to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    return value


def write_figures(results, directory, prefix: str, kinds=None, *, title: str | None = None,
                  rotors=None) -> list:
    """The paper's figures of one run as ``directory/prefix-KIND.png``.

    Parameters
    ----------
    results : bankc.sim.Results
    directory : str or Path
        Created if missing.
    prefix : str
        The CLI uses ``sim-<bank file stem>-<scenario>``.
    kinds : sequence of str, optional
        Subset of ``trajectory3d``, ``position`` (helix only), ``attitude``, ``rates``,
        ``torques``; default all that fit the scenario.
    title : str, optional
        Names the bank in every figure's title (default: the prefix).
    rotors : bankc.quadrotor.Rotors, optional
        Draws the rotor limits at the commanded thrust on the torque figure.

    Returns
    -------
    list of Path
    """
    from bankc.sim import plots

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for tag in plots.kinds_for(results):
        if kinds is not None and tag not in kinds:
            continue
        path = directory / f"{prefix}-{tag}.png"
        plots.plot(tag, results, path, title=title or prefix, rotors=rotors)
        paths.append(path)
    return paths


def evaluate_bank(bank_path, scenario, keys, *, mode=None, lam=None, duration=None, noise=None,
                  wrap=None, workdir=None, trust=None):
    """Run the evaluation of one bank on one scenario; returns (report, Results, controllers).

    Parameters
    ----------
    bank_path : path
    scenario : str or AttitudeScenario or PositionScenario
        A name of :data:`bankc.sim.SCENARIOS` or a scenario.
    keys : sequence of str
        Keys of :data:`CONTROLLERS`.
    mode, lam : optional
        MMPC soft switching (default: the bank's).
    duration : float, optional
        Run only the first ``duration`` s (:func:`cut_scenario`).
    noise : bankc.sim.SensorNoise, optional
    wrap : callable, optional
        ``wrap(controller, index, total, duration) -> proxy`` around each controller while
        it runs (the CLI's progress line); the proxy's ``done()`` is called after its run.
    workdir : path, optional
        Where the hover bank is built (a temporary folder inside it).
    trust : optional
        Trusted public keys the bank must be signed by (:func:`bankc.runtime.load_bank`).

    Raises
    ------
    bankc.errors.BankError, bankc.errors.NumericalError
    """
    from bankc.sim.harness import Results, simulate
    from bankc.sim.metrics import evaluate
    from bankc.sim.scenarios import get_scenario

    ev = load_evaluation_bank(bank_path, trust)
    scen = cut_scenario(get_scenario(scenario) if isinstance(scenario, str) else scenario, duration)
    logs, metrics = {}, {}
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        hover = hover_bank(ev.config, tmp) if "lmpc" in keys else None
        controllers = make_controllers(keys, ev, hover=hover, mode=mode, lam=lam)
        for i, c in enumerate(controllers, 1):
            proxy = wrap(c, i, len(controllers), scen.duration) if wrap is not None else c
            log = simulate(scen, proxy, vehicle=ev.vehicle, noise=noise)
            if wrap is not None:
                proxy.done()
            logs[c.name], metrics[c.name] = log, evaluate(log)
        results = Results(scenario=scen, logs=logs, metrics=metrics)
        pred = evaluate_runs(results, controllers, ev.vehicle, ev.bank.horizon)
    mmpc = next((c.runtime for c in controllers if c.name == "MMPC"), None)
    report = {
        "scenario": scen.name,
        "duration_s": float(scen.duration),
        "bank": str(bank_path),
        "bank_digest": ev.bank.content_digest,
        "n_controllers": int(ev.bank.n_controllers),
        "horizon": int(ev.bank.horizon),
        "sample_time_s": float(ev.bank.sample_time),
        "mode": mmpc.mode if mmpc is not None else (mode or ev.bank.mode),
        "lam": float(mmpc.lam if mmpc is not None else (lam if lam is not None else ev.bank.lam)),
        "hysteresis_deg": float(np.degrees(mmpc.hysteresis if mmpc is not None else ev.bank.hysteresis)),
        "noise": None if noise is None else {"angle_std_deg": math.degrees(noise.angle_std),
                                             "rate_std_deg_s": math.degrees(noise.rate_std),
                                             "seed": noise.seed},
        "controllers": [c.name for c in controllers],
        "metrics": results.metrics,
        "prediction": pred,
    }
    return report, results, controllers
