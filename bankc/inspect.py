"""Review a bank before it flies: summary, validation, pair and near-threshold queries, diff, figures.

Off both chains: this module reads a bank through :func:`bankc.runtime.read.load_bank`
(which verifies format, version, structure, checksums and digest) and reports on it::

    open_bank(path) -> BankView        the verified bank + every layout value (plain h5py)
    summary(view) -> dict              the ``bankc inspect`` table and ``--json``
    review(view) -> (problems, warnings)
                                       checks of the review data the runtime does not read:
                                       gap matrix, coverage radii, health figures recomputed
    validate(path) -> Validation       manifest vs schema file + load_bank + review (``--validate``)
    pair(view, a, b) -> dict           gap of the models nearest two operating points (``--pair``)
    near_threshold(view, k) -> list    cross-cluster pairs closest to the threshold (``--near``)
    diff(a, b) -> dict                 what changed between two banks (``bankc diff``)
    plot_bank(view, folder) -> Figures PNG figures (``--plot``)

matplotlib is imported only by the plotting functions, which draw on ``Figure`` objects
with the Agg canvas (no pyplot, no global backend switch). scipy and cvxpy are imported
only by :func:`pair` (through :mod:`bankc.gap`).

Angles shown to people are in degrees; angles stored in a bank are in rad.
Non-finite floats (an infinite time constant, an undefined peak frequency) become
``None`` in the dictionaries, so they serialize as JSON ``null``.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bankc import format as fmt
from bankc.errors import BankCorruptError, BankError
from bankc.runtime.read import Bank, BankVersionWarning, load_bank

__all__ = [
    "BankView",
    "Problem",
    "Validation",
    "Figures",
    "FIGURE_PIXELS",
    "SLOW_TIME_CONSTANT",
    "open_bank",
    "to_json",
    "summary",
    "review",
    "validate",
    "schema_path",
    "nearest_point",
    "pair",
    "near_threshold",
    "diff",
    "heatmap_order",
    "plot_bank",
]

#: A closed loop slower than this (s) is flagged.
SLOW_TIME_CONSTANT = 1.0
#: Relative tolerance when recomputed review figures are compared with the stored ones.
RECOMPUTE_RTOL = 1e-8
#: Width and height in pixels of every figure written by :func:`plot_bank`.
FIGURE_PIXELS = (1200, 900)
_DPI = 150

# Attributes the writer hangs on every dataset (not layout items themselves).
_DATASET_ATTRS = {"units", "doc"}
_ROOT_ATTRS = (fmt.ATTR_FORMAT, fmt.ATTR_VERSION, fmt.ATTR_DIGEST, fmt.ATTR_DIGEST_ALGO)


# ------------------------------------------------------------------------------------------
# reading
# ------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class BankView:
    """A verified bank with every layout value, for review.

    Attributes
    ----------
    file : str
        Path of the bank.
    bank : Bank
        What the flight runtime reads (validated by :func:`load_bank`).
    values : dict
        Layout path (``bankc.format.LAYOUT``) -> value as stored (rad, s, ...).
    root : dict
        The root attributes: format, format_version, content_digest, content_digest_algorithm.
    notices : tuple of str
        What the reader warned about (a newer minor format version).
    unknown : tuple of str
        HDF5 paths (``/g/d`` or ``/g@a``) the file holds but the layout does not define.
    """

    file: str
    bank: Bank
    values: dict
    root: dict
    notices: tuple = ()
    unknown: tuple = ()

    @property
    def n_scenarios(self) -> int:
        """S, uncertainty scenarios per grid point (1 without uncertainty axes)."""
        sc = self.values.get("/envelope/scenarios")
        return 1 if sc is None else int(np.shape(sc)[0])

    @property
    def scenarios(self) -> np.ndarray:
        """[inertia scale, mass scale] of each scenario, shape (S, 2)."""
        sc = self.values.get("/envelope/scenarios")
        return np.array([[1.0, 1.0]]) if sc is None else np.asarray(sc, dtype=float)

    @property
    def nominal_scenario(self) -> int:
        """The scenario nearest the nominal vehicle (scales 1, 1): the one point-level views show."""
        return int(np.argmin(np.abs(np.log(self.scenarios)).sum(axis=1)))

    @property
    def model_gap_matrix(self) -> np.ndarray:
        """Pairwise gaps of all K = M * S models, shape (K, K) (bounds where not computed)."""
        return self.values["/gap/matrix"]

    @property
    def model_computed(self) -> np.ndarray:
        """True where the model gap was solved (not a pruning bound), shape (K, K)."""
        c = self.values.get("/gap/computed")
        return np.ones(self.model_gap_matrix.shape, dtype=bool) if c is None else np.asarray(c, dtype=bool)

    def _points(self, arr: np.ndarray) -> np.ndarray:
        S, s0 = self.n_scenarios, self.nominal_scenario
        return arr if S == 1 else arr[s0::S, s0::S]

    @property
    def gap_matrix(self) -> np.ndarray:
        """Pairwise gaps of the grid models, shape (M, M) (the nominal scenario when S > 1)."""
        return self._points(self.model_gap_matrix)

    @property
    def computed(self) -> np.ndarray:
        """:attr:`model_computed` of the grid models, shape (M, M)."""
        return self._points(self.model_computed)

    @property
    def worst_case(self) -> np.ndarray:
        """W[i, k]: largest gap from model k to a scenario model of point i, shape (M, K)."""
        from bankc.compile.reduce import worst_case

        return worst_case(self.model_gap_matrix, self.n_scenarios)

    @property
    def representative_models(self) -> np.ndarray:
        """Model index of each controller's model, shape (Mr,)."""
        r = self.values.get("/reduction/representative_models")
        return self.bank.representatives if r is None else np.asarray(r, dtype=np.int64)

    def point_model(self, j: int) -> int:
        """Model index of grid point j in the nominal scenario."""
        return int(j) * self.n_scenarios + self.nominal_scenario

    @property
    def assignment(self) -> np.ndarray:
        """Controller serving each grid point, shape (M,)."""
        return self.bank.assignment

    @property
    def representatives(self) -> np.ndarray:
        """Grid index of each controller's model, shape (Mr,)."""
        return self.bank.representatives

    @property
    def threshold(self) -> float:
        """delta_th."""
        return float(self.values["/gap@threshold"])

    @property
    def metric(self) -> str:
        return str(self.values["/gap@metric"])

    @property
    def operating_points_deg(self) -> np.ndarray:
        """[roll0, pitch0] of every grid point in degrees, shape (M, 2)."""
        return np.rad2deg(self.bank.operating_points)

    @property
    def n_points(self) -> int:
        return int(self.bank.operating_points.shape[0])

    @property
    def n_controllers(self) -> int:
        return int(self.bank.representatives.size)


def _text(v):
    return v.decode("utf-8", "replace") if isinstance(v, bytes) else v


