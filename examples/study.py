"""The measurements behind the recommended bank, one stage at a time.

    python examples/study.py rules         # reduction rules on the tuned vehicle, 11 x 11 grid
    python examples/study.py horizon       # N in {5, 10, 20, 40} x yaw weight {1, 0.4}
    python examples/study.py robustness    # sensor noise, mirrored yaw steps (committed bank)
    python examples/study.py independent   # independent set points: only once the choice is committed
    python examples/study.py render        # docs/study.md from the saved numbers

Each stage saves its numbers under its name in ``benchmarks/results/closed_loop_study.json``
and ``render`` writes ``docs/study.md`` from that file only. Every bank is built from a
config (``examples/tuned-odd.toml`` with the rule's keys changed, or the recommended
``examples/flight.toml``) and flown with :func:`bankc.sim.evaluate.evaluate_bank`, what
``bankc simulate`` runs. The constants below were fixed, with their arguments, before any
of these runs (see the module ``study_rules``' docstring, printed on the page).
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "examples"))

import study_rules as R  # noqa: E402

OUT = REPO / "benchmarks" / "results" / "closed_loop_study.json"
PAGE = REPO / "docs" / "study.md"


# ---- building and flying ----------------------------------------------------------------

def build(config: dict, path: Path) -> dict:
    """Build ``config`` into ``path``; the bank's facts the tables need."""
    from bankc.compile.pipeline import build_bank
    from bankc.quadrotor import attitude_distance

    res = build_bank(config, path, jobs=2, progress=False)
    env, red = res.envelope, res.reduction
    ops = env.operating_points
    served_by = ops[red.representative_points[red.assignment]]
    dist = np.degrees(attitude_distance(ops, served_by, env.roll_periodic).diagonal())
    hover = int(np.argmin(np.abs(ops).sum(axis=1)))
    return {"M": int(len(env)), "M_reduced": int(red.representatives.size),
            "hover_is_representative": bool(np.abs(ops[red.representative_points]).sum(axis=1).min() < 1e-12),
            "hover_served_by_deg": np.degrees(served_by[hover]).tolist(),
            "distance_to_model_deg_max": float(dist.max()),
            "distance_to_model_deg_median": float(np.median(dist)),
            "slowest_time_constant_s": float(np.nanmax(res.controllers.health_time_constant)),
            "digest": res.content_digest}


def fly(bank: Path, scenario, keys, noise=None, workdir=None) -> dict:
    """The metrics of each controller on one scenario (see :data:`study_rules.KEPT`)."""
    from bankc.sim.evaluate import evaluate_bank, to_jsonable

    report, results, _ = evaluate_bank(bank, scenario, keys, noise=noise, workdir=workdir)
    out = {}
    for name, m in report["metrics"].items():
        row = {k: m.get(k) for k in R.KEPT if k in m}
        log = results.logs[name]
        row["tilt_max_deg"] = float(np.degrees(np.hypot(log.x[:, 0], log.x[:, 1])).max())
        row["finite"] = bool(np.all(np.isfinite(log.x)) and np.all(np.isfinite(log.position)))
        out[name] = row
    return to_jsonable(out)


def fly_pair(bank: Path, lmpc_cache: dict, key: str, workdir) -> dict:
    """MMPC on both paper scenarios; LMPC once per distinct MPC setting (``key``)."""
    runs = {s: fly(bank, s, ["mmpc"], workdir=workdir) for s in R.PAPER_SCENARIOS}
    if key not in lmpc_cache:
        lmpc_cache[key] = {s: fly(bank, s, ["lmpc"], workdir=workdir)["LMPC"] for s in R.PAPER_SCENARIOS}
    for s in R.PAPER_SCENARIOS:
        runs[s]["LMPC"] = lmpc_cache[key][s]
    return runs


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ---- stages -----------------------------------------------------------------------------

def stage_rules(work: Path) -> dict:
    lmpc: dict = {}
    rows = {}
    for name, changes in R.RULES.items():
        cfg = R.variant(R.base_config(), changes)
        path = work / f"rule-{name}.h5"
        _say(f"== rule {name}: build")
        facts = build(cfg, path)
        _say(f"== rule {name}: {facts['M_reduced']} controllers; fly")
        rows[name] = {"changes": changes, "bank": facts, "runs": fly_pair(path, lmpc, "base", work)}
    return {"base": str(R.BASE.relative_to(REPO)), "rules": rows,
            "choice": R.choose_rule(rows)}


