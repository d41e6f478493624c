"""The compiler chain: config -> envelope -> linearize -> gap matrix -> reduce -> condense -> write."""

from __future__ import annotations

import datetime as _dt
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bankc.compile.condense import Controllers, condense, slowdown_mask
from bankc.compile.config import BuildConfig, load_config, parse_config
from bankc.compile.envelope import Envelope, make_envelope
from bankc.compile.gapmatrix import GapMatrix, compute_gap_matrix
from bankc.compile.linearize import LinearModels, linearize_scenarios
from bankc.compile.margins import MAX_POINTS, BankMargins, bank_margins, default_refine
from bankc.compile.reduce import METHODS, Reduction, reduce_bank
from bankc.compile.steptime import StepTime, time_steps
from bankc.compile.write import bank_values, write_bank
from bankc.errors import BankError, ConfigError
from bankc.quadrotor import attitude_distance

#: A solved gap closer than this to the threshold may compare differently with the other
#: solver (the SDP and Hamiltonian nu-gaps agree to ~4e-8 on the attitude models).
NEAR_THRESHOLD = 1e-6

__all__ = ["NEAR_THRESHOLD", "BuildResult", "build", "build_bank", "compile_bank", "provenance", "reduction_rules",
           "resolve_config"]


@dataclass
class BuildResult:
    """Everything a build produced.

    Attributes
    ----------
    path : Path or None
        The bank file (None if not written).
    config : BuildConfig
    envelope, models, gaps, reduction, controllers
        The value of each stage.
    seconds : dict
        Wall time of each stage in s.
    alternatives : dict
        M' given by every reduction method on the same gap matrix.
    content_digest : str
    step_time : StepTime or None
        ``MMPC.step`` timed on the compiled bank on this machine (:mod:`bankc.compile.steptime`).
    margins : BankMargins or None
        Disk, gain, phase and delay margins of the served loops over a finer grid
        (:mod:`bankc.compile.margins`).
    """

    path: Path | None
    config: BuildConfig
    envelope: Envelope
    models: LinearModels
    gaps: GapMatrix
    reduction: Reduction
    controllers: Controllers
    seconds: dict = field(default_factory=dict)
    alternatives: dict = field(default_factory=dict)
    content_digest: str = ""
    step_time: StepTime | None = None
    margins: BankMargins | None = None

    @property
    def warnings(self) -> list[str]:
        """Health warnings: each unstable closed loop, one line for slow (> 1 s) ones, a
        runtime step whose median time exceeds the sample time, and each margin floor
        (:data:`bankc.compile.margins.FLOORS`) the served loops fall below."""
        out = [] if self.margins is None else self.margins.warnings()
        st, Ts = self.step_time, self.config.sample_time
        if st is not None and st.median > Ts:
            out.append(f"one MMPC step takes {st.median * 1e6:.0f} us (median of {st.steps} on this "
                       f"machine; p99 {st.p99 * 1e6:.0f} us), more than the sample time Ts = "
                       f"{Ts * 1e6:.0f} us: the horizon N = {self.controllers.horizon} with "
                       f"{len(self.controllers)} controllers cannot run at 1/Ts here")
        c = self.controllers
        ops = np.rad2deg(self.envelope.operating_points)
        slow = []
        for k in range(len(c)):
            rho = np.nanmax(c.health_spectral_radius[k])
            tau = np.nanmax(c.health_time_constant[k])
            r, p = ops[self.reduction.representative_points[k]]
            if rho >= 1.0:
                out.append(f"controller {k} (roll {r:.0f}, pitch {p:.0f} deg): unstable closed loop "
                           f"on a model it serves (spectral radius {rho:.6f})")
            elif tau > 1.0:
                slow.append((tau, k))
        if slow:
            tau, k = max(slow)
            out.append(f"{len(slow)} of {len(c)} controllers have a closed-loop time constant above 1 s "
                       f"(slowest {tau:.4g} s, controller {k}): the weights make the loop sluggish (raise the "
                       f"angle weights of mpc.Q against mpc.R, as examples/flight.toml does, the bank to fly; "
                       f"docs/config.md#the-papers-weights-read-literally)")
        near = self.gaps_near_threshold
        if near:
            out.append(f"{near} model pairs have a gap within {NEAR_THRESHOLD:g} of the threshold "
                       f"{self.reduction.threshold:g}: the two nu-gap solvers (which agree to ~4e-8) "
                       "may then disagree on which representative may serve which point")
        return out

    @property
    def gaps_near_threshold(self) -> int:
        """Pairs whose solved gap lies within :data:`NEAR_THRESHOLD` of the threshold: the only
        place solver noise can change the bank (the reduction compares gaps with the threshold
        only, and breaks ties by attitude distance)."""
        G = self.gaps.matrix
        solved = np.ones(G.shape, bool) if self.gaps.computed is None else self.gaps.computed
        close = np.triu(solved & (np.abs(G - self.reduction.threshold) < NEAR_THRESHOLD), 1)
        return int(close.sum())

    def summary(self) -> dict:
        """Figures for the CLI table and ``--json``."""
        c = self.controllers
        g = self.gaps
        K = len(self.models)
        return {
            "path": str(self.path) if self.path else None,
            "M": len(self.envelope),
            "scenarios": int(self.models.n_scenarios),
            "models": K,
            "pairs_total": K * (K - 1) // 2,
            "pairs_computed": g.n_computed,
            "pivots": 0 if g.pivots is None else int(g.pivots.size),
            "executor": g.executor,
            "M_reduced": int(self.reduction.representatives.size),
            "metric": self.gaps.metric,
            "solver": self.gaps.solver,
            "threshold": self.reduction.threshold,
            "method": self.reduction.method,
            "tie_break": bool(self.reduction.tie_break),
            "proven_minimal": bool(self.reduction.proven_minimal),
            "lower_bound": int(self.reduction.lower_bound),
            "coverage_radius": float(self.reduction.coverage_radius.max()),
            "worst_case_gap": float(self.reduction.worst_case_gap.max()),
            "reduction_alternatives": self.alternatives,
            "torque_bounds_Nm": [float(x) for x in c.u_max],
            "torque_limits": self.config.vehicle.torque_limits_kind,
            "rotor_rows_per_input": int(c.input_rows.shape[0]),
            "slowest_time_constant_s": float(np.nanmax(c.health_time_constant)),
            "max_spectral_radius": float(np.nanmax(c.health_spectral_radius)),
            "step_median_s": None if self.step_time is None else self.step_time.median,
            "step_p99_s": None if self.step_time is None else self.step_time.p99,
            "margins": {"line": _margins_line(self.margins),
                        "worst": None if self.margins is None else self.margins.worst},
            "sample_time_s": self.config.sample_time,
            "seconds": {k: round(v, 4) for k, v in self.seconds.items()},
            "content_digest": self.content_digest,
            "warnings": self.warnings,
        }


