"""The worked example of the README runs top to bottom: build, review, simulate, fly."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_own_vehicle_example_runs_top_to_bottom(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    res = subprocess.run([sys.executable, str(ROOT / "examples" / "own_vehicle.py"), "--quick",
                          "--out", str(tmp_path)], capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    out = res.stdout
    assert "operating points ->" in out and "controllers" in out       # built and reviewed
    assert "MMPC" in out and "LMPC" in out and "phi [deg]" in out      # simulated
    assert "flew 1.5 s" in out                                          # flown in a loop
    assert (tmp_path / "own.h5").is_file()
