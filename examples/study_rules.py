"""The study's rules and constants, each with its argument, fixed before any run.

**Grid.** ``examples/tuned-odd.toml``: the tuned vehicle and weights (realistic kQ, Q =
diag(1e4, 1e4, 1e4, 50, 50, 50), P = DARE, R = I, N = 5) on an 11 x 11 grid over +-60 deg,
so that hover is a node (the 10 x 10 grid has none: its nearest node is 6.7 deg away in
roll and pitch, and the paper's LMPC is the hover model). Spacing 12 deg; the nearest node
is at most 6 sqrt(2) = 8.5 deg away from any attitude inside the grid.

**Rules** (the keys of ``[reduction]`` and ``[switching]`` each adds to the paper's exact
nu-gap cover at delta_th = 0.2):

* ``pin``: hover pinned (``pinned_deg = [[0, 0]]``): hover is then flown by its own
  model, ``LMPC(bank)`` is the hover controller and MMPC contains LMPC.
* ``cap12`` / ``cap24``: a point may be served only by a representative at most one /
  two grid spacings away (:data:`CAPS_DEG`, derived from the base grid). One spacing
  lets each point be served by itself or an axis neighbour; two add the diagonal
  neighbours (17 deg) and the second axis neighbours. The defect to remove was hover flown
  by a model 21 deg away whose kinematics row reads phi_dot = p - 0.36 r (tan 20 deg):
  one spacing bounds that coupling at tan 12 deg = 0.21, two at tan 24 deg = 0.45.
* ``slow2``: closed-loop quality edges (``max_slowdown``): a representative may serve a
  point only if its first-move gain K0, on the point's own model, gives a stable loop
  whose slowest time constant is at most :data:`MAX_SLOWDOWN` = 2 times that of the
  point's own controller. Why 2: the tuned bank promises a 45 deg roll step settled to
  2 deg within 0.6 s (``tests/test_tuned_bank.py``); a first-order envelope enters the
  2 deg band after ln(45 / 2) = 3.1 time constants, so a served loop may have a time
  constant up to 0.6 / 3.1 = 0.19 s; the slowest own loop on the 11 x 11 grid is
  0.097 s (``bankc build examples/tuned-odd.toml``, "slowest loop"), and 0.19 / 0.097 = 2.0.
* ``hyst``: selection hysteresis :data:`HYSTERESIS_DEG` = 1.5 deg: three standard
  deviations of the 0.5 deg attitude noise of :data:`NOISE_LEVELS` (the selector keeps the
  current point until the state is more than h past the cell border, so noise alone
  crosses back with probability ~0.1 % per sample).
* combinations of these, and ``none``: no reduction (121 controllers), the reference.

**Acceptance**, checked by :func:`acceptance`: scenario-1 error norm MMPC <=
LMPC; helix position RMS (whole run) MMPC <= 1.05 x LMPC; no
chattering episode (a pair of controllers alternating within 0.1 s for more than 3
switches) in either scenario; MMPC within 5 % of the unreduced grid's MMPC on both
(scenario-1 error norm and helix position RMS no more than 5 % above; being better is
allowed); every run finite. The late helix RMS (t >= 5 s) is reported, not part of it.

**Choice of rule** (:func:`choose_rule`): among the rules that pass, the fewest
controllers; ties: the smaller scenario-1 MMPC error norm.

**Horizon and yaw weight** (:func:`choose_horizon`), on the chosen rule: N in {5, 10, 20,
40}, with yaw weight 1 (the weights as written) and 0.4 (PX4's MC_YAW_WEIGHT default,
fixed from the physics before any run: yaw does not move the thrust vector, and the
rotors give 13x less yaw than roll/pitch torque). A step must stay well below Ts: median
step time (the harness's, MMPC, worst of the two scenarios) at most :data:`STEP_BUDGET_S`
= Ts / 10 = 0.4 ms in Python. N: among the horizons that pass the acceptance (against the
unreduced grid at the same N and yaw weight) and the budget at yaw weight 1, the one with
the smallest scenario-1 MMPC error norm, except that a shorter horizon within 5 % of that
error is preferred (cheaper, same accuracy). Yaw weight 0.4 is adopted at that N if it
passes the acceptance and lowers MMPC's late helix position RMS (what tilt priority is for).

**Robustness** (:func:`robustness_verdict`), on the committed recommended bank: white
noise on the measured attitude of 0.5 deg and 1 deg/s std (the roll/pitch accuracy MEMS
AHRS datasheets quote, 0.5-1 deg; PX4's EKF2_GYR_NOISE default is 0.015 rad/s = 0.86
deg/s), and twice that, 3 seeds each, on scenario 1, the helix and the helix with
mirrored yaw steps. Divergence: a non-finite state, a tilt beyond 90 deg, or a late helix
position RMS above 0.5 m (a tenth of the helix radius).
"""

