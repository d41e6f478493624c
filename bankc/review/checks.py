"""The review checks: what a bank says about itself that the flight runtime does not read.

:func:`review` returns the problems (the bank contradicts itself) and the warnings (the
bank is consistent, but a reviewer should look).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from bankc import format as fmt
from bankc.review.view import BankView

__all__ = ["Problem", "review", "closed_loop_speed", "CHECK_FAMILIES", "SLOW_TIME_CONSTANT", "RECOMPUTE_RTOL", "LAYOUT_RANK"]

#: A closed loop slower than this (s) is flagged.
SLOW_TIME_CONSTANT = 1.0
#: Relative tolerance when recomputed review figures are compared with the stored ones.
RECOMPUTE_RTOL = 1e-8
#: Position of each layout path in ``bankc.format.LAYOUT``: problems are reported in this order.
LAYOUT_RANK = {it.path: k for k, it in enumerate(fmt.LAYOUT)}


def _row_max(row: np.ndarray) -> float:
    row = row[~np.isnan(row)]
    return float(row.max()) if row.size else math.nan


def closed_loop_speed(rho: np.ndarray, tau: np.ndarray) -> tuple[float, float, bool, bool]:
    """The worst closed loop of one controller over the points it serves.

    Parameters
    ----------
    rho, tau : ndarray, shape (M,)
        Its row of ``/controllers/health_spectral_radius`` and ``health_time_constant`` (s),
        NaN where it does not serve.

    Returns
    -------
    rho_max, tau_max : float
        NaN when it serves no point.
    unstable : bool
        rho_max >= 1.
    slow : bool
        Stable, but tau_max above :data:`SLOW_TIME_CONSTANT`.
    """
    rmax, tmax = _row_max(rho), _row_max(tau)
    return rmax, tmax, bool(rmax >= 1.0), bool(rmax < 1.0 and tmax > SLOW_TIME_CONSTANT)


@dataclass(frozen=True)
class Problem:
    """One bad element of a bank.

    Attributes
    ----------
    key : str or None
        HDF5 path of the element (``/g/d`` or ``/g@a``), None when no single element applies.
    message : str
        What is wrong, expected vs actual.
    """

    key: str | None
    message: str

    def __str__(self) -> str:
        return f"[{self.key}] {self.message}" if self.key else self.message


#: What a check yields: a problem, or a warning for the reviewer.
Finding = Problem | str


def _close(a: float, b: float) -> bool:
    if math.isinf(a) or math.isinf(b):
        return a == b
    return abs(a - b) <= RECOMPUTE_RTOL * max(1.0, abs(a), abs(b))


class _Facts:
    """The values the checks read, taken from the view once.

    ``G`` (K, K) model gaps; ``reps`` (Mr,) representative model indices; ``assign`` (M,)
    controller of each grid point; ``served`` (Mr, M) controller c serves point j;
    ``ops`` (M, 2) operating points in deg.
    """

    def __init__(self, view: BankView):
        self.view = view
        self.v = view.values
        self.bank = view.bank
        self.G = view.model_gap_matrix
        self.th = view.threshold
        self.S = view.n_scenarios
        self.reps, self.assign = view.representative_models, view.bank.assignment
        self.M, self.Mr = view.n_points, view.n_controllers
        self.ops = view.operating_points_deg
        self.served = self.assign[None, :] == np.arange(self.Mr)[:, None]

    @cached_property
    def worst_case(self) -> np.ndarray:
        """(M, K) largest gap from model k to a scenario model of point i."""
        return self.view.worst_case

    @cached_property
    def to_representatives(self) -> np.ndarray:
        """(M, Mr) worst case over each point's scenarios to each representative."""
        return self.worst_case[:, self.reps]

    @cached_property
    def to_own(self) -> np.ndarray:
        """(M,) worst case from each point to the representative serving it."""
        return self.to_representatives[np.arange(self.M), self.assign]


# --- notices ------------------------------------------------------------------------------

def _unknown_elements(f: _Facts) -> Iterator[Finding]:
    unknown = f.view.unknown
    if unknown:
        shown = ", ".join(unknown[:5]) + (" ..." if len(unknown) > 5 else "")
        yield (f"{len(unknown)} element(s) not in the format {fmt.FORMAT_VERSION} layout, "
               f"ignored: {shown}")


# --- gap --------------------------------------------------------------------------------------

