"""Stage 4: the gap matrix of the K(K-1)/2 pairs of models, with ``bankc.gap``.

Work is split in fixed blocks of pairs and sent to an executor: ``local`` (processes
on this machine, the default) or ``dask`` (a ``dask.distributed`` cluster). Every pair
is computed from the same prepared graph symbols whatever the split or the executor,
so the matrix does not depend on either.

Pruning (``prune=True``). The nu-gap and the gap metric are metrics, so for any pivot
model p the triangle inequality bounds every pair from below:

    delta(i, j) >= |delta(p, i) - delta(p, j)|.

The gaps from a few pivots to every model are computed first; a pair whose best lower
bound reaches the threshold (plus a margin covering the solvers' accuracy) can be
neither a cover edge nor a nearest representative, so it is skipped and its bound is
stored. Every method of :mod:`bankc.compile.reduce` reads only the entries below the
threshold (and compares the others with it), so a pruned build gives the same
representatives and assignment as the full one.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass, replace

import numpy as np

from bankc.compile.linearize import LinearModels
from bankc.errors import ConfigError, NumericalError
from bankc.interrupts import held_interrupts

__all__ = ["GapMatrix", "GapMatrixOptions", "compute_gap_matrix", "gap_matrix_with", "Progress",
           "choose_pivots", "lower_bounds", "EXECUTORS", "PRUNE_MARGIN"]

EXECUTORS = ("local", "dask")
#: A pair is pruned only when its lower bound reaches threshold + margin; the margin
#: covers three solver errors (two pivot entries and the entry itself).
PRUNE_MARGIN = {"nugap": 1e-6, "gap": 3e-3}
BLOCK = 64  # pairs per task


@dataclass(frozen=True)
class GapMatrix:
    """Pairwise gaps of the models.

    Attributes
    ----------
    matrix : ndarray, shape (K, K)
        Symmetric, zero diagonal, entries in [0, 1]. Where ``computed`` is False the entry
        is a lower bound (>= threshold), not the gap.
    peak_frequency : ndarray, shape (K, K)
        Frequency of the peak in rad/sample (NaN where not defined or not computed).
    metric : str
        ``"nugap"`` or ``"gap"``.
    solver : str
        ``"sdp"`` or ``"hamiltonian"``.
    seconds : float
        Wall time of the stage.
    computed : ndarray of bool, shape (K, K)
        True where the entry was solved; all True without pruning.
    pivots : ndarray of int, shape (n_pivots,)
        Models whose gaps to every model gave the pruning bounds (empty without pruning).
    executor : str
        ``"local"`` or ``"dask"``.
    solved : int or None
        Pairs actually solved, when fewer than the computed entries (identical models).
    """

    matrix: np.ndarray
    peak_frequency: np.ndarray
    metric: str
    solver: str
    seconds: float
    computed: np.ndarray | None = None
    pivots: np.ndarray | None = None
    executor: str = "local"
    solved: int | None = None

    @property
    def pruned(self) -> bool:
        """Some entries are bounds."""
        return self.computed is not None and not bool(self.computed.all())

    @property
    def n_computed(self) -> int:
        """Pairs solved (i < j); pairs of identical models are copied, not solved."""
        if self.solved is not None:
            return self.solved
        K = self.matrix.shape[0]
        if self.computed is None:
            return K * (K - 1) // 2
        return int(np.triu(self.computed, 1).sum())


class Progress:
    """A plain progress line on stderr: pairs done, rate, ETA. Silent when ``enabled`` is False."""

    def __init__(self, total: int, label: str = "gap pairs", *, enabled: bool = True, stream=None):
        self.total = total
        self.label = label
        self.enabled = enabled and total > 0
        self.stream = stream or sys.stderr
        self.done = 0
        self.t0 = time.perf_counter()
        self._last = 0.0
        self._tty = getattr(self.stream, "isatty", lambda: False)()

    def update(self, n: int) -> None:
        self.done += n
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.done < self.total and now - self._last < (0.2 if self._tty else 5.0):
            return
        self._last = now
        el = now - self.t0
        rate = self.done / el if el > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        width = 24
        fill = int(width * self.done / self.total)
        bar = "#" * fill + "-" * (width - fill)
        msg = (f"{self.label} [{bar}] {self.done}/{self.total}  {rate:7.1f}/s  "
               f"elapsed {el:5.1f} s  ETA {eta:5.1f} s")
        end = "\r" if self._tty and self.done < self.total else "\n"
        print(msg, end=end, file=self.stream, flush=True)


# worker state: set once per process by the initializer
_SPEC = None
#: Seconds between the parent's looks at a held Ctrl-C while it waits for blocks.
_POLL = 0.05
#: Seconds a terminated worker gets to exit before it is killed.
_GRACE = 0.5


def _init_worker(spec, parent: int):
    global _SPEC
    _SPEC = spec
    # Ctrl-C reaches the whole process group: a worker ends at once, by the signal itself
    # (no KeyboardInterrupt traceback, no block finished for nothing); the parent ends the pool
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    _end_with_parent(parent)


def _end_with_parent(parent: int) -> None:
    """Linux: the kernel sends this worker SIGTERM when its parent dies, however it dies
    (SIGKILL included), so no worker outlives its build. A worker started by a fork
    server (another parent) is left as it is."""
    if not sys.platform.startswith("linux") or os.getppid() != parent:
        return
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)


def _pair_values_with(spec, pairs, between=None):
    """[(i, j, gap, peak frequency)] of a block of pairs; spec = (symbols, systems, dt, metric,
    solver); ``between()`` is called after each pair (the parent's Ctrl-C check)."""
    from bankc import gap as gapmod

    symbols, systems, dt, metric, solver = spec
    out = []
    for i, j in pairs:
        if metric == "nugap":
            info = gapmod.nugap_info(symbols[i], symbols[j], solver=solver)
            out.append((i, j, float(info.value), float(info.peak_frequency)))
        else:
            out.append((i, j, float(gapmod.gap(systems[i], systems[j], dt=dt)), float("nan")))
        if between is not None:
            between()
    return out


def _pair_values(pairs):
    return _pair_values_with(_SPEC, pairs)


def dask_block(spec, pairs):
    """One Dask task: the values of a block of pairs (``spec`` is scattered once per worker)."""
    return _pair_values_with(spec, pairs)


@contextmanager
def _local(spec, jobs: int):
    """A runner over blocks with processes on this machine (``jobs`` <= 1: this process).

    Ctrl-C is held while the pool runs (:func:`bankc.interrupts.held_interrupts`): a
    ``KeyboardInterrupt`` raised inside ``submit`` or inside the futures' lock handling
    can leave blocks nobody cancels or a lock the pool's thread waits on forever, so the
    parent takes it only between waits; then, and on any other error, :func:`_stop` ends
    the workers at once instead of letting them finish their blocks.
    """
    if jobs <= 1:
        def run(blocks):
            for blk in blocks:
                yield _pair_values_with(spec, blk)
        yield run
        return
    with held_interrupts() as held:
        pool = ProcessPoolExecutor(max_workers=jobs, initializer=_init_worker,
                                   initargs=(spec, os.getpid()))
        try:
            yield _pool_runner(pool, spec, held)
        except BaseException:
            _stop(pool)
            raise
        pool.shutdown(wait=True)


def _pool_runner(pool, spec, held):
    def run(blocks):
        if len(blocks) <= 1:  # one block: here, without starting the workers
            for blk in blocks:
                yield _pair_values_with(spec, blk, between=held.check)
            return
        futures = [pool.submit(_pair_values, blk) for blk in blocks]
        try:
            pending = set(futures)
            while pending:
                done, pending = wait(pending, timeout=_POLL, return_when=FIRST_COMPLETED)
                held.check()
                for fut in done:
                    yield _block_result(fut, pool, held)
        finally:
            for fut in futures:
                fut.cancel()
    return run


def _workers(pool) -> list:
    """The pool's worker processes (``ProcessPoolExecutor._processes``, private but present
    since Python 3.2; empty if a later Python drops it)."""
    return list((getattr(pool, "_processes", None) or {}).values())


def _block_result(fut, pool, held):
    """The rows of a finished block; a pool broken because Ctrl-C killed a worker is the
    interrupt it is (the same SIGINT is on its way to this process)."""
    try:
        return fut.result()
    except BrokenProcessPool:
        if any(p.exitcode == -signal.SIGINT for p in _workers(pool)):
            held.interrupt()
        raise


def _stop(pool) -> None:
    """End the pool now: pending blocks cancelled, the workers sent SIGTERM (a block in the
    middle of a solve is abandoned), killed if still alive after :data:`_GRACE` s, joined.
    A Ctrl-C meanwhile is held until the workers are gone."""
    with held_interrupts():
        procs = _workers(pool)
        manager = getattr(pool, "_executor_manager_thread", None)
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            if p.exitcode is None:
                p.terminate()
        deadline = time.monotonic() + _GRACE
        for p in procs:
            p.join(max(0.0, deadline - time.monotonic()))
            if p.exitcode is None:
                p.kill()
                p.join(_GRACE)
        if manager is not None:  # it sees the workers gone and ends; the interpreter's exit joins it
            manager.join(_GRACE)


@contextmanager
def _dask(spec, scheduler, retries: int):
    """A runner over blocks on a dask.distributed cluster.

    ``scheduler``: an address (``tcp://host:8786``), a ``dask.distributed.Client`` or a
    cluster object (e.g. ``LocalCluster``). The symbols are scattered to every worker
    once; each block is one task, retried ``retries`` times if it fails (a worker lost,
    an exception); progress follows the tasks as the scheduler reports them done.
    """
    try:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed
    except ImportError:
        raise ConfigError("executor", 'the dask executor needs dask.distributed: pip install "bankc[dask]"') from None
    own = not isinstance(scheduler, Client)
    if own and scheduler is None:
        raise ConfigError("scheduler", "the dask executor needs a scheduler address (--scheduler tcp://host:8786)")
    try:
        client = Client(scheduler) if own else scheduler
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError("scheduler", f"cannot connect to the Dask scheduler {scheduler!r}: {exc}") from None
    try:
        spec_f = client.scatter(spec, broadcast=True, hash=False)

        def run(blocks):
            futures = [client.submit(dask_block, spec_f, blk, pure=False, retries=retries) for blk in blocks]
            try:
                for fut in dask_completed(futures):
                    yield fut.result()
            finally:
                client.cancel(futures)
        yield run
    finally:
        if own:
            client.close()


def choose_pivots(coords: np.ndarray, n: int) -> np.ndarray:
    """Farthest-point sampling of ``n`` pivots, deterministic.

    Parameters
    ----------
    coords : ndarray, shape (K, d)
        Coordinates of the models (e.g. roll, pitch in rad).
    n : int

    Returns
    -------
    ndarray of int, shape (min(n, K),), ascending
        Starts at the model nearest the centroid, then each time the model farthest from
        the pivots so far (ties: lowest index).
    """
    X = np.asarray(coords, dtype=float)
    K = X.shape[0]
    n = max(1, min(int(n), K))
    first = int(np.argmin(((X - X.mean(axis=0)) ** 2).sum(axis=1)))
    chosen = [first]
    dist = ((X - X[first]) ** 2).sum(axis=1)
    while len(chosen) < n:
        k = int(np.argmax(dist))
        if dist[k] <= 0.0:
            break
        chosen.append(k)
        dist = np.minimum(dist, ((X - X[k]) ** 2).sum(axis=1))
    return np.array(sorted(chosen), dtype=np.int64)


def lower_bounds(pivot_rows: np.ndarray, chunk: int = 64) -> np.ndarray:
    """Triangle-inequality lower bounds max_p |d(p, i) - d(p, j)| of every pair.

    Parameters
    ----------
    pivot_rows : ndarray, shape (n_pivots, K)
        Gaps from each pivot to every model.

    Returns
    -------
    ndarray, shape (K, K)
        Symmetric, zero diagonal.
    """
    P = np.asarray(pivot_rows, dtype=float)
    K = P.shape[1]
    LB = np.empty((K, K))
    for a in range(0, K, chunk):
        LB[a:a + chunk] = np.abs(P[:, a:a + chunk, None] - P[:, None, :]).max(axis=0)
    return LB


@dataclass(frozen=True)
class GapMatrixOptions:
    """How the gap matrix is computed: the keywords of :func:`compute_gap_matrix` (which
    documents each), checked when the object is made.

    Raises
    ------
    ConfigError
        Unknown executor.
    ValueError
        ``prune`` without a ``threshold``.
    """

    metric: str = "nugap"
    solver: str = "sdp"
    jobs: int = 1
    progress: bool = False
    executor: str = "local"
    scheduler: object = None
    retries: int = 2
    prune: bool = False
    threshold: float | None = None
    pivots: int = 0

    def __post_init__(self):
        if self.executor not in EXECUTORS:
            raise ConfigError("executor", f"must be one of {', '.join(EXECUTORS)}, got {self.executor!r}")
        if self.prune and self.threshold is None:
            raise ValueError("prune=True needs the threshold")


def compute_gap_matrix(
    models: LinearModels,
    *,
    metric: str = "nugap",
    solver: str = "sdp",
    jobs: int = 1,
    progress: bool = False,
    executor: str = "local",
    scheduler=None,
    retries: int = 2,
    prune: bool = False,
    threshold: float | None = None,
    pivots: int = 0,
    coords: np.ndarray | None = None,
) -> GapMatrix:
    """Gap of every pair of models (or of every pair pruning cannot rule out).

    Parameters
    ----------
    models : LinearModels
        K discrete models, C = I, D = 0.
    metric : {"nugap", "gap"}
    solver : {"sdp", "hamiltonian"}
        nu-gap solver (the gap metric always uses its SDP).
    jobs : int
        Worker processes of the local executor (1 = in this process).
    progress : bool
        Print a progress line on stderr (off unless asked).
    executor : {"local", "dask"}
    scheduler : str, dask Client or cluster, optional
        The Dask scheduler (``executor="dask"`` only).
    retries : int
        Times a failed Dask task is resubmitted.
    prune : bool
        Skip pairs whose triangle-inequality bound reaches ``threshold`` + PRUNE_MARGIN.
    threshold : float
        delta_th (needed with ``prune``).
    pivots : int
        Pivot count for pruning (0: ceil(sqrt(K))).
    coords : ndarray, shape (K, d), optional
        Model coordinates for the pivot choice (default: the operating points).

    Returns
    -------
    GapMatrix

    Raises
    ------
    NumericalError
        A pair failed to solve (the message names the pair).
    ConfigError
        Unknown executor, or no reachable Dask scheduler.
    """
    options = GapMatrixOptions(metric=metric, solver=solver, jobs=jobs, progress=progress,
                               executor=executor, scheduler=scheduler, retries=retries, prune=prune,
                               threshold=threshold, pivots=pivots)
    return gap_matrix_with(models, options, coords)


def gap_matrix_with(models: LinearModels, options: GapMatrixOptions,
                    coords: np.ndarray | None = None) -> GapMatrix:
    """:func:`compute_gap_matrix` with its options in one object.

    Identical models (e.g. mass-only scenarios: the mass is not in eq. 5) are solved once
    and their rows copied.
    """
    t0 = time.perf_counter()
    inv, uniq = _distinct(models)
    if uniq.size < len(models):
        g = gap_matrix_with(_subset(models, uniq), options,
                            None if coords is None else np.asarray(coords)[uniq])
        return _expanded(g, inv, uniq, options, time.perf_counter() - t0)
    return _solved(models, options, coords, t0)


def _distinct(models: LinearModels) -> tuple[np.ndarray, np.ndarray]:
    """(inv, uniq): model k is distinct model inv[k]; uniq[d] is the first model of each."""
    index: dict = {}
    inv = np.array([index.setdefault(models.A[k].tobytes() + models.B[k].tobytes(), len(index))
                    for k in range(len(models))], dtype=np.int64)
    return inv, np.unique(inv, return_index=True)[1]


def _subset(models: LinearModels, keep: np.ndarray) -> LinearModels:
    return replace(models, operating_points=models.operating_points[keep], A=models.A[keep],
                   B=models.B[keep], A_continuous=models.A_continuous[keep],
                   B_continuous=models.B_continuous[keep])


def _expanded(g: GapMatrix, inv: np.ndarray, uniq: np.ndarray, options: GapMatrixOptions,
              seconds: float) -> GapMatrix:
    """The gap matrix of all models from the one ``g`` of the distinct models."""
    ix = np.ix_(inv, inv)
    peak = g.peak_frequency[ix]
    peak[inv[:, None] == inv[None, :]] = np.nan
    return GapMatrix(g.matrix[ix], peak, options.metric, options.solver, seconds,
                     computed=None if g.computed is None else g.computed[ix],
                     pivots=None if g.pivots is None else uniq[g.pivots], executor=options.executor,
                     solved=g.n_computed)


class _Table:
    """The (K, K) arrays being filled, block by block as the runner returns them."""

    def __init__(self, K: int, progress: bool):
        self.matrix = np.zeros((K, K))
        self.peak = np.full((K, K), np.nan)
        self.computed = np.zeros((K, K), dtype=bool)
        np.fill_diagonal(self.computed, True)
        self.progress = progress

    def solve(self, run, mask: np.ndarray, label: str) -> None:
        """Solve the pairs i < j where ``mask`` is True, in blocks of :data:`BLOCK`."""
        ii, jj = np.nonzero(np.triu(mask, 1))
        pairs = list(zip(ii.tolist(), jj.tolist()))
        bar = Progress(len(pairs), label, enabled=self.progress)
        for rows in run([pairs[k:k + BLOCK] for k in range(0, len(pairs), BLOCK)]):
            for i, j, v, w in rows:
                self.matrix[i, j] = self.matrix[j, i] = v
                self.peak[i, j] = self.peak[j, i] = w
                self.computed[i, j] = self.computed[j, i] = True
            bar.update(len(rows))


def _solved(models: LinearModels, options: GapMatrixOptions, coords, t0: float) -> GapMatrix:
    """Every pair of distinct models solved, or bounded when ``options.prune``."""
    from bankc import gap as gapmod

    K = len(models)
    metric, solver = options.metric, options.solver
    ts = models.sample_time
    systems = [(models.A[j], models.B[j], models.C, models.D) for j in range(K)]
    symbols = [gapmod.prepare(s, dt=ts) for s in systems] if metric == "nugap" else [None] * K
    spec = (symbols, systems, ts, metric, solver)
    table = _Table(K, options.progress)
    runner = (_local(spec, options.jobs) if options.executor == "local"
              else _dask(spec, options.scheduler, options.retries))
    piv = np.empty(0, dtype=np.int64)
    label = f"{metric} pairs ({solver})"
    try:
        with runner as run:
            if not options.prune:
                table.solve(run, np.ones((K, K), dtype=bool), label)
            else:
                piv = _solve_pruned(run, table, options,
                                    models.operating_points if coords is None else coords, label)
    except (NumericalError, ConfigError):
        raise
    except Exception as exc:  # a solver failure inside bankc.gap, or a failed task
        raise NumericalError(f"gap matrix: a pair failed to solve ({type(exc).__name__}: {exc})") from exc
    mat = table.matrix
    if not np.all(np.isfinite(mat)):
        bad = np.argwhere(~np.isfinite(mat))[0]
        raise NumericalError(f"gap matrix: pair {tuple(int(b) for b in bad)} is not finite")
    prune = options.prune
    return GapMatrix(mat, table.peak, metric, solver, time.perf_counter() - t0,
                     computed=table.computed if prune else None, pivots=piv if prune else None,
                     executor=options.executor)


def _solve_pruned(run, table: _Table, options: GapMatrixOptions, coords, label: str) -> np.ndarray:
    """Pivot rows first, then the pairs their bounds cannot rule out (module docstring); the
    rest get the bound. Returns the pivots."""
    K = table.matrix.shape[0]
    n_piv = options.pivots if options.pivots > 0 else int(np.ceil(np.sqrt(K)))
    piv = choose_pivots(coords, n_piv)
    is_piv = np.zeros(K, dtype=bool)
    is_piv[piv] = True
    table.solve(run, is_piv[:, None] | is_piv[None, :], f"{label}, {piv.size} pivots")
    LB = lower_bounds(table.matrix[piv])
    table.solve(run, (LB < options.threshold + PRUNE_MARGIN[options.metric]) & ~table.computed,
                f"{label}, unpruned")
    skip = ~table.computed
    table.matrix[skip] = LB[skip]
    return piv