def _margins_line(margins: BankMargins | None) -> str:
    if margins is None:
        return (f"not computed: the bank has more than {MAX_POINTS} operating points; "
                "bankc inspect --margins --refine 1 computes them")
    return margins.summary_line()


def provenance() -> dict:
    """Library versions and build time (not part of the content digest)."""
    import h5py

    from bankc._version import __version__

    return {
        "bankc_version": __version__,
        "numpy_version": np.__version__,
        "h5py_version": h5py.__version__,
        "hdf5_version": h5py.version.hdf5_version,
        "created_utc": _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
    }


def resolve_config(config) -> BuildConfig:
    """A BuildConfig from None (embedded paper config), a path, TOML text, a dict or a BuildConfig."""
    if config is None:
        return load_config(None)
    if isinstance(config, BuildConfig):
        return config
    if isinstance(config, dict):
        return parse_config(config, source="<dict>")
    if isinstance(config, Path) or (isinstance(config, str) and "\n" not in config and "=" not in config):
        return load_config(config)
    return parse_config(config, source="<string>")


def torque_limits(cfg: BuildConfig):
    """Torque box and rotor rows holding in every mass scenario (the tightest of each).

    Returns
    -------
    u_max : ndarray, shape (3,)
    rows : ndarray, shape (ni, 3)
    rows_min, rows_max : ndarray, shape (ni,)
    """
    vehicles = cfg.vehicle_scenarios()
    u_max = np.min([v.torque_limits() for v in vehicles], axis=0)
    polys = [v.torque_polytope() for v in vehicles]  # the rows G of eq. 3 do not depend on the mass
    rows = polys[0][0]
    lo = np.max([p[1] for p in polys], axis=0)
    hi = np.min([p[2] for p in polys], axis=0)
    return u_max, rows, lo, hi


def reduction_rules(cfg: BuildConfig, env: Envelope, models: LinearModels) -> dict:
    """The keyword arguments of :func:`bankc.compile.reduce.reduce_bank` that ``[reduction]``
    and the envelope give: scenarios, time limit, attitude distances (rad), pinned grid
    points, the distance cap (rad) and the slowdown mask."""
    r = cfg.reduction
    ops_deg = np.rad2deg(env.operating_points)
    pinned = [int(np.argmin(np.abs(ops_deg - np.array(p)).max(axis=1))) for p in r.pinned_deg]
    allowed = None
    if r.max_slowdown > 0:
        mpc = cfg.mpc
        allowed = slowdown_mask(models.A, models.B, models.n_scenarios, r.max_slowdown,
                                horizon=mpc.horizon, Q=mpc.Q_weighted, R=mpc.R, P=mpc.P_weighted,
                                sample_time=cfg.sample_time, move_blocks=mpc.move_blocks)
    return dict(n_scenarios=models.n_scenarios, points_deg=ops_deg, time_limit=r.time_limit_s,
                distance=attitude_distance(env.operating_points, env.operating_points, env.roll_periodic),
                pinned=pinned, max_distance=float(np.deg2rad(r.max_distance_deg)), allowed=allowed)