def _raw_values(file: str):
    """Every layout value, the root attributes and the unknown elements, with plain h5py."""
    import h5py

    values, unknown = {}, []
    known_objects = {"/"}
    for it in fmt.LAYOUT:
        obj, _ = fmt.split_path(it.path)
        parts = obj.strip("/").split("/")
        known_objects.update("/" + "/".join(parts[:k]) for k in range(1, len(parts) + 1))
    with h5py.File(file, "r", locking=False) as f:
        root = {k: _text(f.attrs.get(k)) for k in _ROOT_ATTRS}
        for it in fmt.LAYOUT:
            obj, attr = fmt.split_path(it.path)
            if obj not in f:
                continue
            if attr is None:
                ds = f[obj]
                v = ds.asstr()[()] if it.kind == "str" else ds[()]
            elif attr in f[obj].attrs:
                v = f[obj].attrs[attr]
            else:
                continue
            values[it.path] = _text(v)

        def visit(name, obj):
            path = "/" + name
            if path not in known_objects:
                unknown.append(path)
            allowed = _DATASET_ATTRS if isinstance(obj, h5py.Dataset) else set()
            for a in obj.attrs:
                if a not in allowed and f"{path}@{a}" not in fmt.BY_PATH:
                    unknown.append(f"{path}@{a}")

        f.visititems(visit)
        unknown += [f"/@{a}" for a in f.attrs if a not in _ROOT_ATTRS and a != fmt.ATTR_DIGEST_ITEMS]
    return values, root, tuple(unknown)


def open_bank(path) -> BankView:
    """Load, verify and read a bank for review.

    Parameters
    ----------
    path : str or os.PathLike
        The bank file.

    Returns
    -------
    BankView

    Raises
    ------
    BankError
        Any subclass :func:`bankc.runtime.read.load_bank` raises: the file is missing, not
        HDF5, not a bankc bank, of an unknown major version, hostile, or corrupt. The
        message names the file and the HDF5 key.
    """
    file = os.fspath(path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", BankVersionWarning)
        bank = load_bank(file)
    notices = []
    for w in caught:
        if issubclass(w.category, BankVersionWarning):
            notices.append(str(w.message))
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    try:
        values, root, unknown = _raw_values(file)
    except (OSError, KeyError, ValueError, TypeError) as exc:  # the file changed under us
        raise BankCorruptError(file, f"unreadable on the second pass: {type(exc).__name__}: {exc}") from None
    return BankView(file, bank, values, root, tuple(notices), unknown)


def to_json(obj) -> str:
    """Strict JSON text of a result dict (non-finite floats -> null, arrays -> lists)."""

    def clean(x):
        if isinstance(x, dict):
            return {str(k): clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        if isinstance(x, np.ndarray):
            return clean(x.tolist())
        if isinstance(x, (np.bool_, bool)):
            return bool(x)
        if isinstance(x, (np.integer, int)):
            return int(x)
        if isinstance(x, (np.floating, float)):
            return _num(x)
        if isinstance(x, Path):
            return str(x)
        return x

    return json.dumps(clean(obj), allow_nan=False)


# ------------------------------------------------------------------------------------------
# summary and review
# ------------------------------------------------------------------------------------------

def _num(x):
    """A float for JSON: non-finite -> None."""
    x = float(x)
    return x if math.isfinite(x) else None


def _deg(point_rad) -> list:
    return [float(np.rad2deg(a)) for a in point_rad]


def _row_max(row: np.ndarray) -> float:
    row = row[~np.isnan(row)]
    return float(row.max()) if row.size else math.nan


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


def _health_rho(A, B, K0) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A + B @ K0))))


def _time_constant(rho: float, Ts: float) -> float:
    if rho >= 1.0:
        return math.inf
    return 0.0 if rho == 0.0 else -Ts / math.log(rho)


