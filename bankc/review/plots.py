"""The review figures (``bankc inspect --plot``): PNG files drawn with matplotlib's Agg canvas.

matplotlib is imported only inside the functions, which draw on ``Figure`` objects
(no pyplot, no global backend switch).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bankc.review.view import BankView

__all__ = ["Figures", "FIGURE_PIXELS", "heatmap_order", "plot_bank", "draw_figures", "draw_margins", "plot_margins"]

#: Width and height in pixels of every figure written by :func:`plot_bank`.
FIGURE_PIXELS = (1200, 900)
_DPI = 150
_TITLE_POINTS = 10  # three title lines fit above the axes (0.1 of the height)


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


def _scenario_label(view: BankView) -> list:
    """The scenario a point-level figure shows, as a title line (none without scenarios)."""
    if view.n_scenarios == 1:
        return []
    si, sm = view.scenarios[view.nominal_scenario]
    return [f"scenario inertia x{si:g}, mass x{sm:g}"]


def _title(ax, view: BankView, *lines: str) -> None:
    """The bank's file name, then the lines saying what the figure shows."""
    ax.set_title("\n".join([Path(view.file).name, *lines]), fontsize=_TITLE_POINTS)


def _plot_gap_matrix(view: BankView):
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
    extra = _scenario_label(view) + ([] if view.computed.all() else ["white: pruned, gap >= threshold"])
    _title(ax, view, f"{_metric_label(view)} matrix, ordered by cluster (M = {view.n_points}, "
           f"M' = {view.n_controllers}, threshold {view.threshold:g})", *(["; ".join(extra)] if extra else []))
    cax = fig.add_axes((0.85, 0.1, 0.03, 0.8))
    cb = fig.colorbar(im, cax=cax)
    cb.set_label(f"{_metric_label(view)} between grid models")
    cb.ax.axhline(view.threshold, color="red", lw=2)
    return fig


def _cell_edges(values: np.ndarray) -> np.ndarray:
    v = np.sort(values)
    if v.size == 1:
        return np.array([v[0] - 5.0, v[0] + 5.0])
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate(([v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]))


def _plot_cluster_map(view: BankView):
    b = view.bank
    ops = view.operating_points_deg
    Mr = view.n_controllers
    colors = _controller_colors(Mr)
    fig = _figure()
    ax = fig.add_axes((0.1, 0.1, 0.85, 0.8))
    on_grid = b.envelope_kind == "grid" and b.roll_values.size * b.pitch_values.size == view.n_points
    if on_grid:
        _draw_cells(ax, view, colors)
    else:
        _draw_points(ax, view, colors)
    reps = ops[view.representatives]
    ax.scatter(reps[:, 0], reps[:, 1], marker="o", s=260 if on_grid else 900, facecolors="none",
               edgecolors="black", linewidths=2.0)
    ax.set_xlabel("roll operating point (deg)")
    ax.set_ylabel("pitch operating point (deg)")
    _title(ax, view, f"controller serving each operating point: M = {view.n_points} -> M' = {Mr} "
           f"at {_metric_label(view)} threshold {view.threshold:g}",
           "(number: controller index; circled: its representative model)")
    return fig


def _draw_cells(ax, view: BankView, colors: list) -> None:
    """A grid envelope: one coloured cell per point, black borders between clusters."""
    from matplotlib.colors import ListedColormap

    b, ops = view.bank, view.operating_points_deg
    rs, ps = np.sort(np.rad2deg(b.roll_values)), np.sort(np.rad2deg(b.pitch_values))
    ri = np.abs(ops[:, 0:1] - rs[None, :]).argmin(axis=1)
    pj = np.abs(ops[:, 1:2] - ps[None, :]).argmin(axis=1)
    grid = np.full((ps.size, rs.size), -1)
    grid[pj, ri] = view.assignment
    ax.pcolormesh(_cell_edges(rs), _cell_edges(ps), np.ma.masked_less(grid, 0),
                  cmap=ListedColormap(colors), vmin=-0.5, vmax=len(colors) - 0.5, edgecolors="none")
    er, ep = _cell_edges(rs), _cell_edges(ps)
    for y in range(ps.size):  # borders between cells of different controllers
        for x in range(rs.size):
            if x + 1 < rs.size and grid[y, x] != grid[y, x + 1]:
                ax.plot([er[x + 1]] * 2, [ep[y], ep[y + 1]], color="black", lw=1.5)
            if y + 1 < ps.size and grid[y, x] != grid[y + 1, x]:
                ax.plot([er[x], er[x + 1]], [ep[y + 1]] * 2, color="black", lw=1.5)
    if view.n_points <= 400:
        _label_points(ax, view)
    ax.set_xlim(er[0], er[-1])
    ax.set_ylim(ep[0], ep[-1])


def _draw_points(ax, view: BankView, colors: list) -> None:
    """A list envelope: one coloured disc per point."""
    ops = view.operating_points_deg
    ax.scatter(ops[:, 0], ops[:, 1], c=[colors[c] for c in view.assignment], s=500,
               edgecolors="black", linewidths=0.5)
    _label_points(ax, view)
    span = np.ptp(ops, axis=0).max() if view.n_points > 1 else 10.0
    ax.margins(0.08 if span > 0 else 0.5)


def _label_points(ax, view: BankView) -> None:
    """The index of its controller written on each operating point."""
    ops = view.operating_points_deg
    for j in range(view.n_points):
        ax.text(ops[j, 0], ops[j, 1], str(int(view.assignment[j])), ha="center", va="center",
                fontsize=7, color="black")


def _plot_histogram(view: BankView):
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
    _title(ax, view, f"pairwise {_metric_label(view)} of the {view.n_points} grid models ({i.size} pairs)",
           *_scenario_label(view))
    ax.legend()
    return fig


