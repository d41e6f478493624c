"""Issue 13 acceptance, suite size: the writer-fault campaign of ``tests/stress/writer_faults.py``
through typer's CliRunner (every scene that runs in-process) and through real ``bankc build``
processes (the scenes the issue names, and the file-size limit, which needs a process).
Counts: 0 files damaged that the build was not asked to write, 0 temporary files left, 0
tracebacks, every exit code as promised, every exit 2 before the stage log started.

The large run: ``python -m tests.stress.writer_faults``."""

from __future__ import annotations

import pytest
from stress import writer_faults as wf
from typer.testing import CliRunner

from bankc.compile import write as write_mod


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return wf.reference_bank(tmp_path_factory.mktemp("reference"))


def _scene(name):
    (scene,) = [s for s in wf.SCENES if s.name == name]
    if not wf.can_run(scene):
        pytest.skip("needs root")
    return scene


@pytest.mark.slow  # a campaign: the slow set (README)
def test_every_fault_through_the_cli_runner(reference, tmp_path):
    runner = CliRunner()
    scenes = [s for s in wf.SCENES if wf.can_run(s) and s.needs != "process"]
    outcomes = [wf.run_scene(s, tmp_path, *reference, runner=runner) for s in scenes]
    report = wf.report(outcomes, "CliRunner")
    assert all(o.handled for o in outcomes), report
    assert sum(len(o.damaged) + len(o.temp_left) + len(o.stray) for o in outcomes) == 0, report
    assert not any(o.traceback for o in outcomes), report
    codes = {o.code for o in outcomes}
    assert codes == {0, 1, 2}, report  # builds, failed writes and refusals were all reached
    # every scene where the output cannot be used is refused before any stage ran
    assert all(not o.started_work for o in outcomes if o.code == 2), report


@pytest.mark.parametrize("name", [
    "read-only folder, new name", "directory with a file", "empty path", "FIFO",
    "symlink to an unrelated file", "input config", "file-size limit (RLIMIT_FSIZE 64 KiB)",
    "disk full (ENOSPC injected)", "glob: bank[v2].h5",
])
def test_fault_in_a_real_bankc_build_process(reference, tmp_path, name):
    out = wf.run_scene(_scene(name), tmp_path, *reference)
    assert out.handled, wf.report([out], "process")
    assert out.code == out.scene.expect and not out.traceback


def test_the_campaign_sees_damage_and_wrong_exit_codes(reference, tmp_path, monkeypatch):
    """The harness can fail: with the output checks disabled and the old unescaped glob
    cleanup, the FIFO is replaced (exit 0, promised 2) and another bank's leftover is
    deleted (a damaged file)."""
    import os

    def old_cleanup(target):
        for p in target.parent.glob(f".{target.name}.*.tmp"):
            os.unlink(p)
        return []

    monkeypatch.setattr(write_mod, "check_output", lambda path, **kw: write_mod.Path(path))
    monkeypatch.setattr(write_mod, "remove_stale_temp_files", old_cleanup)
    runner = CliRunner()
    fifo = wf.run_scene(_scene("FIFO"), tmp_path, *reference, runner=runner)
    globbed = wf.run_scene(_scene("glob: bank[v2].h5"), tmp_path, *reference, runner=runner)
    assert not fifo.handled and fifo.code == 0
    assert not globbed.handled and globbed.damaged