from __future__ import annotations

import copy
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
BASE = REPO / "examples" / "tuned-odd.toml"
RECOMMENDED_CONFIG = REPO / "examples" / "flight.toml"
RECOMMENDED_BANK = REPO / "banks" / "flight.h5"
PAPER_SCENARIOS = ("attitude", "position")

NOISE_LEVELS = ({"angle_std_deg": 0.5, "rate_std_deg_s": 1.0}, {"angle_std_deg": 1.0, "rate_std_deg_s": 2.0})
MAX_SLOWDOWN = 2.0
#: Three standard deviations of the first noise level's attitude noise.
HYSTERESIS_DEG = 3 * NOISE_LEVELS[0]["angle_std_deg"]
YAW_WEIGHT = 0.4
HORIZONS = (5, 10, 20, 40)
YAW_WEIGHTS = (1.0, YAW_WEIGHT)
STEP_BUDGET_S = 0.004 / 10
HELIX_RATIO = 1.05
VS_UNREDUCED = 1.05
SHORTER_WITHIN = 1.05
NOISE_SEEDS = (1, 2, 3)
ROBUSTNESS_SCENARIOS = ("attitude", "position", "position-mirrored")
DIVERGED_TILT_DEG = 90.0
DIVERGED_LATE_POSITION_M = 0.5

#: Metrics kept per run.
KEPT = ("rms_error_deg", "rms_error_norm_deg", "rms_torque", "rms_torque_norm", "compute_ms_median",
        "compute_ms_p99", "settling_time_max", "rms_position_error_norm", "rms_position_error_norm_late",
        "controller_changes", "controller_changes_per_s", "chattering_episodes")


def base_config() -> dict:
    from bankc.compile.config import load_config

    return load_config(BASE).to_dict()


def grid_spacing_deg(config: dict) -> float:
    """Roll spacing of the base grid (the pitch axis is the same), deg."""
    e = config["envelope"]
    return (e["roll_deg"][1] - e["roll_deg"][0]) / (e["roll_count"] - 1)


_SPACING = grid_spacing_deg(base_config())
#: One and two grid spacings of the base grid.
CAPS_DEG = (_SPACING, 2 * _SPACING)

_PIN = {"reduction.pinned_deg": [[0.0, 0.0]]}
_CAP = {f"cap{c:g}": {"reduction.max_distance_deg": c} for c in CAPS_DEG}
_SLOW = {"reduction.max_slowdown": MAX_SLOWDOWN}
_HYST = {"switching.hysteresis_deg": HYSTERESIS_DEG}
_c1, _c2 = (f"cap{c:g}" for c in CAPS_DEG)

#: Rule name -> config changes ("section.key": value) on the base config.
RULES = {
    "paper": {},
    "pin": _PIN,
    _c1: _CAP[_c1],
    _c2: _CAP[_c2],
    "slow2": _SLOW,
    "hyst": _HYST,
    f"pin+{_c1}": {**_PIN, **_CAP[_c1]},
    f"pin+{_c2}": {**_PIN, **_CAP[_c2]},
    "pin+slow2": {**_PIN, **_SLOW},
    "pin+hyst": {**_PIN, **_HYST},
    f"pin+{_c1}+slow2": {**_PIN, **_CAP[_c1], **_SLOW},
    f"pin+{_c2}+slow2": {**_PIN, **_CAP[_c2], **_SLOW},
    f"pin+{_c1}+hyst": {**_PIN, **_CAP[_c1], **_HYST},
    f"pin+{_c2}+hyst": {**_PIN, **_CAP[_c2], **_HYST},
    "pin+slow2+hyst": {**_PIN, **_SLOW, **_HYST},
    f"pin+{_c1}+slow2+hyst": {**_PIN, **_CAP[_c1], **_SLOW, **_HYST},
    f"pin+{_c2}+slow2+hyst": {**_PIN, **_CAP[_c2], **_SLOW, **_HYST},
    "none": {"reduction.method": "none"},
}


def variant(config: dict, changes: dict) -> dict:
    """A copy of ``config`` with ``{"section.key": value}`` changes."""
    out = copy.deepcopy(config)
    for key, value in changes.items():
        section, name = key.split(".")
        out.setdefault(section, {})[name] = copy.deepcopy(value)
    return out


def _err(runs, who="MMPC"):
    return runs["attitude"][who]["rms_error_norm_deg"]


def _pos(runs, who="MMPC"):
    return runs["position"][who]["rms_position_error_norm"]


