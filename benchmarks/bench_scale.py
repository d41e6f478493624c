"""How the build scales: 100, 400 and 2,500 models, 1 and 2 workers, with and without pruning.

    python benchmarks/bench_scale.py                 # 10 x 10, 20 x 20, 50 x 50 (about 20 min here)
    python benchmarks/bench_scale.py --quick         # 10 x 10 and 20 x 20 only
    python benchmarks/bench_scale.py --sizes 50 --workers 2

Every build is the default (paper) config on an n x n grid over the same +-60 deg
envelope, with the Hamiltonian nu-gap solver and the exact reduction, through
``bankc.compile.pipeline.build_bank`` (the local executor, ``--jobs`` = workers). The exact
set cover runs with ``reduction.time_limit_s = --time-limit`` (default 120 s); a row whose
M' is not proven minimal shows HiGHS's lower bound as ``(>= L)``.

Unpruned builds above ``--max-full-pairs`` pairs (the 2,500-model one: 3,123,750 pairs,
about 50 CPU-minutes) are not run in full: the gap stage is timed on ``--sample-pairs``
pairs drawn at random, and its full time is that rate times the pair count; such rows say
"sampled". Every pruned build that has a full twin is checked to give the same
representatives and assignment.

Target (issue 8, this 2-core machine): the 2,500-model bank with pruning in <= 15 min,
and a near-2x speed-up of the gap stage from 1 to 2 workers. Prints a table and one
JSON line; ``--out`` also writes the JSON to a file.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # as the CLI does
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from bankc.compile.config import default_config_text, parse_config  # noqa: E402
from bankc.compile.envelope import make_envelope  # noqa: E402
from bankc.compile.gapmatrix import BLOCK, _local  # noqa: E402
from bankc.compile.linearize import linearize  # noqa: E402
from bankc.compile.pipeline import build_bank  # noqa: E402

TARGET_2500_PRUNED_S = 15 * 60.0


def grid_config(n: int, time_limit: float):
    text = (default_config_text().replace("roll_count = 10", f"roll_count = {n}")
            .replace("pitch_count = 10", f"pitch_count = {n}")
            .replace('method = "exact"', f'method = "exact"\ntime_limit_s = {time_limit!r}'))
    return parse_config(text).with_overrides(solver="hamiltonian")


def sampled_rate(cfg, n_pairs: int, workers: int, seed: int = 0) -> tuple[float, int]:
    """Pairs per second of the local executor on ``n_pairs`` random pairs of the bank."""
    from bankc import gap as gapmod

    env = make_envelope(cfg.envelope)
    m = linearize(env.operating_points, cfg.vehicle.inertia, cfg.sample_time)
    K = len(m)
    rng = np.random.default_rng(seed)
    i = rng.integers(0, K, size=2 * n_pairs)
    j = rng.integers(0, K, size=2 * n_pairs)
    keep = i < j
    pairs = list(zip(i[keep][:n_pairs].tolist(), j[keep][:n_pairs].tolist()))
    t0 = time.perf_counter()
    systems = [(m.A[k], m.B[k], m.C, m.D) for k in range(K)]
    symbols = [gapmod.prepare(s, dt=m.sample_time) for s in systems]
    spec = (symbols, systems, m.sample_time, "nugap", "hamiltonian")
    blocks = [pairs[k:k + BLOCK] for k in range(0, len(pairs), BLOCK)]
    with _local(spec, workers) as run:
        done = sum(len(rows) for rows in run(blocks))
    return done / (time.perf_counter() - t0), done


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="sizes 10 and 20 only")
    ap.add_argument("--sizes", default=None, help="grid sizes n (n x n models), comma-separated")
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--max-full-pairs", type=int, default=100_000)
    ap.add_argument("--sample-pairs", type=int, default=20_000)
    ap.add_argument("--time-limit", type=float, default=120.0,
                    help="reduction.time_limit_s of the exact set cover (s); 0 = until proven")
    ap.add_argument("--out", default=None, help="also write the JSON here")
    args = ap.parse_args(argv)
    sizes = [int(s) for s in (args.sizes or ("10,20" if args.quick else "10,20,50")).split(",")]
    workers = [int(w) for w in args.workers.split(",")]

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            cfg = grid_config(n, args.time_limit)
            K = n * n
            pairs = K * (K - 1) // 2
            for w in workers:
                results = {}
                for prune in (True, False):
                    tag = f"n{n}-w{w}-{'pruned' if prune else 'full'}"
                    if not prune and pairs > args.max_full_pairs:
                        rate, done = sampled_rate(cfg, args.sample_pairs, w)
                        rows.append({"models": K, "workers": w, "prune": False, "sampled": True,
                                     "pairs_total": pairs, "pairs_computed": done,
                                     "gap_s": pairs / rate, "total_s": None, "pairs_per_s": rate,
                                     "skipped_fraction": 0.0, "reduce_s": None, "M_reduced": None,
                                     "same_as_full": None})
                        print(f"  {tag}: sampled {done} pairs, {rate:.0f} pairs/s", file=sys.stderr)
                        continue
                    t0 = time.perf_counter()
                    res = build_bank(cfg, os.path.join(tmp, f"{tag}.h5"), jobs=w, prune=prune, progress=False)
                    total = time.perf_counter() - t0
                    results[prune] = res
                    done = res.gaps.n_computed
                    rows.append({"models": K, "workers": w, "prune": prune, "sampled": False,
                                 "pairs_total": pairs, "pairs_computed": done,
                                 "gap_s": res.seconds["gap_matrix"], "total_s": total,
                                 "pairs_per_s": done / res.seconds["gap_matrix"],
                                 "skipped_fraction": 1.0 - done / pairs, "reduce_s": res.seconds["reduce"],
                                 "M_reduced": int(res.reduction.representatives.size),
                                 "tie_break": bool(res.reduction.tie_break),
                                 "proven_minimal": bool(res.reduction.proven_minimal),
                                 "lower_bound": int(res.reduction.lower_bound), "same_as_full": None})
                    print(f"  {tag}: {total:.1f} s, {done} pairs", file=sys.stderr)
                if True in results and False in results:
                    a, b = results[True].reduction, results[False].reduction
                    same = bool(np.array_equal(a.representatives, b.representatives)
                                and np.array_equal(a.assignment, b.assignment))
                    for r in rows[-2:]:
                        r["same_as_full"] = same

    print(f"{'models':>6s} {'workers':>7s} {'pruning':>8s} {'pairs solved':>14s} {'skipped':>8s} "
          f"{'pairs/s':>8s} {'gap s':>8s} {'reduce s':>8s} {'build s':>8s} {'Mr':>4s} {'same':>5s}")
    for r in rows:
        build = "-" if r["total_s"] is None else f"{r['total_s']:.1f}"
        red = "-" if r["reduce_s"] is None else f"{r['reduce_s']:.1f}"
        mr = "-" if r["M_reduced"] is None else str(r["M_reduced"])
        if r.get("proven_minimal") is False:
            mr += f" (>= {r['lower_bound']})"
        same = "-" if r["same_as_full"] is None else ("yes" if r["same_as_full"] else "NO")
        gap = f"{r['gap_s']:.1f}" + ("*" if r["sampled"] else "")
        print(f"{r['models']:6d} {r['workers']:7d} {'on' if r['prune'] else 'off':>8s} {r['pairs_computed']:14d} "
              f"{100 * r['skipped_fraction']:7.1f}% {r['pairs_per_s']:8.0f} {gap:>8s} {red:>8s} {build:>8s} "
              f"{mr:>4s} {same:>5s}")
    print("* sampled: the rate on --sample-pairs random pairs times the pair count")
    speedups = {}
    for K in sorted({r["models"] for r in rows}):
        for prune in (True, False):
            t = {r["workers"]: r["gap_s"] for r in rows if r["models"] == K and r["prune"] == prune}
            if 1 in t and 2 in t:
                speedups[f"{K}-{'pruned' if prune else 'full'}"] = t[1] / t[2]
                print(f"gap-stage speed-up 1 -> 2 workers, {K} models, pruning {'on' if prune else 'off'}: "
                      f"{t[1] / t[2]:.2f}x")
    big = [r for r in rows if r["models"] == 2500 and r["prune"] and r["total_s"] is not None]
    for r in big:
        ok = r["total_s"] <= TARGET_2500_PRUNED_S
        print(f"2,500-model pruned build, {r['workers']} worker(s): {r['total_s'] / 60:.1f} min "
              f"(target <= 15 min: {'met' if ok else 'NOT met'})")
    out = {"bench": "scale", "quick": args.quick, "rows": rows, "speedup_1_to_2": speedups}
    print(json.dumps(out))
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
