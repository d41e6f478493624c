"""bankc's attitude loop on RotorPy's Hummingbird: docs/rotorpy.md and benchmarks/results/rotorpy.json.

    python examples/rotorpy_study.py                 # the campaign, ~40 min on 2 cores (--jobs 2)
    python examples/rotorpy_study.py --load benchmarks/results/rotorpy.json   # re-render the page
    python examples/rotorpy_study.py --quick --out DIR   # 0.5 s flights, a 3 x 3 bank (a test)

RotorPy (``pip install rotorpy``; no torch needed, see :mod:`bankc.sim.rotorpy_bridge`)
flies its Hummingbird (``rotorpy/vehicles/hummingbird_params.py``) with its own SE3
position loop, mixer, motor lag (5 ms), rotor drag and Dryden wind. The attitude loop is
RotorPy's SE3Control, or bankc's runtime at 250 Hz given SE3Control's desired attitude and
thrust:

* **LMPC**: a bank of one operating point, hover;
* **MMPC**: a bank over +-60 deg of roll and pitch.

Both banks are built with :func:`bankc.build` from the vehicle's config
(:meth:`RotorPyVehicle.build_config`) and the tuning tables of ``examples/flight.toml``
(the recommended bank: N = 20, Q = diag(1e4, 1e4, 1e4, 50, 50, 50), R = I, DARE terminal
cost, yaw weight 0.4, hover pinned, 11 x 11 grid, 1.5 deg hysteresis), unchanged: this is
what the recommended tuning gives on a 0.5 kg vehicle, not a tuning for it.

The campaign (:data:`CASES`, the wind and its seeds) was fixed and committed before any
wind case ran. Runs marked *diagnostic* answer a question about the result and are never
the result.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import functools
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "benchmarks" / "results" / "rotorpy.json"
PAGE = REPO / "docs" / "rotorpy.md"
FIGURES = REPO / "docs" / "figures"

# ---- the campaign, fixed before any wind case ran -------------------------------------------

#: Dryden gusts: a 2.2 m/s mean wind and RotorPy's own examples' gust intensities
#: (``DrydenGust(sig_wind=[75, 75, 30])``, which give gusts of a few tenths of a m/s).
WIND = {"avg_wind": (2.0, 1.0, 0.0), "sig_wind": (75.0, 75.0, 30.0), "altitude": 2.0}
#: One flight per seed and trajectory and controller.
WIND_SEEDS = (1, 2, 3)
SIM_RATE = 500  # Hz, RotorPy's step (its Dryden model's default dt)
SETTLE_S = 2.0  # s: the "settled" position RMS counts from here
TRAJECTORIES = ("circle", "lissajous", "minsnap", "fast-circle")
MAIN = ("SE3", "LMPC", "MMPC")
#: Diagnostics: (key, what it asks, controllers, trajectories, options)
DIAGNOSTICS = (
    ("rest", "the fast circle started at rest and level (RotorPy's examples start so)",
     MAIN, ("fast-circle",), {"start_at_rest": True}),
    ("se3-250", "RotorPy's SE3Control itself at 250 Hz, held (bankc's rate)",
     ("SE3 @ 250 Hz",), TRAJECTORIES, {}),
    ("thrust-direction", "the same thrust direction given as bankc's own position loop "
     "gives it (roll, pitch at the measured yaw; SE3's heading as the yaw)",
     ("LMPC", "MMPC"), TRAJECTORIES, {"inputs": "thrust-direction"}),
    ("soft-r", "R scaled by the square of the hover stiffness ratio to SE3 (R = 38.7 I), "
     "meant to bring the hover law near SE3's stiffness (the table above gives what it gave)",
     ("LMPC", "MMPC"), ("fast-circle",), {"bank": "soft-r"}),
)
SOFT_R = 38.7  # (6.22)^2: the measured hover stiffness ratio to SE3, squared


def tuning(quick: bool) -> dict:
    """The non-vehicle tables of examples/flight.toml (quick: a 3 x 3 grid)."""
    import tomllib
    with open(REPO / "examples" / "flight.toml", "rb") as f:
        cfg = tomllib.load(f)
    cfg.pop("vehicle")
    if quick:
        cfg["envelope"] = dict(cfg["envelope"], roll_count=3, pitch_count=3)
    return cfg


# ---- banks ---------------------------------------------------------------------------------

def build_banks(out: Path, quick: bool) -> dict:
    """Build the MMPC bank, the one-point LMPC bank and the diagnostic soft-R pair."""
    from rotorpy.vehicles.hummingbird_params import quad_params

    import bankc
    from bankc.sim.rotorpy_bridge import vehicle_facts
    facts = vehicle_facts(quad_params)
    base = tuning(quick)
    hover = dict(base, envelope={"points_deg": [[0.0, 0.0]]})
    soft = {k: dict(v) for k, v in base.items()}
    soft["mpc"]["R"] = [SOFT_R] * 3
    soft_hover = dict(soft, envelope={"points_deg": [[0.0, 0.0]]})
    specs = {"mmpc": base, "lmpc": hover}
    if not quick:
        specs.update({"mmpc-soft-r": soft, "lmpc-soft-r": soft_hover})
    banks = {}
    for key, tun in specs.items():
        t0 = time.perf_counter()
        path = bankc.build(facts.build_config(tun), out / f"hummingbird-{key}.h5", jobs=2)
        banks[key] = {"path": str(path), "build_s": time.perf_counter() - t0}
    return banks


@functools.lru_cache(maxsize=None)
def _bank(path: str):
    from bankc.runtime import load_bank
    return load_bank(path)


# ---- one case --------------------------------------------------------------------------------

def _controller(name: str, banks: dict, bank_set: str, inputs: str | None):
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.vehicles.hummingbird_params import quad_params

    from bankc.runtime import MMPC
    from bankc.sim import rotorpy_bridge as rb
    if name == "SE3":
        return SE3Control(quad_params), None
    if name == "SE3 @ 250 Hz":
        return rb.HeldSE3(quad_params, 0.004), None
    suffix = "-soft-r" if bank_set == "soft-r" else ""
    bank = _bank(banks[name.lower() + suffix]["path"])
    conv = rb.ThrustDirectionInputs() if inputs == "thrust-direction" else None
    return rb.BankcAttitudeLoop(quad_params, MMPC(bank), name, inputs=conv), bank


def run_one(case: dict) -> dict:
    """Fly one case (a dict: trajectory, controller, seed, diagnostic, options, banks, quick)."""
    from rotorpy.vehicles.hummingbird_params import quad_params

    from bankc.sim import rotorpy_bridge as rb
    opts = case["options"]
    ctl, bank = _controller(case["controller"], case["banks"], opts.get("bank", "main"),
                            opts.get("inputs"))
    if bank is None:  # SE3: compare with the main MMPC bank's limit
        bank = _bank(case["banks"]["mmpc"]["path"])
    spec = rb.trajectories(case["quick"])[case["trajectory"]]
    wind = None if case["seed"] is None else rb.WindSpec(**WIND, seed=case["seed"])
    res, series = rb.run_case(quad_params, spec, ctl, wind=wind, sim_rate=SIM_RATE,
                              start_at_rest=opts.get("start_at_rest", False), settle_s=SETTLE_S,
                              limit_rotors=bank.rotors, limit_box=bank.u_max)
    out = {"diagnostic": case["diagnostic"], **dataclasses.asdict(res)}
    if case["trajectory"] == "fast-circle" and case["seed"] is None and case["diagnostic"] is None:
        keep = slice(None, None, 5)
        out["series"] = {"t": series["t"][keep].tolist(), "x": series["x"][keep].tolist(),
                         "x_des": series["x_des"][keep].tolist()}
        if "u" in series:
            out["series"]["tick_t"] = series["tick_t"].tolist()
            out["series"]["controller"] = series["controller"].tolist()
            out["series"]["u"] = series["u"].tolist()
    return out


def cases(banks: dict, quick: bool) -> list:
    """Every case of the campaign, main ones first."""
    seeds = (None,) + (WIND_SEEDS[:1] if quick else WIND_SEEDS)
    todo = [{"trajectory": t, "controller": c, "seed": s, "diagnostic": None, "options": {}}
            for t in TRAJECTORIES for s in seeds for c in MAIN]
    if not quick:
        for key, _, ctls, trajs, opts in DIAGNOSTICS:
            todo += [{"trajectory": t, "controller": c, "seed": None, "diagnostic": key,
                      "options": opts} for t in trajs for c in ctls]
    for c in todo:
        c.update(banks=banks, quick=quick)
    return todo


# ---- analysis without flight -------------------------------------------------------------------

def stiffness(banks: dict) -> dict:
    """The hover laws side by side: SE3's tau = -J (kp e_R + kd omega) against the hover
    controller's unconstrained first move K0 e, and their closed loops on the hover model."""
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.vehicles.hummingbird_params import quad_params

    from bankc.runtime import hover_controller
    se3 = SE3Control(quad_params)
    J = np.diag(se3.inertia)
    out = {"se3": {"kp_att": float(se3.kp_att), "kd_att": float(se3.kd_att),
                   "angle_gain": (J * se3.kp_att).tolist(), "rate_gain": (J * se3.kd_att).tolist(),
                   "wn_rad_s": math.sqrt(se3.kp_att),
                   "zeta": se3.kd_att / (2.0 * math.sqrt(se3.kp_att))}}
    for key in ("lmpc", "mmpc", "lmpc-soft-r"):
        if key not in banks:
            continue
        b = _bank(banks[key]["path"])
        c = hover_controller(b)
        K = -np.asarray(b.K0[c])
        A, B = np.asarray(b.A[c]), np.asarray(b.B[c])
        roll = [0, 3]  # the hover model is decoupled: roll angle and roll rate
        Acl = (A - B @ K)[np.ix_(roll, roll)]
        s = np.log(np.linalg.eigvals(Acl).astype(complex)) / float(b.sample_time)
        info = {"angle_gain": np.diag(K[:, :3]).tolist(), "rate_gain": np.diag(K[:, 3:]).tolist(),
                "angle_ratio": (np.diag(K[:, :3]) / (J * se3.kp_att)).tolist(),
                "rate_ratio": (np.diag(K[:, 3:]) / (J * se3.kd_att)).tolist(),
                "roll_poles_rad_s": sorted((-s.real).round(2).tolist())}
        if key == "mmpc":
            norms = [float(np.linalg.norm(np.asarray(b.K0[i])[:, :3], 2)) for i in range(b.n_controllers)]
            off = [float(np.abs(np.asarray(b.K0[i])[:2, 2]).max()) for i in range(b.n_controllers)]
            info.update(angle_gain_norm_hover=norms[c], angle_gain_norm_max=max(norms),
                        yaw_to_tilt_gain_max=max(off), n_controllers=int(b.n_controllers),
                        representatives_deg=np.degrees(b.operating_points[b.representatives]).round(1).tolist())
        out[key] = info
    return out


