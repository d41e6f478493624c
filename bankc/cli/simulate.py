"""``bankc simulate``: a bank in closed loop against the paper's baselines (section IV).

This module parses the options and prints; what it runs and scores is
:func:`bankc.sim.evaluate.evaluate_bank` (the bank, its stored vehicle, MMPC, LMPC on a
one-point hover bank, NMPC / INDI / SMC, Table I, settling, overshoot, residual,
controller changes and chattering, prediction errors), shared with
``benchmarks/bench_closed_loop.py`` and ``examples/results.py``.

Exit codes: 0 ok; 1 a numerical failure (building the hover bank); 2 bad input: a bad
option, a missing, corrupt or foreign bank, a bank without its build config, or a
missing optional dependency (CasADi for ``nmpc``, matplotlib for ``--plot``).
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import List, Optional

import numpy as np
import typer

from bankc.cli._app import app, progress_enabled

__all__ = [
    "DEFAULT_BANK",
    "DEFAULT_CONTROLLERS",
    "SCENARIOS",
    "report_table",
    "simulate_bank",
]

#: ``--scenario`` -> name in :data:`bankc.sim.SCENARIOS`.
SCENARIOS = {"attitude": "attitude", "attitude-wide": "attitude-wide", "helix": "position",
             "helix-mirrored": "position-mirrored", "attitude-independent": "attitude-independent",
             "helix-independent": "position-independent"}
#: The paper's comparisons: all five on scenario 1, MMPC vs LMPC on the helix (scenario 2).
DEFAULT_CONTROLLERS = {"attitude": "mmpc,lmpc,nmpc,indi,smc",
                       "attitude-wide": "mmpc,lmpc,nmpc,indi,smc", "helix": "mmpc,lmpc",
                       "helix-mirrored": "mmpc,lmpc", "attitude-independent": "mmpc,lmpc,nmpc,indi,smc",
                       "helix-independent": "mmpc,lmpc"}
DEFAULT_BANK = Path("banks/paper.h5")


class UsageProblem(Exception):
    """A bad option or input; the CLI prints it as one line and exits 2."""


# ---- text output ----------------------------------------------------------------------

def report_table(report: dict) -> str:
    """The text the command prints: Table I with compute times and prediction errors,
    then per set point the settling time, overshoot and residual error."""
    from bankc.sim import format_table
    from bankc.sim.metrics import format_cell as _fmt

    metrics, pred = report["metrics"], report["prediction"]
    names = list(metrics)
    w = max(10, *(len(n) for n in names)) + 2
    head = (f"scenario {report['scenario']!r} ({report['duration_s']:g} s), bank {report['bank']}"
            f" ({report['n_controllers']} controllers, N = {report['horizon']}, "
            f"Ts = {1e3 * report['sample_time_s']:g} ms, MMPC mode {report['mode']}, "
            f"lambda {report['lam']:g})")
    lines = [head, "", "Table I: RMS errors [deg] and torques [N m]; compute time per step [us]",
             format_table(metrics)]
    rows = [("pred err N [deg]", "angle_rms_deg"), ("pred max N [deg]", "angle_max_deg"),
            ("pred err N [deg/s]", "rate_rms_deg_s")]
    for label, key in rows:
        lines.append("".join([f"{label:<18}"] + [f"{_fmt((pred[n] or {}).get(key)):>{w}}" for n in names]))
    lines.append("".join([f"{'pred model':<18}"] + [f"{(pred[n] or {}).get('model', '-')[:w - 2]:>{w}}"
                                                    for n in names]))
    first = metrics[names[0]]
    if "segments" in first:
        tables = (("settling time to the 2 deg band [s] ('-': not settled)",
                   lambda s: s["settling_time"], ".3f"),
                  ("largest overshoot over the stepped axes [deg] ('-': no axis stepped)",
                   _largest_overshoot, ".2f"),
                  ("residual error at the end of the set point, largest axis [deg]",
                   lambda s: float(np.max(np.abs(s["residual_deg"]))), ".3f"))
        for title, get, spec in tables:
            lines += ["", title,
                      "".join([f"{'set point [deg]':<22}"] + [f"{n:>{w}}" for n in names])]
            for i, seg in enumerate(first["segments"]):
                sp = "(" + ", ".join(f"{a:g}" for a in np.round(seg["setpoint_deg"], 1)) + ")"
                lines.append("".join([f"{sp:<22}"] + [f"{_fmt(float(get(metrics[n]['segments'][i])) + 0.0, spec):>{w}}"
                                                      for n in names]))
    return "\n".join(lines)


def _largest_overshoot(seg) -> float:
    over = np.asarray(seg["overshoot_deg"], dtype=float)
    return float(np.nanmax(over)) if np.any(np.isfinite(over)) else float("nan")


# ---- progress -------------------------------------------------------------------------

class _Progress:
    """Harness-facing proxy printing ``[k/n] NAME t = ... s`` while a controller runs.

    ``step`` is the wrapped controller's own bound method, so the harness times the
    controller alone; the progress line is written from ``observe``, which the harness
    calls outside the timed region.
    """

    def __init__(self, inner, index: int, total: int, duration: float, tty: bool):
        self.inner = inner
        self.name, self.sample_time = inner.name, inner.sample_time
        self.step = inner.step
        self._observe = getattr(inner, "observe", None)
        self._tag = f"[{index}/{total}] {inner.name}"
        self._duration, self._tty = duration, tty
        self._every = max(1, round(0.5 / self.sample_time))
        self._k, self._t0 = 0, 0.0

    @property
    def last_info(self):
        return getattr(self.inner, "last_info", {})

    def reset(self) -> None:
        self.inner.reset()
        self._k, self._t0 = 0, time.perf_counter()
        self._line(0.0, end="" if self._tty else "\n")

    def observe(self, tau) -> None:
        self._k += 1
        if self._tty and self._k % self._every == 0:
            self._line(self._k * self.sample_time, end="")
        if self._observe is not None:
            self._observe(tau)

    def done(self) -> None:
        wall = time.perf_counter() - self._t0
        self._line(self._duration, end=f"   done in {wall:.1f} s wall\n")

    def _line(self, t, end):
        lead = "\r" if self._tty else ""
        sys.stderr.write(f"{lead}{self._tag:<14} t = {t:6.2f} / {self._duration:g} s{end}")
        sys.stderr.flush()


# ---- the whole evaluation -------------------------------------------------------------

def parse_controllers(text: str) -> list:
    from bankc.sim.evaluate import CONTROLLERS

    keys = [k.strip().lower() for k in text.split(",") if k.strip()]
    if not keys:
        raise UsageProblem("--controllers: give at least one of " + ",".join(CONTROLLERS))
    bad = [k for k in keys if k not in CONTROLLERS]
    if bad:
        raise UsageProblem(f"--controllers: unknown {', '.join(bad)}; choose from {','.join(CONTROLLERS)}")
    if len(set(keys)) != len(keys):
        raise UsageProblem(f"--controllers: each controller once, got {text}")
    return keys


def simulate_bank(bank_path, scenario_key: str, keys, *, mode=None, lam=None, duration=None,
                  progress: bool = False, workdir=None, trust=None):
    """:func:`bankc.sim.evaluate.evaluate_bank` for a ``--scenario`` key, with the progress
    line on stderr; returns (report, Results, controllers), ``report["scenario"]`` the key.

    Raises
    ------
    bankc.errors.BankError, bankc.errors.NumericalError
    """
    from bankc.sim.evaluate import evaluate_bank

    tty = sys.stderr.isatty()
    wrap = (lambda c, i, n, duration: _Progress(c, i, n, duration, tty)) if progress else None
    report, results, controllers = evaluate_bank(bank_path, SCENARIOS[scenario_key], keys, mode=mode,
                                                 lam=lam, duration=duration, wrap=wrap, workdir=workdir,
                                                 trust=trust)
    report["scenario"] = scenario_key
    return report, results, controllers


def _fail(message: str, code: int = 2):
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def _check_options(scenario, controllers, bank, mode, lam, duration, plot) -> tuple[list, Path]:
    """The controller keys and the bank path, after every option and the extras they need
    are checked (a bad one exits 2 naming it)."""
    if scenario not in SCENARIOS:
        _fail(f"--scenario: unknown {scenario!r}; choose from {', '.join(SCENARIOS)}")
    try:
        keys = parse_controllers(controllers or DEFAULT_CONTROLLERS[scenario])
    except UsageProblem as exc:
        _fail(str(exc))
    from bankc.format import LAM_RANGE, SWITCHING_MODES

    if mode is not None and mode not in SWITCHING_MODES:
        _fail(f"--mode: unknown {mode!r}; choose {' or '.join(SWITCHING_MODES)}")
    if lam is not None and not (LAM_RANGE[0] <= lam <= LAM_RANGE[1]):
        _fail(f"--lam: must lie in [0, 1], got {lam:g}")
    if duration is not None and not (duration > 0 and math.isfinite(duration)):
        _fail(f"--duration: must be > 0 s, got {duration:g}")
    if bank is None:
        if not DEFAULT_BANK.is_file():
            _fail(f"no --bank given and {DEFAULT_BANK} not found; build the paper's bank with "
                  f"`bankc build -o paper.h5` and pass --bank paper.h5")
        bank = DEFAULT_BANK
    if "nmpc" in keys:
        try:
            import casadi  # noqa: F401
        except ImportError:
            _fail('nmpc needs CasADi, which is not installed: pip install ".[eval]"')
    if plot is not None:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            _fail("--plot needs matplotlib, which is not installed: pip install matplotlib")
    return keys, bank


@app.command("simulate")
def simulate_command(
    scenario: str = typer.Option("attitude", help="attitude | attitude-wide | helix (scenario 2) | helix-mirrored "
                                                   "(yaw steps mirrored) | attitude-independent | "
                                                   "helix-independent (the independent set points, seeded)."),
    controllers: Optional[str] = typer.Option(
        None, help="Comma-separated subset of mmpc,lmpc,nmpc,indi,smc (default: all five; "
                   "mmpc,lmpc on helix)."),
    bank: Optional[Path] = typer.Option(None, help=f"Bank file (default {DEFAULT_BANK} if present)."),
    mode: Optional[str] = typer.Option(None, help="MMPC soft-switching mode: weights | models "
                                                  "(default: the bank's)."),
    lam: Optional[float] = typer.Option(None, help="MMPC soft-switching lambda in [0, 1] "
                                                   "(default: the bank's)."),
    duration: Optional[float] = typer.Option(None, help="Run only the first DURATION s of the "
                                                        "scenario (quick looks, tests)."),
    plot: Optional[Path] = typer.Option(None, help="Write the figures (PNG) into this folder."),
    as_json: bool = typer.Option(False, "--json", help="Print the report as one JSON object."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress and no table."),
    trust: Optional[List[Path]] = typer.Option(None, "--trust", "-t", help="Trusted ed25519 public key "
                                               "(OpenSSH or PEM); repeat for several: the bank must be "
                                               "signed by one of them."),
):
    """Closed-loop evaluation: Table I of the paper and more, for a bank and the baselines.

    The plant and the baselines use the vehicle of the bank's stored build config; NMPC
    gets the bank's horizon, sample time, weights (its hover controller's), torque bounds
    and rotor-limit rows; LMPC is the flight runtime on a one-point bank built from the same config at
    exact hover. Exit codes: 0 ok; 1 numerical failure; 2 bad option or bank, missing extra.
    """
    from bankc.errors import BankcValueError, BankError, NumericalError

    keys, bank = _check_options(scenario, controllers, bank, mode, lam, duration, plot)
    trusted = list(trust) if trust else None
    try:
        report, results, _ = simulate_bank(bank, scenario, keys, mode=mode, lam=lam, duration=duration,
                                           progress=not quiet and not as_json and progress_enabled(),
                                           trust=trusted)
    except (BankError, BankcValueError, ImportError) as exc:  # ImportError: --trust without cryptography
        _fail(f"cannot use the bank: {exc}")
    except NumericalError as exc:
        _fail(f"numerical failure: {exc}", 1)
    if plot is not None:
        from bankc.sim.evaluate import load_evaluation_bank, write_figures

        paths = write_figures(results, plot, f"sim-{Path(bank).stem}-{scenario}", title=Path(bank).name,
                              rotors=load_evaluation_bank(bank, trusted).vehicle.rotors)
        report["figures"] = [str(p) for p in paths]
    if as_json:
        from bankc.sim.evaluate import to_jsonable

        typer.echo(json.dumps(to_jsonable(report)))
    elif not quiet:
        typer.echo(report_table(report))
        for p in report.get("figures", []):
            typer.echo(f"wrote {p}")
