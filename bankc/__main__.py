"""``python -m bankc`` and the ``bankc`` script (pyproject's ``bankc = "bankc.__main__:main"``).

Ctrl-C is handled from the first instant: SIGINT is recorded before the command line's
modules are imported (0.4 s: typer, click, rich), so an early Ctrl-C ends the process
with the same one line and exit code 130 as a late one, never an import traceback
(:mod:`bankc.interrupts`).
"""

import sys

from bankc import interrupts


def main():
    """Entry point of the ``bankc`` script and of ``python -m bankc``."""
    interrupts.install_console()
    from bankc.cli import EXIT_INTERRUPTED
    from bankc.cli import main as cli_main

    if interrupts.interrupted_early():
        sys.stderr.write("bankc: interrupted\n")
        sys.stderr.flush()
        return EXIT_INTERRUPTED
    return cli_main()


if __name__ == "__main__":  # worker processes (spawn, forkserver) re-import this module
    sys.exit(main())
