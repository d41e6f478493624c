"""Issue 7, items 5 and 8: absurd configs end ``bankc build`` cleanly (exit 2, the field named,
nothing written), valid configs pass, and a build gives the same content digest whatever the
process, hash seed, time zone and job count.

The large runs: ``python -m tests.stress.configs`` and ``python -m tests.stress.determinism``.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from stress.configs import (
    base_config,
    check_cli,
    check_invalid,
    check_subprocess,
    check_valid,
    invalid_cases,
    valid_configs,
)
from typer.testing import CliRunner

from bankc.compile.config import parse_config
from bankc.errors import ConfigError

runner = CliRunner()


def fast(n):
    return settings(max_examples=n, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# --- regressions found by the campaign -------------------------------------------------------


def test_rotors_too_slow_to_hover_names_the_minimum_speed():
    """A minimum rotor speed above the hover speed was reported as vehicle.rotor_speed_max."""
    d = base_config("paper")
    d["vehicle"].update(rotor_speed_min=400.0, rotor_speed_max=800.0)  # hover: 361.5 rad/s
    with pytest.raises(ConfigError, match="cannot hover") as info:
        parse_config(d)
    assert info.value.path == "vehicle.rotor_speed_min"
    d["vehicle"].update(rotor_speed_min=0.0, rotor_speed_max=300.0)
    with pytest.raises(ConfigError, match="cannot hover") as info:
        parse_config(d)
    assert info.value.path == "vehicle.rotor_speed_max"


@pytest.mark.parametrize("path,n", [("mpc.Q", 6), ("mpc.R", 3), ("vehicle.inertia", 3)])
@pytest.mark.parametrize("scale", [1e-9, 1.0, 1e6])
def test_matrix_checks_do_not_depend_on_units(path, n, scale):
    """The symmetry and definiteness tolerances were absolute below 1: a tiny weight with a
    0.05 % asymmetry passed as symmetric, and R = 1e-13 I was refused as not definite."""
    sec, key = path.split(".")
    skew = scale * np.eye(n)
    skew[0, 1] = 5e-4 * scale
    d = base_config("tuned")
    d[sec][key] = skew.tolist()
    with pytest.raises(ConfigError, match="symmetric") as info:
        parse_config(d)
    assert info.value.path == path
    d[sec][key] = [1e-4 * scale] * n
    cfg = parse_config(d)
    got = cfg.vehicle.inertia if sec == "vehicle" else getattr(cfg.mpc, key)
    np.testing.assert_array_equal(got, 1e-4 * scale * np.eye(n))
    singular = [scale] * n
    singular[-1] = 1e-14 * scale if key != "Q" else -1e-9 * scale
    d[sec][key] = singular
    with pytest.raises(ConfigError, match="positive") as info:
        parse_config(d)
    assert info.value.path == path


# --- item 5: invalid configs ------------------------------------------------------------------


@fast(1500)
@given(invalid_cases())
def test_invalid_config_is_refused_naming_the_field(case):
    outcome, detail = check_invalid(case)
    assert outcome == "rejected", detail


@fast(300)
@given(invalid_cases())
def test_invalid_config_through_the_cli_exits_2_and_writes_nothing(case):
    outcome, detail = check_cli(case, runner)
    assert outcome == "rejected", detail


@settings(max_examples=3, deadline=None)
@given(invalid_cases())
def test_invalid_config_through_a_real_process(case):
    outcome, detail = check_subprocess(case)
    assert outcome == "rejected", detail


@fast(800)
@given(valid_configs())
def test_valid_config_is_accepted_and_keeps_its_values(d):
    outcome, detail = check_valid(d)
    assert outcome == "accepted", detail
