"""The typer application every command module registers on, and the conventions they share.

* ``--version`` / ``-V``: the package version and the bank format version it writes.
* ``-h`` / ``--help`` on every command (click's ``help_option_names``, inherited).
* ``--verbose`` / ``--quiet`` on the app: the level of the ``bankc`` logger, whose records
  go to stderr (INFO: stage lines and progress, the default; DEBUG with ``-v``; warnings
  and errors only with ``-q``). The library itself never configures logging.
* Ctrl-C: the unfinished progress line is ended, one line ``bankc: interrupted`` goes to
  stderr and the exit code is 130 (128 + SIGINT), whatever typer version is installed. In
  the ``bankc`` process the first Ctrl-C is raised inside the command (one that came while
  the CLI was still importing is raised as the command starts) and any later one is
  ignored: the shutdown it starts is bounded (:mod:`bankc.interrupts`).
* Shell completion: typer's ``--install-completion`` / ``--show-completion``.
"""

from __future__ import annotations

import logging
import sys

import typer
import typer.core

from bankc import __version__

#: Exit code after Ctrl-C: 128 + SIGINT, the shell's convention.
EXIT_INTERRUPTED = 130

log = logging.getLogger("bankc")


class _LineTracker:
    """sys.stderr as seen by bankc's CLI, remembering whether a line was left open.

    Progress lines on a terminal end in ``\\r``; after Ctrl-C the message must start on a
    new line. Everything else is delegated to the wrapped stream.
    """

    def __init__(self, inner):
        self._inner = inner
        self.line_open = False

    def write(self, text):
        if text:
            self.line_open = not text.endswith("\n")
        return self._inner.write(text)

    def __getattr__(self, name):
        return getattr(self._inner, name)


def track_stderr() -> None:
    """Wrap sys.stderr in a :class:`_LineTracker` (once); the console entry points call it."""
    if not isinstance(sys.stderr, _LineTracker):
        sys.stderr = _LineTracker(sys.stderr)


def _interrupted() -> typer.Exit:
    stream = sys.stderr
    if getattr(stream, "line_open", False):
        stream.write("\n")
    stream.write("bankc: interrupted\n")
    stream.flush()
    return typer.Exit(EXIT_INTERRUPTED)


class _Group(typer.core.TyperGroup):
    """The root command group: turns Ctrl-C inside any command into :func:`_interrupted`."""

    def invoke(self, ctx):
        from bankc import interrupts

        try:
            interrupts.take_interrupts()
            return super().invoke(ctx)
        except KeyboardInterrupt:
            raise _interrupted() from None
        finally:
            interrupts.command_done()


class _StderrHandler(logging.Handler):
    """Writes each record to the current sys.stderr (which CliRunner and track_stderr swap)."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            sys.stderr.write(self.format(record) + "\n")
            sys.stderr.flush()
        except Exception:  # logging's contract: a failing handler does not raise
            self.handleError(record)


class _Formatter(logging.Formatter):
    """INFO as the plain message (stage lines); other levels prefixed with the level name."""

    def format(self, record: logging.LogRecord) -> str:
        msg = super().format(record)
        return msg if record.levelno == logging.INFO else f"{record.levelname.lower()}: {msg}"


def configure_logging(level: int | None) -> None:
    """Send the ``bankc`` logger's records of ``level`` and above to stderr (idempotent);
    None removes the handler again and leaves the level to the application."""
    for h in [h for h in log.handlers if isinstance(h, _StderrHandler)]:
        log.removeHandler(h)
    if level is None:
        log.setLevel(logging.NOTSET)
        return
    handler = _StderrHandler()
    handler.setFormatter(_Formatter())
    log.addHandler(handler)
    log.setLevel(level)


def progress_enabled() -> bool:
    """True unless ``--quiet`` was given on the app: progress is INFO-level output."""
    return log.isEnabledFor(logging.INFO)


def _show_version(value: bool) -> None:
    if value:
        from bankc.format import FORMAT_NAME, FORMAT_VERSION

        typer.echo(f"bankc {__version__} (bank format {FORMAT_NAME} {FORMAT_VERSION})")
        raise typer.Exit()


app = typer.Typer(
    name="bankc",
    cls=_Group,
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    # markdown: paragraphs are reflowed to the terminal width (mode "rich" keeps the
    # docstrings' line breaks and so breaks sentences at odd places on narrow terminals)
    rich_markup_mode="markdown",
    context_settings={"help_option_names": ["-h", "--help"]},
)


@app.callback()
def _root(
    ctx: typer.Context,
    version: bool = typer.Option(False, "--version", "-V", callback=_show_version, is_eager=True,
                                 help="Print the bankc version and the bank format version, then exit."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Also log debug detail on stderr."),
    quiet: bool = typer.Option(False, "--quiet", "-q",
                               help="Log only warnings and errors: no stage lines, no progress. "
                               "Tables and JSON still print (a command's own --quiet drops them)."),
):
    """Compile, inspect and evaluate multi-model predictive attitude control banks.

    Every command exits 0 on success, 1 when a numerical step fails, 2 on bad input
    (config, usage, or an untrustworthy bank file) and 130 when interrupted (Ctrl-C).
    """
    if verbose and quiet:
        raise typer.BadParameter("give --verbose or --quiet, not both", param_hint="'--verbose'")
    configure_logging(logging.DEBUG if verbose else logging.WARNING if quiet else logging.INFO)
    ctx.call_on_close(lambda: configure_logging(None))  # in-process callers (tests) get it back
    log.debug("bankc %s, Python %s, argv %s", __version__, sys.version.split()[0], sys.argv[1:])