def authority() -> dict:
    """Torque at hover thrust along a few directions (zero elsewhere): the X frame as it
    is (RotorPy's mixer and rotor limits) against the "+" stand-in of the bank."""
    from rotorpy.vehicles.hummingbird_params import quad_params

    from bankc.sim.rotorpy_bridge import vehicle_facts
    f = vehicle_facts(quad_params)
    plus = f.plus_stand_in()
    T = f.mass * 9.81
    M_inv = np.linalg.inv(f.mixer_matrix())
    f_lo, f_hi = f.k_eta * f.rotor_speed_min**2, f.k_eta * f.rotor_speed_max**2
    lo, hi = plus.row_bound_values(T)
    G = plus.rows()
    def extents(d):
        v = M_inv @ np.concatenate([[0.0], d])
        x_s = min(((f_hi - T / 4) / vi if vi > 0 else (f_lo - T / 4) / vi) for vi in v if abs(vi) > 1e-15)
        g = G @ d
        p_s = min((hi / gi if gi > 0 else lo / gi) for gi in g if abs(gi) > 1e-15)
        return float(x_s), float(p_s)

    rows = {}
    for name, d in (("roll", (1, 0, 0)), ("pitch", (0, 1, 0)), ("roll = pitch", (1, 1, 0)),
                    ("yaw", (0, 0, 1))):
        d = np.asarray(d, float) / np.linalg.norm(d)
        x_s, p_s = extents(d)
        rows[name] = {"direction": d.tolist(), "x_frame_Nm": x_s, "plus_stand_in_Nm": p_s}
    # the direction where the stand-in reaches furthest beyond the X frame: 4000 directions
    # evenly on the sphere (a Fibonacci lattice)
    n = 4000
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = math.pi * (3.0 - math.sqrt(5.0)) * k
    dirs = np.column_stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z])
    ratios = [(extents(d)[1] / extents(d)[0], i) for i, d in enumerate(dirs)]
    worst = dirs[max(ratios)[1]]
    x_s, p_s = extents(worst)
    rows["worst, with yaw"] = {"direction": worst.tolist(), "x_frame_Nm": x_s, "plus_stand_in_Nm": p_s}
    return {"thrust_N": T, "directions": rows}


