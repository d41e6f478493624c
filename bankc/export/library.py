"""Export stage 3: the output folder of ``bankc export``.

::

    DIR/
      PREFIX.h          the API: sizes, settings / result / workspace structs, functions
      PREFIX.c          the step and its QP solver (the template c/bkc.c)
      PREFIX_data.h/.c  the bank's constants (const arrays), their CRC-32, the content digest
      example.c         a program that flies the bank for a few steps
      Makefile          libPREFIX.a
      README.md         what is here, how to build and call it, footprint

Nothing else is needed: ``cc -std=c99 -O2 -c DIR/*.c`` builds it (no include paths).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import bankc
from bankc import format as fmt
from bankc.errors import BankcValueError
from bankc.export import render
from bankc.export.constants import Constants, bank_constants, exportable_modes, real_literal
from bankc.runtime.activeset import SINGLE_SETTINGS
from bankc.runtime.read import Bank, load_bank

__all__ = ["ExportResult", "export_bank", "export_mode", "default_prefix", "PRECISIONS",
           "SINGLE_TOLERANCES", "library_files"]

#: precision name -> (C type, size in bytes)
PRECISIONS = {"double": ("double", 8), "single": ("float", 4)}

#: Solver tolerances of a single-precision export (float's epsilon is 1.2e-7; the double
#: defaults, 1e-6 and 1e-11, lie at or below its resolution):
#: :data:`bankc.runtime.activeset.SINGLE_SETTINGS`.
SINGLE_TOLERANCES = {k: v for k, v in SINGLE_SETTINGS.items() if k != "iter_limit"}


@dataclass
class ExportResult:
    """What :func:`export_bank` wrote.

    Attributes
    ----------
    directory : Path
    prefix : str
    precision : str
    files : list of Path
        Every file written.
    data_bytes : int
        Flash of the bank's constant arrays.
    data_breakdown : dict
        Array name -> bytes.
    mode : str
        The switching mode the library's default settings run.
    digest : str
    measured : dict or None
        :func:`bankc.export.build.measure_footprint`, when asked for.
    """

    directory: Path
    prefix: str
    precision: str
    files: list = field(default_factory=list)
    data_bytes: int = 0
    data_breakdown: dict = field(default_factory=dict)
    mode: str = "moves"
    digest: str = ""
    measured: dict | None = None


def default_prefix(bank: Bank) -> str:
    """The bank file's stem as a C identifier (``tuned-odd.h5`` -> ``tuned_odd``), else ``mmpc``."""
    stem = Path(bank.file).stem if bank.file != "<memory>" else "mmpc"
    name = "".join(ch if ch.isalnum() else "_" for ch in stem).strip("_").lower()
    name = "_".join(p for p in name.split("_") if p)
    if not name or not name[0].isalpha():
        name = "mmpc_" + name if name else "mmpc"
    return name[:24]


def _digest(bank: Bank) -> tuple[str, str]:
    """(digest, algorithm): the file's content digest, or one of the Bank's arrays if in memory."""
    if bank.content_digest:
        return bank.content_digest, fmt.DIGEST_ALGO
    import dataclasses

    values = {f"/bank/{f.name}": getattr(bank, f.name) for f in dataclasses.fields(bank)
              if f.name not in ("file", "format_version", "content_digest")}
    return fmt.canonical_digest(values, sorted(values)), "sha256 of the in-memory Bank's fields"


def _data_bytes(k: Constants, real_size: int) -> dict:
    return {name: int(np.asarray(arr).size) * (4 if kind == "int" else real_size)
            for name, (kind, arr) in k.arrays.items()}


def export_mode(bank: Bank, mode: str | None = None) -> str:
    """The switching mode an export runs by default: ``mode``, else the bank's; refused when
    the C library does not run it (:func:`bankc.export.constants.exportable_modes`).

    Raises
    ------
    BankcValueError
        One line naming the mode, why, and what to choose instead.
    """
    chosen = bank.mode if mode is None else str(mode)
    allowed = exportable_modes(bank)
    if chosen not in allowed:
        why = ("re-condenses and refactorizes the QP at every switch step (14-20x a steady step)"
               if chosen in ("models", "weights") else "is not a switching mode")
        where = "the bank's switching mode" if mode is None else "mode"
        raise BankcValueError(f"{where} {chosen!r} {why}: the C library runs {' or '.join(map(repr, allowed))}; "
                              "export with --mode moves (blended first moves)")
    return chosen


def _header_values(bank: Bank, precision: str, digest: tuple, k: Constants, prefix: str, mode: str) -> dict:
    """The ``@NAME@`` values of the templates (filled after the prefix is applied)."""
    single = precision == "single"
    note = (f" (single precision: primal_tol {SINGLE_TOLERANCES['primal_tol']:g}, zero_tol "
            f"{SINGLE_TOLERANCES['zero_tol']:g})" if single else "")
    vals = dict(BANKC_VERSION=bankc.__version__, BANK_FILE=bank.file, DIGEST=digest[0],
                DIGEST_ALGO=digest[1], PRECISION=f"{precision} ({PRECISIONS[precision][0]})",
                SINGLE="1" if single else "0", REAL=PRECISIONS[precision][0], LAM=real_literal(bank.lam),
                MODE_NAME=mode, HYSTERESIS=real_literal(bank.hysteresis), SINGLE_NOTE=note,
                MODES_AVAILABLE=", ".join(exportable_modes(bank)))
    vals.update({key: str(v) for key, v in k.sizes.items()})
    vals.update(k.header)
    return vals


