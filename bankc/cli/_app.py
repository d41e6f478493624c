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
* A closed pipe: output into a pipe whose reader has gone (``bankc inspect BANK | head -1``,
  ``bankc build 2>&1 | head``) is dropped and the command goes on: it finishes its work (a
  build still writes its bank) and exits with its own code, 0 when it succeeded, quietly
  (no ``BrokenPipeError``; exit 1 stays the numerical failures').
* Shell completion: typer's ``--install-completion`` / ``--show-completion``.
"""

from __future__ import annotations

import logging
import os
import sys

import typer
import typer.core

from bankc import __version__

#: Exit code after Ctrl-C: 128 + SIGINT, the shell's convention.
EXIT_INTERRUPTED = 130

log = logging.getLogger("bankc")


class _Stream:
    """sys.stdout or sys.stderr as seen by bankc's CLI.

    A reader that has gone (``bankc inspect BANK | head -1``, ``bankc build 2>&1 | head``)
    is no failure and does not stop the command: what it would have read is dropped
    (:func:`_drop_closed`), the command finishes and exits with its own code. On stderr the
    stream also remembers whether a line was left open: progress lines on a terminal end in
    ``\\r``, and after Ctrl-C the message must start on a new line. Everything else is
    delegated to the wrapped stream.
    """

    def __init__(self, inner):
        self._inner = inner
        self.line_open = False

    def write(self, text):
        if text:
            self.line_open = not text.endswith("\n")
        try:
            return self._inner.write(text)
        except BrokenPipeError:
            _drop_closed(self._inner)
            return len(text)

    def flush(self):
        try:
            self._inner.flush()
        except BrokenPipeError:
            _drop_closed(self._inner)

    def __getattr__(self, name):
        return getattr(self._inner, name)


def wrap_streams() -> None:
    """Wrap sys.stdout and sys.stderr in a :class:`_Stream` (once); the console entry points
    call it."""
    for name in ("stdout", "stderr"):
        stream = getattr(sys, name)
        if stream is not None and not isinstance(stream, _Stream):
            setattr(sys, name, _Stream(stream))


def _drop_closed(stream) -> None:
    """Point the file descriptor of ``stream``, whose reader has gone, at /dev/null: what is
    still buffered and anything written later go nowhere, and no flush fails (the
    interpreter's last one included, which would print an error and exit 120)."""
    try:
        fd = stream.fileno()
    except (AttributeError, OSError, ValueError):
        return
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, fd)
    finally:
        os.close(null)


def _interrupted() -> typer.Exit:
    stream = sys.stderr
    if getattr(stream, "line_open", False):
        stream.write("\n")
    stream.write("bankc: interrupted\n")
    stream.flush()
    return typer.Exit(EXIT_INTERRUPTED)


def _plain_params(params: list) -> list:
    """Help as click writes it: an argument by its name in capitals (``BANK``), a flag with no
    value type (it takes none). typer would show ``{bank}`` and ``<bool>``."""
    for p in params:
        if p.metavar is not None:
            continue
        if isinstance(p, typer.core.TyperArgument):
            p.metavar = p.name.upper()
        elif getattr(p, "is_flag", False):
            p.metavar = ""  # the type column stays empty
    return params


class _Command(typer.core.TyperCommand):
    """Every command: :func:`_plain_params`, and the usage line in click's form
    (``[OPTIONS] A B``, an optional argument in brackets, a repeated one with ``...``)."""

    def get_params(self, ctx):
        return _plain_params(super().get_params(ctx))

    def collect_usage_pieces(self, ctx):
        pieces = [self.options_metavar] if self.options_metavar else []
        for p in self.get_params(ctx):
            if isinstance(p, typer.core.TyperArgument):
                name = p.metavar + ("..." if p.nargs != 1 else "")
                pieces.append(name if p.required else f"[{name}]")
            else:
                pieces.extend(p.get_usage_pieces(ctx))
        return pieces


class _Typer(typer.Typer):
    """``app.command`` makes a :class:`_Command` unless told otherwise."""

    def command(self, *args, cls=None, **kwargs):
        return super().command(*args, cls=cls or _Command, **kwargs)


class _Group(typer.core.TyperGroup):
    """The root command group: turns Ctrl-C inside any command into :func:`_interrupted`;
    its own options as :func:`_plain_params` shows them."""

    def get_params(self, ctx):
        return _plain_params(super().get_params(ctx))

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
    """Writes each record to the current sys.stderr (which CliRunner and wrap_streams swap)."""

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


app = _Typer(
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
