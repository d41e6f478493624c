"""The margins of a bank's served loops (``bankc inspect --margins``), and their floor warnings.

The numbers come from :mod:`bankc.compile.margins` (python-control / slycot are offline
tools); this module applies them to a :class:`~bankc.review.view.BankView`.
"""

from __future__ import annotations

from bankc.review.view import BankView

__all__ = ["margins", "margin_warnings"]


def margins(view: BankView, refine: int | None = None):
    """Disk, gain, phase and delay margins over a grid ``refine`` times finer than the build's.

    Parameters
    ----------
    view : BankView
    refine : int, optional
        Fine-grid factor, >= 1 (default :data:`bankc.compile.margins.REFINE`).

    Returns
    -------
    bankc.compile.margins.BankMargins
    """
    from bankc.compile.margins import REFINE, bank_margins

    return bank_margins(view.bank, REFINE if refine is None else refine)


def margin_warnings(view: BankView) -> list[str]:
    """The floor warnings of :func:`margins` on the grid ``bankc build`` uses
    (:func:`bankc.compile.margins.default_refine`), for ``--validate``."""
    from bankc.compile.margins import MAX_POINTS, bank_margins, default_refine

    refine = default_refine(view.bank)
    if refine is None:
        return [f"margins not checked: more than {MAX_POINTS} operating points (bankc inspect --margins "
                "--refine 1 computes them)"]
    return bank_margins(view.bank, refine).warnings()
