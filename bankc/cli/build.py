"""``bankc build``: compile a config into a bank file."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Optional

import typer

from bankc.cli._app import app, progress_enabled
from bankc.compile.reduce import METHODS


def _table(summary: dict) -> str:
    s = summary
    lines = [
        "",
        "bank summary",
        "------------",
        f"  output            {s['path']}",
        f"  models M -> M'    {s['M']} -> {s['M_reduced']}   ({s['method']}; "
        + ", ".join(f"{k} {v}" for k, v in s["reduction_alternatives"].items()) + ")",
    ]
    if s["method"] == "exact" and not s["proven_minimal"]:
        lines.append(f"  exact reduction   stopped at reduction.time_limit_s: M' = {s['M_reduced']} is the best "
                     f"cover found, {s['lower_bound']} the proven lower bound")
    if s["scenarios"] > 1:
        lines.append(f"  scenarios         {s['scenarios']} per grid point ({s['models']} models); "
                     f"worst-case gap {s['worst_case_gap']:.4f}")
    lines += [
        f"  metric / solver   {s['metric']} / {s['solver']}  ({s['executor']} executor)",
        f"  pairs solved      {s['pairs_computed']} of {s['pairs_total']}"
        + (f"  (pruned by the triangle inequality through {s['pivots']} pivots)" if s["pivots"] else ""),
        f"  threshold         {s['threshold']:g}",
        f"  coverage radius   {s['coverage_radius']:.4f}",
        f"  torque bounds     +-[{', '.join(f'{x:.4g}' for x in s['torque_bounds_Nm'])}] N*m"
        + (f"  (extent of the rotor polytope, {s['rotor_rows_per_input']} rows per input)"
           if s["rotor_rows_per_input"] else ""),
        f"  slowest loop      {s['slowest_time_constant_s']:.4g} s  (max spectral radius "
        f"{s['max_spectral_radius']:.6f})",
        (f"  step time         median {s['step_median_s'] * 1e6:.0f} us, p99 {s['step_p99_s'] * 1e6:.0f} us "
         f"on this machine, stress test: every step a new state and reference across the envelope "
         f"(Ts = {s['sample_time_s'] * 1e6:.0f} us)" if s["step_median_s"] is not None
         else "  step time         not measured"),
        f"  margins           {s['margins']['line']}",
        "  time per stage    " + ", ".join(f"{k} {v:.2f} s" for k, v in s["seconds"].items()),
        f"  content digest    {s['content_digest']}",
    ]
    for w in s["warnings"]:
        lines.append(f"  WARNING           {w}")
    return "\n".join(lines)


def _check_options(jobs, executor: str, scheduler) -> int:
    """The job count (all cores when None), after the options that cannot be checked by
    typer alone; a bad one exits 2 naming it."""
    if jobs is None:
        import os

        jobs = os.cpu_count() or 1
    problem = None
    if jobs < 1:
        problem = f"--jobs: must be >= 1, got {jobs}"
    elif executor not in ("local", "dask"):
        problem = f"--executor: must be local or dask, got {executor!r}"
    elif executor == "dask" and scheduler is None:
        problem = ("--scheduler: --executor dask needs the address of a running Dask scheduler, "
                   "e.g. --scheduler tcp://host:8786")
    elif executor != "dask" and scheduler is not None:
        problem = (f"--scheduler: {scheduler!r} is a Dask scheduler address, used only with "
                   "--executor dask (the default executor is local processes)")
    if problem:
        typer.echo(f"error: {problem}", err=True)
        raise typer.Exit(2)
    return jobs


@app.command("build")
def build_command(
    config: Optional[Path] = typer.Argument(None, help="TOML build config (default: the embedded paper config)."),
    output: str = typer.Option("bank.h5", "-o", "--output", help="Bank file to write."),
    jobs: Optional[int] = typer.Option(None, "--jobs", "-j",
                                       help="Processes for the gap matrix (>= 1; default: all cores)."),
    solver: Optional[str] = typer.Option(None, help="Override gap.solver: sdp | hamiltonian."),
    threshold: Optional[float] = typer.Option(None, help="Override gap.threshold, in (0, 1)."),
    metric: Optional[str] = typer.Option(None, help="Override gap.metric: nugap | gap."),
    method: Optional[str] = typer.Option(None, help=f"Override reduction.method: {' | '.join(METHODS)}."),
    prune: Optional[bool] = typer.Option(None, "--prune/--no-prune",
                                         help="Override gap.prune: skip pairs the triangle inequality rules out."),
    executor: str = typer.Option("local", help="Where the gap pairs are solved: local | dask."),
    scheduler: Optional[str] = typer.Option(None, help="Dask scheduler address, e.g. tcp://host:8786 "
                                            "(with --executor dask)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress and no table."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON object on stdout."),
    force: bool = typer.Option(False, "--force", help="Build past the work caps, and replace an output "
                               "that is not a bank or is a symbolic link (the link, not its file)."),
):
    """Compile a build config into a versioned, checksummed HDF5 bank.

    The output path and the work the config asks for are checked before anything is
    computed. Exit codes: 0 built; 1 a numerical step failed, or the bank could not be
    written (disk full, file-size limit: the previous bank is kept); 2 bad config, option,
    output path, or work beyond the caps (without --force).
    """
    from bankc.compile.pipeline import build_bank
    from bankc.errors import BankWriteError, ConfigError, NumericalError

    jobs = _check_options(jobs, executor, scheduler)
    chatty = not quiet and not as_json
    log = logging.getLogger(__name__).info if chatty else (lambda msg: None)  # stderr, unless `bankc -q`
    try:
        res = build_bank(config, output, jobs=jobs, solver=solver, threshold=threshold, metric=metric,
                         method=method, prune=prune, executor=executor, scheduler=scheduler,
                         progress=not quiet and progress_enabled(), log=log, force=force)
    except ConfigError as exc:
        if exc.path in ("executor", "scheduler", "output"):  # an option, not the config
            typer.echo(f"error: --{exc.path}: {exc.message}", err=True)
        else:
            typer.echo(f"error: bad config: {exc}", err=True)
        raise typer.Exit(2) from None
    except NumericalError as exc:
        typer.echo(f"error: numerical failure: {exc}", err=True)
        raise typer.Exit(1) from None
    except BankWriteError as exc:  # disk full, file-size limit, I/O error
        typer.echo(f"error: cannot write the bank to {exc.filename!r}: {exc.strerror}; "
                   "the previous file there, if any, is unchanged", err=True)
        raise typer.Exit(1) from None
    summary = res.summary()
    if as_json:
        typer.echo(json.dumps(summary))
    elif not quiet:
        typer.echo(_table(summary))
