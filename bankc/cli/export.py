"""``bankc export``: a bank as a self-contained C99 library (see :mod:`bankc.export`).

Exit codes: 0 written; 2 bad input (an untrustworthy bank, a bad option, a switching mode the
C library does not run); 1 the footprint measurement's compile failed.
"""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from bankc.cli._app import app


@app.command("export")
def export_command(
    bank: Path = typer.Argument(..., help="Bank file (.h5)."),
    output: Path = typer.Option(..., "-o", "--output", help="Folder to write the C library into."),
    precision: str = typer.Option("double", help="Real type of the library: double | single."),
    prefix: Optional[str] = typer.Option(None, help="Prefix of every symbol and file "
                                         "(default: the bank file's name)."),
    mode: Optional[str] = typer.Option(None, help="Switching mode of the library's default settings: "
                                       "moves | weights (default: the bank's)."),
    measure: bool = typer.Option(True, "--measure/--no-measure",
                                 help="Compile once to measure code, RAM and heap (needs a C compiler)."),
    trust: Optional[List[Path]] = typer.Option(None, "--trust", "-t", help="Trusted ed25519 public key "
                                               "(OpenSSH or PEM); repeat for several: the bank must be "
                                               "signed by one of them."),
):
    """Write the C library of BANK: the step of bankc.runtime and its QP solver in C99, the bank
    as const data, nothing allocated, every symbol prefixed; prints the files and the RAM/flash
    footprint."""
    from bankc.errors import BankcValueError, BankError
    from bankc.export import export_bank
    from bankc.export.build import CompileError
    from bankc.export.readme import footprint_lines
    from bankc.runtime.read import load_bank

    try:
        loaded = load_bank(bank, trust=list(trust) if trust else None)  # --trust without cryptography: ImportError
        result = export_bank(loaded, output, precision=precision, prefix=prefix, mode=mode,
                             measure=measure)
    except (BankError, BankcValueError, ImportError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2)
    except CompileError as exc:
        typer.echo(f"error: measuring the footprint failed (--no-measure skips it): {exc}", err=True)
        raise typer.Exit(1)
    own = [f for f in result.files if f.parent == result.directory]
    typer.echo(f"wrote {result.directory}/ ({result.precision} precision, prefix {result.prefix}, "
               f"mode {result.mode}): " + ", ".join(f.name for f in own))
    typer.echo(f"content digest {result.digest}")
    for line in footprint_lines(result, result.measured):
        typer.echo(f"  {line}")
    typer.echo(f"build: cc -std=c99 -O2 -c {result.prefix}.c {result.prefix}_data.c "
               f"(see {result.directory / 'README.md'})")
    if result.precision == "single":
        typer.echo("note: single precision is not step-equal to the Python runtime (double): its torques "
                   "differ by float rounding; the documented tolerance is in the README's 'Flight code in C'. "
                   "Double precision matches it to 1e-9 N m.", err=True)
