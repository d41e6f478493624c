"""Export stage 3: the output folder of ``bankc export``.

::

    DIR/
      PREFIX.h          the API: sizes, settings / result / workspace structs, functions
      PREFIX.c          the step (the template c/bkc.c)
      PREFIX_data.h/.c  the bank's constants (const arrays) and content digest
      PREFIX_daqp.h     DAQP's API, every external function renamed PREFIX_<name>
      PREFIX_daqp.c     DAQP's C files as one translation unit
      daqp/             DAQP's headers, sources and LICENSE, as in its sdist (flattened)
      Makefile          libPREFIX.a
      README.md         what is here, how to build and call it, footprint, DAQP's origin

Nothing else is needed: ``cc -std=c99 -O2 -c DIR/*.c`` builds it (no include paths).
"""

from __future__ import annotations

import math
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import bankc
from bankc import format as fmt
from bankc.errors import BankcValueError
from bankc.export import render
from bankc.export.constants import Constants, bank_constants, real_literal
from bankc.export.daqp_source import DaqpSource, daqp_source, external_symbols
from bankc.runtime.read import Bank, load_bank

__all__ = ["ExportResult", "export_bank", "write_daqp", "default_prefix", "PRECISIONS", "SINGLE_TOLERANCES"]

#: precision name -> (C type, size in bytes)
PRECISIONS = {"double": ("double", 8), "single": ("float", 4)}

#: DAQP settings of a single-precision export. With DAQP's defaults float32 solves cycle
#: (EXIT_CYCLE: 27 on tuned.h5, 10 on tuned-odd.h5 in 20,000 sweep steps); pivot_tol 1e-5
#: removes the cycling. primal_tol, measured with ``python -m tests.stress.export_equality
#: --precision single --steps 20000`` (80,000 steps, the four committed banks, against the
#: double-precision Python runtime): 3e-5: 66 solves end inexact (exit 4, 65 on the N = 20
#: flight.h5), whose fallback plans put torques up to 2.69 N m off, 23 steps beyond
#: 5e-4 N m; 1e-4: 10 inexact ends, 12 steps beyond 5e-4, at most 0.0158 N m; 3e-4: 3 and
#: 28, 0.0157; 1e-3: 1 and 68, 0.0157. 1e-4 has the fewest torques beyond 5e-4 N m, and
#: its worst case is as small as the others'. dual/zero/progress tolerances at float's resolution (DAQP's
#: defaults, 1e-12..1e-14, lie below it).
SINGLE_TOLERANCES = {"primal_tol": 1e-4, "dual_tol": 1e-6, "zero_tol": 1e-7, "pivot_tol": 1e-5,
                     "progress_tol": 1e-7}


