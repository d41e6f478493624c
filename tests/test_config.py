"""Stage 1: every bad input is refused with a ConfigError naming the field; nothing is written."""

import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from bankc.cli import app
from bankc.compile.config import default_config_text, load_config, parse_config
from bankc.errors import ConfigError

from helpers.configs import DELETE, default_config, dump_toml, with_overrides

ROOT = Path(__file__).resolve().parents[1]


def _with(path, value):
    return with_overrides(default_config(), {path: value})


BAD = [
    ("vehicle.mass", 0.0, "> 0"),
    ("vehicle.mass", -1.0, "> 0"),
    ("vehicle.arm_length", 0.0, "> 0"),
    ("vehicle.arm_length", -0.2, "> 0"),
    ("vehicle.inertia", [0.02, -0.01, 0.03], "positive definite"),
    ("vehicle.inertia", [[0.02, 0.03, 0], [0.03, 0.02, 0], [0, 0, 0.03]], "positive definite"),
    ("vehicle.inertia", [[0.02, 0.001, 0], [0.0, 0.02, 0], [0, 0, 0.03]], "symmetric"),
    ("vehicle.inertia", [0.02, 0.03], "expected 3"),
    ("vehicle.k_thrust", math.nan, "finite"),
    ("vehicle.k_torque", math.inf, "finite"),
    ("vehicle.rotor_speed_max", 100.0, "cannot hover"),
    ("mpc.R", [1.0, 0.0, 1.0], "positive definite"),
    ("mpc.R", [1.0, -1.0, 1.0], "positive definite"),
    ("mpc.Q", [10.0, 10, -1, 150, 150, 150], "positive semidefinite"),
    ("mpc.Q", [[1.0 if i == j else (0.5 if (i, j) == (0, 1) else 0.0) for j in range(6)] for i in range(6)], "symmetric"),
    ("mpc.P", [10.0, 10, 10, 150, 150, -150], "positive semidefinite"),
    ("mpc.P", "riccati", "wrong type"),
    ("mpc.horizon", 0, "[1, 200]"),
    ("mpc.horizon", -3, "[1, 200]"),
    ("mpc.horizon", 2.5, "wrong type"),
    ("gap.threshold", 0.0, "(0, 1)"),
    ("gap.threshold", 1.0, "(0, 1)"),
    ("gap.threshold", 1.5, "(0, 1)"),
    ("gap.threshold", math.nan, "finite"),
    ("gap.solver", "magic", "must be one of"),
    ("gap.metric", "l2", "must be one of"),
    ("envelope.roll_count", 0, ">= 1"),
    ("envelope.pitch_count", -1, ">= 1"),
    ("envelope.pitch_count", 2.5, "wrong type"),
    ("envelope.roll_count", 3.0, "integer"),
    ("envelope.pitch_deg", [-90.0, 45.0], "singular"),
    ("envelope.pitch_deg", [-45.0, 90.0], "singular"),
    ("envelope.pitch_deg", [-45.0, 95.0], "singular"),
    ("envelope.roll_deg", [-200.0, 45.0], "[-180, 180]"),
    ("envelope.roll_deg", [45.0, -45.0], "min must not exceed max"),
    ("envelope.roll_deg", [-45.0, math.inf], "finite"),
    ("model.sample_time", 0.0, "> 0"),
    ("model.sample_time", -0.004, "> 0"),
    ("switching.lam", 1.5, "[0, 1]"),
    ("switching.lam", -0.1, "[0, 1]"),
    ("switching.mode", "blend", "must be one of"),
    ("vehicle.torque_limits", "polytope", "must be one of"),
    ("vehicle.torque_limits", 1, "must be one of"),
    ("vehicle.mass", "heavy", "wrong type"),
    ("vehicle.wings", 2, "unknown key"),
    ("mpc.Qf", [1.0], "unknown key"),
    ("vehicle.mass", DELETE, "required"),
]


@pytest.mark.parametrize("path,value,needle", BAD, ids=[f"{p}={v!r}"[:40] for p, v, _ in BAD])
def test_bad_field_is_named(path, value, needle):
    with pytest.raises(ConfigError) as info:
        parse_config(_with(path, value))
    msg = str(info.value)
    assert info.value.path.startswith(path.rsplit(".", 1)[0]), msg
    if needle != "unknown key":
        assert info.value.path.startswith(path), msg
    assert needle in msg, msg