def _close(a: float, b: float) -> bool:
    if math.isinf(a) or math.isinf(b):
        return a == b
    return abs(a - b) <= RECOMPUTE_RTOL * max(1.0, abs(a), abs(b))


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

    Parameters
    ----------
    view : BankView

    Returns
    -------
    problems : list of Problem
        In layout order.
    warnings : list of str
    """
    v = view.values
    b = view.bank
    G = view.model_gap_matrix
    th = view.threshold
    Ts = b.sample_time
    S = view.n_scenarios
    reps, assign = view.representative_models, b.assignment
    M, Mr = view.n_points, view.n_controllers
    ops = view.operating_points_deg
    problems: list[Problem] = []
    notes = list(view.notices)
    if view.unknown:
        shown = ", ".join(view.unknown[:5]) + (" ..." if len(view.unknown) > 5 else "")
        notes.append(f"{len(view.unknown)} element(s) not in the format {fmt.FORMAT_VERSION} layout, "
                     f"ignored: {shown}")

    # --- gap matrix ------------------------------------------------------------------------
    if not np.all(np.isfinite(G)):
        problems.append(Problem("/gap/matrix", "holds NaN or Inf"))
    elif not np.array_equal(G, G.T):
        i, j = np.unravel_index(np.argmax(np.abs(G - G.T)), G.shape)
        problems.append(Problem("/gap/matrix", f"not symmetric: [{i}, {j}] = {G[i, j]!r} but "
                                               f"[{j}, {i}] = {G[j, i]!r}"))
    elif np.any(np.diag(G) != 0.0):
        i = int(np.flatnonzero(np.diag(G))[0])
        problems.append(Problem("/gap/matrix", f"diagonal [{i}, {i}] is {G[i, i]!r}, expected 0"))
    elif G.min() < 0.0 or G.max() > 1.0:
        problems.append(Problem("/gap/matrix", f"entries must lie in [0, 1]; found "
                                               f"[{G.min():.6g}, {G.max():.6g}]"))
    W = v["/gap/peak_frequency"]
    finite = W[np.isfinite(W)]
    if not np.array_equal(W, W.T, equal_nan=True):
        problems.append(Problem("/gap/peak_frequency", "not symmetric"))
    elif finite.size and (finite.min() < 0.0 or finite.max() > math.pi * (1 + 1e-12)):
        problems.append(Problem("/gap/peak_frequency", f"must lie in [0, pi] rad/sample; found "
                                                       f"[{finite.min():.6g}, {finite.max():.6g}]"))
    if not 0.0 < th < 1.0:
        problems.append(Problem("/gap@threshold", f"must lie in (0, 1), got {th!r}"))

    # --- reduction --------------------------------------------------------------------------
    radius = v["/reduction/coverage_radius"]
    if radius.shape != (Mr,):
        problems.append(Problem("/reduction/coverage_radius",
                                f"wrong shape; expected ({Mr},) instead of {radius.shape}"))
    elif np.all(np.isfinite(G)):
        WC = view.worst_case
        for c in range(Mr):
            want = float(WC[assign == c, reps[c]].max())
            if not _close(float(radius[c]), want):
                problems.append(Problem("/reduction/coverage_radius",
                                        f"controller {c}: stored {radius[c]!r}, but the largest gap from "
                                        f"its representative to the points it serves is {want!r}"))
                break
        d = WC[:, reps]  # (M, Mr): worst case over each point's scenarios
        own = d[np.arange(M), assign]
        stored = v.get("/reduction/worst_case_gap")
        if stored is not None and not np.allclose(stored, own, rtol=RECOMPUTE_RTOL, atol=0.0):
            i = int(np.argmax(np.abs(stored - own)))
            problems.append(Problem("/reduction/worst_case_gap", f"point {i}: stored {stored[i]!r}, the "
                                    f"gap matrix gives {own[i]!r}"))
        if "/gap/computed" in v:
            comp = view.model_computed
            K = G.shape[0]
            n_bound = int((~comp)[np.triu_indices(K, 1)].sum())
            low = ~comp & (G < th)
            if low.any():
                i, j = (int(x) for x in np.argwhere(low)[0])
                problems.append(Problem("/gap/computed", f"[{i}, {j}] is a pruning bound below the "
                                        f"threshold ({G[i, j]!r}): the reduction needed its value"))
            notes.append(f"{n_bound} of {K * (K - 1) // 2} model pairs were pruned: their entries are "
                         f"triangle-inequality lower bounds >= threshold, not gaps")
        far = np.flatnonzero(own >= th)
        if far.size:
            i = int(far[np.argmax(own[far])])
            notes.append(f"{far.size} point(s) at a gap >= threshold {th:g} from their representative "
                         f"(worst: roll {ops[i, 0]:.1f}, pitch {ops[i, 1]:.1f} deg at {own[i]:.4f}): "
                         f"not covered")
        better = np.flatnonzero(d.min(axis=1) < own)
        if better.size:
            i = int(better[0])
            notes.append(f"{better.size} point(s) not served by their nearest representative (first: "
                         f"roll {ops[i, 0]:.1f}, pitch {ops[i, 1]:.1f} deg, controller {assign[i]} at "
                         f"{own[i]:.4f}, controller {int(np.argmin(d[i]))} at {d[i].min():.4f})")

    # --- controllers ------------------------------------------------------------------------
    for name in ("A", "B"):
        if not np.array_equal(v[f"/controllers/{name}"], v[f"/models/{name}"][reps]):
            c = int(np.flatnonzero(np.any(v[f"/controllers/{name}"] != v[f"/models/{name}"][reps],
                                          axis=(1, 2)))[0])
            problems.append(Problem(f"/controllers/{name}", f"controller {c}: prediction model differs "
                                    f"from /models/{name} of its representative (model {reps[c]})"))
    rho, tau, own_tau = (v["/controllers/health_spectral_radius"], v["/controllers/health_time_constant"],
                         v["/controllers/health_own_time_constant"])
    served = assign[None, :] == np.arange(Mr)[:, None]  # (Mr, M)
    for key, arr in (("/controllers/health_spectral_radius", rho), ("/controllers/health_time_constant", tau)):
        bad = np.argwhere(np.isnan(arr) == served)
        if bad.size:
            c, j = (int(x) for x in bad[0])
            what = "NaN although controller serves it" if served[c, j] else "a number although not served"
            problems.append(Problem(key, f"[{c}, {j}] is {what}"))
    if not any(p.key.startswith("/controllers/health") for p in problems if p.key):
        for c, j in np.argwhere(served):
            want = max(_health_rho(v["/models/A"][k], v["/models/B"][k], b.K0[c])
                       for k in range(j * S, (j + 1) * S))
            if not _close(float(rho[c, j]), want):
                problems.append(Problem("/controllers/health_spectral_radius",
                                        f"[{c}, {j}] is {rho[c, j]!r}, recomputed {want!r}"))
                break
            if not _close(float(tau[c, j]), _time_constant(float(rho[c, j]), Ts)):
                problems.append(Problem("/controllers/health_time_constant",
                                        f"[{c}, {j}] is {tau[c, j]!r}, -Ts/ln(rho) gives "
                                        f"{_time_constant(float(rho[c, j]), Ts)!r}"))
                break
        for c in range(Mr):
            want = _time_constant(_health_rho(b.A[c], b.B[c], b.K0[c]), Ts)
            if not _close(float(own_tau[c]), want):
                problems.append(Problem("/controllers/health_own_time_constant",
                                        f"controller {c}: {own_tau[c]!r}, recomputed {want!r}"))
                break
    slow = []
    for c in range(Mr):
        r, p = ops[b.representatives[c]]
        rmax, tmax = _row_max(rho[c]), _row_max(tau[c])
        if rmax >= 1.0:
            notes.append(f"controller {c} (roll {r:.1f}, pitch {p:.1f} deg): unstable closed loop on a "
                         f"model it serves (spectral radius {rmax:.6f})")
        elif tmax > SLOW_TIME_CONSTANT:
            slow.append((tmax, c))
    if slow:
        tmax, c = max(slow)
        notes.append(f"{len(slow)} of {Mr} controllers have a closed-loop time constant above "
                     f"{SLOW_TIME_CONSTANT:g} s (slowest {tmax:.4g} s, controller {c}): sluggish loop")
    order = {it.path: k for k, it in enumerate(fmt.LAYOUT)}
    problems.sort(key=lambda p: order.get(p.key, len(order)))
    return problems, notes


def _controller_rows(view: BankView) -> list[dict]:
    v, b = view.values, view.bank
    rho, tau = v["/controllers/health_spectral_radius"], v["/controllers/health_time_constant"]
    own = v["/controllers/health_own_time_constant"]
    radius = v["/reduction/coverage_radius"]
    rows = []
    for c in range(view.n_controllers):
        rep = int(b.representatives[c])
        rmax, tmax = _row_max(rho[c]), _row_max(tau[c])
        rows.append({
            "index": c,
            "representative": rep,
            "operating_point_deg": _deg(b.operating_points[rep]),
            "size": int(np.count_nonzero(b.assignment == c)),
            "coverage_radius": float(radius[c]),
            "max_spectral_radius": _num(rmax),
            "max_time_constant_s": _num(tmax),
            "own_time_constant_s": _num(own[c]),
            "unstable": bool(rmax >= 1.0),
            "slow": bool(rmax < 1.0 and tmax > SLOW_TIME_CONSTANT),
        })
    return rows


def summary(view: BankView) -> dict:
    """What a reviewer reads first (the ``bankc inspect`` table; ``--json`` prints it).

    Parameters
    ----------
    view : BankView

    Returns
    -------
    dict
        JSON-serializable. Keys: ``file``, ``format``, ``format_version``, ``content_digest``,
        ``content_digest_algorithm``, ``provenance`` (bankc/numpy/h5py/hdf5 versions,
        ``created_utc``, ``config_sha256``), ``vehicle`` (SI units in the key names),
        ``envelope`` (kind, ranges and axes in deg, ``roll_periodic``), ``sample_time_s``,
        ``M``, ``M_reduced``, ``metric``, ``solver``, ``threshold``, ``method``,
        ``coverage_radius`` (the largest), ``scenarios`` ([inertia scale, mass scale] each),
        ``worst_case_gap`` (per grid point; empty without scenarios), ``pairs_total``,
        ``pairs_computed`` (the rest are pruning bounds), ``horizon``, ``torque_min_Nm``, ``torque_max_Nm``
        (the torque box), ``input_rows`` (number ni of rotor-limit rows on each input),
        ``switching`` (``lam``, ``mode``, ``hysteresis_deg``), ``max_spectral_radius``,
        ``slowest_time_constant_s``, ``controllers`` (one dict per controller: ``index``,
        ``representative``, ``operating_point_deg``, ``size``, ``coverage_radius``,
        ``max_spectral_radius``, ``max_time_constant_s``, ``own_time_constant_s``,
        ``unstable``, ``slow``), ``problems`` (``[key, message]`` pairs, see :func:`review`)
        and ``warnings``.
    """
    v, b = view.values, view.bank
    problems, notes = review(view)
    rho, tau = v["/controllers/health_spectral_radius"], v["/controllers/health_time_constant"]
    ops = view.operating_points_deg
    env = {
        "kind": b.envelope_kind,
        "roll_deg": [float(ops[:, 0].min()), float(ops[:, 0].max())],
        "pitch_deg": [float(ops[:, 1].min()), float(ops[:, 1].max())],
        "roll_values_deg": [float(x) for x in np.rad2deg(b.roll_values)],
        "pitch_values_deg": [float(x) for x in np.rad2deg(b.pitch_values)],
        "roll_periodic": bool(b.roll_periodic),
    }
    return {
        "file": view.file,
        "format": view.root[fmt.ATTR_FORMAT],
        "format_version": view.root[fmt.ATTR_VERSION],
        "content_digest": view.root[fmt.ATTR_DIGEST],
        "content_digest_algorithm": view.root[fmt.ATTR_DIGEST_ALGO],
        "provenance": {k: v.get(f"/provenance@{k}") for k in (
            "bankc_version", "created_utc", "config_sha256", "numpy_version", "h5py_version",
            "hdf5_version")},
        "vehicle": {
            "mass_kg": float(v["/vehicle/mass"]),
            "inertia_kg_m2": np.asarray(v["/vehicle/inertia"], dtype=float).tolist(),
            "arm_length_m": float(v["/vehicle/arm_length"]),
            "k_thrust_N_s2_per_rad2": float(v["/vehicle/k_thrust"]),
            "k_torque_N_m_s2_per_rad2": float(v["/vehicle/k_torque"]),
            "rotor_speed_min_rad_s": float(v["/vehicle/rotor_speed_min"]),
            "rotor_speed_max_rad_s": float(v["/vehicle/rotor_speed_max"]),
        },
        "envelope": env,
        "sample_time_s": float(b.sample_time),
        "M": view.n_points,
        "M_reduced": view.n_controllers,
        "metric": view.metric,
        "solver": str(v["/gap@solver"]),
        "threshold": view.threshold,
        "method": str(v["/reduction@method"]),
        "coverage_radius": float(np.max(v["/reduction/coverage_radius"])),
        "scenarios": view.scenarios.tolist(),
        "worst_case_gap": [float(x) for x in v.get("/reduction/worst_case_gap", [])],
        "pairs_total": int(view.model_gap_matrix.shape[0] * (view.model_gap_matrix.shape[0] - 1) // 2),
        "pairs_computed": int(np.triu(view.model_computed, 1).sum()),
        "horizon": int(b.horizon),
        "torque_min_Nm": [float(x) for x in b.u_min],
        "torque_max_Nm": [float(x) for x in b.u_max],
        "input_rows": int(np.shape(v.get("/controllers/input_rows", np.empty((0, 3))))[0]),
        "switching": {"lam": float(b.lam), "mode": b.mode,
                      "hysteresis_deg": float(np.rad2deg(b.hysteresis))},
        "max_spectral_radius": _num(np.nanmax(rho)),
        "slowest_time_constant_s": _num(np.nanmax(tau)),
        "controllers": _controller_rows(view),
        "problems": [[p.key, p.message] for p in problems],
        "warnings": notes,
    }


# ------------------------------------------------------------------------------------------
# validation
# ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Validation:
    """Outcome of :func:`validate`.

    Attributes
    ----------
    file : str
    schema : str
        The schema file checked against, or ``"<built-in>"``.
    problems : list of Problem
        Empty when valid; the first names the first bad element.
    warnings : list of str
    view : BankView or None
        The bank, when it loaded.
    """

    file: str
    schema: str
    problems: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    view: BankView | None = field(default=None, repr=False, compare=False)

    @property
    def ok(self) -> bool:
        return not self.problems

    def to_dict(self) -> dict:
        """JSON form: ``ok``, ``file``, ``schema``, ``key`` and ``message`` of the first
        problem (None when valid), ``problems`` and ``warnings``."""
        first = self.problems[0] if self.problems else None
        return {"ok": self.ok, "file": self.file, "schema": self.schema,
                "key": first.key if first else None, "message": first.message if first else None,
                "problems": [[p.key, p.message] for p in self.problems], "warnings": list(self.warnings)}


def schema_path() -> Path | None:
    """``schemas/bank.schema.json`` of the source tree bankc runs from, or None if absent."""
    p = Path(__file__).resolve().parent.parent / "schemas" / "bank.schema.json"
    return p if p.is_file() else None


_FIELD_RANK = {"missing": 0, "kind": 1, "dtype": 2, "shape": 3, "units": 4, "fletcher32": 5, "chunked": 6}
_LAYOUT_RANK = {it.path: i for i, it in enumerate(fmt.LAYOUT)}


def _schema_message(key, field, value, entry, error) -> str:
    """Expected vs actual for one failing manifest element, in the reader's words where it has them."""
    it = fmt.BY_PATH.get(key)
    if field == "missing":
        return "required element missing" if key is not None and key.startswith("/") else \
            f"{error.message}"
    if key == f"/@{fmt.ATTR_FORMAT}" and field == "value":
        return f"not a bankc bank: format is {value!r}, expected {fmt.FORMAT_NAME!r}"
    if field == "value":
        return f"root attribute value {value!r}: {error.message}"
    if field == "kind":
        return f"expected a {error.validator_value}, found a {entry.get('kind')}"
    if it is not None and field == "dtype":
        return f"expected kind {it.kind}, found dtype {entry.get('dtype')}"
    if it is not None and field == "shape":
        got = entry.get("shape")
        return f"wrong shape; expected {it.shape} instead of {None if got is None else tuple(got)}"
    if it is not None and field == "units":
        if "units" not in entry:
            return f"units attribute missing, expected {it.units!r}"
        return f"units {entry['units']!r}, expected {it.units!r}"
    if field == "fletcher32":
        return "numeric array without the fletcher32 checksum"
    if field == "chunked":
        return "numeric array not chunked (fletcher32 needs chunks)"
    return error.message


