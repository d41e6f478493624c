"""bankc.export: a bank as a self-contained C99 library (``bankc export``), and the flight
runtime on that C core (:class:`bankc.export.cbackend.CMMPC`).

The chain, one module per stage::

    Bank -> constants.py   the numbers the C step reads: the bank's arrays and what the
                           runtime derives from them (each controller's gain K, R^-1 and row
                           scales, selector constants), taken from bankc.runtime's own objects
         -> render.py      C text: the templates c/bkc.h, c/bkc.c with the bank's sizes and
                           the prefix, the const arrays and their CRC-32
         -> library.py     the output folder: sources, example, README and Makefile (readme.py)
         -> build.py       a C compiler on it: programs, measured footprint
         -> cbackend.py    CMMPC: MMPC's API and StepResult on the compiled step (cffi)

Only the standard library, numpy and bankc.runtime are imported; cffi only by cbackend.
The flight runtime does not import this package.
"""

from bankc.export.library import ExportResult, export_bank

__all__ = ["ExportResult", "export_bank"]