def test_unknown_top_level_section():
    d = default_config()
    d["solver"] = {"x": 1}
    with pytest.raises(ConfigError, match="unknown key") as info:
        parse_config(d)
    assert info.value.path == "solver"


def test_points_list_refuses_singular_pitch_and_duplicates():
    d = default_config()
    d["envelope"] = {"points_deg": [[0.0, 0.0], [10.0, 90.0]]}
    with pytest.raises(ConfigError, match="singular") as info:
        parse_config(d)
    assert info.value.path == "envelope.points_deg[1][1]"
    d["envelope"] = {"points_deg": [[0.0, 0.0], [0.0, 0.0]]}
    with pytest.raises(ConfigError, match="distinct"):
        parse_config(d)


def test_toml_syntax_error_and_unreadable_file(tmp_path):
    with pytest.raises(ConfigError, match="not valid TOML"):
        parse_config("[vehicle\nmass = 1")
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "nope.toml")


def test_default_is_the_paper_and_the_example_is_the_same_file():
    assert (ROOT / "examples" / "paper.toml").read_text() == default_config_text()
    cfg = load_config()
    v = cfg.vehicle
    assert (v.mass, v.arm_length, v.k_thrust, v.k_torque) == (0.65, 0.225, 1.22e-5, 6.89e-5)
    np.testing.assert_array_equal(np.diag(v.inertia), [0.021, 0.023, 0.032])
    assert cfg.mpc.horizon == 5 and cfg.gap.threshold == 0.2 and cfg.switching.lam == 0.5
    np.testing.assert_array_equal(np.diag(cfg.mpc.Q), [10, 10, 10, 150, 150, 150])
    np.testing.assert_array_equal(cfg.mpc.R, np.eye(3))
    assert cfg.sample_time == 0.004
    assert cfg.envelope.roll_count * cfg.envelope.pitch_count == 100


def test_to_toml_round_trips():
    cfg = load_config()
    again = parse_config(cfg.to_toml())
    assert again.to_toml() == cfg.to_toml()


def _vehicle(**changes):
    return parse_config(_with_all({f"vehicle.{k}": v for k, v in changes.items()})).vehicle


def _with_all(changes):
    """The default config with {"table.key": value} set; DELETE of an absent key is a no-op."""
    d = default_config()
    present = {k: v for k, v in changes.items() if v is not DELETE or k.split(".")[1] in d[k.split(".")[0]]}
    return with_overrides(d, present)


def test_torque_bounds_through_the_mixer():
    h = 0.65 * 9.81 / (4 * 1.22e-5)  # hover Omega^2
    up, down = 700.0**2 - h, h
    d = min(up, down)
    # "box": one axis at a time, the pair moves by +-d in Omega^2
    box = _vehicle(torque_limits="box")
    np.testing.assert_allclose(box.torque_limits(), [2 * 0.225 * 1.22e-5 * d] * 2 + [4 * 6.89e-5 * d])
    assert box.torque_polytope()[0].shape == (4, 3)  # the rotor rows come with every kind
    # "mixer" (the default): the outer box of the rotor polytopes of every producible thrust,
    # reached at mid-range level (w_max - w_min) / 2: roll/pitch 2 l kT of that (rotor 2 at
    # w_max, rotor 4 at w_min), yaw 4 kQ of it (both pairs moved by it)
    v = load_config().vehicle
    assert v.torque_limits_kind == "mixer"
    half = 0.5 * 700.0**2
    np.testing.assert_allclose(v.torque_limits(), [2 * 0.225 * 1.22e-5 * half] * 2 + [4 * 6.89e-5 * half])


def _toml_with_vehicle(vehicle):
    """The default config with this vehicle, as stored TOML (round trip)."""
    from dataclasses import replace

    return replace(load_config(), vehicle=vehicle).to_toml()


def _eq3(omega_sq, v):
    """Eq. 3: torque of the rotor speeds squared (4,) -> (3,)."""
    w1, w2, w3, w4 = omega_sq
    lkT = v.arm_length * v.k_thrust
    return np.array([lkT * (w2 - w4), lkT * (w3 - w1), v.k_torque * (-w1 + w2 - w3 + w4)])