def wind_statistics(quick: bool) -> dict:
    """The gusts each seed gives over the longest flight, before any flight."""
    from bankc.sim.rotorpy_bridge import WindSpec, dryden_wind
    n = int(round(10.0 * SIM_RATE))
    out = {}
    for seed in WIND_SEEDS[:1] if quick else WIND_SEEDS:
        w = dryden_wind(WindSpec(**WIND, seed=seed), 1.0 / SIM_RATE)
        s = np.array([w.update(k / SIM_RATE, np.zeros(3)) for k in range(n)])
        out[str(seed)] = {"mean": s.mean(0).tolist(), "std": s.std(0).tolist(),
                          "max_speed": float(np.linalg.norm(s, axis=1).max())}
    return out


# ---- the measurement -------------------------------------------------------------------------------

def _git(*args) -> str:
    try:
        return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _progress(i: int, n: int, f: dict) -> dict:
    print(f"[{i + 1}/{n}] {f['trajectory']} {f['controller']} seed {f['wind_seed']} "
          f"{f['diagnostic'] or ''}: {f['position_rms_m']:.3f} m, {f['wall_s']:.0f} s", flush=True)
    return f


def measure(work: Path, quick: bool, jobs: int) -> dict:
    import importlib.metadata as md

    from rotorpy.vehicles.hummingbird_params import quad_params

    import bankc
    from bankc.sim.rotorpy_bridge import trajectories, vehicle_facts
    t0 = time.perf_counter()
    banks = build_banks(work, quick)
    info = {}
    for key, b in banks.items():
        bank = _bank(b["path"])
        info[key] = {"build_s": round(b["build_s"], 1), "digest": bank.content_digest,
                     "operating_points": int(bank.n_points), "controllers": int(bank.n_controllers),
                     "horizon": int(bank.horizon), "u_max": np.asarray(bank.u_max).tolist(),
                     "size_bytes": Path(b["path"]).stat().st_size}
    todo = cases(banks, quick)
    if jobs > 1:
        from multiprocessing import get_context
        with get_context("spawn").Pool(jobs) as pool:
            flights = [_progress(i, len(todo), f) for i, f in
                       enumerate(pool.imap(run_one, todo, chunksize=1))]
    else:
        flights = [_progress(i, len(todo), run_one(c)) for i, c in enumerate(todo)]
    facts = vehicle_facts(quad_params)
    return {
        "kind": "bankc rotorpy study", "quick": quick, "date": datetime.date.today().isoformat(),
        "commit": _git("rev-parse", "--short", "HEAD"), "bankc": bankc.__version__,
        "rotorpy": md.version("rotorpy"), "python": platform.python_version(),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores", "jobs": jobs,
        "campaign_s": round(time.perf_counter() - t0, 1), "sim_rate_hz": SIM_RATE,
        "settle_s": SETTLE_S, "wind": {**WIND, "seeds": list(WIND_SEEDS[:1] if quick else WIND_SEEDS)},
        "vehicle": {"mass": facts.mass, "inertia_diag": np.diag(facts.inertia).tolist(),
                    "layout": facts.layout, "arm_length": facts.arm_length,
                    "plus_arm_length": facts.plus_arm_length, "k_eta": facts.k_eta, "k_m": facts.k_m,
                    "rotor_speed_min": facts.rotor_speed_min, "rotor_speed_max": facts.rotor_speed_max,
                    "tau_m": facts.tau_m, "config": facts.vehicle_config()},
        "trajectories": {k: {"description": v.description, "duration_s": v.duration}
                         for k, v in trajectories(quick).items()},
        "diagnostics": {k: q for k, q, *_ in DIAGNOSTICS},
        "banks": info, "stiffness": stiffness(banks), "authority": authority(),
        "wind_statistics": wind_statistics(quick), "flights": flights,
    }