def _schema_problems(schema: dict, manifest: dict) -> list:
    """Problems of a manifest against the schema, one per HDF5 path, in layout order."""
    import jsonschema

    found = []
    for error in jsonschema.Draft202012Validator(schema).iter_errors(manifest):
        loc = list(error.absolute_path)
        if error.validator == "required" and isinstance(error.instance, dict):
            locs = [(loc + [name], True) for name in error.validator_value if name not in error.instance]
        else:
            locs = [(loc, False)]
        for where, missing in locs:
            key = field = value = None
            entry = {}
            if where[:1] == ["paths"] and len(where) > 1:
                key = str(where[1])
                entry = manifest["paths"].get(key, {}) if isinstance(manifest.get("paths"), dict) else {}
                entry = entry if isinstance(entry, dict) else {}
                field = "missing" if missing and len(where) == 2 else (str(where[2]) if len(where) > 2 else None)
            elif where[:1] == ["root_attributes"] and len(where) > 1:
                key = f"/@{where[1]}"
                field = "missing" if missing and len(where) == 2 else "value"
                value = manifest["root_attributes"].get(where[1])
            elif where[:1] == ["truncated"]:
                error.message = "the file has too many objects or too deep groups to describe"
            if key is not None and key.startswith("/@") and field == "missing":
                field, value = ("value", None) if key == f"/@{fmt.ATTR_FORMAT}" else ("missing", None)
            group = 0 if key is not None and key.startswith("/@") else 1 if key is not None else 2
            rank = (group, _LAYOUT_RANK.get(key, len(_LAYOUT_RANK)), key or "", _FIELD_RANK.get(field, 9))
            found.append((rank, key, _schema_message(key, field, value, entry, error)))
    problems, keys = [], set()
    for _, key, message in sorted(found, key=lambda f: f[0]):
        if key not in keys:
            keys.add(key)
            problems.append(Problem(key, f"schema: {message}"))
    return problems