@dataclass
class ExportResult:
    """What :func:`export_bank` wrote.

    Attributes
    ----------
    directory : Path
    prefix : str
    precision : str
    files : list of Path
        Every file written, DAQP's included.
    data_bytes : int
        Flash of the bank's constant arrays.
    data_breakdown : dict
        Array name -> bytes.
    daqp : DaqpSource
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
    daqp: DaqpSource | None = None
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


def _header_values(bank: Bank, precision: str, digest: tuple, src: DaqpSource, k: Constants,
                   prefix: str) -> dict:
    """The ``@NAME@`` values of the templates (filled after the prefix is applied)."""
    single = precision == "single"
    note = (f" with the single-precision tolerances of {prefix}_data.h" if single else "")
    vals = dict(BANKC_VERSION=bankc.__version__, BANK_FILE=bank.file, DIGEST=digest[0],
                DIGEST_ALGO=digest[1], PRECISION=f"{precision} ({PRECISIONS[precision][0]})",
                DAQP_VERSION=src.version, SINGLE="1" if single else "0",
                REAL=PRECISIONS[precision][0], LAM=real_literal(bank.lam), MODE_NAME=bank.mode,
                HYSTERESIS=real_literal(bank.hysteresis), SINGLE_NOTE=note)
    vals.update({key: str(v) for key, v in k.sizes.items()})
    vals.update(k.header)
    return vals


def _write(path: Path, text: str, files: list) -> None:
    path.write_text(text, encoding="utf-8")
    files.append(path)


def _copy_daqp(src: DaqpSource, folder: Path, files: list) -> list[str]:
    folder.mkdir(parents=True, exist_ok=True)
    names = []
    for p in src.headers + src.sources:
        if (folder / p.name).exists() and p.name in names:
            raise BankcValueError(f"DAQP file {p.name} appears twice in {src.root}")
        shutil.copyfile(p, folder / p.name)
        files.append(folder / p.name)
        names.append(p.name)
    shutil.copyfile(src.root / "LICENSE", folder / "LICENSE")
    files.append(folder / "LICENSE")
    return [p.name for p in src.sources]


def write_daqp(directory, prefix: str, precision: str, src: DaqpSource) -> list:
    """DAQP's part of an export (``daqp/``, ``PREFIX_daqp.h``, ``PREFIX_daqp.c``): the same for
    every bank of one prefix and precision. Returns the files written."""
    out = Path(directory)
    files: list = []
    sources = _copy_daqp(src, out / render.DAQP_FOLDER, files)
    for name, text in (("bkc_daqp.h", render.daqp_header(external_symbols(src), precision == "single",
                                                         src.version)),
                       ("bkc_daqp.c", render.daqp_unit(sources, src.version, src.origin))):
        _write(out / render.apply_prefix(name, prefix), render.apply_prefix(text, prefix), files)
    return files


def export_bank(bank, directory, *, precision: str = "double", prefix: str | None = None,
                daqp=None, measure: bool = False) -> ExportResult:
    """Write the C library of a bank.

    Parameters
    ----------
    bank : Bank or str or os.PathLike
    directory : str or os.PathLike
        Output folder (created; files of the same names are replaced).
    precision : {"double", "single"}
    prefix : str, optional
        Prefix of every external symbol and file name; default :func:`default_prefix`.
    daqp : str or os.PathLike or DaqpSource, optional
        DAQP's sources (see :func:`bankc.export.daqp_source.daqp_source`).
    measure : bool
        Compile the library once to measure code, workspace and heap (needs a C compiler;
        skipped without one); the README and :attr:`ExportResult.measured` then hold them.

    Returns
    -------
    ExportResult

    Raises
    ------
    BankcValueError
        A bad precision or prefix.
    DaqpSourceError
        DAQP's sources could not be had.
    """
    if not isinstance(bank, Bank):
        bank = load_bank(bank)
    if precision not in PRECISIONS:
        raise BankcValueError(f"precision must be one of {sorted(PRECISIONS)}, got {precision!r}")
    prefix = _checked_prefix(default_prefix(bank) if prefix is None else str(prefix))
    src = daqp if isinstance(daqp, DaqpSource) else daqp_source(daqp)
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    k = bank_constants(bank)
    digest = _digest(bank)
    files = _write_library(out, prefix, precision, bank, k, digest, src)
    breakdown = _data_bytes(k, PRECISIONS[precision][1])
    result = ExportResult(directory=out, prefix=prefix, precision=precision, files=files,
                          data_bytes=sum(breakdown.values()), data_breakdown=breakdown, daqp=src,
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


def _checked_prefix(prefix: str) -> str:
    if not render.PREFIX_PATTERN.fullmatch(prefix) or prefix.lower().startswith("daqp"):
        raise BankcValueError(f"prefix {prefix!r} must be a C identifier of letters, digits and single "
                              "underscores (at most 24 characters before the first one), not "
                              "starting with 'daqp'")
    return prefix


def _write_library(out: Path, prefix: str, precision: str, bank: Bank, k: Constants, digest: tuple,
                   src: DaqpSource) -> list:
    """The step, its header, the bank's constants and DAQP's part; returns the files written."""
    files: list = []
    values = _header_values(bank, precision, digest, src, k, prefix)

    def emit(name: str, text: str) -> None:
        _write(out / render.apply_prefix(name, prefix), render.fill(render.apply_prefix(text, prefix),
                                                                       values), files)

    emit("bkc.h", render.template("bkc.h"))
    emit("bkc.c", render.template("bkc.c"))
    emit("bkc_data.h", render.data_header(k, SINGLE_TOLERANCES if precision == "single" else None))
    emit("bkc_data.c", render.data_source(k, digest[0], src.version))
    return files + write_daqp(out, prefix, precision, src)


def kib(n: float) -> str:
    """Bytes as KiB with one decimal."""
    return f"{n / 1024.0:.1f} KiB" if math.isfinite(n) else "n/a"