# ---- the page ------------------------------------------------------------------------------------

def _f(v, spec=".3g") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(float(v) + 0.0, spec)


def _pct(v) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{100 * v:.1f} %"


def _table(header, rows) -> list:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return out + ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]


def _flight_row(f, label=None) -> list:
    step = f["step_cpu_us"]
    div = "**yes** (" + f["exit"] + f", {f['duration_s']:.2f} s)" if f["diverged"] else "no"
    changes = "-" if f["controller_changes"] < 0 else str(f["controller_changes"])
    return [label or f["controller"], _f(f["position_rms_m"]), _f(f["position_rms_settled_m"]),
            _f(f["attitude_rms_deg"]), _f(f["thrust_direction_rms_deg"]), _f(f["max_tilt_deg"]),
            _pct(f["at_bank_limit"]),
            _pct(f["mixer_clipped"]), changes,
            "-" if step is None else f"{step[0]:.0f} / {step[1]:.0f}",
            "-" if f["position_cpu_us"] is None else f"{step[0] / f['position_cpu_us']:.1f}", div]


HEADER = ["controller", "position RMS [m]", "after 2 s [m]", "attitude RMS [deg]",
          "thrust direction RMS [deg]", "max tilt [deg]",
          "torque at bank limit", "mixer clipped", "controller changes",
          "step CPU median / p99 [us]", "step / SE3 update", "diverged"]


