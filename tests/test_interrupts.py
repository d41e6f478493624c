"""Ctrl-C during ``bankc build --jobs 2`` ends the build and all its workers: exit 130, the one
line ``bankc: interrupted``, no traceback, no orphan, the output untouched. A few interrupts
of the campaign ``tests/stress/interrupts.py`` (100 at random moments), at chosen moments:
while the command line is still importing, in the gap matrix with both solvers, and twice
(Ctrl-C again during the shutdown). Waits are bounded (``interrupts.HANG_S``), never timed.
"""

from __future__ import annotations

import sys

import pytest
from stress import interrupts

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")

#: (solver, seconds to the Ctrl-C, seconds to a second Ctrl-C, counted from)
CASES = [
    ("hamiltonian", 0.25, None, "start"),    # mostly while the CLI's modules are imported
    ("hamiltonian", 0.3, None, "workers"),
    ("sdp", 0.3, 0.1, "workers"),             # an SDP block takes seconds: the shutdown must not wait
    ("sdp", 1.0, None, "workers"),
]


@pytest.mark.parametrize("solver, delay, second, since", CASES)
def test_ctrl_c_ends_the_build_and_every_worker(tmp_path, solver, delay, second, since):
    t = interrupts.run_trial(tmp_path, solver, delay, second, after_workers=since == "workers")
    assert t.returncode == 130, t.stderr
    assert t.one_line and not t.traceback, t.stderr
    assert t.gone_s is not None and t.orphans == []
    assert t.output == "previous bank" and t.temp_left == 0
    if since == "workers":
        assert t.workers_seen == 2 and t.stage == "gap matrix (workers)"


@pytest.mark.slow  # ten builds interrupted: ~20 s
def test_ctrl_c_as_the_worker_pool_starts_still_exits_130():
    """The campaign's first full run found 2 of 100 builds killed by the signal (exit -2) after
    printing their line, both interrupted at 0.5-0.6 s, as the worker pool starts (reproduced:
    11 of 30 at 0.4-0.8 s): a Ctrl-C still pending when the interpreter's finalization put SIGINT
    back to its default action. Ten such moments, every one exit 130."""
    import tempfile
    from pathlib import Path

    codes = []
    for k in range(10):
        with tempfile.TemporaryDirectory() as tmp:
            t = interrupts.run_trial(Path(tmp), "hamiltonian", 0.45 + 0.02 * k, None)
        if not t.finished_first:
            codes.append((t.returncode, t.one_line, t.traceback))
    assert codes and all(c == (130, True, False) for c in codes), codes


def test_the_campaign_report_counts_each_outcome():
    """The report's counts, on made-up trials (no process started)."""
    ok = "linearize: 100 models\nbankc: interrupted\n"
    trials = [interrupts.Trial("sdp", 1.0, None, 130, 0.2, 0.3, 2, [], ok, "previous bank"),
              interrupts.Trial("sdp", 9.0, 0.1, 130, 0.2, 0.3, 2, [], ok, "new bank", second_sent=True),
              interrupts.Trial("sdp", 2.0, None, 130, None, None, 2, [(7, 1)], ok + "Traceback\n", "previous bank"),
              interrupts.Trial("hamiltonian", 60.0, None, 0, 0.0, 0.0, 2, [], "", "new bank")]
    res = interrupts.Campaign(4, 0, {"sdp": (10.0, "d"), "hamiltonian": (5.0, "e")}, trials)
    text = res.report()
    row = next(ln.split() for ln in text.splitlines() if ln.startswith("sdp "))
    # solver trials ended-first interrupted exit-130 one-line with-orphans gone<=2s ... previous new damaged temp
    assert row[:8] == ["sdp", "3", "0", "3", "3", "2", "1", "2"], text
    assert row[-4:] == ["2", "1", "0", "0"], text
    assert next(ln for ln in text.splitlines() if ln.startswith("hamiltonian ")).split()[1:4] == ["1", "1", "0"]
    assert "1 delivered (of 1 trials that had one" in text and "trials outside the promise: 1" in text


def test_call_interruptibly_returns_raises_and_takes_ctrl_c_before_the_call_ends():
    """A Ctrl-C during a long C call that releases the GIL and never checks for signals (here
    PBKDF2 in OpenSSL; HiGHS in the exact reduction) is raised in the main thread while the
    call still runs; called directly, the same Ctrl-C would wait for it to return."""
    import hashlib
    import signal
    import threading

    from bankc.interrupts import call_interruptibly

    assert call_interruptibly(divmod, 7, 2) == (3, 1)
    with pytest.raises(ZeroDivisionError):
        call_interruptibly(divmod, 1, 0)
    finished = threading.Event()

    def long_call():
        hashlib.pbkdf2_hmac("sha256", b"x", b"salt", 3_000_000)  # ~1-2 s in C, GIL released
        finished.set()

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    timer = threading.Timer(0.2, lambda: signal.raise_signal(signal.SIGINT))
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            call_interruptibly(long_call)
        assert not finished.is_set()  # taken while the call was still running ...
        assert finished.wait(30.0)    # ... in its own thread, which then ran to its end
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, previous)
