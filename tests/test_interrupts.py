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