def _mean_over_seeds(flights, traj, ctl) -> list:
    fs = [f for f in flights if f["diagnostic"] is None and f["trajectory"] == traj
          and f["controller"] == ctl and f["wind_seed"] is not None]
    if not fs:
        return []
    def m(key):
        vals = [f[key] for f in fs]
        return float(np.mean(vals)), float(np.min(vals)), float(np.max(vals))
    pos, att, b3 = m("position_rms_m"), m("attitude_rms_deg"), m("thrust_direction_rms_deg")
    lim, clip = m("at_bank_limit"), m("mixer_clipped")
    div = sum(f["diverged"] for f in fs)
    ch = [f["controller_changes"] for f in fs]
    return [ctl, f"{_f(pos[0])} ({_f(pos[1])}-{_f(pos[2])})", f"{_f(att[0])} ({_f(att[1])}-{_f(att[2])})",
            f"{_f(b3[0])} ({_f(b3[1])}-{_f(b3[2])})",
            _pct(lim[0]), _pct(clip[0]), "-" if ch[0] < 0 else "/".join(str(c) for c in ch),
            f"{div} of {len(fs)}"]


def render(data: dict, figures: list) -> str:
    v, st, au = data["vehicle"], data["stiffness"], data["authority"]
    fl = data["flights"]
    se3 = st["se3"]
    lines = [
        "# bankc on RotorPy's Hummingbird",
        "",
        "<!-- generated by examples/rotorpy_study.py from benchmarks/results/rotorpy.json; do not edit -->",
        "",
        "[RotorPy](https://github.com/spencerfolk/rotorpy) (UPenn, PyPI `rotorpy` "
        f"{data['rotorpy']}) is a multirotor simulator with its own SE3 position and attitude "
        "controller, mixer, first-order motors, rotor drag and Dryden wind. Here it is the plant, "
        "flown as a RotorPy user would fly bankc: RotorPy's `SE3Control` computes the desired "
        "attitude and the collective thrust; bankc's runtime (`MMPC.step`) turns them into body "
        "torques at 250 Hz, held between its ticks; RotorPy's own mixer (`cmd_ctbm`) allocates "
        "the rotors. The bridge is `bankc.sim.rotorpy_bridge`; the campaign is "
        "`examples/rotorpy_study.py`"
        + (" (**quick mode: 0.5 s flights on a 3 x 3 bank, not the result**)" if data["quick"] else "")
        + f". Measured at commit {data['commit']} (bankc {data['bankc']}, Python {data['python']}, "
        f"{data['machine']}, {data['jobs']} flights at a time, {data['campaign_s'] / 60:.0f} min).",
        "",
        "    pip install rotorpy            # no torch: the bridge loads RotorPy's numpy Dryden classes only",
        "    python examples/rotorpy_study.py --jobs 2",
        "",
        "## The vehicle and the banks",
        "",
        f"RotorPy's AscTec Hummingbird as its parameter file gives it: m = {v['mass']} kg, "
        f"J = diag({', '.join(_f(x, '.3g') for x in v['inertia_diag'])}) kg m^2, an X frame with "
        f"rotors d = {_f(v['arm_length'], '.3g')} m from the centre, k_eta = {v['k_eta']:.3g} "
        f"N s^2/rad^2, k_m = {v['k_m']:.3g} N m s^2/rad^2, rotor speeds {v['rotor_speed_min']:g}-"
        f"{v['rotor_speed_max']:g} rad/s (thrust-to-weight "
        f"{4 * v['k_eta'] * v['rotor_speed_max'] ** 2 / (v['mass'] * 9.81):.1f}), motor time "
        f"constant {v['tau_m'] * 1e3:g} ms.",
        "",
        "bankc's build config describes the \"+\" layout of the paper's eq. 3 only. The bank is "
        f"built for the \"+\" stand-in with arm d / sqrt(2) = {_f(v['plus_arm_length'], '.4g')} m, "
        "whose torque set lies inside the X frame's at zero yaw torque; RotorPy's mixer uses the "
        f"true X geometry. At hover thrust ({au['thrust_N']:.2f} N) the two give:",
        "",
    ]
    rows = [[k + (" (" + ", ".join(_f(c, ".2f") for c in r["direction"]) + ")" if k.startswith("worst") else ""),
             _f(r["x_frame_Nm"], ".3f"), _f(r["plus_stand_in_Nm"], ".3f"),
             _f(r["plus_stand_in_Nm"] / r["x_frame_Nm"], ".2f")] for k, r in au["directions"].items()]
    lines += _table(["torque direction", "X frame [N m]", "\"+\" stand-in [N m]", "ratio"], rows)
    lines += [
        "",
        "At zero yaw torque the stand-in's (tau_x, tau_y) set is the square inscribed in the X "
        "frame's diamond: the same torque with roll and pitch together, half of it on one axis "
        "alone (the X frame moves all four rotors for roll, the stand-in two). With yaw torque "
        "the stand-in is not inside the X frame: in the last row's direction (found among "
        "4000 directions) it allows the ratio shown, and RotorPy's mixer must clip what the "
        "bank believes it can have (the column \"mixer clipped\").",
        "",
    ]
    rows = [[k, b["operating_points"], b["controllers"], b["horizon"], b["build_s"],
             b["digest"][:12], f"{b['size_bytes'] / 1e6:.2f}"] for k, b in data["banks"].items()]
    lines += _table(["bank", "operating points", "controllers", "N", "build [s]", "digest",
                     "size [MB]"], rows)
    lines += [
        "",
        "Tuning: the tables of `examples/flight.toml` (the recommended bank), unchanged; "
        "`lmpc` is the same tuning on one operating point (hover), `mmpc` the +-60 deg grid. "
        "The `soft-r` banks are a diagnostic (below). The banks are built by the script and not "
        "committed.",
        "",
        "## How stiff the hover laws are",
        "",
        f"SE3Control's attitude law is tau = -J (kp e_R + kd omega) + omega x J omega with kp = "
        f"{se3['kp_att']:g}, kd = {se3['kd_att']:g} (the parameter file's): "
        f"{_f(se3['angle_gain'][0], '.3g')} N m/rad and {_f(se3['rate_gain'][0], '.3g')} N m s/rad "
        f"on roll, a closed loop of {_f(se3['wn_rad_s'], '.3g')} rad/s, damping "
        f"{_f(se3['zeta'], '.2f')}. The bank's hover controller's unconstrained first move u = -K0 e:",
        "",
    ]
    rows = []
    for key in ("lmpc", "lmpc-soft-r"):
        if key in st:
            s = st[key]
            rows.append([key, f"{_f(s['angle_gain'][0], '.3g')} / {_f(s['rate_gain'][0], '.3g')}",
                         f"{_f(s['angle_ratio'][0], '.3g')}x", f"{_f(s['rate_ratio'][0], '.3g')}x",
                         ", ".join(_f(w, ".3g") for w in s["roll_poles_rad_s"])])
    rows.append(["SE3", f"{_f(se3['angle_gain'][0], '.3g')} / {_f(se3['rate_gain'][0], '.3g')}",
                 "1x", "1x", f"{_f(se3['wn_rad_s'], '.3g')} (double)"])
    lines += _table(["hover law", "roll gain [N m/rad] / [N m s/rad]", "angle gain / SE3",
                     "rate gain / SE3", "roll closed-loop poles [rad/s]"], rows)
    lmpc = st.get("lmpc")
    if lmpc:
        lines += [
            "",
            f"The bank's hover law is {_f(lmpc['angle_ratio'][0], '.2f')}x as stiff as SE3's in "
            f"angle gain and {_f(lmpc['rate_ratio'][0], '.2f')}x in rate gain, so it is heavily "
            f"damped: its slower roll pole ({_f(lmpc['roll_poles_rad_s'][0], '.3g')} rad/s, on "
            "the bank's model, motors and delay left out) is slower than SE3's double pole at "
            f"{_f(se3['wn_rad_s'], '.3g')} rad/s, its faster one "
            f"({_f(lmpc['roll_poles_rad_s'][-1], '.3g')} rad/s) is what the 5 ms motors and the "
            "250 Hz hold must follow.",
        ]
    if "mmpc" in st:
        m = st["mmpc"]
        lines += [
            "",
            f"Off hover the MMPC bank's {m['n_controllers']} controllers are stiffer still: the "
            f"largest angle-gain norm is {_f(m['angle_gain_norm_max'], '.3g')} N m/rad against "
            f"{_f(m['angle_gain_norm_hover'], '.3g')} at hover, and their models, linearized in "
            "Euler angles, turn a yaw-angle error into roll and pitch torque (up to "
            f"{_f(m['yaw_to_tilt_gain_max'], '.3g')} N m/rad; the hover model turns it into yaw "
            "torque only).",
        ]
    lines += ["", "## Results", ""]
    for traj, meta in data["trajectories"].items():
        lines += [f"### {traj}: {meta['description']}, {meta['duration_s']:.2f} s", ""]
        rows = [_flight_row(f) for f in fl if f["diagnostic"] is None and f["trajectory"] == traj
                and f["wind_seed"] is None]
        lines += ["No wind:", ""] + _table(HEADER, rows) + [""]
        rows = [r for r in (_mean_over_seeds(fl, traj, c) for c in MAIN) if r]
        if rows:
            lines += [f"Dryden wind, seeds {', '.join(str(s) for s in data['wind']['seeds'])}: mean "
                      "(min-max) over the seeds:", ""]
            lines += _table(["controller", "position RMS [m]", "attitude RMS [deg]",
                             "thrust direction RMS [deg]", "torque at bank limit", "mixer clipped", "controller changes",
                             "diverged"], rows) + [""]
    lines += [
        "Columns: position RMS of |x - x_d| over every 2 ms step from t = 0 (every flight starts "
        "on the trajectory, moving with it, at the attitude of its feed-forward), and from "
        f"t = {data['settle_s']:g} s on; attitude RMS: the angle between SE3Control's desired "
        "rotation and the attitude; thrust direction RMS: the angle between the desired and "
        "the actual body z axis (the heading about it left out); torque at bank limit: the share of bankc steps whose torque "
        "lies on the bank's limit (the stand-in's rotor rows at the step's thrust, or its box), "
        "for SE3 the share of its torques *beyond* that limit; mixer clipped: the share of "
        "steps at which RotorPy's mixer had to clip a rotor speed (true X geometry); step CPU: "
        "thread CPU time of one `MMPC.step` in the loop, and its ratio to the SE3Control update "
        "at the same tick (measured in the same run: the machine is shared, the ratio is the "
        "steadier number); diverged: RotorPy's safety stop, a non-finite state or tilt beyond "
        "90 deg.",
        "",
        "The wind (RotorPy's `DrydenGust` model, mean "
        f"{tuple(data['wind']['avg_wind'])} m/s, `sig_wind` = {tuple(data['wind']['sig_wind'])}, "
        f"altitude {data['wind']['altitude']} m; seeds fixed before any wind case ran) over 10 s:",
        "",
    ]
    rows = [[seed, ", ".join(_f(x, ".2f") for x in w["mean"]), ", ".join(_f(x, ".2f") for x in w["std"]),
             _f(w["max_speed"], ".2f")] for seed, w in data["wind_statistics"].items()]
    lines += _table(["seed", "mean [m/s]", "std [m/s]", "max speed [m/s]"], rows)
    lines += [
        "",
        "RotorPy's `sig_wind` is not the gusts' standard deviation: its filter is fed one "
        "uniform draw per step, so the gusts it gives are far weaker than the parameter reads.",
        "",
    ]
    diag = [f for f in fl if f["diagnostic"] is not None]
    if diag:
        lines += ["## Diagnostics (never the result)", ""]
        for key, question in data["diagnostics"].items():
            rows = [_flight_row(f, f"{f['controller']}, {f['trajectory']}") for f in diag
                    if f["diagnostic"] == key]
            if rows:
                lines += [f"**{key}**: {question}.", ""] + _table(HEADER, rows) + [""]
    for fig, caption in figures:
        lines += [f"![{caption}](figures/{fig})", "", f"*{caption}*", ""]
    lines += [
        "## Conventions",
        "",
        "* RotorPy's quaternion is [x, y, z, w] (scalar last), body to world, z up, as scipy's "
        "`Rotation.from_quat` reads it; bankc's angles are the ZYX angles of eq. 1, "
        "R = Rz(yaw) Ry(pitch) Rx(roll), also z up: the same frame, no sign change. The "
        "conversion is tested against closed forms and against scipy.",
        "* The body rates are RotorPy's `w` (body axes), bankc's [p, q, r].",
        "* The desired attitude is SE3Control's R_d (`cmd_q`); x_ref is its ZYX angles and the "
        "desired rates (0, 0, yaw rate of the trajectory), as SE3Control uses them.",
        "* The thrust given to `MMPC.step` is SE3Control's `cmd_thrust`, the desired force on "
        "the current body z axis; the torque limits of the step follow it.",
        "",
    ]
    return "\n".join(lines)


