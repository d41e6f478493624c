"""Stage 5: reduce the bank to the fewest models covering the envelope within delta_th.

The paper: "for any two systems whose gap is below the threshold we keep only one".
Read as a covering problem: choose representatives so that every grid model lies
strictly below the threshold from its representative (``gap < delta_th``), and then
assign every grid point to its nearest representative by gap.

* ``exact``: the minimum cover, MILPs solved by HiGHS (``scipy.optimize.milp``): the
  fewest representatives (a set cover) and, among covers of that size, the smallest
  total gap of the assignment (a second MILP, run up to a problem size).
* ``greedy``: repeatedly take the candidate covering the most uncovered points
  (ties: smaller total gap to them, then lower index).
* ``sequential``: the paper's rule read literally in grid order: keep a model if its
  gap to every model kept so far is at least the threshold.
* ``none``: no reduction, every grid point keeps its own model (the reference that a
  reduced bank is measured against).

**Which representative may serve which point** (the cover's edges): the gap below the
threshold, and optionally (the compiler passes them from ``[reduction]``) a cap on the
roll/pitch distance between the point and the representative's operating point, and any
further mask (the closed-loop slowdown rule of :func:`bankc.compile.condense.slowdown`).
*Pinned* representatives (hover, say) are kept whatever the cover would choose.

**Ties and the assignment.** With the attitude distances given (the compiler always
gives them), the tie-break among minimum covers minimizes the total roll/pitch distance
from each point to its representative, and each point is served by the nearest (in
attitude) representative allowed to serve it, ties to the lower index. Both use only the
geometry and the cover's edges, not the gap values, so the two nu-gap solvers (which
agree to ~1e-8) give the same bank unless a gap lies within that noise of the threshold.
Without distances both fall back to the gap (the smallest total gap; the nearest by gap).

Uncertainty scenarios (S > 1 models per grid point, model k = point * S + scenario).
The runtime selects by roll/pitch only, so a grid point is served by one controller
whose model must lie below the threshold from *every* scenario model of that point:
the cover works on the worst-case gap W[i, j] = max_s gap(model (i, s), model j), an
M x K matrix (rows: grid points, columns: candidate models, all K of them). With S = 1,
W is the gap matrix and everything reduces to the case above.

Entries >= threshold are only compared with it, never used as values, so a gap matrix
whose pruned entries are lower bounds >= threshold gives the same result.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bankc.errors import ConfigError, NumericalError
from bankc.interrupts import call_interruptibly

__all__ = ["Reduction", "reduce_bank", "assign_nearest", "worst_case", "METHODS"]

METHODS = ("exact", "greedy", "sequential", "none")


@dataclass(frozen=True)
class Reduction:
    """The reduced bank.

    Attributes
    ----------
    representatives : ndarray of int, shape (Mr,)
        Model indices (0..K-1) of the kept models, ascending; grid indices when S = 1.
    assignment : ndarray of int, shape (M,)
        Controller index (into ``representatives``) serving each grid point.
    coverage_radius : ndarray, shape (Mr,)
        Largest (worst-case) gap from each representative to the points it serves.
    method : str
    threshold : float
    worst_case_gap : ndarray, shape (M,)
        Gap from each point's controller model to the farthest scenario of the point.
    n_scenarios : int
        S.
    tie_break : bool
        ``exact`` only: the total gap was minimized over the minimum covers (False: the
        count is still the minimum; the tie-break was skipped as too large, see
        :data:`EXACT_TIE_BREAK_MAX_PAIRS`).
    lower_bound : int
        ``exact``: the proven lower bound on the count (== Mr unless stopped by the time limit).
    """

    representatives: np.ndarray
    assignment: np.ndarray
    coverage_radius: np.ndarray
    method: str
    threshold: float
    worst_case_gap: np.ndarray | None = None
    n_scenarios: int = 1
    tie_break: bool = False
    lower_bound: int = 0

    @property
    def proven_minimal(self) -> bool:
        """``exact`` only: the count is proven the minimum."""
        return self.method == "exact" and self.lower_bound == self.representatives.size

    @property
    def representative_points(self) -> np.ndarray:
        """Grid point of each representative's model, shape (Mr,)."""
        return self.representatives // self.n_scenarios

    @property
    def covered(self) -> bool:
        """Every point lies strictly below the threshold from its representative."""
        return bool(np.all(self.coverage_radius < self.threshold))