def _gap_matrix(f: _Facts) -> Iterator[Finding]:
    """The first of: finite, symmetric, zero diagonal, entries in [0, 1]."""
    G = f.G
    if not np.all(np.isfinite(G)):
        yield Problem("/gap/matrix", "holds NaN or Inf")
    elif not np.array_equal(G, G.T):
        i, j = np.unravel_index(np.argmax(np.abs(G - G.T)), G.shape)
        yield Problem("/gap/matrix", f"not symmetric: [{i}, {j}] = {G[i, j]!r} but "
                                     f"[{j}, {i}] = {G[j, i]!r}")
    elif np.any(np.diag(G) != 0.0):
        i = int(np.flatnonzero(np.diag(G))[0])
        yield Problem("/gap/matrix", f"diagonal [{i}, {i}] is {G[i, i]!r}, expected 0")
    elif G.min() < 0.0 or G.max() > 1.0:
        yield Problem("/gap/matrix", f"entries must lie in [0, 1]; found [{G.min():.6g}, {G.max():.6g}]")


def _peak_frequency(f: _Facts) -> Iterator[Finding]:
    W = f.v["/gap/peak_frequency"]
    finite = W[np.isfinite(W)]
    if not np.array_equal(W, W.T, equal_nan=True):
        yield Problem("/gap/peak_frequency", "not symmetric")
    elif finite.size and (finite.min() < 0.0 or finite.max() > math.pi * (1 + 1e-12)):
        yield Problem("/gap/peak_frequency", f"must lie in [0, pi] rad/sample; found "
                                             f"[{finite.min():.6g}, {finite.max():.6g}]")


def _threshold(f: _Facts) -> Iterator[Finding]:
    if not 0.0 < f.th < 1.0:
        yield Problem("/gap@threshold", f"must lie in (0, 1), got {f.th!r}")


# --- reduction ------------------------------------------------------------------------------

def _reduction(f: _Facts) -> Iterator[Finding]:
    """Coverage radii of the right shape, then (on a finite gap matrix) the reduction checks."""
    radius = f.v["/reduction/coverage_radius"]
    if radius.shape != (f.Mr,):
        yield Problem("/reduction/coverage_radius",
                      f"wrong shape; expected ({f.Mr},) instead of {radius.shape}")
    elif np.all(np.isfinite(f.G)):
        for check in (_coverage_radius, _worst_case_gap, _pruning_bounds, _uncovered_points,
                      _nearest_representative):
            yield from check(f)


def _coverage_radius(f: _Facts) -> Iterator[Finding]:
    """Largest worst-case gap from each representative to the points it serves (0 if none)."""
    radius = f.v["/reduction/coverage_radius"]
    for c in range(f.Mr):
        members = f.assign == c
        want = float(f.worst_case[members, f.reps[c]].max()) if members.any() else 0.0
        if not _close(float(radius[c]), want):
            yield Problem("/reduction/coverage_radius",
                          f"controller {c}: stored {radius[c]!r}, but the largest gap from "
                          f"its representative to the points it serves is {want!r}")
            return


def _worst_case_gap(f: _Facts) -> Iterator[Finding]:
    stored, own = f.v.get("/reduction/worst_case_gap"), f.to_own
    if stored is not None and not np.allclose(stored, own, rtol=RECOMPUTE_RTOL, atol=0.0):
        i = int(np.argmax(np.abs(stored - own)))
        yield Problem("/reduction/worst_case_gap", f"point {i}: stored {stored[i]!r}, the "
                      f"gap matrix gives {own[i]!r}")


def _pruning_bounds(f: _Facts) -> Iterator[Finding]:
    """A pruning bound must lie at or above the threshold (the reduction never needed it)."""
    if "/gap/computed" not in f.v:
        return
    comp, G = f.view.model_computed, f.G
    n_pairs = f.view.n_model_pairs
    low = ~comp & (G < f.th)
    if low.any():
        i, j = (int(x) for x in np.argwhere(low)[0])
        yield Problem("/gap/computed", f"[{i}, {j}] is a pruning bound below the "
                      f"threshold ({G[i, j]!r}): the reduction needed its value")
    yield (f"{n_pairs - f.view.n_pairs_computed} of {n_pairs} model pairs were pruned: their entries are "
           f"triangle-inequality lower bounds >= threshold, not gaps")


def _uncovered_points(f: _Facts) -> Iterator[Finding]:
    own, ops = f.to_own, f.ops
    far = np.flatnonzero(own >= f.th)
    if far.size:
        i = int(far[np.argmax(own[far])])
        yield (f"{far.size} point(s) at a gap >= threshold {f.th:g} from their representative "
               f"(worst: roll {ops[i, 0]:.1f}, pitch {ops[i, 1]:.1f} deg at {own[i]:.4f}): "
               f"not covered")