def _plot_coverage(view: BankView):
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
    _title(ax, view, f"coverage radius of each of the {Mr} controllers")
    ax.legend(loc="lower right")
    return fig


def _plot_worst_case(view: BankView):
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
    _title(ax, view, f"worst-case {_metric_label(view)} from each point's controller model to its "
           f"{view.n_scenarios} scenarios", f"(max {wc.max():.4f}, threshold {view.threshold:g})")
    cax = fig.add_axes((0.85, 0.1, 0.03, 0.8))
    fig.colorbar(im, cax=cax).set_label(f"worst-case {_metric_label(view)}")
    return fig


def plot_bank(view: BankView, folder) -> Figures:
    """Write the review figures of a bank as PNG (matplotlib, Agg canvas).

    Figures, each :data:`FIGURE_PIXELS` pixels, each title opening with the bank's file name:

    * ``gap_matrix.png``: the gap matrix as a heatmap, rows and columns ordered by
      cluster (:func:`heatmap_order`) with white cluster borders, threshold marked on
      the colour bar;
    * ``cluster_map.png``: the roll/pitch grid in degrees, one colour per controller,
      each cell labelled with its controller, borders between clusters, representatives
      circled, threshold in the title;
    * ``gap_histogram.png``: pairwise gaps, same-controller and cross-controller pairs
      stacked, with the threshold line (the nominal scenario's models, named in the
      title, when the bank has scenarios);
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
    files = {}
    for name, fig in draw_figures(view).items():
        files[name] = out / f"{name}.png"
        fig.savefig(files[name], dpi=_DPI, format="png")
    return Figures(files, heatmap_order(view.assignment, view.representatives))


def draw_figures(view: BankView) -> dict:
    """The figures :func:`plot_bank` writes, drawn but not saved.

    Parameters
    ----------
    view : BankView

    Returns
    -------
    dict
        Figure name -> ``matplotlib.figure.Figure`` (Agg canvas), in the order of
        :func:`plot_bank`; ``worst_case_gap`` only for banks with uncertainty scenarios.
    """
    figs = {"gap_matrix": _plot_gap_matrix(view), "cluster_map": _plot_cluster_map(view),
            "gap_histogram": _plot_histogram(view), "coverage_radius": _plot_coverage(view)}
    if view.n_scenarios > 1:
        figs["worst_case_gap"] = _plot_worst_case(view)
    return figs


def draw_margins(view: BankView, margins):
    """The margins over roll/pitch (``bankc inspect --margins --plot``), drawn but not saved.

    Four panels over the fine grid of ``margins``: the MIMO disk-based gain (dB) and phase
    (deg) margins, the worst loop-at-a-time disk gain margin (dB) and the worst
    loop-at-a-time delay margin (samples of Ts), each the worst over the controllers the
    runtime may fly at the point; the floor drawn as a white contour, the build's operating
    points as dots.

    Parameters
    ----------
    view : BankView
    margins : bankc.compile.margins.BankMargins

    Returns
    -------
    matplotlib.figure.Figure
    """
    from bankc.compile.margins import disk_to_gain_phase

    f = margins.floors
    lat_gain = disk_to_gain_phase(margins._per_point(margins.loops.channel_disk.min(axis=1)))[0]
    panels = [("MIMO disk gain margin (dB)", margins.point_gain_db, f.gain_db),
              ("MIMO disk phase margin (deg)", margins.point_phase_deg, f.phase_deg),
              ("loop-at-a-time disk gain margin, worst channel (dB)", lat_gain, f.gain_db),
              ("loop-at-a-time delay margin, worst channel (samples)", margins.point_delay_samples, f.delay_samples)]
    r, p = (np.rad2deg(a) for a in margins.axes)
    on_grid = r.size * p.size == margins.points.shape[0]
    ops = view.operating_points_deg
    fig = _figure()
    for k, (label, values, floor) in enumerate(panels):
        ax = fig.add_axes((0.07 + 0.5 * (k % 2), 0.07 + 0.42 * (1 - k // 2), 0.33, 0.3))
        v = np.where(np.isfinite(values), values, np.nan)
        if on_grid:
            grid = v.reshape(r.size, p.size).T
            im = ax.pcolormesh(_cell_edges(r), _cell_edges(p), grid, cmap="viridis", shading="flat")
            if r.size > 1 and p.size > 1 and np.nanmin(grid) < floor < np.nanmax(grid):
                ax.contour(r, p, grid, levels=[floor], colors="white", linewidths=1.5)
        else:
            pts = np.rad2deg(margins.points)
            im = ax.scatter(pts[:, 0], pts[:, 1], c=v, cmap="viridis", s=30)
        ax.scatter(ops[:, 0], ops[:, 1], s=4, color="black")
        ax.set_title(f"{label}\nworst {np.nanmin(v):.3g}, floor {floor:g}", fontsize=8)
        ax.set_xlabel("roll (deg)", fontsize=8)
        ax.set_ylabel("pitch (deg)", fontsize=8)
        ax.tick_params(labelsize=7)
        cb = fig.colorbar(im, ax=ax, fraction=0.08, pad=0.02)
        cb.ax.tick_params(labelsize=7)
    fig.suptitle(f"{Path(view.file).name}\nmargins of the served unconstrained loop, broken at the torque "
                 f"command\n({margins.refine}x the build grid, {margins.points.shape[0]} points; dots: the "
                 f"build's operating points)", fontsize=_TITLE_POINTS - 1)
    return fig


def plot_margins(view: BankView, margins, folder) -> Path:
    """Write :func:`draw_margins` as ``margins.png`` into ``folder`` (created if missing); its path."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "margins.png"
    draw_margins(view, margins).savefig(path, dpi=_DPI, format="png")
    return path