def validate(path, schema=None) -> Validation:
    """Check a bank against the schema, its checksums, its digest and itself.

    In order: the :func:`bankc.format.manifest` of the file (its structure, no data) must
    validate against the JSON Schema file (``jsonschema``, draft 2020-12): required paths,
    dtype kinds, shapes, ``units``, fletcher32 and the root attributes; the first problem
    names the HDF5 path of the first failing element. Then
    :func:`bankc.runtime.read.load_bank` checks the file as the runtime does (hostile
    structure, dimensions consistent across arrays, fletcher32 checksums, content digest,
    meaning of the runtime data) and :func:`review` checks the review data.

    Parameters
    ----------
    path : str or os.PathLike
        The bank.
    schema : str or os.PathLike, optional
        Schema file (default :func:`schema_path`, else the built-in
        :func:`bankc.format.json_schema`).

    Returns
    -------
    Validation
        Never raises for a bad bank: the first problem names the HDF5 key.
    """
    import jsonschema

    file = os.fspath(path)
    schema = schema if schema is not None else schema_path()
    label = "<built-in>" if schema is None else os.fspath(schema)
    if schema is None:
        doc = fmt.json_schema()
    else:
        try:
            doc = json.loads(Path(schema).read_text("utf-8"))
            jsonschema.Draft202012Validator.check_schema(doc)
        except (OSError, ValueError) as exc:
            return Validation(file, label, [Problem(None, f"schema {label} unreadable: {exc}")])
        except jsonschema.SchemaError as exc:
            return Validation(file, label, [Problem(None, f"schema {label} is not a JSON Schema: {exc.message}; "
                                            "regenerate it with: python -m bankc.format > "
                                            "schemas/bank.schema.json")])
    try:
        manifest = fmt.manifest(file) if os.path.isfile(file) else None
    except (OSError, KeyError, ValueError, RuntimeError, TypeError):
        manifest = None  # not a readable HDF5 file: load_bank names the reason below
    if manifest is not None:
        problems = _schema_problems(doc, manifest)
        if problems:
            return Validation(file, label, problems)
    try:
        view = open_bank(file)
    except BankError as exc:
        return Validation(file, label, [Problem(exc.key, exc.message)])
    problems, notes = review(view)
    return Validation(file, label, problems, notes, view)


# ------------------------------------------------------------------------------------------
# pair and near-threshold queries
# ------------------------------------------------------------------------------------------

def nearest_point(view: BankView, roll_deg: float, pitch_deg: float) -> int:
    """Grid index of the operating point nearest (roll, pitch), as the runtime selects it.

    Euclidean distance in (roll, pitch), the roll difference taken on the circle when the
    roll grid is periodic; ties go to the lower index.

    Parameters
    ----------
    view : BankView
    roll_deg, pitch_deg : float
        deg.

    Returns
    -------
    int
    """
    ops = view.bank.operating_points
    dr = math.radians(roll_deg) - ops[:, 0]
    if view.bank.roll_periodic:
        dr = (dr + math.pi) % (2 * math.pi) - math.pi
    dp = math.radians(pitch_deg) - ops[:, 1]
    return int(np.argmin(np.hypot(dr, dp)))


def _system(view: BankView, j: int):
    v, k = view.values, view.point_model(j)
    return (v["/models/A"][k], v["/models/B"][k], np.eye(fmt.NX), np.zeros((fmt.NX, fmt.NU)))


def pair(view: BankView, first, second) -> dict:
    """The gap between the models nearest two operating points, recomputed.

    Parameters
    ----------
    view : BankView
    first, second : (float, float)
        (roll, pitch) in deg.

    Returns
    -------
    dict
        ``points`` (for each: ``requested_deg``, ``index``, ``operating_point_deg``,
        ``controller``, ``representative``), ``metric``, ``solver``, ``gap`` (recomputed with
        :mod:`bankc.gap` and the bank's metric and solver on the grid models, C = I, D = 0),
        ``stored_gap`` (the bank's matrix entry), ``peak_frequency_rad_per_sample``,
        ``peak_frequency_hz`` (None for the gap metric or when undefined),
        ``same_controller``, ``threshold``, ``below_threshold``.
    """
    from bankc import gap as gapmod

    b = view.bank
    idx = [nearest_point(view, *first), nearest_point(view, *second)]
    P1, P2 = _system(view, idx[0]), _system(view, idx[1])
    solver = str(view.values["/gap@solver"])
    if view.metric == "nugap":
        info = gapmod.nugap_info(P1, P2, solver=solver, dt=b.sample_time)
        value, w = info.value, info.peak_frequency
    else:
        value, w = gapmod.gap(P1, P2, dt=b.sample_time), math.nan
    points = []
    for req, j in zip((first, second), idx):
        c = int(b.assignment[j])
        points.append({"requested_deg": [float(req[0]), float(req[1])], "index": j,
                       "operating_point_deg": _deg(b.operating_points[j]), "controller": c,
                       "representative": int(b.representatives[c])})
    return {
        "points": points,
        "metric": view.metric,
        "solver": solver,
        "gap": float(value),
        "stored_gap": float(view.gap_matrix[idx[0], idx[1]]),
        "stored_is_bound": not bool(view.computed[idx[0], idx[1]]),
        "peak_frequency_rad_per_sample": _num(w),
        "peak_frequency_hz": _num(w / (2 * math.pi * b.sample_time)),
        "same_controller": points[0]["controller"] == points[1]["controller"],
        "threshold": view.threshold,
        "below_threshold": bool(value < view.threshold),
    }


