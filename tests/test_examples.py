"""The worked example of the README runs top to bottom: build, review, simulate, fly."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_own_vehicle_example_runs_top_to_bottom(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    # no --out: the bank lands in own-vehicle/ of the current folder, where the user finds it
    res = subprocess.run([sys.executable, str(ROOT / "examples" / "own_vehicle.py"), "--quick"],
                         capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr
    out = res.stdout
    assert "operating points ->" in out and "controllers" in out       # built and reviewed
    assert "MMPC" in out and "LMPC" in out and "phi [deg]" in out      # simulated
    assert "flew 1.5 s" in out                                          # flown in a loop
    bank = tmp_path / "own-vehicle" / "own.h5"
    assert bank.is_file()
    for i in range(1, 5):  # each stage announced and timed, the bank's place said at the end
        assert f"[{i}/4]" in out and f"[{i}/4] done in" in out
    assert f"the bank: {bank.resolve()}" in out