def _write(path: Path, text: str, files: list) -> None:
    path.write_text(text, encoding="utf-8")
    files.append(path)


def export_bank(bank, directory, *, precision: str = "double", prefix: str | None = None,
                mode: str | None = None, measure: bool = False) -> ExportResult:
    """Write the C library of a bank.

    Parameters
    ----------
    bank : Bank or str or os.PathLike
    directory : str or os.PathLike
        Output folder: created if missing (its parent must exist), or an existing folder that
        holds nothing but this prefix's library (:func:`library_files`), whose files are
        replaced; anything else is refused before a file is written.
    precision : {"double", "single"}
    prefix : str, optional
        Prefix of every external symbol and file name; default :func:`default_prefix`.
    mode : str, optional
        Switching mode of the library's default settings (:func:`export_mode`); default: the
        bank's.
    measure : bool
        Compile the library once to measure code and workspace (needs a C compiler; skipped
        without one); the README and :attr:`ExportResult.measured` then hold them.

    Returns
    -------
    ExportResult

    Raises
    ------
    BankcValueError
        A bad precision, prefix or mode; an output that is a file, a folder holding other
        files (another prefix's library), or a folder whose parent does not exist.
    """
    if not isinstance(bank, Bank):
        bank = load_bank(bank)
    if precision not in PRECISIONS:
        raise BankcValueError(f"precision must be one of {', '.join(sorted(PRECISIONS))}, got {precision!r}")
    prefix = _checked_prefix(default_prefix(bank) if prefix is None else str(prefix))
    mode = export_mode(bank, mode)
    out = _checked_directory(Path(directory), prefix)
    k = bank_constants(bank, settings=SINGLE_TOLERANCES if precision == "single" else None)
    k.scalars["BKC_BANK_MODE"] = f"BKC_MODE_{mode.upper()}"
    digest = _digest(bank)
    files = _write_library(out, prefix, precision, bank, k, digest, mode)
    breakdown = _data_bytes(k, PRECISIONS[precision][1])
    result = ExportResult(directory=out, prefix=prefix, precision=precision, files=files,
                          data_bytes=sum(breakdown.values()), data_breakdown=breakdown, mode=mode,
                          digest=digest[0])
    from bankc.export.readme import example, makefile, readme

    _write(out / "example.c", example(prefix), files)
    _write(out / "Makefile", makefile(prefix), files)
    if measure:
        from bankc.export.build import find_compiler, measure_footprint

        if find_compiler() is not None:
            result.measured = measure_footprint(out, prefix)
    _write(out / "README.md", readme(bank, result, k, result.measured), files)
    return result


def _checked_directory(out: Path, prefix: str) -> Path:
    """``out``, created if missing, when the export may write there (:func:`export_bank`)."""
    where = f"cannot export to {str(out)!r}"
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise BankcValueError(f"{where}: it exists and is not a folder (export writes a folder of C files)")
    if out.is_dir():
        foreign = sorted(set(p.name for p in out.iterdir()) - set(library_files(prefix)))
        if foreign:
            shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
            raise BankcValueError(f"{where}: the folder holds files an export of prefix {prefix!r} does not "
                                  f"write ({shown}); export into a new or empty folder, or one holding "
                                  f"only {prefix}'s library")
        return out
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise BankcValueError(f"{where}: the folder {str(parent)!r} does not exist")
    try:
        out.mkdir()
    except OSError as exc:
        raise BankcValueError(f"{where}: {exc.strerror or exc}") from None
    return out


def _checked_prefix(prefix: str) -> str:
    if not render.PREFIX_PATTERN.fullmatch(prefix):
        raise BankcValueError(f"prefix {prefix!r} must be a C identifier of letters, digits and single "
                              "underscores (at most 24 characters before the first one)")
    return prefix


def library_files(prefix: str) -> list[str]:
    """The names of the files an export of ``prefix`` writes."""
    return [f"{prefix}.h", f"{prefix}.c", f"{prefix}_data.h", f"{prefix}_data.c", "example.c",
            "Makefile", "README.md"]


def _write_library(out: Path, prefix: str, precision: str, bank: Bank, k: Constants, digest: tuple,
                   mode: str) -> list:
    """The step, its header and the bank's constants; returns the files written."""
    files: list = []
    values = _header_values(bank, precision, digest, k, prefix, mode)

    def emit(name: str, text: str) -> None:
        _write(out / render.apply_prefix(name, prefix), render.fill(render.apply_prefix(text, prefix),
                                                                       values), files)

    emit("bkc.h", render.template("bkc.h"))
    emit("bkc.c", render.template("bkc.c"))
    emit("bkc_data.h", render.data_header(k))
    emit("bkc_data.c", render.data_source(k, digest[0], precision == "single"))
    return files

