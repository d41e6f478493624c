"""Review a bank before it flies: summary, checks, validation, queries, diff, figures.

Off both chains: the package reads a bank through :func:`bankc.runtime.read.load_bank`
(which verifies format, version, structure, checksums and digest) and reports on it.
Every module starts from :mod:`~bankc.review.view`::

    view     open_bank(path) -> BankView       the verified bank + every layout value (plain h5py);
             to_json(result) -> str            strict JSON of any result below
      |
      +-- checks   review(view) -> (problems, warnings)
      |                                        CHECK_FAMILIES: the review data the runtime does
      |                                        not read (gap matrix, coverage, health recomputed)
      +-- summary  summary(view) -> dict       the ``bankc inspect`` table and ``--json``
      +-- schema   validate(path) -> Validation
      |                                        manifest vs schema file, load_bank, review (``--validate``)
      +-- queries  nearest_point(view, r, p) -> int, pair(view, a, b) -> dict (``--pair``),
      |            near_threshold(view, k) -> list  cross-cluster pairs nearest the threshold (``--near``)
      +-- diff     diff(a, b) -> dict          what changed between two banks (``bankc diff``);
      |            equal_within(a, b) -> dict  the same bank but for round-off? (``--check``)
      +-- plots    plot_bank(view, folder) -> Figures  PNG figures (``--plot``);
      |            draw_figures(view) -> dict  the same figures, not saved
      +-- margins  margins(view, refine) -> BankMargins  disk, gain, phase and delay margins of the
                   served loops over a finer grid (``--margins``; computed by
                   :mod:`bankc.compile.margins`); plot_margins(view, m, folder) its figure

``bankc/cli/inspect.py`` parses the options of ``bankc inspect`` and ``bankc diff``,
calls these and prints.

matplotlib is imported only by the plotting functions, which draw on ``Figure`` objects
with the Agg canvas (no pyplot, no global backend switch). scipy and cvxpy are imported
only by :func:`pair` (through :mod:`bankc.gap`).

Angles shown to people are in degrees; angles stored in a bank are in rad.
Non-finite floats (an infinite time constant, an undefined peak frequency) become
``None`` in the dictionaries, so they serialize as JSON ``null``.
"""

from bankc.review.checks import SLOW_TIME_CONSTANT, Problem, review
from bankc.review.diff import diff, equal_within
from bankc.review.margins import margin_warnings, margins
from bankc.review.plots import (
    FIGURE_PIXELS,
    Figures,
    draw_figures,
    draw_margins,
    heatmap_order,
    plot_bank,
    plot_margins,
)
from bankc.review.queries import near_threshold, nearest_point, pair
from bankc.review.schema import Validation, schema_path, validate
from bankc.review.summary import summary
from bankc.review.view import BankView, open_bank, to_json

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
    "equal_within",
    "heatmap_order",
    "plot_bank",
    "draw_figures",
    "margins",
    "margin_warnings",
    "draw_margins",
    "plot_margins",
]