def near_threshold(view: BankView, k: int) -> list[dict]:
    """The ``k`` cross-cluster pairs whose gap lies closest to the threshold.

    A cross-cluster pair is two grid points served by different controllers; the ones
    whose gap sits near delta_th are where a slightly different threshold (or a slightly
    different gap solver) would have changed the bank.

    Parameters
    ----------
    view : BankView
    k : int
        How many pairs (>= 1); fewer when the bank has fewer cross-cluster pairs.

    Returns
    -------
    list of dict
        Sorted by ``abs(margin)`` (ties: grid order). Keys: ``indices`` ([i, j], i < j),
        ``operating_points_deg``, ``controllers``, ``gap``, ``margin`` (gap - threshold),
        ``peak_frequency_rad_per_sample``, ``representatives`` (which of i, j are one).
    """
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    G, a, th = view.gap_matrix, view.assignment, view.threshold
    i, j = np.triu_indices(view.n_points, 1)
    cross = (a[i] != a[j]) & view.computed[i, j]  # pruning bounds are not gaps
    i, j = i[cross], j[cross]
    margin = G[i, j] - th
    order = np.lexsort((j, i, np.abs(margin)))[:k]
    reps = set(int(r) for r in view.representatives)
    ops = view.bank.operating_points
    W = view.values["/gap/peak_frequency"]
    return [{
        "indices": [int(i[n]), int(j[n])],
        "operating_points_deg": [_deg(ops[i[n]]), _deg(ops[j[n]])],
        "controllers": [int(a[i[n]]), int(a[j[n]])],
        "gap": float(G[i[n], j[n]]),
        "margin": float(margin[n]),
        "peak_frequency_rad_per_sample": _num(W[i[n], j[n]]),
        "representatives": [int(i[n]) in reps, int(j[n]) in reps],
    } for n in order]


# ------------------------------------------------------------------------------------------
# diff
# ------------------------------------------------------------------------------------------

def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for key, val in d.items():
        name = f"{prefix}{key}"
        if isinstance(val, dict):
            out.update(_flatten(val, name + "."))
        else:
            out[name] = val
    return out


def _config(view: BankView) -> dict:
    import tomllib

    try:
        return _flatten(tomllib.loads(view.values["/provenance/config_toml"]))
    except (tomllib.TOMLDecodeError, TypeError) as exc:
        return {"<config_toml unreadable>": str(exc)}


def diff(a: BankView, b: BankView, top: int = 10) -> dict:
    """What changed from bank ``a`` to bank ``b``.

    Grid points are matched by operating point (to 1e-9 rad), so banks over different
    envelopes compare on the points they share. Controllers are compared by the operating
    point of their representative, since controller indices of two banks are unrelated.

    Parameters
    ----------
    a, b : BankView
    top : int
        How many of the largest gap differences to list.

    Returns
    -------
    dict
        ``files``, ``identical_content`` (equal content digests), ``content_digest``,
        ``config`` (``changed``: key -> [a, b]; ``only_a``, ``only_b``: key -> value),
        ``summary`` (key -> [a, b] for the summary figures that differ),
        ``grid`` (``common``, ``only_a``, ``only_b`` point counts),
        ``representatives`` (``kept``, ``removed_deg``, ``added_deg``),
        ``assignment`` (``changed``: count of common points served by a different
        representative; ``points``: up to ``top`` of them, each ``operating_point_deg``,
        ``representative_a_deg``, ``representative_b_deg``),
        ``gap`` (``max_abs_difference`` and ``largest``: up to ``top`` pairs, each
        ``operating_points_deg``, ``a``, ``b``, ``difference`` = b - a).
    """
    ca, cb = _config(a), _config(b)
    config = {
        "changed": {k: [ca[k], cb[k]] for k in sorted(ca.keys() & cb.keys()) if ca[k] != cb[k]},
        "only_a": {k: ca[k] for k in sorted(ca.keys() - cb.keys())},
        "only_b": {k: cb[k] for k in sorted(cb.keys() - ca.keys())},
    }
    keys = ("format_version", "M", "M_reduced", "metric", "solver", "threshold", "method",
            "coverage_radius", "sample_time_s", "horizon", "max_spectral_radius",
            "slowest_time_constant_s")
    sa, sb = summary(a), summary(b)
    changed = {k: [sa[k], sb[k]] for k in keys if sa[k] != sb[k]}
    if sa["provenance"]["bankc_version"] != sb["provenance"]["bankc_version"]:
        changed["bankc_version"] = [sa["provenance"]["bankc_version"], sb["provenance"]["bankc_version"]]

    # match grid points by operating point
    oa, ob = a.bank.operating_points, b.bank.operating_points
    dist = np.abs(oa[:, None, :] - ob[None, :, :]).max(axis=2)  # (Ma, Mb)
    ia, ib = np.nonzero(dist <= 1e-9)
    _, first = np.unique(ia, return_index=True)
    ia, ib = ia[first], ib[first]
    ra = {tuple(np.round(np.rad2deg(oa[r]), 9)) for r in a.representatives}
    rb = {tuple(np.round(np.rad2deg(ob[r]), 9)) for r in b.representatives}
    rep_a = a.representatives[a.assignment[ia]]  # grid index (in a) of the serving representative
    rep_b = b.representatives[b.assignment[ib]]
    moved = np.flatnonzero(np.abs(oa[rep_a] - ob[rep_b]).max(axis=1) > 1e-9)

    pairs = []
    max_diff = 0.0
    if ia.size >= 2:
        p, q = np.triu_indices(ia.size, 1)
        ga, gb = a.gap_matrix[ia[p], ia[q]], b.gap_matrix[ib[p], ib[q]]
        d = gb - ga
        max_diff = float(np.abs(d).max())
        for n in np.lexsort((q, p, -np.abs(d)))[:top]:
            pairs.append({"operating_points_deg": [_deg(oa[ia[p[n]]]), _deg(oa[ia[q[n]]])],
                          "a": float(ga[n]), "b": float(gb[n]), "difference": float(d[n])})
    return {
        "files": [a.file, b.file],
        "identical_content": a.root[fmt.ATTR_DIGEST] == b.root[fmt.ATTR_DIGEST],
        "content_digest": [a.root[fmt.ATTR_DIGEST], b.root[fmt.ATTR_DIGEST]],
        "config": config,
        "summary": changed,
        "grid": {"common": int(ia.size), "only_a": int(oa.shape[0] - ia.size),
                 "only_b": int(ob.shape[0] - np.unique(ib).size)},
        "representatives": {"kept": len(ra & rb),
                            "removed_deg": [list(x) for x in sorted(ra - rb)],
                            "added_deg": [list(x) for x in sorted(rb - ra)]},
        "assignment": {"changed": int(moved.size), "points": [
            {"operating_point_deg": _deg(oa[ia[n]]), "representative_a_deg": _deg(oa[rep_a[n]]),
             "representative_b_deg": _deg(ob[rep_b[n]])} for n in moved[:top]]},
        "gap": {"max_abs_difference": max_diff, "largest": pairs},
    }


