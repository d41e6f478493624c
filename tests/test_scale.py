"""Issue 8: uncertainty scenarios (robust cover), pair pruning, the Dask executor.

Independent truth: a brute-force minimum cover, the full gap matrix (pruning must not
change the bank), scenario models linearized by hand, and the local executor (a Dask
build must equal it bit for bit).
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from bankc.compile.config import parse_config
from bankc.compile.envelope import make_envelope
from bankc.compile.gapmatrix import (
    PRUNE_MARGIN,
    choose_pivots,
    compute_gap_matrix,
    lower_bounds,
)
from bankc.compile.linearize import jacobians, linearize, linearize_scenarios, zoh
from bankc.compile.reduce import METHODS, reduce_bank, worst_case
from bankc.errors import ConfigError, NumericalError
from bankc.quadrotor import attitude_distance

from helpers.configs import default_config, dump_toml, with_overrides

TH = 0.2
REPO = Path(__file__).resolve().parents[1]


def _grid_config(n: int, uncertainty: dict | None = None, solver: str = "hamiltonian",
                 half_width_deg: float = 60.0):
    """The paper config on an n x n grid over +-half_width_deg, with an [uncertainty] table."""
    w = [-half_width_deg, half_width_deg]
    overrides = {"envelope.roll_deg": w, "envelope.pitch_deg": w, "envelope.roll_count": n,
                 "envelope.pitch_count": n, "gap.solver": solver}
    if uncertainty is not None:
        overrides["uncertainty"] = uncertainty
    return parse_config(dump_toml(with_overrides(default_config(), overrides)))


def _models(n: int, half_width_deg: float = 60.0):
    cfg = _grid_config(n, half_width_deg=half_width_deg)
    env = make_envelope(cfg.envelope)
    return linearize(env.operating_points, cfg.vehicle.inertia, cfg.sample_time)


# ----------------------------------------------------------------------------- pruning

def test_lower_bounds_are_the_brute_force_triangle_bound():
    rng = np.random.default_rng(1)
    X = rng.uniform(size=(30, 2))
    D = np.sqrt(((X[:, None] - X[None]) ** 2).sum(-1))
    piv = np.array([0, 7, 19])
    LB = lower_bounds(D[piv], chunk=7)
    want = np.array([[max(abs(D[p, i] - D[p, j]) for p in piv) for j in range(30)] for i in range(30)])
    np.testing.assert_allclose(LB, want, rtol=0, atol=1e-15)
    assert np.all(LB <= D + 1e-15)  # a metric: the bound never exceeds the distance


def test_pivots_are_deterministic_spread_and_distinct():
    X = np.array([[i, j] for i in range(7) for j in range(7)], dtype=float)
    a, b = choose_pivots(X, 5), choose_pivots(X.copy(), 5)
    np.testing.assert_array_equal(a, b)
    assert a.size == 5 and np.unique(a).size == 5
    assert 24 in a  # the centre comes first
    assert {0, 6, 42, 48} & set(a.tolist())  # then the farthest corners
    # duplicates (mass-only scenarios) never become two pivots
    assert choose_pivots(np.repeat(X, 2, axis=0), 200).size == 49


@pytest.fixture(scope="module")
def full_and_pruned_10():
    m = _models(10)
    full = compute_gap_matrix(m, solver="hamiltonian", jobs=2, progress=False)
    pruned = compute_gap_matrix(m, solver="hamiltonian", jobs=2, progress=False, prune=True, threshold=TH)
    return full, pruned


def test_pruned_entries_are_exact_where_computed_and_sound_bounds_elsewhere(full_and_pruned_10):
    full, pr = full_and_pruned_10
    assert pr.pruned and pr.computed.shape == full.matrix.shape
    c = pr.computed
    np.testing.assert_array_equal(pr.matrix[c], full.matrix[c])
    assert np.all(pr.matrix[~c] >= TH + PRUNE_MARGIN["nugap"])
    assert np.all(pr.matrix[~c] <= full.matrix[~c] + 1e-9)  # a lower bound of the true gap
    assert np.all(full.matrix[~c] >= TH)  # no pair that could be a cover edge was skipped
    np.testing.assert_array_equal(pr.matrix, pr.matrix.T)
    K = full.matrix.shape[0]
    assert pr.n_computed < 0.5 * K * (K - 1) // 2  # measured 26 % on this grid


@pytest.mark.parametrize("method", METHODS)
def test_pruned_build_keeps_the_representatives_and_assignment(full_and_pruned_10, method):
    full, pr = full_and_pruned_10
    a, b = reduce_bank(full.matrix, TH, method), reduce_bank(pr.matrix, TH, method)
    np.testing.assert_array_equal(a.representatives, b.representatives)
    np.testing.assert_array_equal(a.assignment, b.assignment)
    np.testing.assert_array_equal(a.coverage_radius, b.coverage_radius)


def test_pruning_the_paper_banks_sdp_matrix_keeps_its_reduction():
    """The committed paper bank (SDP nu-gaps): pruned through its own pivot rows, same bank."""
    from helpers.h5 import read_bank_h5

    vals, _ = read_bank_h5(REPO / "banks" / "paper.h5")
    D = vals["/gap/matrix"]
    th = float(vals["/gap@threshold"])
    piv = choose_pivots(vals["/envelope/operating_points"], 10)
    LB = lower_bounds(D[piv])
    keep = (LB < th + PRUNE_MARGIN["nugap"]) | np.isin(np.arange(D.shape[0]), piv)[:, None]
    keep |= keep.T
    pruned = np.where(keep, D, LB)
    assert np.all(D[~keep] >= th) and (~keep).mean() > 0.5
    ops = vals["/envelope/operating_points"]
    # as the build does (bankc.compile.pipeline.reduction_rules): ties by attitude distance
    red = reduce_bank(pruned, th, str(vals["/reduction@method"]), distance=attitude_distance(ops, ops))
    np.testing.assert_array_equal(red.representatives, vals["/reduction/representatives"])
    np.testing.assert_array_equal(red.assignment, vals["/reduction/assignment"])


@pytest.mark.slow
def test_pruned_build_keeps_the_bank_on_a_finer_grid():
    """12 x 12 = 144 models over +-30 deg: a grid step of 5.5 deg instead of 13.3 (10,296 pairs)."""
    m = _models(12, half_width_deg=30.0)
    full = compute_gap_matrix(m, solver="hamiltonian", jobs=2, progress=False)
    pr = compute_gap_matrix(m, solver="hamiltonian", jobs=2, progress=False, prune=True, threshold=TH)
    K = len(m)
    assert pr.n_computed < 0.5 * K * (K - 1) // 2  # measured 42 %: a narrow envelope keeps more pairs near
    assert np.all(full.matrix[~pr.computed] >= TH)
    for method in METHODS:
        a, b = reduce_bank(full.matrix, TH, method), reduce_bank(pr.matrix, TH, method)
        np.testing.assert_array_equal(a.representatives, b.representatives)
        np.testing.assert_array_equal(a.assignment, b.assignment)


def test_pruned_bank_file_marks_bounds_and_loads(tmp_path):
    from bankc.compile.pipeline import build_bank
    from bankc.review import open_bank, review
    from bankc.runtime import load_bank

    cfg = _grid_config(6)
    full = build_bank(cfg, tmp_path / "full.h5", jobs=1, progress=False)
    pr = build_bank(cfg, tmp_path / "pruned.h5", jobs=1, prune=True, progress=False)
    np.testing.assert_array_equal(full.reduction.representatives, pr.reduction.representatives)
    np.testing.assert_array_equal(full.reduction.assignment, pr.reduction.assignment)
    bank = load_bank(pr.path)
    view = open_bank(pr.path)
    assert not view.computed.all() and view.values["/gap/pivots"].size == pr.gaps.pivots.size
    np.testing.assert_array_equal(bank.representatives, load_bank(full.path).representatives)
    problems, notes = review(view)
    assert not problems
    assert any("pruned" in n for n in notes)


# ----------------------------------------------------------------------------- uncertainty

UNC = {"inertia_scale": [0.9, 1.1], "inertia_count": 2, "mass_scale": [1.0, 1.2], "mass_count": 2}


def _brute_min_cover(W: np.ndarray, th: float) -> int:
    M, K = W.shape
    cover = W < th
    for k in range(1, K + 1):
        for cols in itertools.combinations(range(K), k):
            if cover[:, list(cols)].any(axis=1).all():
                return k
    raise AssertionError("no cover")


@pytest.mark.parametrize("seed", range(6))
def test_robust_exact_cover_is_minimum_by_brute_force(seed):
    rng = np.random.default_rng(seed)
    M, S = 6, 2
    pts = rng.uniform(size=(M, 2))
    X = np.concatenate([np.repeat(pts, S, axis=0), np.tile(rng.uniform(0, 0.15, size=(S, 1)), (M, 1))], axis=1)
    D = np.minimum(np.sqrt(((X[:, None] - X[None]) ** 2).sum(-1)), 1.0)  # a metric in [0, 1]
    th = 0.45
    W = worst_case(D, S)
    np.testing.assert_array_equal(W, np.array([[max(D[i * S + s, k] for s in range(S)) for k in range(M * S)]
                                               for i in range(M)]))
    if np.any(W.min(axis=1) >= th):
        with pytest.raises(ConfigError, match="gap.threshold"):
            reduce_bank(D, th, "exact", n_scenarios=S)
        return
    red = reduce_bank(D, th, "exact", n_scenarios=S)
    assert red.representatives.size == _brute_min_cover(W, th)
    for method in ("greedy", "sequential"):
        assert reduce_bank(D, th, method, n_scenarios=S).representatives.size >= red.representatives.size
    # every point is served within the threshold in every scenario, and the stored worst case is exact
    for i in range(M):
        k = red.representatives[red.assignment[i]]
        wc = max(D[i * S + s, k] for s in range(S))
        assert wc < th and red.worst_case_gap[i] == wc


def test_time_limited_exact_reduction_returns_a_cover_and_a_proven_bound():
    rng = np.random.default_rng(3)
    X = rng.uniform(size=(300, 2))
    D = np.minimum(np.sqrt(((X[:, None] - X[None]) ** 2).sum(-1)), 1.0)
    red = reduce_bank(D, 0.12, "exact", time_limit=1e-3)
    assert np.all(D[np.arange(300), red.representatives[red.assignment]] < 0.12)
    assert 1 <= red.lower_bound <= red.representatives.size
    assert red.representatives.size <= reduce_bank(D, 0.12, "greedy").representatives.size
    if not red.proven_minimal:
        assert not red.tie_break


def test_scenario_models_are_the_linearization_with_scaled_inertia():
    cfg = _grid_config(3, UNC)
    env = make_envelope(cfg.envelope)
    vehicles = cfg.vehicle_scenarios()
    assert len(vehicles) == 4
    m = linearize_scenarios(env.operating_points, np.array([v.inertia for v in vehicles]), cfg.sample_time)
    assert len(m) == 9 * 4 and m.n_scenarios == 4
    J = cfg.vehicle.inertia
    for k in (0, 5, 22, 35):
        i, s = divmod(k, 4)
        scale = cfg.uncertainty.scenarios()[s, 0]
        Ac, Bc = jacobians(*env.operating_points[i], J * scale)
        Ad, Bd = zoh(Ac, Bc, cfg.sample_time)
        np.testing.assert_array_equal(m.A[k], Ad)
        np.testing.assert_allclose(m.B[k], Bd, rtol=1e-15)
        np.testing.assert_allclose(m.B_continuous[k][3:], np.linalg.inv(J) / scale, rtol=1e-12)


def test_mass_only_scenarios_give_the_nominal_bank_with_the_tightest_rotor_rows(tmp_path):
    from bankc.compile.pipeline import build_bank

    nominal = build_bank(_grid_config(5), tmp_path / "a.h5", progress=False)
    heavy = {"mass_scale": [1.0, 1.4], "mass_count": 3}
    res = build_bank(_grid_config(5, heavy), tmp_path / "b.h5", progress=False)
    assert res.models.n_scenarios == 3
    assert res.gaps.n_computed == 25 * 24 // 2  # identical models are solved once
    np.testing.assert_array_equal(res.gaps.matrix[::3, ::3], nominal.gaps.matrix)
    assert np.all(res.gaps.matrix.reshape(25, 3, 25, 3)[np.arange(25), :, np.arange(25), :] == 0.0)
    # identical attitude models: the nu-gap between mass scenarios is 0, the cover is unchanged
    np.testing.assert_array_equal(res.reduction.representative_points, nominal.reduction.representatives)
    np.testing.assert_array_equal(res.reduction.assignment, nominal.reduction.assignment)
    cfg = _grid_config(5, heavy)
    polys = [v.torque_polytope() for v in cfg.vehicle_scenarios()]
    np.testing.assert_array_equal(res.controllers.input_max, np.min([p[2] for p in polys], axis=0))
    np.testing.assert_array_equal(res.controllers.input_min, np.max([p[1] for p in polys], axis=0))
    # the heaviest vehicle has the least room upward: tighter than the nominal rows
    assert np.all(res.controllers.input_max <= nominal.controllers.input_max)
    assert np.any(res.controllers.input_max < nominal.controllers.input_max)


def test_uncertainty_bank_stores_scenarios_and_worst_case_and_flies(tmp_path):
    from bankc.compile.pipeline import build_bank
    from bankc.errors import Status
    from bankc.review import open_bank, review, summary
    from bankc.runtime import MMPC, load_bank

    res = build_bank(_grid_config(4, UNC), tmp_path / "u.h5", progress=False, prune=True)
    view = open_bank(res.path)
    assert view.n_scenarios == 4
    np.testing.assert_array_equal(view.scenarios, res.config.uncertainty.scenarios())
    G = view.model_gap_matrix
    reps = view.representative_models
    for i in range(16):  # worst case recomputed from the stored matrix
        k = reps[view.assignment[i]]
        want = max(G[i * 4 + s, k] for s in range(4))
        assert view.values["/reduction/worst_case_gap"][i] == want < TH
    problems, _ = review(view)
    assert not problems
    s = summary(view)
    assert len(s["worst_case_gap"]) == 16 and len(s["scenarios"]) == 4
    # the review catches a stored worst case or a pruning mask that contradicts the matrix
    import dataclasses

    vals = dict(view.values)
    vals["/reduction/worst_case_gap"] = vals["/reduction/worst_case_gap"] * 0.5
    assert [p.key for p in review(dataclasses.replace(view, values=vals))[0]] == ["/reduction/worst_case_gap"]
    vals = dict(view.values)
    comp = np.array(vals["/gap/computed"])
    i, j = (int(x) for x in np.argwhere(~comp)[0])
    G = np.array(vals["/gap/matrix"])
    G[i, j] = G[j, i] = 0.5 * TH
    vals["/gap/computed"], vals["/gap/matrix"] = comp, G
    keys = [p.key for p in review(dataclasses.replace(view, values=vals))[0]]
    assert "/gap/computed" in keys
    bank = load_bank(res.path)
    assert bank.n_points == 16
    step = MMPC(bank).step(np.array([0.3, -0.2, 0.0, 0.0, 0.0, 0.0]), np.zeros(6))
    assert step.status == Status.OK and np.all(np.isfinite(step.u))


def test_uncertainty_wider_than_the_threshold_is_a_config_error_and_writes_nothing(tmp_path):
    from typer.testing import CliRunner

    from bankc.cli import app

    cfg = tmp_path / "wide.toml"
    cfg.write_text(dump_toml(with_overrides(default_config(), {
        "envelope.roll_count": 3, "envelope.pitch_count": 3, "gap.solver": "hamiltonian",
        "uncertainty": {"inertia_scale": [0.3, 3.0], "inertia_count": 2}})), "utf-8")
    out = tmp_path / "wide.h5"
    r = CliRunner().invoke(app, ["build", str(cfg), "-o", str(out), "-q", "-j", "1"])
    assert r.exit_code == 2, r.output
    assert "gap.threshold" in r.output and "scenarios" in r.output
    assert list(tmp_path.iterdir()) == [cfg]


BAD_UNCERTAINTY = [
    ({"inertia_scale": [0.0, 1.0]}, "uncertainty.inertia_scale"),
    ({"inertia_scale": [1.2, 0.8]}, "uncertainty.inertia_scale"),
    ({"inertia_count": 0}, "uncertainty.inertia_count"),
    ({"inertia_scale": [1.0, 1.0], "inertia_count": 3}, "uncertainty.inertia_scale"),
    ({"mass_scale": [1.0, 40.0], "mass_count": 2}, "uncertainty.mass_scale"),
    ({"mass_count": 1.5}, "uncertainty.mass_count"),
    ({"payload": 1}, "uncertainty.payload"),
]


@pytest.mark.parametrize("bad, field", BAD_UNCERTAINTY,
                         ids=[", ".join(f"{k}={v}" for k, v in bad.items()) for bad, _ in BAD_UNCERTAINTY])
def test_bad_uncertainty_fields_are_named(bad, field):
    with pytest.raises(ConfigError) as exc:
        parse_config(dump_toml(with_overrides(default_config(), {"uncertainty": bad})))
    assert exc.value.field == field if hasattr(exc.value, "field") else field in str(exc.value)
    assert field in str(exc.value)


# ----------------------------------------------------------------------------- dask

distributed = pytest.importorskip("dask.distributed")


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as cl:
        yield cl


def test_dask_build_equals_the_local_build(cluster, tmp_path):
    from bankc.compile.pipeline import build_bank

    cfg = _grid_config(5)
    local = build_bank(cfg, tmp_path / "local.h5", jobs=2, progress=False)
    dask = build_bank(cfg, tmp_path / "dask.h5", executor="dask", scheduler=cluster.scheduler_address,
                      progress=False)
    assert dask.gaps.executor == "dask"
    np.testing.assert_array_equal(dask.gaps.matrix, local.gaps.matrix)
    assert dask.content_digest == local.content_digest
    pruned = build_bank(cfg, tmp_path / "dp.h5", executor="dask", scheduler=cluster, prune=True, progress=False)
    np.testing.assert_array_equal(pruned.reduction.assignment, local.reduction.assignment)


def test_dask_progress_comes_from_the_cluster(cluster, capsys):
    m = _models(4)
    compute_gap_matrix(m, solver="hamiltonian", executor="dask", scheduler=cluster, progress=True)
    err = capsys.readouterr().err
    assert "120/120" in err  # 16 models: 120 pairs in two blocks, reported as they complete


def test_cli_builds_on_a_dask_scheduler(cluster, tmp_path):
    import json

    from typer.testing import CliRunner

    from bankc.cli import app

    cfg = tmp_path / "c.toml"
    cfg.write_text(_grid_config(4).to_toml(), "utf-8")
    runner = CliRunner()
    a = runner.invoke(app, ["build", str(cfg), "-o", str(tmp_path / "a.h5"), "--json", "-j", "1"])
    b = runner.invoke(app, ["build", str(cfg), "-o", str(tmp_path / "b.h5"), "--json",
                            "--executor", "dask", "--scheduler", cluster.scheduler_address])
    assert a.exit_code == 0 and b.exit_code == 0, b.output
    sa, sb = json.loads(a.stdout), json.loads(b.stdout)
    assert sb["executor"] == "dask" and sa["content_digest"] == sb["content_digest"]
    bad = runner.invoke(app, ["build", str(cfg), "-o", str(tmp_path / "c.h5"), "--executor", "dask"])
    assert bad.exit_code == 2 and "--scheduler" in bad.output
    # a scheduler that does not answer: exit 2 naming the option, nothing written
    import dask.config

    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        gone = runner.invoke(app, ["build", str(cfg), "-o", str(tmp_path / "d.h5"), "-q",
                                   "--executor", "dask", "--scheduler", "tcp://127.0.0.1:9"])
    assert gone.exit_code == 2 and "--scheduler: cannot connect" in gone.output, gone.output
    assert not (tmp_path / "d.h5").exists()


_FAILS: dict = {}


def _flaky_block(spec, pairs):
    from bankc.compile import gapmatrix

    key = pairs[0]
    if _FAILS.setdefault(key, 0) < 1:  # each block fails on its first attempt
        _FAILS[key] += 1
        raise RuntimeError(f"injected failure on block {key}")
    return gapmatrix._pair_values_with(spec, pairs)


def test_a_failed_dask_task_is_retried(monkeypatch):
    from bankc.compile import gapmatrix

    m = _models(4)
    local = compute_gap_matrix(m, solver="hamiltonian", progress=False)
    monkeypatch.setattr(gapmatrix, "dask_block", _flaky_block)
    _FAILS.clear()
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=":0") as cl:
        g = compute_gap_matrix(m, solver="hamiltonian", executor="dask", scheduler=cl, retries=1,
                               progress=False)
        assert sum(_FAILS.values()) == 2  # both blocks failed once and were retried
        np.testing.assert_array_equal(g.matrix, local.matrix)
        _FAILS.clear()
        with pytest.raises(NumericalError, match="injected failure"):
            compute_gap_matrix(m, solver="hamiltonian", executor="dask", scheduler=cl, retries=0,
                               progress=False)