def stage_horizon(work: Path, rule: str) -> dict:
    lmpc: dict = {}
    rows = {}
    for N in R.HORIZONS:
        for yw in R.YAW_WEIGHTS:
            for ref in (rule, "none"):
                cfg = R.variant(R.base_config(), {**R.RULES[ref], "mpc.horizon": N, "mpc.yaw_weight": yw})
                tag = f"N{N}-yw{yw:g}-{ref}"
                path = work / f"{tag}.h5"
                _say(f"== {tag}: build")
                facts = build(cfg, path)
                _say(f"== {tag}: {facts['M_reduced']} controllers; fly")
                rows[tag] = {"N": N, "yaw_weight": yw, "rule": ref, "bank": facts,
                             "runs": fly_pair(path, lmpc, f"N{N}-yw{yw:g}", work)}
    return {"rule": rule, "rows": rows, "choice": R.choose_horizon(rows, rule)}


def stage_robustness(work: Path, bank: Path) -> dict:
    from bankc.sim.harness import SensorNoise

    rows = []
    for level in R.NOISE_LEVELS:
        for seed in R.NOISE_SEEDS:
            noise = SensorNoise(math.radians(level["angle_std_deg"]), math.radians(level["rate_std_deg_s"]), seed)
            for scen in R.ROBUSTNESS_SCENARIOS:
                _say(f"== noise {level} seed {seed}: {scen}")
                rows.append({"noise": level, "seed": seed, "scenario": scen,
                             "runs": fly(bank, scen, ["mmpc", "lmpc"], noise=noise, workdir=work)})
    for scen in R.ROBUSTNESS_SCENARIOS:
        _say(f"== no noise: {scen}")
        rows.append({"noise": None, "seed": None, "scenario": scen,
                     "runs": fly(bank, scen, ["mmpc", "lmpc"], workdir=work)})
    return {"bank": str(bank.relative_to(REPO)), "rows": rows, "verdict": R.robustness_verdict(rows)}


def stage_independent(work: Path, bank: Path) -> dict:
    from bankc.sim.scenarios import INDEPENDENT_SEED, independent_scenarios

    committed = _git("log", "-1", "--format=%h %s", "--", str(R.RECOMMENDED_CONFIG.relative_to(REPO)))
    dirty = _git("status", "--porcelain", "--", str(R.RECOMMENDED_CONFIG.relative_to(REPO)), str(bank.relative_to(REPO)))
    if not committed or dirty:
        raise SystemExit("independent set points run only on a committed recommended config and bank "
                         f"({R.RECOMMENDED_CONFIG.name}, {bank.name}): commit the choice first")
    attitude, position = independent_scenarios()
    runs = {}
    for scen, keys in ((attitude, ["mmpc", "lmpc", "nmpc", "indi", "smc"]), (position, ["mmpc", "lmpc", "nmpc"])):
        _say(f"== independent: {scen.name}")
        runs[scen.name] = fly(bank, scen, keys, workdir=work)
    return {"bank": str(bank.relative_to(REPO)), "seed": INDEPENDENT_SEED, "config_commit": committed,
            "setpoints_deg": [list(p) for p in attitude.setpoints_deg],
            "helix": {"radius_m": position.radius, "angular_rate_rad_s": position.angular_rate,
                      "climb_rate_m_s": position.climb_rate, "yaw_sequence_deg": list(position.yaw_sequence_deg)},
            "runs": runs}


# ---- bookkeeping --------------------------------------------------------------------------

def _git(*args) -> str:
    try:
        return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ""


def load() -> dict:
    return json.loads(OUT.read_text()) if OUT.is_file() else {}


def save(data: dict, stage: str, value: dict) -> None:
    value["generated_utc"] = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    value["commit"] = _git("rev-parse", "--short", "HEAD") or "unknown"
    data[stage] = value
    OUT.write_text(json.dumps(data, indent=1) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stage", choices=["rules", "horizon", "robustness", "independent", "render"])
    ap.add_argument("--workdir", type=Path, help="where the study's banks are built (default: a temporary folder)")
    ap.add_argument("--rule", help="horizon: the rule to sweep (default: the rules stage's choice)")
    ap.add_argument("--bank", type=Path, default=R.RECOMMENDED_BANK,
                    help="robustness / independent: the bank (default: the recommended one)")
    args = ap.parse_args(argv)
    data = load()
    if args.stage != "render":
        with tempfile.TemporaryDirectory(dir=args.workdir) as tmp:
            work = Path(tmp)
            if args.stage == "rules":
                save(data, "rules", stage_rules(work))
            elif args.stage == "horizon":
                rule = args.rule or data["rules"]["choice"]["rule"]
                save(data, "horizon", stage_horizon(work, rule))
            elif args.stage == "robustness":
                save(data, "robustness", stage_robustness(work, args.bank.resolve()))
            else:
                save(data, "independent", stage_independent(work, args.bank.resolve()))
    from study_page import render

    PAGE.write_text(render(data) + "\n")
    _say(f"wrote {PAGE.relative_to(REPO)}" + ("" if args.stage == "render" else f" and {OUT.relative_to(REPO)}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