def _nearest_representative(f: _Facts) -> Iterator[Finding]:
    d, own, ops = f.to_representatives, f.to_own, f.ops
    better = np.flatnonzero(d.min(axis=1) < own)
    if better.size:
        i = int(better[0])
        yield (f"{better.size} point(s) not served by their nearest representative by gap (first: "
               f"roll {ops[i, 0]:.1f}, pitch {ops[i, 1]:.1f} deg, controller {f.assign[i]} at "
               f"{own[i]:.4f}, controller {int(np.argmin(d[i]))} at {d[i].min():.4f}); expected: the "
               f"reduction gives each point the nearest representative in roll/pitch among those that "
               f"cover it (gap < {f.th:g}), so such a point is still covered")


# --- controllers ------------------------------------------------------------------------------

def _prediction_models(f: _Facts) -> Iterator[Finding]:
    """Each controller predicts with its representative's grid model."""
    for name in ("A", "B"):
        ctl, grid = f.v[f"/controllers/{name}"], f.v[f"/models/{name}"][f.reps]
        if not np.array_equal(ctl, grid):
            c = int(np.flatnonzero(np.any(ctl != grid, axis=(1, 2)))[0])
            yield Problem(f"/controllers/{name}", f"controller {c}: prediction model differs "
                          f"from /models/{name} of its representative (model {f.reps[c]})")


def _closed_loops(f: _Facts) -> Iterator[Finding]:
    """Warnings: a controller unstable on a model it serves; how many are sluggish."""
    rho, tau = f.v["/controllers/health_spectral_radius"], f.v["/controllers/health_time_constant"]
    slow = []
    for c in range(f.Mr):
        r, p = f.ops[f.bank.representatives[c]]
        rmax, tmax, unstable, sluggish = closed_loop_speed(rho[c], tau[c])
        if unstable:
            yield (f"controller {c} (roll {r:.1f}, pitch {p:.1f} deg): unstable closed loop on a "
                   f"model it serves (spectral radius {rmax:.6f})")
        elif sluggish:
            slow.append((tmax, c))
    if slow:
        tmax, c = max(slow)
        yield (f"{len(slow)} of {f.Mr} controllers have a closed-loop time constant above "
               f"{SLOW_TIME_CONSTANT:g} s (slowest {tmax:.4g} s, controller {c}): sluggish loop")


#: The families of checks :func:`review` runs, in this order: (name, check). A check takes
#: the bank's facts and yields :class:`Problem` s and warning strings.
CHECK_FAMILIES = (
    ("unknown elements", _unknown_elements),
    ("gap matrix", _gap_matrix),
    ("peak frequency", _peak_frequency),
    ("threshold", _threshold),
    ("reduction", _reduction),
    ("prediction models", _prediction_models),
    ("closed-loop speed", _closed_loops),
)


def review(view: BankView) -> tuple[list[Problem], list[str]]:
    """Check the review data of a bank, which the flight runtime does not read.

    Problems (the bank contradicts itself): the gap matrix is not symmetric with a zero
    diagonal and entries in [0, 1]; a peak frequency lies outside [0, pi] rad/sample; a
    coverage radius differs from the largest gap of its representative to the points it
    serves; a prediction model differs from its representative's grid model; a health
    figure is NaN where it should not be (or the reverse) or differs from the spectral
    radius / time constant recomputed from ``/models``, ``/controllers/K0`` and Ts.

    Warnings (the bank is consistent but a reviewer should look): a closed loop with
    spectral radius >= 1 or a time constant above :data:`SLOW_TIME_CONSTANT`; a point at a
    gap >= threshold from its representative; a point not served by its nearest
    representative; unknown elements; a newer minor format version.

    The checks run family by family (:data:`CHECK_FAMILIES`), in that order.

    Parameters
    ----------
    view : BankView

    Returns
    -------
    problems : list of Problem
        In layout order.
    warnings : list of str
    """
    facts = _Facts(view)
    problems: list[Problem] = []
    notes = list(view.notices)
    for _, family in CHECK_FAMILIES:
        for found in family(facts):
            (problems if isinstance(found, Problem) else notes).append(found)
    problems.sort(key=lambda p: LAYOUT_RANK.get(p.key, len(LAYOUT_RANK)))
    return problems, notes