# ------------------------------------------------------------------------------------------
# figures
# ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Figures:
    """What :func:`plot_bank` wrote.

    Attributes
    ----------
    files : dict
        Figure name -> PNG path: ``gap_matrix``, ``cluster_map``, ``gap_histogram``,
        ``coverage_radius``.
    order : ndarray of int, shape (M,)
        Grid indices in the row/column order of the gap-matrix heatmap.
    """

    files: dict
    order: np.ndarray


def heatmap_order(assignment: np.ndarray, representatives: np.ndarray) -> np.ndarray:
    """Grid indices grouped by controller: controller 0's points first, each group
    starting with its representative, then in grid order.

    Parameters
    ----------
    assignment : ndarray of int, shape (M,)
    representatives : ndarray of int, shape (Mr,)

    Returns
    -------
    ndarray of int, shape (M,)
    """
    assignment = np.asarray(assignment)
    M = assignment.size
    is_rep = np.zeros(M, dtype=bool)
    is_rep[np.asarray(representatives)] = True
    return np.lexsort((np.arange(M), ~is_rep, assignment))


def _figure():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(FIGURE_PIXELS[0] / _DPI, FIGURE_PIXELS[1] / _DPI), dpi=_DPI)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=_DPI, format="png")
    return path


def _controller_colors(n: int):
    from matplotlib import colormaps

    if n <= 20:
        base = colormaps["tab20"].colors
        # pairs of tab20 are light/dark of one hue: take the dark ones first
        pick = list(base[0::2]) + list(base[1::2])
        return [pick[k] for k in range(n)]
    return [colormaps["hsv"](k / n) for k in range(n)]


def _metric_label(view: BankView) -> str:
    return "nu-gap" if view.metric == "nugap" else "gap"


def _plot_gap_matrix(view: BankView, path: Path) -> np.ndarray:
    order = heatmap_order(view.assignment, view.representatives)
    G = np.where(view.computed, view.gap_matrix, np.nan)[np.ix_(order, order)]  # bounds: blank
    a = view.assignment[order]
    fig = _figure()
    ax = fig.add_axes((0.1, 0.1, 0.72, 0.8))
    im = ax.imshow(G, cmap="viridis", vmin=0.0, vmax=max(float(np.nanmax(G)), view.threshold),
                   interpolation="nearest", origin="upper")
    borders = np.flatnonzero(np.diff(a)) + 0.5
    for x in borders:
        ax.axhline(x, color="white", lw=0.8)
        ax.axvline(x, color="white", lw=0.8)
    starts = np.concatenate(([0], np.flatnonzero(np.diff(a)) + 1))
    ends = np.concatenate((starts[1:], [a.size]))
    centers = (starts + ends - 1) / 2.0
    step = max(1, int(math.ceil(len(starts) / 25)))
    ax.set_xticks(centers[::step], [str(int(a[s])) for s in starts[::step]], fontsize=7)
    ax.set_yticks(centers[::step], [str(int(a[s])) for s in starts[::step]], fontsize=7)
    ax.set_xlabel("grid points grouped by controller (controller index)")
    ax.set_ylabel("grid points grouped by controller (controller index)")
    extra = []
    if view.n_scenarios > 1:
        si, sm = view.scenarios[view.nominal_scenario]
        extra.append(f"scenario inertia x{si:g}, mass x{sm:g}")
    if not view.computed.all():
        extra.append("white: pruned, gap >= threshold")
    ax.set_title(f"{_metric_label(view)} matrix, ordered by cluster "
                 f"(M = {view.n_points}, M' = {view.n_controllers}, threshold {view.threshold:g})"
                 + ("\n" + "; ".join(extra) if extra else ""))
    cax = fig.add_axes((0.85, 0.1, 0.03, 0.8))
    cb = fig.colorbar(im, cax=cax)
    cb.set_label(f"{_metric_label(view)} between grid models")
    cb.ax.axhline(view.threshold, color="red", lw=2)
    _save(fig, path)
    return order


def _cell_edges(values: np.ndarray) -> np.ndarray:
    v = np.sort(values)
    if v.size == 1:
        return np.array([v[0] - 5.0, v[0] + 5.0])
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate(([v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]))


def _plot_cluster_map(view: BankView, path: Path) -> None:
    from matplotlib.colors import ListedColormap

    b = view.bank
    ops = view.operating_points_deg
    Mr = view.n_controllers
    colors = _controller_colors(Mr)
    fig = _figure()
    ax = fig.add_axes((0.1, 0.1, 0.85, 0.8))
    roll_v, pitch_v = np.rad2deg(b.roll_values), np.rad2deg(b.pitch_values)
    on_grid = b.envelope_kind == "grid" and roll_v.size * pitch_v.size == view.n_points
    if on_grid:
        rs, ps = np.sort(roll_v), np.sort(pitch_v)
        ri = np.abs(ops[:, 0:1] - rs[None, :]).argmin(axis=1)
        pj = np.abs(ops[:, 1:2] - ps[None, :]).argmin(axis=1)
        grid = np.full((ps.size, rs.size), -1)
        grid[pj, ri] = view.assignment
        ax.pcolormesh(_cell_edges(rs), _cell_edges(ps), np.ma.masked_less(grid, 0),
                      cmap=ListedColormap(colors), vmin=-0.5, vmax=Mr - 0.5, edgecolors="none")
        er, ep = _cell_edges(rs), _cell_edges(ps)
        for y in range(ps.size):  # borders between cells of different controllers
            for x in range(rs.size):
                if x + 1 < rs.size and grid[y, x] != grid[y, x + 1]:
                    ax.plot([er[x + 1]] * 2, [ep[y], ep[y + 1]], color="black", lw=1.5)
                if y + 1 < ps.size and grid[y, x] != grid[y + 1, x]:
                    ax.plot([er[x], er[x + 1]], [ep[y + 1]] * 2, color="black", lw=1.5)
        if view.n_points <= 400:
            for j in range(view.n_points):
                ax.text(ops[j, 0], ops[j, 1], str(int(view.assignment[j])), ha="center", va="center",
                        fontsize=7, color="black")
        ax.set_xlim(er[0], er[-1])
        ax.set_ylim(ep[0], ep[-1])
    else:
        ax.scatter(ops[:, 0], ops[:, 1], c=[colors[c] for c in view.assignment], s=500,
                   edgecolors="black", linewidths=0.5)
        for j in range(view.n_points):
            ax.text(ops[j, 0], ops[j, 1], str(int(view.assignment[j])), ha="center", va="center",
                    fontsize=7, color="black")
        span = np.ptp(ops, axis=0).max() if view.n_points > 1 else 10.0
        ax.margins(0.08 if span > 0 else 0.5)
    reps = ops[view.representatives]
    ax.scatter(reps[:, 0], reps[:, 1], marker="o", s=260 if on_grid else 900, facecolors="none",
               edgecolors="black", linewidths=2.0)
    ax.set_xlabel("roll operating point (deg)")
    ax.set_ylabel("pitch operating point (deg)")
    ax.set_title(f"controller serving each operating point: M = {view.n_points} -> M' = {Mr} "
                 f"at {_metric_label(view)} threshold {view.threshold:g}\n"
                 "(number: controller index; circled: its representative model)", fontsize=10)
    _save(fig, path)


