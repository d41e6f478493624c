"""bankc: multi-model predictive attitude control (MMPC) for quadrotors.

Two chains, one module per stage::

    OFFLINE  (bankc.compile, bankc.gap: numpy, scipy, python-control, cvxpy + Clarabel)

      config.py      TOML  -> BuildConfig            (schema + semantic checks)
      envelope.py    BuildConfig -> Envelope         (roll/pitch operating points)
      linearize.py   Envelope -> LinearModels        (analytic Jacobians of eq. 5, ZOH)
      gapmatrix.py   LinearModels -> GapMatrix       (bankc.gap on all M(M-1)/2 pairs)
      reduce.py      GapMatrix -> Reduction          (exact minimum cover, MILP)
      condense.py    Reduction -> Controllers        (QP matrices of eq. 8-9, health)
      write.py       everything -> bank.h5           (bankc.format, atomic, checksummed)

    FLIGHT   (bankc.runtime: numpy, h5py, DAQP only)

      read.py        bank.h5 -> Bank                 (digest, checksums, read-only arrays)
      selector.py    attitude -> controller index    (nearest operating point)
      softswitch.py  switch -> alpha/beta schedule   (section III-D)
      qp.py          QP workspace per controller     (DAQP, warm start)
      controller.py  MMPC.step(x, x_ref) -> StepResult (torque, status)

``bankc.format`` is the contract between ``write.py`` and ``read.py``;
``bankc.errors`` holds the exception tree and the runtime ``Status``.
``bankc.sim`` is the closed-loop evaluation (nonlinear plant, scenarios, baselines).

Importing ``bankc`` imports nothing heavy; ``bankc.build`` is loaded on first use.
"""

from bankc._version import __version__

__all__ = ["__version__", "build"]


def build(config=None, output="bank.h5", *, jobs: int = 1, solver=None, threshold=None, metric=None,
          method=None, prune=None, executor: str = "local", scheduler=None, progress: bool = False,
          force: bool = False):
    """Build a bank from a config and write it, as ``bankc build`` does; returns its path.

    Parameters
    ----------
    config : None, path, TOML text, dict or BuildConfig
        None builds the embedded paper config.
    output : path
        The bank file to write (its folder must exist).
    jobs : int
        Processes for the gap matrix (``bankc build`` uses all cores).
    solver, threshold, metric, method, prune : optional
        Override ``gap.solver``, ``gap.threshold``, ``gap.metric``, ``reduction.method``,
        ``gap.prune``.
    executor, scheduler : optional
        ``"local"`` or ``"dask"`` and the Dask scheduler.
    progress : bool
        Progress line on stderr (the library prints nothing unless asked).
    force : bool
        Build past the work caps and replace a non-bank output (see ``bankc build --force``).

    Returns
    -------
    pathlib.Path

    See :func:`bankc.compile.pipeline.build_bank` for every stage's result.
    """
    try:
        from bankc.compile.pipeline import build_bank
    except ModuleNotFoundError as exc:  # the runtime-only distribution has no compiler
        raise ModuleNotFoundError(f"bankc.build needs the compiler ({exc.name} is missing): this is a "
                                  "runtime-only install; install the full bankc to build banks") from None
    return build_bank(config, output, jobs=jobs, solver=solver, threshold=threshold, metric=metric,
                      method=method, prune=prune, executor=executor, scheduler=scheduler,
                      progress=progress, force=force).path
