"""Issue 13: the compiler times the runtime's step on the compiled bank and warns when the
median exceeds Ts (never refusing: the flight computer may be faster). No timing threshold
here: the clock is replaced by one whose every step lasts a chosen time."""

from __future__ import annotations

import itertools
import json

import pytest
from typer.testing import CliRunner

from bankc.cli import app
from bankc.compile import steptime
from bankc.compile.pipeline import build_bank
from bankc.errors import ConfigError
from bankc.runtime import load_bank

from helpers.configs import default_config, dump_toml, with_overrides

TINY_CONFIG = with_overrides(default_config(), {
    "envelope.roll_count": 3, "envelope.pitch_count": 2, "gap.solver": "hamiltonian"})
TINY = dump_toml(TINY_CONFIG)


def _clock(step_seconds: float):
    """A clock that advances ``step_seconds`` between two calls: every timed step lasts that."""
    ticks = itertools.count()
    return lambda: next(ticks) * step_seconds


@pytest.mark.parametrize("step_s, warned", [(0.005, True), (0.001, False)])
def test_a_step_slower_than_ts_is_a_warning_not_a_refusal(tmp_path, monkeypatch, step_s, warned):
    monkeypatch.setattr(steptime, "_timer", _clock(step_s))
    res = build_bank(TINY, tmp_path / "b.h5", progress=False)
    assert res.step_time.median == pytest.approx(step_s) and res.step_time.p99 == pytest.approx(step_s)
    assert res.step_time.steps == steptime.STEPS
    slow = [w for w in res.warnings if "MMPC step" in w]
    assert bool(slow) == warned
    if warned:
        assert slow == [f"one MMPC step takes 5000 us (median of {steptime.STEPS} on this machine; p99 5000 us), "
                        "more than the sample time Ts = 4000 us: the horizon N = 5 with "
                        f"{len(res.controllers)} controllers cannot run at 1/Ts here"]
    assert load_bank(res.path).content_digest == res.content_digest  # written all the same
    s = res.summary()
    assert s["step_median_s"] == pytest.approx(step_s) and s["sample_time_s"] == 0.004


def test_the_cli_prints_the_step_time_always_and_the_warning_in_text_and_json(tmp_path, monkeypatch):
    monkeypatch.setattr(steptime, "_timer", _clock(0.005))
    cfg = tmp_path / "c.toml"
    cfg.write_text(TINY)
    runner = CliRunner()
    res = runner.invoke(app, ["build", str(cfg), "-o", str(tmp_path / "a.h5"), "--jobs", "1"])
    assert res.exit_code == 0, res.output
    assert "step time         median 5000 us, p99 5000 us on this machine, stress test" in res.stdout
    assert "WARNING           one MMPC step takes 5000 us" in res.stdout
    res = runner.invoke(app, ["build", str(cfg), "-o", str(tmp_path / "b.h5"), "--jobs", "1", "--json"])
    s = json.loads(res.stdout)
    assert s["step_median_s"] == pytest.approx(0.005) and any("MMPC step" in w for w in s["warnings"])


def test_a_compiled_bank_the_runtime_would_refuse_is_not_written(tmp_path, monkeypatch):
    """The build loads what it compiled with the runtime's own checks before writing. Two pitch
    values 1e-5 deg apart (below the format's 1e-6 rad grid spacing) used to reach that check;
    the config stage now refuses them, naming the count. To reach the check itself, the
    runtime's Hessian cap is lowered below what the tiny bank holds: the build stops after
    condensing, naming the element, and writes nothing."""
    import bankc.runtime.checks as runtime_checks

    cfg = dump_toml(with_overrides(TINY_CONFIG, {"envelope.pitch_deg": [0.0, 0.00001]}))
    with pytest.raises(ConfigError, match="rad apart") as info:
        build_bank(cfg, tmp_path / "b.h5", progress=False)
    assert info.value.path == "envelope.pitch_count"
    monkeypatch.setattr(runtime_checks, "MAX_HESSIAN", 1e-3)
    with pytest.raises(ConfigError, match=r"would not load .*\[/controllers/H\]"):
        build_bank(TINY, tmp_path / "b.h5", progress=False)
    assert not list(tmp_path.iterdir())
