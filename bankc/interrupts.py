"""Ctrl-C (SIGINT) delivered where the code can take it: the stdlib only, no bankc import.

Python raises ``KeyboardInterrupt`` at whatever bytecode runs when SIGINT arrives: inside
a lock's bookkeeping, between a ``ProcessPoolExecutor.submit`` and the ``try`` that would
cancel it, between creating a temporary file and remembering its name. Two tools keep
that from leaving a hung pool, orphan workers or a stray file:

* :func:`held_interrupts`, for code that must not be cut anywhere (a process pool, the
  atomic write of a bank): while it runs, SIGINT is only recorded; the code delivers it
  with :meth:`Hold.check` at points where it can clean up, and a held one is delivered
  when the block ends. Delivery calls the handler that was installed before (by default
  Python's, which raises ``KeyboardInterrupt``), so callers see what they always saw.
* The command line's handlers (:func:`install_console`, :func:`take_interrupts`): the
  ``bankc`` process records SIGINT from its first instant (the CLI's imports take 0.4 s),
  raises it once inside the command, and ignores any later one: what follows the first
  Ctrl-C is a bounded shutdown that a second Ctrl-C must not cut short.

Only the main thread receives Python signal handlers; elsewhere every function here does
nothing. A SIGINT that is ignored (``SIG_IGN``: a background job) or left to the
operating system (``SIG_DFL``) is left alone.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

__all__ = ["Hold", "held_interrupts", "install_console", "take_interrupts", "command_done",
           "interrupted_early", "call_interruptibly"]


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


class Hold:
    """SIGINT recorded instead of raised (made by :func:`held_interrupts`).

    Attributes
    ----------
    pending : bool
        A SIGINT came and has not been delivered yet.
    """

    def __init__(self, previous=None):
        self._previous = previous
        self._frame = None
        self.pending = False

    def _record(self, signum, frame) -> None:
        self.pending = True
        self._frame = frame

    def interrupt(self) -> None:
        """Deliver an interrupt now, as if SIGINT had just come (a worker killed by Ctrl-C
        says one is on its way to this process too)."""
        self.pending = True
        self.check()

    def check(self) -> None:
        """Deliver a held SIGINT now: restore the previous handler and call it (Python's
        raises ``KeyboardInterrupt``). Nothing happens when none came."""
        if self.pending:
            self.release()

    def release(self) -> None:
        """Stop holding: the previous handler back, then a held SIGINT delivered to it."""
        global _active
        previous, self._previous = self._previous, None
        if previous is None:  # released already, or nothing was installed
            return
        if _active is self:
            _active = None
        signal.signal(signal.SIGINT, previous)
        if self.pending:
            self.pending = False
            previous(signal.SIGINT, self._frame)


#: The hold in force (holds do not nest: an inner block shares the outer one).
_active: Hold | None = None


@contextmanager
def held_interrupts():
    """Hold SIGINT while the block runs; yields the :class:`Hold`.

    A held SIGINT is delivered by :meth:`Hold.check` or when the block ends (also when it
    ends by an exception: the ``KeyboardInterrupt`` then carries it as its context). Inside
    a block that already holds, the outer hold is shared.
    """
    global _active
    if _active is not None:
        yield _active
        return
    previous = signal.getsignal(signal.SIGINT) if _main_thread() else None
    if not callable(previous):  # not the main thread, ignored, or the OS default
        yield Hold()
        return
    hold = Hold(previous)
    signal.signal(signal.SIGINT, hold._record)
    _active = hold
    try:
        yield hold
    finally:
        hold.release()


#: Seconds between the main thread's looks at a Ctrl-C while :func:`call_interruptibly` waits.
_WAIT_SLICE = 0.05


def call_interruptibly(fn, /, *args, **kwargs):
    """``fn(*args, **kwargs)``, with a Ctrl-C taken within :data:`_WAIT_SLICE` s.

    A long call into C that releases the GIL (HiGHS inside ``scipy.optimize.milp``: the exact
    reduction's MILPs) keeps Python's signal handler waiting until it returns, seconds later.
    Called in the main thread, ``fn`` runs in a daemon thread while the main thread waits in
    short slices, so the handler runs (a ``KeyboardInterrupt`` is raised here) at once; the
    abandoned call ends with the process. Elsewhere ``fn`` is simply called.
    """
    if not _main_thread():
        return fn(*args, **kwargs)
    box: dict = {}

    def run():
        try:
            box["value"] = fn(*args, **kwargs)
        except BaseException as exc:  # noqa: BLE001 -- re-raised in the caller's thread
            box["error"] = exc

    worker = threading.Thread(target=run, name=f"bankc-{getattr(fn, '__name__', 'call')}", daemon=True)
    worker.start()
    while worker.is_alive():
        worker.join(_WAIT_SLICE)
    if "error" in box:
        raise box["error"]
    return box["value"]


# --- the bankc process ---------------------------------------------------------------------

class _Console:
    """State of the ``bankc`` process's SIGINT handling (one per process)."""

    early = False  # a SIGINT came before the command started
    taken = False  # take_interrupts installed the command's handler


def _record_early(signum, frame) -> None:
    _Console.early = True


def _first_interrupt(signum, frame) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the shutdown that follows is bounded
    raise KeyboardInterrupt


def install_console() -> None:
    """At the start of the ``bankc`` process: record SIGINT until :func:`take_interrupts`
    (imports and argument parsing are not cut). Does nothing when SIGINT is not Python's
    default handler (ignored by the shell, or a caller's own handler)."""
    if _main_thread() and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _record_early)


def take_interrupts() -> None:
    """When the command starts: the first SIGINT raises ``KeyboardInterrupt`` (at once if
    one came since :func:`install_console`), later ones are ignored."""
    if not _main_thread() or signal.getsignal(signal.SIGINT) is not _record_early:
        return
    signal.signal(signal.SIGINT, _first_interrupt)
    _Console.taken = True
    if _Console.early:
        _first_interrupt(signal.SIGINT, None)


def command_done() -> None:
    """When the command has ended (returned, failed or been interrupted): a later SIGINT is
    ignored and blocked, so the process's exit (exit code, flushes, pool threads joined) is
    not cut. Only in the ``bankc`` process (after :func:`take_interrupts` took over)."""
    if not (_main_thread() and _Console.taken):
        return
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # ... and blocked: the interpreter's finalization puts SIGINT back to its default action,
    # and a Ctrl-C still pending then (measured: 11 of 30 builds interrupted as their worker
    # pool started) killed the process by the signal (exit -2) after it had printed its line
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})


def interrupted_early() -> bool:
    """A SIGINT came before the command started and has not been raised."""
    return _Console.early and signal.getsignal(signal.SIGINT) is _record_early