@pytest.mark.parametrize("config", ["paper", "tuned", "slow-rotors"])
def test_rotor_rows_are_the_inverse_of_eq3(config, rng):
    """Closed form of the polytope against eq. 3 itself: every torque the rotors make at hover
    thrust satisfies the rows, the rows map it back to the rotor speeds, and a torque just
    outside (a face pushed out by 1e-6) violates one."""
    if config == "paper":
        v = load_config().vehicle
    elif config == "tuned":
        v = load_config(ROOT / "examples" / "tuned.toml").vehicle
    else:  # hover above mid-range of Omega^2 (up < down) and a minimum speed
        v = _vehicle(rotor_speed_min=200.0, rotor_speed_max=450.0, k_torque=2e-7)
    G, lo, hi = v.torque_polytope()
    assert G.shape == (4, 3) and lo.shape == hi.shape == (4,)
    np.testing.assert_allclose(np.linalg.norm(G, axis=1), 1.0, rtol=0, atol=1e-15)
    h = v.hover_rotor_speed_sq
    dmin, dmax = v.rotor_speed_min**2 - h, v.rotor_speed_max**2 - h
    norm = math.hypot(1 / (2 * v.arm_length * v.k_thrust), 1 / (4 * v.k_torque))
    inside = 0
    while inside < 300:
        delta = rng.uniform(dmin, dmax, 4)
        delta -= delta.mean()  # hover thrust kept
        if not np.all((delta >= dmin) & (delta <= dmax)):
            continue
        inside += 1
        tau = _eq3(h + delta, v)
        g = G @ tau
        assert np.all(g >= lo - 1e-12) and np.all(g <= hi + 1e-12)
        np.testing.assert_allclose(g * norm, delta, rtol=0, atol=1e-9 * h)  # exactly the inverse
    # a torque on a face (one rotor at a limit), pushed out by 1e-6, violates a row
    for i in range(4):
        for limit in (dmin, dmax):
            for _ in range(5):
                delta = rng.uniform(0.3 * dmin, 0.3 * dmax, 4)
                others = [j for j in range(4) if j != i]
                delta[i] = limit
                delta[others] -= (delta.sum()) / 3.0
                if not np.all((delta >= dmin) & (delta <= dmax)):
                    continue
                tau = _eq3(h + delta, v)
                g = G @ tau
                assert np.all(g >= lo - 1e-12) and np.all(g <= hi + 1e-12)
                g_out = G @ (tau * (1.0 + 1e-6))
                assert np.any(g_out > hi + 1e-9) or np.any(g_out < lo - 1e-9)


@pytest.mark.parametrize("config", ["paper", "tuned", "slow-rotors", "lopsided"])
def test_mixer_box_is_the_extent_of_the_polytope_over_every_thrust(config):
    """The box of mode "mixer" equals the largest torque on each axis the rotors make at any
    thrust: linear programs over (tau, level L) with the rotor speeds of eq. 3 in their limits."""
    from scipy.optimize import linprog

    v = {"paper": lambda: load_config().vehicle,
         "tuned": lambda: load_config(ROOT / "examples" / "tuned.toml").vehicle,
         "slow-rotors": lambda: _vehicle(rotor_speed_min=200.0, rotor_speed_max=450.0),
         "lopsided": lambda: _vehicle(rotor_speed_min=300.0, rotor_speed_max=900.0)}[config]()
    k, q = 1 / (2 * v.arm_length * v.k_thrust), 1 / (4 * v.k_torque)
    # w_i = L + delta_i, delta = D tau (eq. 3 inverted by hand), variables [tau_x, tau_y, tau_z, L]
    A = np.array([[0, -k, -q, 1], [k, 0, q, 1], [0, k, -q, 1], [-k, 0, q, 1]], dtype=float)
    A_ub = np.vstack([A, -A])
    b_ub = np.concatenate([np.full(4, v.rotor_speed_max**2), np.full(4, -v.rotor_speed_min**2)])
    for j in range(3):
        for sign in (1.0, -1.0):
            res = linprog(-sign * np.eye(4)[j], A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * 4,
                          method="highs")
            assert res.status == 0
            assert sign * res.x[j] == pytest.approx(v.torque_limits()[j], rel=1e-9)