def figure(data: dict, out: Path) -> list:
    """The fast circle without wind: path and torque of each main controller."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fs = [f for f in data["flights"] if "series" in f]
    if not fs:
        return []
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4.2))
    for f in fs:
        x = np.asarray(f["series"]["x"])
        a.plot(x[:, 0], x[:, 1], label=f["controller"], lw=1)
    xd = np.asarray(fs[0]["series"]["x_des"])
    a.plot(xd[:, 0], xd[:, 1], "k--", lw=0.8, label="reference")
    a.set_aspect("equal")
    a.set_xlabel("x [m]")
    a.set_ylabel("y [m]")
    a.legend(fontsize=8)
    for f in fs:
        if "u" in f["series"]:
            u = np.asarray(f["series"]["u"])
            b.plot(f["series"]["tick_t"], u[:, 0], lw=0.8, label=f"{f['controller']} tau_x")
    b.set_xlabel("t [s]")
    b.set_ylabel("N m")
    b.legend(fontsize=8)
    fig.tight_layout()
    name = "rotorpy-fast-circle.png"
    fig.savefig(out / name, dpi=90)
    plt.close(fig)
    return [(name, "Fast circle (1 m at 0.5 Hz), no wind: the paths, and bankc's roll torque")]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="0.5 s flights, a 3 x 3 bank, one seed")
    ap.add_argument("--jobs", type=int, default=1, help="flights at a time (processes)")
    ap.add_argument("--load", type=Path, help="render the page from this JSON, fly nothing")
    ap.add_argument("--out", type=Path, help="folder for the JSON, the page and the figure "
                    "(default: benchmarks/results, docs and docs/figures of the repository)")
    args = ap.parse_args(argv)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
    results = args.out / "rotorpy.json" if args.out else RESULTS
    page = args.out / "rotorpy.md" if args.out else PAGE
    figures = args.out if args.out else FIGURES
    if args.load:
        data = json.loads(args.load.read_text())
    else:
        with tempfile.TemporaryDirectory() as tmp:
            data = measure(Path(tmp), args.quick, args.jobs)
        results.write_text(json.dumps(data, indent=1) + "\n")
        print(f"wrote {results}")
    figs = figure(data, figures)
    page.write_text(render(data, figs))
    print(f"wrote {page}")
    for f in data["flights"]:
        if f["diagnostic"] is None:
            print(f"{f['trajectory']:12s} {str(f['wind_seed']):5s} {f['controller']:6s} "
                  f"pos {f['position_rms_m']:.3f} m  att {f['attitude_rms_deg']:.1f} deg  "
                  f"limit {100 * f['at_bank_limit']:.1f} %  changes {f['controller_changes']}  "
                  f"{'DIVERGED ' + f['exit'] if f['diverged'] else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
