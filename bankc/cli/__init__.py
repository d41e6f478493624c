"""Command line: one module per command, each registering itself on :data:`app`.

Exit codes shared by every command: 0 success, 1 numerical failure, 2 bad input
(config, usage, or an untrustworthy bank file), 130 interrupted (Ctrl-C). The options and
conventions every command shares are in :mod:`bankc.cli._app`.
"""

import os

# One BLAS thread: the compiler's small dense problems (6x6 Riccati equations, 12-state
# LMIs) run ~16x slower with a threaded BLAS on a 2-core machine, and parallelism comes
# from --jobs processes instead. Must be set before numpy is first imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

# each import registers one command on `app`
from bankc.cli import build as _build  # noqa: F401,E402
from bankc.cli import export as _export  # noqa: F401,E402
from bankc.cli import inspect as _inspect  # noqa: F401,E402
from bankc.cli import sign as _sign  # noqa: F401,E402
from bankc.cli import simulate as _simulate  # noqa: F401,E402
from bankc.cli._app import EXIT_INTERRUPTED, app, wrap_streams  # noqa: E402

__all__ = ["app", "main", "EXIT_INTERRUPTED"]


def main():
    """The command line in this process (the ``bankc`` script and ``python -m bankc`` go
    through :func:`bankc.__main__.main`, which takes Ctrl-C before this module is imported)."""
    from bankc import interrupts

    interrupts.install_console()
    wrap_streams()
    app()