def _pivot_coords(models: LinearModels, cfg: BuildConfig) -> np.ndarray:
    """Model coordinates for the pivot choice: roll, pitch (rad) and log inertia scale."""
    S = models.n_scenarios
    if S == 1:
        return models.operating_points
    scales = np.log(cfg.uncertainty.scenarios()[:, 0])
    return np.column_stack([models.operating_points, np.tile(scales, len(models) // S)])


def _reduce(cfg: BuildConfig, env, models, gap_matrix):
    """The configured reduction, and M' of every method under the same rules."""
    rules = reduction_rules(cfg, env, models)
    red = reduce_bank(gap_matrix, cfg.gap.threshold, cfg.reduction.method, **rules)
    alternatives = {m: (red.representatives.size if m == red.method else
                        reduce_bank(gap_matrix, cfg.gap.threshold, m, **rules).representatives.size)
                    for m in METHODS}
    return red, alternatives


def _reduce_line(red, n_points: int, S: int) -> str:
    """The reduce stage's log line: the count, whether it is proven minimal, the tie-break."""
    tb = ""
    if red.method == "exact" and not red.proven_minimal:
        tb = (f", stopped at the time limit: {red.representatives.size} controllers, proven lower bound "
              f"{red.lower_bound}")
    elif red.method == "exact":
        tb = (", count proven minimal" + (", total attitude distance minimal among those" if red.tie_break else
              "; distance tie-break skipped (problem too large)"))
    return (f"reduce ({red.method}{tb}): {n_points} grid points -> {red.representatives.size} controllers"
            + (f" (worst-case gap over {S} scenarios <= {red.worst_case_gap.max():.4f})" if S > 1 else ""))


def _condense(cfg: BuildConfig, models, red, S: int):
    """Condensed QPs of the kept models (eq. 8-9) with the weights and the rotor rows of the config."""
    mpc = cfg.mpc
    u_max, rows, rows_min, rows_max = torque_limits(cfg)
    return condense(
        models.A, models.B, red.representatives, red.assignment,
        horizon=mpc.horizon, Q=mpc.Q_weighted, R=mpc.R, P=mpc.P_weighted,
        u_max=u_max, sample_time=cfg.sample_time, n_scenarios=S,
        roll_bounds=None if mpc.roll_bounds_deg is None else tuple(np.deg2rad(mpc.roll_bounds_deg)),
        pitch_bounds=None if mpc.pitch_bounds_deg is None else tuple(np.deg2rad(mpc.pitch_bounds_deg)),
        input_rows=rows, input_min=rows_min, input_max=rows_max, move_blocks=mpc.move_blocks,
    )


def compile_bank(cfg: BuildConfig, *, jobs: int = 1, progress: bool = False, log=None,
                 executor: str = "local", scheduler=None) -> BuildResult:
    """Run every stage but the write.

    Parameters
    ----------
    cfg : BuildConfig
    jobs : int
        Processes for the gap matrix (local executor); 1 (no worker processes) unless asked.
        ``bankc build`` defaults to all cores.
    progress : bool
        Progress line on stderr for the gap matrix; off unless asked (``bankc build`` turns
        it on).
    log : callable, optional
        Called with one line per finished stage.
    executor : {"local", "dask"}
    scheduler : str, dask Client or cluster, optional
        The Dask scheduler (executor "dask").
    """
    say = log or logging.getLogger(__name__).info  # silent unless the caller configures logging
    sec = {}

    t = time.perf_counter()
    env = make_envelope(cfg.envelope)
    sec["envelope"] = time.perf_counter() - t
    say(f"envelope: {len(env)} operating points ({env.kind})")

    t = time.perf_counter()
    vehicles = cfg.vehicle_scenarios()
    S = len(vehicles)
    models = linearize_scenarios(env.operating_points, np.array([v.inertia for v in vehicles]),
                                 cfg.sample_time)
    sec["linearize"] = time.perf_counter() - t
    say(f"linearize: {len(models)} models ({len(env)} points x {S} scenarios), Ts = {cfg.sample_time} s")

    g = cfg.gap
    gaps = compute_gap_matrix(models, metric=g.metric, solver=g.solver, jobs=jobs, progress=progress,
                              executor=executor, scheduler=scheduler, prune=g.prune,
                              threshold=g.threshold, pivots=g.pivots, coords=_pivot_coords(models, cfg))
    sec["gap_matrix"] = gaps.seconds
    K = len(models)
    pruned = f" ({gaps.n_computed} solved, the rest bounded by {gaps.pivots.size} pivots)" if g.prune else ""
    say(f"gap matrix: {K * (K - 1) // 2} pairs{pruned} in {gaps.seconds:.2f} s")

    t = time.perf_counter()
    red, alternatives = _reduce(cfg, env, models, gaps.matrix)
    sec["reduce"] = time.perf_counter() - t
    say(_reduce_line(red, len(env), S))

    t = time.perf_counter()
    ctrl = _condense(cfg, models, red, S)
    sec["condense"] = time.perf_counter() - t
    say(f"condense: {len(ctrl)} controllers, N = {cfg.mpc.horizon}, "
        f"{ctrl.input_rows.shape[0]} rotor-limit rows per input")

    t = time.perf_counter()
    values = bank_values(config=cfg, envelope=env, models=models, gaps=gaps, reduction=red, controllers=ctrl,
                         provenance=provenance())
    try:
        step = time_steps(values)
    except BankError as exc:  # the compiler never writes a bank the runtime would refuse
        raise ConfigError("", f"the compiled bank would not load in the flight runtime: "
                          f"[{exc.key}] {exc.message}") from None
    sec["step_timing"] = time.perf_counter() - t
    say(f"step timing: median {step.median * 1e6:.0f} us, p99 {step.p99 * 1e6:.0f} us over {step.steps} "
        f"stress steps, each a new state and reference across the envelope (Ts = {cfg.sample_time * 1e6:.0f} us)")

    t = time.perf_counter()
    from bankc.runtime import Bank

    bank = Bank.from_values(values)
    refine = default_refine(bank)
    margins = None if refine is None else bank_margins(bank, refine)
    sec["margins"] = time.perf_counter() - t
    say(f"margins: {_margins_line(margins)}")
    return BuildResult(None, cfg, env, models, gaps, red, ctrl, sec, {k: int(v) for k, v in alternatives.items()},
                       step_time=step, margins=margins)


def build(config=None, output=None, **kwargs) -> Path:
    """Build a bank and write it; returns the bank's path. Keywords as :func:`build_bank`."""
    return build_bank(config, output, **kwargs).path


def build_bank(config=None, output=None, *, jobs: int = 1, solver=None, threshold=None, metric=None,
               method=None, prune=None, executor: str = "local", scheduler=None, progress: bool = False,
               log=None, force: bool = False) -> BuildResult:
    """Build a bank from a config and write it; returns every stage's result.

    Parameters
    ----------
    config : None, path, TOML text, dict or BuildConfig
        None builds the embedded paper config.
    output : path, optional
        Bank file to write (default ``bank.h5``); its folder must exist.
    jobs : int
        Processes for the gap matrix; 1 (no worker processes) unless asked. ``bankc build``
        defaults to all cores.
    solver, threshold, metric, method, prune : optional
        Override the config's ``gap.solver``, ``gap.threshold``, ``gap.metric``,
        ``reduction.method``, ``gap.prune``.
    executor : {"local", "dask"}
        Where the gap pairs are solved.
    scheduler : str, dask Client or cluster, optional
        The Dask scheduler (executor "dask").
    progress, log
        As :func:`compile_bank`: nothing is printed unless asked.
    force : bool
        Build past the work caps of :mod:`bankc.compile.budget`, and replace an output that
        is not a bank or is a symbolic link (see :func:`bankc.compile.write.check_output`).

    Returns
    -------
    BuildResult

    Raises
    ------
    ConfigError
        Before any stage runs: a bad config, an output path the bank cannot be written to
        (field ``"output"``), or work beyond the caps (:class:`bankc.compile.budget.BudgetError`);
        after condensing: a compiled bank the flight runtime would refuse (nothing written).
    BankWriteError
        The bank could not be written (disk full, file-size limit); the previous one is kept.
    """
    from bankc import format as fmt
    from bankc.compile.budget import check_budget
    from bankc.compile.write import check_output

    cfg = resolve_config(config).with_overrides(solver=solver, threshold=threshold, metric=metric,
                                                method=method, prune=prune)
    out = check_output(output if output is not None else "bank.h5", inputs=(cfg.source,), force=force)
    check_budget(cfg, force=force)
    res = compile_bank(cfg, jobs=jobs, progress=progress, log=log, executor=executor, scheduler=scheduler)
    t = time.perf_counter()
    vals = bank_values(config=cfg, envelope=res.envelope, models=res.models, gaps=res.gaps,
                       reduction=res.reduction, controllers=res.controllers, provenance=provenance())
    res.content_digest = fmt.canonical_digest(vals)
    res.path = write_bank(out, vals, force=force)
    res.seconds["write"] = time.perf_counter() - t
    return res