def acceptance(runs: dict, unreduced: dict) -> dict:
    """Each acceptance point of the module docstring: name -> (passed, measured text)."""
    e, el, pm, pl = _err(runs), _err(runs, "LMPC"), _pos(runs), _pos(runs, "LMPC")
    eu, pu = _err(unreduced), _pos(unreduced)
    chat = [runs[s]["MMPC"].get("chattering_episodes", 0) for s in PAPER_SCENARIOS]
    finite = all(r[w]["finite"] for r in runs.values() for w in r)
    return {
        "error <= LMPC": (e <= el, f"{e:.3g} vs {el:.3g} deg"),
        "helix <= 1.05 LMPC": (pm <= HELIX_RATIO * pl, f"{pm:.4g} vs {pl:.4g} m ({pm / pl:.3f})"),
        "no chattering": (sum(chat) == 0, f"{chat[0]} / {chat[1]} episodes"),
        "error within 5 % of unreduced": (e <= VS_UNREDUCED * eu, f"{e:.3g} vs {eu:.3g} deg ({e / eu:.3f})"),
        "helix within 5 % of unreduced": (pm <= VS_UNREDUCED * pu, f"{pm:.4g} vs {pu:.4g} m ({pm / pu:.3f})"),
        "finite": (finite, "yes" if finite else "no"),
    }


def choose_rule(rows: dict) -> dict:
    """The fewest controllers among the rules that pass; ties: smaller scenario-1 error."""
    unreduced = rows["none"]["runs"]
    verdicts = {name: acceptance(r["runs"], unreduced) for name, r in rows.items()}
    passing = [n for n in rows if n != "none" and all(ok for ok, _ in verdicts[n].values())]
    pick = min(passing, key=lambda n: (rows[n]["bank"]["M_reduced"], _err(rows[n]["runs"])), default=None)
    return {"rule": pick, "passing": passing,
            "verdicts": {n: {k: [bool(ok), txt] for k, (ok, txt) in v.items()} for n, v in verdicts.items()}}


def _step(runs) -> float:
    return max(runs[s]["MMPC"]["compute_ms_median"] for s in PAPER_SCENARIOS) / 1e3


def choose_horizon(rows: dict, rule: str) -> dict:
    """N and yaw weight by the module docstring's rule."""
    def row(N, yw, ref=rule):
        return rows[f"N{N}-yw{yw:g}-{ref}"]

    def passes(N, yw):
        acc = acceptance(row(N, yw)["runs"], row(N, yw, "none")["runs"])
        return all(ok for ok, _ in acc.values()), acc

    ok_n = [N for N in HORIZONS if passes(N, 1.0)[0] and _step(row(N, 1.0)["runs"]) <= STEP_BUDGET_S]
    verdicts = {f"N{N}-yw{yw:g}": {k: [bool(ok), txt] for k, (ok, txt) in passes(N, yw)[1].items()}
                for N in HORIZONS for yw in YAW_WEIGHTS}
    budget = {N: _step(row(N, 1.0)["runs"]) <= STEP_BUDGET_S for N in HORIZONS}
    if not ok_n:
        return {"N": None, "yaw_weight": None, "candidates": [], "verdicts": verdicts, "budget": budget}
    best = min(_err(row(N, 1.0)["runs"]) for N in ok_n)
    N = min(n for n in ok_n if _err(row(n, 1.0)["runs"]) <= SHORTER_WITHIN * best)
    late = {yw: row(N, yw)["runs"]["position"]["MMPC"]["rms_position_error_norm_late"] for yw in YAW_WEIGHTS}
    tilt_ok = passes(N, YAW_WEIGHT)[0] and late[YAW_WEIGHT] < late[1.0]
    return {"N": N, "yaw_weight": YAW_WEIGHT if tilt_ok else 1.0, "candidates": ok_n,
            "verdicts": verdicts, "budget": budget, "late_helix_m": {f"{k:g}": v for k, v in late.items()}}


def diverged(run: dict, scenario: str) -> bool:
    if not run["finite"] or run["tilt_max_deg"] > DIVERGED_TILT_DEG:
        return True
    late = run.get("rms_position_error_norm_late")
    return scenario != "attitude" and (late is None or late > DIVERGED_LATE_POSITION_M)


def robustness_verdict(rows: list) -> dict:
    """Runs that diverged, per controller; ``ok`` when MMPC never did."""
    bad = [{"noise": r["noise"], "seed": r["seed"], "scenario": r["scenario"], "controller": c}
           for r in rows for c, run in r["runs"].items() if diverged(run, r["scenario"])]
    return {"diverged": bad, "ok": not any(b["controller"] == "MMPC" for b in bad),
            "runs": sum(len(r["runs"]) for r in rows)}