def worst_case(gap_matrix: np.ndarray, n_scenarios: int = 1) -> np.ndarray:
    """W[i, j] = max over the scenarios s of point i of gap(model i*S + s, model j).

    Parameters
    ----------
    gap_matrix : ndarray, shape (K, K), K = M * S
    n_scenarios : int
        S.

    Returns
    -------
    ndarray, shape (M, K)
    """
    D = np.asarray(gap_matrix, dtype=float)
    S = int(n_scenarios)
    if S == 1:
        return D
    K = D.shape[0]
    return D.reshape(K // S, S, K).max(axis=1)


def assign_nearest(gap_matrix: np.ndarray, representatives: np.ndarray, n_scenarios: int = 1, *,
                   distance: np.ndarray | None = None, allowed: np.ndarray | None = None):
    """Assign each grid point to its nearest representative.

    Nearest by attitude when ``distance`` is given (among the representatives ``allowed``
    to serve the point), else by worst-case gap. Ties go to the lower controller index; a
    representative serves its own grid point unless another one is strictly nearer.

    Parameters
    ----------
    gap_matrix : ndarray, shape (K, K)
    representatives : ndarray of int, shape (Mr,)
        Model indices.
    n_scenarios : int
        S (K = M * S).
    distance : ndarray, shape (M, M), optional
        Roll/pitch distances between the grid points.
    allowed : ndarray of bool, shape (M, K), optional
        Which model may serve which point (default: all).

    Returns
    -------
    assignment : ndarray of int, shape (M,)
    coverage_radius : ndarray, shape (Mr,)
    worst_case_gap : ndarray, shape (M,)
    """
    W = worst_case(gap_matrix, n_scenarios)
    reps = np.asarray(representatives, dtype=np.int64)
    own = reps // n_scenarios
    g = W[:, reps]  # (M, Mr)
    d = g if distance is None else np.asarray(distance, dtype=float)[:, own]
    if allowed is not None:
        d = np.where(allowed[:, reps], d, np.inf)
    assignment = np.argmin(d, axis=1).astype(np.int64)
    for c, i in enumerate(own):
        if d[i, c] <= d[i, assignment[i]]:
            assignment[i] = c
    worst = g[np.arange(W.shape[0]), assignment]
    radius = np.zeros(reps.size)
    for c in range(reps.size):
        members = assignment == c
        radius[c] = float(worst[members].max()) if members.any() else 0.0
    return assignment, radius, worst


#: The total-gap tie-break MILP of the exact method runs when the eligible (point,
#: model) pairs of the undominated candidates are at most this many; measured on this
#: 2-core machine: 640 pairs (100 models) 1-5 s, 11,248 pairs (400 models) 60-140 s;
#: 3,840 pairs over all 600 models of examples/robust.toml > 15 min, its 640 undominated
#: pairs (100 models) 3 s.
EXACT_TIE_BREAK_MAX_PAIRS = 5000


def _min_cover(cover: np.ndarray, cost: np.ndarray, pinned: np.ndarray,
               time_limit: float = 0.0) -> tuple[np.ndarray, int]:
    """Minimum set cover (HiGHS MILP): the fewest candidates covering every point.

    Unit costs: weighting the candidates (to prefer central ones among minimum covers)
    made HiGHS 5x slower at 400 points; the total-gap tie-break is stage 2's job.

    With ``time_limit`` > 0 s, HiGHS may stop early with its best cover (the greedy
    cover if it found none better) and a proven lower bound on the count.

    Returns
    -------
    representatives : ndarray of int
    lower_bound : int
        Proven lower bound on the count (equal to the count when optimal).
    """
    from scipy.optimize import Bounds, LinearConstraint, milp
    from scipy.sparse import csr_matrix

    M, K = cover.shape
    lb = np.zeros(K)
    lb[pinned] = 1.0
    options = {}
    if time_limit > 0:
        options["time_limit"] = float(time_limit)
    res = call_interruptibly(  # HiGHS runs for seconds without returning to Python: Ctrl-C taken at once
        milp, c=np.ones(K), constraints=[LinearConstraint(csr_matrix(cover.astype(float)), lb=1.0, ub=np.inf)],
        integrality=np.ones(K), bounds=Bounds(lb, 1), options=options)
    if res.status == 0:
        y = np.round(res.x).astype(bool)
        if not cover[:, y].any(axis=1).all():
            raise NumericalError("reduction: the minimum-cover MILP returned a non-cover")
        return np.flatnonzero(y), int(y.sum())
    if res.status != 1 or time_limit <= 0:  # 1: the time limit
        raise NumericalError(f"reduction: minimum-cover MILP failed: {res.message}")
    bound = getattr(res, "mip_dual_bound", None)
    lower = int(np.ceil(bound - 1e-6)) if bound is not None and np.isfinite(bound) else 1
    best = _greedy(cover, cost, pinned)
    if res.x is not None:
        y = np.round(res.x).astype(bool)
        if cover[:, y].any(axis=1).all() and y.sum() <= best.size:
            best = np.flatnonzero(y)
    return best, min(lower, best.size)


def _exact(cover: np.ndarray, cost: np.ndarray, pinned: np.ndarray,
           time_limit: float = 0.0, n_scenarios: int = 1) -> tuple[np.ndarray, bool, int]:
    """The fewest representatives, then (when small enough) the smallest total cost.

    Stage 1, :func:`_min_cover`, proves the minimum count k. Stage 2,
    :func:`_min_total_cost` (when the eligible pairs of the undominated candidates number
    at most :data:`EXACT_TIE_BREAK_MAX_PAIRS`), minimizes the total cost of the assignment
    over covers of k representatives; given integral y the assignment polytope is
    integral, so x stays continuous. Rows i are grid points, columns j candidate models
    (W is M x K, S scenario models per point).

    Returns
    -------
    representatives : ndarray of int
    tie_break : bool
        Stage 2 ran (the total gap is the minimum over minimum covers).
    lower_bound : int
        Proven lower bound on the count (the count itself unless stage 1 hit its time limit).
    """
    first, lower = _min_cover(cover, cost, pinned, time_limit)
    if lower < first.size:
        return first, False, lower
    # stage 2 on the undominated candidates (with them it is the same problem, far smaller)
    keep = _undominated(cover, cost, pinned, n_scenarios)
    picked = _min_total_cost(cover[:, keep], cost[:, keep], np.searchsorted(keep, pinned), first.size)
    if picked is None:
        return first, False, lower
    return keep[picked], True, lower


def _undominated(cover: np.ndarray, cost: np.ndarray, pinned: np.ndarray, n_scenarios: int) -> np.ndarray:
    """Candidates (sorted) that no other scenario model of the same grid point dominates.

    Model j is dominated by j2 of the same point when j2 may serve every point j may, at a
    cost no larger on each of them (equal sets and costs: the lower index stays). A cover of
    minimum count never holds both (dropping j would leave a smaller cover), so replacing j by
    j2 keeps it a minimum cover and does not raise its total cost: stage 2 loses nothing by
    leaving j out. Without scenarios (S = 1) every candidate stays. Pinned ones always stay.
    """
    M, K = cover.shape
    S = int(n_scenarios)
    keep = cover.any(axis=0)
    keep[pinned] = True
    if S == 1:
        return np.flatnonzero(keep)
    for j in range(K):
        if not keep[j] or j in pinned:
            continue
        rows = cover[:, j]
        for j2 in range(j - j % S, j - j % S + S):
            if j2 == j or not keep[j2] or not cover[rows, j2].all():
                continue
            if (cost[rows, j2] <= cost[rows, j]).all() and (
                    j2 < j or cover[:, j2].sum() > rows.sum() or (cost[rows, j2] < cost[rows, j]).any()):
                keep[j] = False
                break
    return np.flatnonzero(keep)


def _min_total_cost(cover: np.ndarray, cost: np.ndarray, pinned: np.ndarray, count: int):
    """Stage 2 of :func:`_exact`: among covers of ``count`` candidates, the one of least total
    assignment cost (ties: lower indices). None when the eligible (point, candidate) pairs
    exceed :data:`EXACT_TIE_BREAK_MAX_PAIRS`."""
    from scipy.optimize import Bounds, LinearConstraint, milp
    from scipy.sparse import coo_matrix, csr_matrix, hstack

    M, K = cover.shape
    ii, jj = np.nonzero(cover)  # allowed assignments x_ij
    E = ii.size
    if E > EXACT_TIE_BREAK_MAX_PAIRS:
        return None
    c = np.concatenate([np.zeros(K), cost[ii, jj] + 1e-9 * jj])  # tiny index tie-break
    lb = np.zeros(K + E)
    lb[pinned] = 1.0
    # each i assigned exactly once: sum_j x_ij = 1
    A_assign = hstack([csr_matrix((M, K)), coo_matrix((np.ones(E), (ii, np.arange(E))), shape=(M, E))])
    # x_ij <= y_j
    A_link = hstack([coo_matrix((-np.ones(E), (np.arange(E), jj)), shape=(E, K)),
                     coo_matrix((np.ones(E), (np.arange(E), np.arange(E))), shape=(E, E))])
    # exactly the minimum count
    A_count = hstack([csr_matrix(np.ones((1, K))), csr_matrix((1, E))])
    k = float(count)
    res = call_interruptibly(
        milp, c=c,
        constraints=[LinearConstraint(A_assign, lb=1.0, ub=1.0), LinearConstraint(A_link, lb=-np.inf, ub=0.0),
                     LinearConstraint(A_count, lb=k, ub=k)],
        integrality=np.concatenate([np.ones(K), np.zeros(E)]),
        bounds=Bounds(lb, 1),
        options={"mip_rel_gap": 1e-9},
    )
    if res.status != 0:
        raise NumericalError(f"reduction: minimum-total-cost MILP failed: {res.message}")
    y = np.round(res.x[:K]).astype(bool)
    if not cover[:, y].any(axis=1).all():
        raise NumericalError("reduction: the minimum-total-cost MILP returned a non-cover")
    return np.flatnonzero(y)


def _greedy(cover: np.ndarray, cost: np.ndarray, pinned: np.ndarray) -> np.ndarray:
    """Pinned first, then repeatedly the candidate covering the most uncovered points (ties:
    smaller total cost to them, then lower index)."""
    M = cover.shape[0]
    reps = [int(j) for j in pinned]
    uncovered = ~cover[:, reps].any(axis=1) if reps else np.ones(M, dtype=bool)
    while uncovered.any():
        counts = (cover & uncovered[:, None]).sum(axis=0)
        best = counts.max()
        cand = np.flatnonzero(counts == best)
        j = min((cost[uncovered & cover[:, j], j].sum(), j) for j in cand)[1]
        reps.append(int(j))
        uncovered &= ~cover[:, j]
    return np.array(sorted(reps), dtype=np.int64)


def _sequential(cover: np.ndarray, own_model: np.ndarray, pinned: np.ndarray) -> np.ndarray:
    """Grid order, after the pinned: a point no kept model may serve keeps its own model."""
    kept = [int(j) for j in pinned]
    for i in range(cover.shape[0]):
        if not cover[i, kept].any():
            kept.append(int(own_model[i]))
    return np.array(sorted(kept), dtype=np.int64)


def reduce_bank(gap_matrix: np.ndarray, threshold: float, method: str = "exact", *,
                n_scenarios: int = 1, points_deg: np.ndarray | None = None,
                time_limit: float = 0.0, distance: np.ndarray | None = None,
                pinned=(), max_distance: float = 0.0, allowed: np.ndarray | None = None) -> Reduction:
    """Reduce the models of M grid points to M' representatives.

    Parameters
    ----------
    gap_matrix : ndarray, shape (K, K), K = M * S
        Symmetric pairwise gaps, zero diagonal (entries >= threshold may be lower bounds).
    threshold : float
        delta_th in (0, 1).
    method : {"exact", "greedy", "sequential", "none"}
    n_scenarios : int
        S, uncertainty scenarios per grid point (model k = point * S + scenario).
    points_deg : ndarray, shape (M, 2), optional
        Operating points in degrees, for error messages.
    time_limit : float
        ``exact``: seconds the set-cover MILP may take (0: until optimal). When it stops
        early the count is the best found, ``lower_bound`` what HiGHS proved.
    distance : ndarray, shape (M, M), optional
        Roll/pitch distances between the grid points (rad): the tie-break and the
        assignment use them (module docstring).
    pinned : sequence of int
        Grid points whose model is always a representative.
    max_distance : float
        With ``distance``: a point may be served only by a representative at most this far
        (same unit); 0: no cap.
    allowed : ndarray of bool, shape (M, K), optional
        Further restriction of which model may serve which point.

    Returns
    -------
    Reduction

    Raises
    ------
    ConfigError
        A grid point no model may serve: ``gap.threshold`` (with S > 1: no model lies
        below it from every scenario), or the rule that excluded the rest.
    """
    D = np.asarray(gap_matrix, dtype=float)
    S = int(n_scenarios)
    if D.ndim != 2 or D.shape[0] != D.shape[1] or D.shape[0] % S:
        raise ValueError(f"gap matrix of shape {D.shape} does not hold {S} scenarios per point")
    if method not in METHODS:
        raise ValueError(f"reduction method must be one of {', '.join(METHODS)}, got {method!r}")
    W = worst_case(D, S)
    M, K = W.shape
    own_model = np.arange(M) * S + np.argmin(W.reshape(M, M, S)[np.arange(M), np.arange(M)], axis=1)
    Dm = None if distance is None else np.repeat(np.asarray(distance, dtype=float), S, axis=1)
    cover = _edges(W, threshold, S, points_deg, Dm, max_distance, allowed)
    pins = own_model[np.asarray(pinned, dtype=np.int64)] if len(pinned) else np.zeros(0, np.int64)
    reps, tie_break, lower = _choose(method, cover, W if Dm is None else Dm, own_model, pins,
                                     time_limit, S)
    assignment, radius, worst = assign_nearest(D, reps, S, distance=distance, allowed=cover)
    used = np.isin(np.arange(reps.size), assignment)
    if not used.all():  # greedy / sequential can keep a model every point finds a nearer one than
        reps = reps[used]
        assignment, radius, worst = assign_nearest(D, reps, S, distance=distance, allowed=cover)
    return Reduction(reps, assignment, radius, method, float(threshold), worst, S, tie_break,
                     lower if lower is not None else reps.size)


def _choose(method: str, cover, cost, own_model, pins, time_limit: float, n_scenarios: int = 1):
    """(representatives sorted, tie_break, lower bound or None) of one reduction method."""
    tie_break = False
    lower = None
    if method == "exact":
        reps, tie_break, lower = _exact(cover, cost, pins, time_limit, n_scenarios)
    elif method == "greedy":
        reps = _greedy(cover, cost, pins)
    elif method == "sequential":
        reps = _sequential(cover, own_model, pins)
    else:
        reps = own_model.copy()
    return np.sort(reps).astype(np.int64), tie_break, lower


def _edges(W, threshold, S, points_deg, Dm, max_distance, allowed) -> np.ndarray:
    """cover[i, j]: model j may serve grid point i (module docstring); every point needs one."""
    def where(i):
        return f"grid point {i}" if points_deg is None else \
            f"grid point {i} (roll {points_deg[i][0]:g}, pitch {points_deg[i][1]:g} deg)"

    cover = W < threshold
    best = W.min(axis=1)
    if np.any(best >= threshold):
        i = int(np.argmax(best >= threshold))
        raise ConfigError("gap.threshold",
            f"{where(i)}: no model lies below the gap threshold {threshold:g} from all {S} uncertainty "
            f"scenarios (best worst-case gap {best[i]:.4f}); raise gap.threshold or narrow [uncertainty]")
    for field, mask in (("reduction.max_distance_deg",
                         None if Dm is None or not max_distance > 0 else Dm <= max_distance * (1 + 1e-12)),
                        ("reduction.max_slowdown", allowed)):
        if mask is None:
            continue
        cover = cover & mask
        bad = ~cover.any(axis=1)
        if bad.any():
            i = int(np.argmax(bad))
            raise ConfigError(field, f"{where(i)}: no model both lies below the gap threshold and "
                              f"passes {field}; loosen it")
    return cover
