"""``bankc diff``: what changed from one bank to another (:func:`diff`), and whether two banks
are the same bank within the round-off of a rebuild (:func:`equal_within`, ``--check``)."""

from __future__ import annotations

import numpy as np

from bankc import format as fmt
from bankc.review.summary import summary
from bankc.review.view import BankView, _deg

__all__ = ["diff", "equal_within", "SAME_POINT_RAD"]

#: Two operating points closer than this on both axes (rad) are the same point.
SAME_POINT_RAD = 1e-9
#: The summary figures compared (keys of :func:`bankc.review.summary`).
_SUMMARY_KEYS = ("format_version", "M", "M_reduced", "metric", "solver", "threshold", "method",
                 "coverage_radius", "sample_time_s", "horizon", "max_spectral_radius",
                 "slowest_time_constant_s")
#: Summary figures that restate a config key (the stored config has every default filled in):
#: a change of the key is reported once, under ``config``.
_FROM_CONFIG = {"metric": "gap.metric", "solver": "gap.solver", "threshold": "gap.threshold",
                "method": "reduction.method", "sample_time_s": "model.sample_time",
                "horizon": "mpc.horizon"}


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
        ``summary`` (key -> [a, b] for the summary figures that differ, except a figure
        that restates a config key whose change ``config`` already reports with the same
        values, such as ``threshold`` and ``gap.threshold``),
        ``grid`` (``common``, ``only_a``, ``only_b`` point counts),
        ``representatives`` (``kept``, ``removed_deg``, ``added_deg``),
        ``assignment`` (``changed``: count of common points served by a different
        representative; ``points``: up to ``top`` of them, each ``operating_point_deg``,
        ``representative_a_deg``, ``representative_b_deg``),
        ``gap`` (``max_abs_difference`` and ``largest``: up to ``top`` pairs, each
        ``operating_points_deg``, ``a``, ``b``, ``difference`` = b - a).
    """
    oa, ob = a.bank.operating_points, b.bank.operating_points
    ia, ib = _common_points(oa, ob)
    config = _config_changes(a, b)
    return {
        "files": [a.file, b.file],
        "identical_content": a.root[fmt.ATTR_DIGEST] == b.root[fmt.ATTR_DIGEST],
        "content_digest": [a.root[fmt.ATTR_DIGEST], b.root[fmt.ATTR_DIGEST]],
        "config": config,
        "summary": _summary_changes(a, b, config["changed"]),
        "grid": {"common": int(ia.size), "only_a": int(oa.shape[0] - ia.size),
                 "only_b": int(ob.shape[0] - np.unique(ib).size)},
        "representatives": _representative_changes(a, b),
        "assignment": _assignment_changes(a, b, ia, ib, top),
        "gap": _gap_changes(a, b, ia, ib, top),
    }


def _config_changes(a: BankView, b: BankView) -> dict:
    """Config keys (dotted) changed, only in a, only in b."""
    ca, cb = _config(a), _config(b)
    return {
        "changed": {k: [ca[k], cb[k]] for k in sorted(ca.keys() & cb.keys()) if ca[k] != cb[k]},
        "only_a": {k: ca[k] for k in sorted(ca.keys() - cb.keys())},
        "only_b": {k: cb[k] for k in sorted(cb.keys() - ca.keys())},
    }


def _summary_changes(a: BankView, b: BankView, config_changed: dict) -> dict:
    """Summary figures that differ, key -> [a, b], less those ``config_changed`` already reports."""
    sa, sb = summary(a), summary(b)
    changed = {k: [sa[k], sb[k]] for k in _SUMMARY_KEYS if sa[k] != sb[k]
               and config_changed.get(_FROM_CONFIG.get(k)) != [sa[k], sb[k]]}
    if sa["provenance"]["bankc_version"] != sb["provenance"]["bankc_version"]:
        changed["bankc_version"] = [sa["provenance"]["bankc_version"], sb["provenance"]["bankc_version"]]
    return changed


def _common_points(oa: np.ndarray, ob: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices (ia, ib) of the operating points a and b share, each point of a once.

    Parameters
    ----------
    oa, ob : ndarray, shape (Ma, 2) and (Mb, 2)
        Operating points, rad.
    """
    dist = np.abs(oa[:, None, :] - ob[None, :, :]).max(axis=2)  # (Ma, Mb)
    ia, ib = np.nonzero(dist <= SAME_POINT_RAD)
    _, first = np.unique(ia, return_index=True)
    return ia[first], ib[first]


def _representative_changes(a: BankView, b: BankView) -> dict:
    """Representatives compared by operating point (deg, to 9 decimals)."""
    oa, ob = a.bank.operating_points, b.bank.operating_points
    ra = {tuple(np.round(np.rad2deg(oa[r]), 9)) for r in a.representatives}
    rb = {tuple(np.round(np.rad2deg(ob[r]), 9)) for r in b.representatives}
    return {"kept": len(ra & rb),
            "removed_deg": [list(x) for x in sorted(ra - rb)],
            "added_deg": [list(x) for x in sorted(rb - ra)]}


def _assignment_changes(a: BankView, b: BankView, ia, ib, top: int) -> dict:
    """Common points whose serving representative sits at another operating point."""
    oa, ob = a.bank.operating_points, b.bank.operating_points
    rep_a = a.representatives[a.assignment[ia]]  # grid index (in a) of the serving representative
    rep_b = b.representatives[b.assignment[ib]]
    moved = np.flatnonzero(np.abs(oa[rep_a] - ob[rep_b]).max(axis=1) > SAME_POINT_RAD)
    return {"changed": int(moved.size), "points": [
        {"operating_point_deg": _deg(oa[ia[n]]), "representative_a_deg": _deg(oa[rep_a[n]]),
         "representative_b_deg": _deg(ob[rep_b[n]])} for n in moved[:top]]}


