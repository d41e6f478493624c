"""Issue 7, items 5 and 8: absurd configs end ``bankc build`` cleanly (exit 2, the field named,
nothing written), valid configs pass, and a build gives the same content digest whatever the
process, hash seed, time zone and job count.

The large runs: ``python -m tests.stress.configs`` and ``python -m tests.stress.determinism``.
"""

from __future__ import annotations

from pathlib import Path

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
    tiny_valid_configs,
    to_toml,
    valid_configs,
)
from typer.testing import CliRunner

from bankc.compile.config import parse_config
from bankc.errors import ConfigError

from helpers.configs import default_config, dump_toml, with_overrides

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


@pytest.mark.slow  # hundreds of configs: the slow set (README)
@fast(1000)
@given(invalid_cases())
def test_invalid_config_is_refused_naming_the_field(case):
    outcome, detail = check_invalid(case)
    assert outcome == "rejected", detail


@pytest.mark.slow  # hundreds of configs: the slow set (README)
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


@pytest.mark.slow  # hundreds of configs: the slow set (README)
@fast(400)
@given(valid_configs())
def test_valid_config_is_accepted_and_keeps_its_values(d):
    outcome, detail = check_valid(d)
    assert outcome == "accepted", detail


@settings(max_examples=2, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tiny_valid_configs())
def test_valid_config_builds_a_bank_that_flies(tmp_path_factory, d):
    """Two real builds of drawn valid configs (a few operating points): exit 0, a bank that
    loads, and a step with a finite torque inside its bounds."""
    from bankc.cli import app
    from bankc.runtime import MMPC, load_bank

    tmp = tmp_path_factory.mktemp("valid")
    cfg = tmp / "cfg.toml"
    cfg.write_text(to_toml(d))
    res = runner.invoke(app, ["build", str(cfg), "-o", str(tmp / "out.h5"), "--jobs", "1", "--quiet"])
    assert res.exit_code == 0, res.output
    bank = load_bank(tmp / "out.h5")
    u = MMPC(bank).step(np.zeros(6), np.array([0.1, -0.1, 0.2])).u
    assert np.all(np.isfinite(u)) and np.all((u >= bank.u_min) & (u <= bank.u_max))


def test_near_singular_inertia_builds_a_loadable_bank(tmp_path):
    """A valid config (inertia symmetric positive definite, smallest eigenvalue 1.3e-10 kg m^2):
    the build exits 0, and the bank must then load (found by the campaign: the reader compared K0,
    a solve with H of cond 4.5e11, with a tolerance blind to cond(H) and refused the bank)."""
    from bankc.compile.pipeline import build_bank
    from bankc.runtime import load_bank

    J = [[1.440341338636187e-06, 3.8018721185529815e-06, 7.748722502350243e-07],
         [3.8018721185529815e-06, 1.0446634074732893e-05, -1.894139798875455e-07],
         [7.748722502350243e-07, -1.894139798875455e-07, 1.2589391039627954e-05]]
    d = {"vehicle": {"mass": 1.0, "inertia": J, "arm_length": 1.0, "k_thrust": 1e-09,
                     "k_torque": 1e-10, "rotor_speed_max": 49572.24477971518},
         "envelope": {"points_deg": [[0.0, 0.0]]}, "gap": {"solver": "hamiltonian"}}
    build_bank(to_toml(d), tmp_path / "b.h5", progress=False)
    load_bank(tmp_path / "b.h5")


# --- item 8: determinism ------------------------------------------------------------------------


def test_separate_processes_with_other_hash_seeds_time_zones_and_jobs_give_one_digest(tmp_path):
    """Three `bankc build` processes of a 4 x 3 grid (PYTHONHASHSEED 0 / 12345 / random, three
    time zones, --jobs 1 / 2 / 3): one content digest, equal to a plain-h5py recomputation, and
    it covers the gap matrix and the QPs but not the build time."""
    from stress import determinism

    cfg = tmp_path / "small.toml"
    cfg.write_text(dump_toml(with_overrides(default_config(), {
        "envelope.roll_count": 4, "envelope.pitch_count": 3, "gap.solver": "hamiltonian"})))
    rows = determinism.run(str(cfg), determinism.VARIANTS[:3], timeout=300)
    assert len({r["stored"] for r in rows}) == 1
    assert all(r["recomputed"] == r["stored"] for r in rows)
    items = set(rows[0]["items"])  # the file's own content_digest_items
    assert {"/gap/matrix", "/controllers/H", "/provenance/config_toml"} <= items
    assert "/provenance@created_utc" not in items


def test_dare_without_a_weight_on_every_angle_is_refused_naming_q():
    """Found by the valid-config builds: a rank-1 PSD Q with P = "dare" passed validation and
    then failed in the DARE (exit 1). Such a Q leaves an attitude integrator undetectable, so
    no stabilizing solution exists: validation refuses it, naming mpc.Q."""
    import json

    d = json.loads((Path(__file__).parent / "fixtures" / "dare-rank1-q.json").read_text())
    with pytest.raises(ConfigError, match="angle block") as info:
        parse_config(d)
    assert info.value.path == "mpc.Q"
    d["mpc"]["P"] = [1.0] * 6  # the same Q with an explicit P is a valid config
    parse_config(d)


@pytest.mark.parametrize("rates", [0.0, 1.0])
def test_dare_with_every_angle_weighted_builds_a_stabilizing_terminal_cost(rates):
    """The other side of that rule: angle weights alone (the rate block may be 0) give a DARE
    solution whose LQR gain makes every eigenvalue of A - B K lie inside the unit circle, at
    hover and at (50, -70) deg."""
    from bankc.compile.condense import terminal_weight
    from bankc.quadrotor import jacobians, zoh

    d = base_config("tuned")
    d["mpc"]["Q"] = [1e-6, 2.0, 1.0, rates, rates, rates]
    cfg = parse_config(d)
    for roll, pitch in ((0.0, 0.0), (50.0, -70.0)):
        A, B = zoh(*jacobians(np.radians(roll), np.radians(pitch), cfg.vehicle.inertia), cfg.sample_time)
        R = cfg.mpc.R
        S = terminal_weight(A, B, cfg.mpc.Q_weighted, R, "dare")
        K = np.linalg.solve(R + B.T @ S @ B, B.T @ S @ A)
        assert np.abs(np.linalg.eigvals(A - B @ K)).max() < 1.0