def _plot_histogram(view: BankView, path: Path) -> None:
    G, a = view.gap_matrix, view.assignment
    i, j = np.triu_indices(view.n_points, 1)
    keep = view.computed[i, j]  # pruning bounds are not gaps
    i, j = i[keep], j[keep]
    same = a[i] == a[j]
    fig = _figure()
    ax = fig.add_axes((0.1, 0.1, 0.85, 0.8))
    bins = np.linspace(0.0, max(1.0, float(G.max())), 51)
    ax.hist([G[i, j][same], G[i, j][~same]], bins=bins, stacked=True,
            color=["tab:blue", "tab:orange"],
            label=[f"same controller ({same.sum()} pairs)", f"different controllers ({(~same).sum()} pairs)"])
    ax.axvline(view.threshold, color="red", ls="--", lw=2, label=f"threshold {view.threshold:g}")
    ax.set_xlabel(f"{_metric_label(view)} between two grid models (dimensionless)")
    ax.set_ylabel("number of pairs")
    ax.set_title(f"pairwise {_metric_label(view)} of the {view.n_points} grid models "
                 f"({i.size} pairs)")
    ax.legend()
    _save(fig, path)


def _plot_coverage(view: BankView, path: Path) -> None:
    radius = view.values["/reduction/coverage_radius"]
    ops = view.operating_points_deg
    Mr = view.n_controllers
    colors = _controller_colors(Mr)
    fig = _figure()
    ax = fig.add_axes((0.3, 0.1, 0.65, 0.8))
    y = np.arange(Mr)
    ax.barh(y, radius, color=colors, edgecolor="black", linewidth=0.5)
    ax.scatter(radius, y, c=colors, s=60, edgecolors="black", linewidths=0.5, zorder=3,
               clip_on=False)  # visible at radius 0 too
    ax.axvline(view.threshold, color="red", ls="--", lw=2, label=f"threshold {view.threshold:g}")
    sizes = np.bincount(view.assignment, minlength=Mr)
    xmax = max(view.threshold, float(radius.max())) * 1.15
    if Mr <= 40:
        for c in range(Mr):
            ax.text(0.02 * xmax, c, f"{sizes[c]} point{'s' if sizes[c] != 1 else ''}", ha="left", va="center", fontsize=7,
                    bbox={"facecolor": "white", "alpha": 0.7, "edgecolor": "none", "pad": 1})
    labels = [f"{c}: roll {ops[r, 0]:.0f}, pitch {ops[r, 1]:.0f}" for c, r in enumerate(view.representatives)]
    step = max(1, int(math.ceil(Mr / 40)))
    ax.set_yticks(y[::step], labels[::step], fontsize=7 if Mr <= 25 else 5)
    ax.invert_yaxis()
    ax.set_ylabel("controller: representative operating point (deg)")
    ax.set_xlabel(f"coverage radius: largest {_metric_label(view)} from the representative to a served point")
    ax.set_xlim(0.0, xmax)
    ax.set_title(f"coverage radius of each of the {Mr} controllers")
    ax.legend(loc="lower right")
    _save(fig, path)


def _plot_worst_case(view: BankView, path: Path) -> None:
    """Worst-case gap over the uncertainty scenarios of each grid point (grid banks)."""
    b = view.bank
    wc = np.asarray(view.values["/reduction/worst_case_gap"], dtype=float)
    fig = _figure()
    ax = fig.add_axes((0.1, 0.1, 0.72, 0.8))
    if b.envelope_kind == "grid":
        r, p = np.rad2deg(b.roll_values), np.rad2deg(b.pitch_values)
        im = ax.pcolormesh(_cell_edges(r), _cell_edges(p), wc.reshape(r.size, p.size).T, cmap="magma",
                           vmin=0.0, vmax=view.threshold)
        ax.set_xlabel("roll (deg)")
        ax.set_ylabel("pitch (deg)")
    else:
        ops = view.operating_points_deg
        im = ax.scatter(ops[:, 0], ops[:, 1], c=wc, cmap="magma", vmin=0.0, vmax=view.threshold, s=80)
        ax.set_xlabel("roll (deg)")
        ax.set_ylabel("pitch (deg)")
    ax.set_title(f"worst-case {_metric_label(view)} from each point's controller model to its "
                 f"{view.n_scenarios} scenarios (max {wc.max():.4f}, threshold {view.threshold:g})")
    cax = fig.add_axes((0.85, 0.1, 0.03, 0.8))
    fig.colorbar(im, cax=cax).set_label(f"worst-case {_metric_label(view)}")
    _save(fig, path)


def plot_bank(view: BankView, folder) -> Figures:
    """Write the review figures of a bank as PNG (matplotlib, Agg canvas).

    Figures, each :data:`FIGURE_PIXELS` pixels:

    * ``gap_matrix.png``: the gap matrix as a heatmap, rows and columns ordered by
      cluster (:func:`heatmap_order`) with white cluster borders, threshold marked on
      the colour bar;
    * ``cluster_map.png``: the roll/pitch grid in degrees, one colour per controller,
      each cell labelled with its controller, borders between clusters, representatives
      circled, threshold in the title;
    * ``gap_histogram.png``: pairwise gaps, same-controller and cross-controller pairs
      stacked, with the threshold line;
    * ``coverage_radius.png``: each controller's coverage radius with the threshold and
      the number of points it serves;
    * ``worst_case_gap.png`` (banks with uncertainty scenarios only): the worst-case gap
      over the scenarios of each grid point, on the roll/pitch grid.

    Parameters
    ----------
    view : BankView
    folder : str or os.PathLike
        Created if missing.

    Returns
    -------
    Figures
    """
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    files = {name: out / f"{name}.png" for name in
             ("gap_matrix", "cluster_map", "gap_histogram", "coverage_radius")}
    order = _plot_gap_matrix(view, files["gap_matrix"])
    _plot_cluster_map(view, files["cluster_map"])
    _plot_histogram(view, files["gap_histogram"])
    _plot_coverage(view, files["coverage_radius"])
    if view.n_scenarios > 1:
        files["worst_case_gap"] = out / "worst_case_gap.png"
        _plot_worst_case(view, files["worst_case_gap"])
    return Figures(files, order)
