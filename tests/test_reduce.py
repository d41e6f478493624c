"""Stage 5: the exact cover is minimal (brute force), every method covers, the literal rule."""

import itertools

import numpy as np
import pytest

from bankc.compile.reduce import assign_nearest, reduce_bank


def _random_metric(rng, M):
    pts = rng.uniform(0, 1, (M, 2))
    D = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    return D / D.max()


def _min_cover_size(D, th):
    M = D.shape[0]
    cover = D < th
    for k in range(1, M + 1):
        for combo in itertools.combinations(range(M), k):
            if cover[:, list(combo)].any(axis=1).all():
                return k
    return M


@pytest.mark.parametrize("seed", range(12))
def test_exact_is_minimum_and_all_methods_cover(seed):
    rng = np.random.default_rng(seed)
    M = 11
    D = _random_metric(rng, M)
    th = rng.uniform(0.2, 0.5)
    exact = reduce_bank(D, th, "exact")
    assert exact.representatives.size == _min_cover_size(D, th)
    for method in ("exact", "greedy", "sequential"):
        red = reduce_bank(D, th, method)
        assert red.covered, method
        assert red.representatives.size >= exact.representatives.size
        # every point is served by its nearest representative
        reps = red.representatives
        np.testing.assert_array_equal(
            D[np.arange(M), reps[red.assignment]], D[:, reps].min(axis=1)
        )
        # a representative serves itself
        np.testing.assert_array_equal(red.assignment[reps], np.arange(reps.size))


def test_sequential_is_the_literal_rule_in_grid_order():
    # 0 -- 1 -- 2 on a line: gaps 0.15 between neighbours, 0.3 between the ends
    D = np.array([[0, 0.15, 0.3], [0.15, 0, 0.15], [0.3, 0.15, 0]])
    seq = reduce_bank(D, 0.2, "sequential")
    np.testing.assert_array_equal(seq.representatives, [0, 2])
    exact = reduce_bank(D, 0.2, "exact")
    np.testing.assert_array_equal(exact.representatives, [1])


def test_exact_breaks_ties_toward_smallest_total_gap():
    # points 0 and 1 each could represent both; 1 -> 0 costs the same, so add a third point
    # closer to 1: the cover {1} has smaller total gap than {0}
    D = np.array([[0, 0.1, 0.18], [0.1, 0, 0.05], [0.18, 0.05, 0]])
    red = reduce_bank(D, 0.2, "exact")
    np.testing.assert_array_equal(red.representatives, [1])


def test_assign_nearest_coverage_radius():
    D = np.array([[0, 0.1, 0.5], [0.1, 0, 0.4], [0.5, 0.4, 0]])
    a, r, w = assign_nearest(D, np.array([0, 2]))
    np.testing.assert_array_equal(a, [0, 0, 1])
    np.testing.assert_allclose(r, [0.1, 0.0])
    np.testing.assert_allclose(w, [0.0, 0.1, 0.0])


@pytest.mark.parametrize("seed", range(6))
def test_dominated_scenario_models_do_not_change_the_minimum_total_cost(seed):
    """Stage 2 of the exact method runs on the undominated scenario models of each point;
    a brute force over every cover of the minimum count, on all K = M S candidates, finds
    the same least total cost (the pruning is exact, not a heuristic)."""
    from bankc.compile.reduce import _min_cover, _min_total_cost, _undominated

    rng = np.random.default_rng(100 + seed)
    M, S = 7, 3
    K = M * S
    cover = rng.random((M, K)) < 0.3
    cover[np.arange(M), np.arange(M) * S] = True  # every point can serve itself
    cost = np.repeat(rng.random((M, M)), S, axis=1)  # a candidate's cost is its point's
    if seed % 2:  # and one where scenario models differ in cost too
        cost = cost + 0.1 * rng.random((M, K))
    pinned = np.zeros(0, dtype=np.int64)
    first, lower = _min_cover(cover, cost, pinned)
    k = first.size

    def total(reps):
        sub = cover[:, reps]
        return sum(cost[i, reps][sub[i]].min() for i in range(M))

    best = min(total(list(c)) for c in itertools.combinations(range(K), k) if cover[:, list(c)].any(axis=1).all())
    keep = _undominated(cover, cost, pinned, S)
    assert keep.size < K
    picked = keep[_min_total_cost(cover[:, keep], cost[:, keep], pinned, k)]
    assert picked.size == k and cover[:, picked].any(axis=1).all()
    assert total(picked) == pytest.approx(best, abs=1e-7)