def _gap_changes(a: BankView, b: BankView, ia, ib, top: int) -> dict:
    """The largest gap differences b - a between pairs of common points."""
    oa = a.bank.operating_points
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
    return {"max_abs_difference": max_diff, "largest": pairs}


def equal_within(a: BankView, b: BankView, gap_tol: float = fmt.REBUILD_GAP_TOL,
                 rtol: float = fmt.REBUILD_RTOL, top: int = 10) -> dict:
    """Whether banks ``a`` and ``b`` are the same bank but for round-off (``bankc diff --check``).

    Every element of the content digest (the layout's elements but the build date and library
    versions) is compared, except ``bankc.format.REBUILD_NOT_COMPARED`` (why: there). Strings
    (the whole config among them), integers and booleans (representatives, assignment, which
    gaps were solved) must be equal; a float element must have the same shape and the same
    non-finite entries, and differ by at most ``gap_tol`` for the gap values
    (``REBUILD_GAP_VALUES``), ``rtol * max(1, max |a|, max |b|)`` elsewhere. An element that
    only one bank holds differs; so does an element this bankc does not define (a newer minor
    format version), which it cannot compare.

    Parameters
    ----------
    a, b : BankView
    gap_tol : float
        Absolute, on the gap values (default ``bankc.format.REBUILD_GAP_TOL``).
    rtol : float
        Relative, on every other float element (default ``bankc.format.REBUILD_RTOL``).
    top : int
        How many differences to list.

    Returns
    -------
    dict
        ``equal`` (bool), ``tolerances`` (``gap``, ``relative``), ``compared`` (the number of
        elements compared), ``not_compared`` (paths), ``n_differences``, and ``differences``:
        up to ``top`` elements beyond tolerance (those that differ in kind, shape or an exact
        value first, in layout order, then the furthest past tolerance), each ``path``, ``what``
        (a phrase), ``difference`` (largest absolute difference of a float element, else
        None) and ``tolerance`` (that element's, else None).
    """
    paths = [it.path for it in fmt.LAYOUT  # layout order: the config first
             if it.digest and it.path not in fmt.REBUILD_NOT_COMPARED
             and (it.path in a.values or it.path in b.values)]
    found = [d for p in paths if (d := _element_difference(p, a.values, b.values, gap_tol, rtol))]
    found += [{"path": p, "what": "an element this bankc does not define: not compared",
               "difference": None, "tolerance": None}
              for p in sorted(set(a.unknown) | set(b.unknown))]
    found.sort(key=_excess, reverse=True)  # stable: differences of kind, shape or value first
    return {"equal": not found, "tolerances": {"gap": gap_tol, "relative": rtol},
            "compared": len(paths), "not_compared": list(fmt.REBUILD_NOT_COMPARED),
            "n_differences": len(found), "differences": found[:top]}


def _element_difference(path: str, va: dict, vb: dict, gap_tol: float, rtol: float) -> dict | None:
    """How element ``path`` differs beyond tolerance between two banks' values, or None."""
    def differs(what, difference=None, tolerance=None):
        return {"path": path, "what": what, "difference": difference, "tolerance": tolerance}

    if path not in va or path not in vb:
        return differs("only in A" if path in va else "only in B")
    x, y = va[path], vb[path]
    if fmt.BY_PATH[path].kind != "f8":
        same = np.array_equal(x, y) if isinstance(x, np.ndarray) or isinstance(y, np.ndarray) else x == y
        return None if same else differs(_changed(x, y))
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.shape != y.shape:
        return differs(f"shape {x.shape} -> {y.shape}")
    fa, fb = np.isfinite(x), np.isfinite(y)
    if not (np.array_equal(fa, fb) and np.array_equal(x[~fa], y[~fb], equal_nan=True)):
        return differs("non-finite entries differ")
    if not fa.any():
        return None
    d = float(np.abs(x[fa] - y[fa]).max())
    scale = max(1.0, float(np.abs(x[fa]).max()), float(np.abs(y[fa]).max()))
    tol = gap_tol if path in fmt.REBUILD_GAP_VALUES else rtol * scale
    if d <= tol:
        return None
    if x.ndim == 0:
        return differs(f"{x.item()!r} -> {y.item()!r} (tolerance {tol:.3g})", d, tol)
    return differs(f"max |B - A| {d:.3g} > {tol:.3g}", d, tol)


def _excess(difference: dict) -> float:
    """How far beyond its tolerance a difference lies (inf: not a matter of tolerance)."""
    d, tol = difference["difference"], difference["tolerance"]
    return np.inf if d is None else (np.inf if tol == 0 else d / tol)


def _changed(x, y) -> str:
    """``x -> y`` for short values, else the sizes or the number of entries that differ."""
    if isinstance(x, str) and isinstance(y, str):
        return f"{x!r} -> {y!r}" if max(len(x), len(y)) <= 40 else "differs"
    if np.ndim(x) == 0 and np.ndim(y) == 0:
        return f"{np.asarray(x).item()!r} -> {np.asarray(y).item()!r}"
    if np.shape(x) != np.shape(y):
        return f"shape {np.shape(x)} -> {np.shape(y)}"
    return f"{int(np.sum(np.asarray(x) != np.asarray(y)))} of {np.size(x)} entries differ"