def test_torque_limits_key_and_explicit_bounds():
    assert _vehicle(torque_limits="box").torque_limits_kind == "box"
    # explicit bounds: that box (with the rotor rows), whether the key says "box" or is left out
    for kind in ("box", DELETE):
        tb = _vehicle(torque_bounds=[0.5, 0.5, 0.1], torque_limits=kind)
        assert tb.torque_limits_kind == "box"
        np.testing.assert_array_equal(tb.torque_limits(), [0.5, 0.5, 0.1])
        assert tb.torque_polytope()[0].shape == (4, 3)
        assert parse_config(_toml_with_vehicle(tb)).vehicle.torque_limits_kind == "box"
    # explicit bounds with an explicit "mixer" contradict each other (the paper config says "mixer")
    with pytest.raises(ConfigError, match="cannot be combined") as info:
        _vehicle(torque_bounds=[0.5, 0.5, 0.1])
    assert info.value.path == "vehicle.torque_limits"
    # the key is always in the stored config
    assert 'torque_limits = "mixer"' in load_config().to_toml()
    assert 'torque_limits = "box"' in parse_config(_with("vehicle.torque_limits", "box")).to_toml()


runner = CliRunner()


@pytest.mark.parametrize("path,value,needle", BAD[::4])
def test_cli_exit_2_and_nothing_written(tmp_path, path, value, needle):
    import json

    d = _with(path, value)
    cfg = tmp_path / "bad.toml"
    cfg.write_text(dump_toml(d))
    out = tmp_path / "bank.h5"
    res = runner.invoke(app, ["build", str(cfg), "-o", str(out), "--quiet"])
    assert res.exit_code == 2, res.output
    assert path.split(".")[0] in res.output
    assert list(tmp_path.iterdir()) == [cfg]
    json.dumps(d, default=str)


def test_cli_output_in_missing_folder(tmp_path):
    res = runner.invoke(app, ["build", "-o", str(tmp_path / "missing" / "b.h5"), "--quiet"])
    assert res.exit_code == 2
    assert "output" in res.output and "does not exist" in res.output
    assert not (tmp_path / "missing").exists()


def test_cli_bad_override(tmp_path):
    res = runner.invoke(app, ["build", "-o", str(tmp_path / "b.h5"), "--threshold", "1.5", "--quiet"])
    assert res.exit_code == 2 and "gap.threshold" in res.output
    res = runner.invoke(app, ["build", "-o", str(tmp_path / "b.h5"), "--jobs", "0", "--quiet"])
    assert res.exit_code == 2 and "--jobs" in res.output
    assert list(tmp_path.iterdir()) == []


def test_switching_rules_are_the_formats():
    """The config schema's modes and the lambda check say what the bank format says
    (bankc.format.SWITCHING_MODES, LAM_RANGE), the one place the runtime reads them from."""
    import json

    from bankc import format as fmt
    from bankc.compile.config import config_schema

    sw = config_schema()["properties"]["switching"]["properties"]
    assert tuple(sw["mode"]["enum"]) == fmt.SWITCHING_MODES
    lo, hi = fmt.LAM_RANGE
    for lam, ok in ((lo, True), (hi, True), (lo - 1e-12, False), (hi + 1e-12, False)):
        if ok:
            assert parse_config(_with("switching.lam", lam)).switching.lam == lam
        else:
            with pytest.raises(ConfigError, match="switching.lam"):
                parse_config(_with("switching.lam", lam))
    assert json.loads((ROOT / "schemas" / "build-config.schema.json").read_text()) == config_schema()


def test_a_config_that_validates_builds_a_grid_and_pitch_the_reader_accepts():
    """Two configs hypothesis found that passed validation but built banks the reader refused:
    an operating pitch 2e-14 deg short of 90 (QP Hessian 1.9e29) and roll values closer than
    the format's grid spacing. Both are config errors now, naming the field."""
    from bankc.format import MIN_GRID_SPACING

    with pytest.raises(ConfigError, match="singular") as info:
        parse_config(_with("envelope", {"points_deg": [[0.0, 89.99999999999997]]}))
    assert info.value.path == "envelope.points_deg[0][1]"
    with pytest.raises(ConfigError, match="singular") as info:
        parse_config(_with("envelope.pitch_deg", [-10.0, 89.5]))
    assert info.value.path == "envelope.pitch_deg[1]"
    assert parse_config(_with("envelope.pitch_deg", [-89.0, 89.0])).envelope.pitch_deg == (-89.0, 89.0)
    width = np.rad2deg(MIN_GRID_SPACING)  # two values exactly at the spacing pass, closer fail
    ok = parse_config(_with_all({"envelope.roll_deg": [0.0, width * 1.01], "envelope.roll_count": 2}))
    assert ok.envelope.roll_count == 2
    with pytest.raises(ConfigError, match="rad apart") as info:
        parse_config(_with_all({"envelope.roll_deg": [0.0, width * 0.99], "envelope.roll_count": 2}))
    assert info.value.path == "envelope.roll_count"
