"""bankc simulate through the CLI, checked against bankc.sim run on independently built controllers."""

import json
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from bankc.cli import app
from bankc.compile.config import parse_config
from bankc.compile.linearize import linearize
from bankc.compile.pipeline import build_bank
from bankc.runtime import LMPC, MMPC, load_bank
from bankc.sim import (
    INDI,
    SMC,
    AttitudeScenario,
    RuntimeController,
    Vehicle,
    prediction_errors_along,
    run,
    scenario_1,
)

from helpers.configs import dump_toml, load_example, with_overrides

# examples/tuned.toml on a 4 x 4 grid over +-60 deg: 16 models, 16 controllers (every grid
# point its own, so scenario 1 switches often), P = DARE (weights differ per controller)
SMALL_CONFIG = with_overrides(load_example("tuned"), {
    "envelope.roll_count": 4, "envelope.pitch_count": 4, "gap.solver": "hamiltonian"})
SMALL = dump_toml(SMALL_CONFIG)
# the first two set points of scenario 1 (3 s each) are exactly `--duration 6`
TWO_SETPOINTS = 6.0

runner = CliRunner()


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    path = tmp_path_factory.mktemp("sim") / "small.h5"
    build_bank(SMALL, path, progress=False)
    return path


@pytest.fixture(scope="module")
def hover(tmp_path_factory):
    """The LMPC's one-point bank, built here from the config text (not from the bank)."""
    text = dump_toml(with_overrides(SMALL_CONFIG, {"envelope": {"points_deg": [[0.0, 0.0]]}}))
    path = tmp_path_factory.mktemp("sim") / "hover.h5"
    build_bank(text, path, progress=False)
    return load_bank(path)


def _invoke(*args):
    return runner.invoke(app, ["simulate", *map(str, args)])


def _one_error_line(res, code=2):
    assert res.exit_code == code, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert "Traceback" not in res.output
    return lines[0]


def _close(a, b, path=""):
    """Recursive comparison of a JSON value with a metrics value (NaN <-> None)."""
    if isinstance(b, dict):
        assert isinstance(a, dict) and set(a) == set(b), (path, set(a) ^ set(b))
        for k in b:
            _close(a[k], b[k], f"{path}/{k}")
    elif isinstance(b, (list, tuple)) and b and isinstance(b[0], dict):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _close(x, y, f"{path}[{i}]")
    elif isinstance(b, str):
        assert a == b, path
    else:
        bb = np.asarray(b, dtype=float)
        aa = np.array(np.asarray(a, dtype=object) if a is not None else None, dtype=object)
        aa = np.where(aa == None, np.nan, aa).astype(float)  # noqa: E711
        assert aa.shape == bb.shape, path
        np.testing.assert_allclose(aa, bb, rtol=1e-9, atol=1e-12, equal_nan=True, err_msg=path)


def _truth_prediction(log, model, vehicle, horizon):
    """RMS / max of the angle and rate error norms after N steps, via bankc.sim directly."""
    err = prediction_errors_along(log, model, vehicle, horizon, stride=horizon)[:, horizon]
    ang = np.linalg.norm(np.degrees(err[:, :3]), axis=1)
    rate = np.linalg.norm(np.degrees(err[:, 3:]), axis=1)
    return {"starts": len(ang), "angle_rms_deg": np.sqrt(np.mean(ang**2)), "angle_max_deg": ang.max(),
            "rate_rms_deg_s": np.sqrt(np.mean(rate**2)), "rate_max_deg_s": rate.max()}


def test_json_equals_bankc_sim_run_on_independently_built_controllers(bank, hover):
    res = _invoke("--bank", bank, "--controllers", "mmpc,lmpc,indi,smc", "--duration", TWO_SETPOINTS,
                  "--mode", "models", "--lam", "0", "--json")
    assert res.exit_code == 0, res.output
    rep = json.loads(res.stdout)

    # truth: the vehicle and bounds from the config text and the bank, plain bankc.sim.run
    cfg = parse_config(SMALL)
    vehicle = Vehicle.from_config(cfg.vehicle)
    b = load_bank(bank)
    scen = AttitudeScenario("attitude", scenario_1().setpoints_deg[:2], scenario_1().hold)
    ctls = [RuntimeController(MMPC(b, mode="models", lam=0.0), "MMPC"),
            RuntimeController(LMPC(hover), "LMPC"),
            INDI(vehicle, b.sample_time, u_min=b.u_min, u_max=b.u_max),
            SMC(vehicle, b.sample_time, u_min=b.u_min, u_max=b.u_max)]
    truth = run(scen, ctls, vehicle=vehicle)

    assert rep["controllers"] == ["MMPC", "LMPC", "INDI", "SMC"]
    assert rep["mode"] == "models" and rep["lam"] == 0.0 and rep["duration_s"] == TWO_SETPOINTS
    assert rep["horizon"] == b.horizon and rep["n_controllers"] == b.n_controllers == 16
    for name in rep["controllers"]:
        got, want = rep["metrics"][name], truth.metrics[name]
        assert set(got) == set(want)
        timing = {"compute_ms_median", "compute_ms_p99"}
        _close({k: v for k, v in got.items() if k not in timing},
               {k: v for k, v in want.items() if k not in timing}, name)
        assert all(got[k] > 0 for k in timing)
    # scored where it matters: two set points, each settled by every controller
    assert [len(rep["metrics"][n]["segments"]) for n in rep["controllers"]] == [2] * 4

    # prediction errors: MMPC's selected model, which must serve a nearest grid point (numpy
    # distances; at exact ties, e.g. hover on this grid, the logged choice among them), and
    # LMPC's hover model
    ops, N = np.asarray(b.operating_points), b.horizon
    log = truth.logs["MMPC"]
    logged = log.info["controller"].astype(int)

    def nearest(x):
        k = int(np.flatnonzero(np.all(log.x == x, axis=1))[0])
        d = np.sum((ops - x[:2]) ** 2, axis=1)
        candidates = set(b.assignment[d <= d.min() + 1e-12].tolist())
        assert logged[k] in candidates, (k, candidates, logged[k])
        return b.A[logged[k]], b.B[logged[k]]

    want = {"MMPC": ("selected", nearest), "LMPC": ("hover", (hover.A[0], hover.B[0]))}
    for name, (label, model) in want.items():
        got = rep["prediction"][name]
        assert got.pop("model") == label
        _close(got, _truth_prediction(truth.logs[name], model, vehicle, N), name)
    assert rep["prediction"]["INDI"] is None and rep["prediction"]["SMC"] is None


def test_selected_model_predicts_better_than_hover_off_hover(bank, hover):
    """On the same off-hover states and torques the nearest model beats the hover model."""
    b = load_bank(bank)
    vehicle = Vehicle.from_config(parse_config(SMALL).vehicle)
    scen = AttitudeScenario("tilt", ((50.0, 40.0, 0.0),), hold=1.0)
    log = run(scen, [RuntimeController(MMPC(b), "MMPC")], vehicle=vehicle).logs["MMPC"]
    ops = np.asarray(b.operating_points)

    def nearest(x):
        c = b.assignment[int(np.argmin(np.sum((ops - x[:2]) ** 2, axis=1)))]
        return b.A[c], b.B[c]

    late = slice(150, None)  # settled near (50, 40) deg
    sel = prediction_errors_along(log, nearest, vehicle, b.horizon)[late, b.horizon, :3]
    hov = prediction_errors_along(log, (hover.A[0], hover.B[0]), vehicle, b.horizon)[late, b.horizon, :3]
    assert np.linalg.norm(sel) < 0.5 * np.linalg.norm(hov)


def test_lmpc_bank_is_the_exact_hover_model_with_the_same_settings(bank, tmp_path):
    from bankc.sim.evaluate import hover_bank, load_evaluation_bank

    ev = load_evaluation_bank(bank)
    h = hover_bank(ev.config, tmp_path)
    np.testing.assert_array_equal(h.operating_points, [[0.0, 0.0]])
    lin = linearize(np.zeros((1, 2)), np.diag([0.021, 0.023, 0.032]), 0.004)
    np.testing.assert_allclose(h.A[0], lin.A[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(h.B[0], lin.B[0], rtol=0, atol=1e-12)
    assert (h.horizon, h.sample_time) == (ev.bank.horizon, ev.bank.sample_time)
    np.testing.assert_array_equal(h.Q[0], ev.bank.Q[0])
    np.testing.assert_array_equal(h.R[0], ev.bank.R[0])
    for name in ("u_min", "u_max", "input_rows", "input_min", "input_max"):
        np.testing.assert_array_equal(getattr(h, name), getattr(ev.bank, name), err_msg=name)


def test_baselines_use_the_banks_vehicle_and_settings(bank):
    pytest.importorskip("casadi")
    from bankc.sim.evaluate import load_evaluation_bank, make_controllers

    ev = load_evaluation_bank(bank)
    assert ev.vehicle.k_torque == pytest.approx(1.952e-7)  # tuned.toml, not the printed 6.89e-5
    nmpc, indi, smc = make_controllers(["nmpc", "indi", "smc"], ev)
    hover_ctl = ev.bank.assignment[int(np.argmin(np.sum(np.asarray(ev.bank.operating_points) ** 2, axis=1)))]
    s = nmpc.settings
    assert (s.horizon, s.sample_time) == (ev.bank.horizon, ev.bank.sample_time)
    for name in ("Q", "R", "P"):
        np.testing.assert_array_equal(getattr(s, name), getattr(ev.bank, name)[hover_ctl], err_msg=name)
    for c in (s, indi, smc):
        np.testing.assert_array_equal(c.u_min, ev.bank.u_min)
        np.testing.assert_array_equal(c.u_max, ev.bank.u_max)
    for name in ("input_rows", "input_min", "input_max"):  # the rotor polytope, as MMPC's QP
        np.testing.assert_array_equal(getattr(s, name), getattr(ev.bank, name), err_msg=name)
    assert ev.bank.input_rows.shape == (4, 3)
    np.testing.assert_array_equal(indi.J, ev.vehicle.inertia)


def test_table_shows_table_one_extra_metrics_and_progress(bank):
    res = _invoke("--bank", bank, "--controllers", "mmpc,smc", "--duration", TWO_SETPOINTS)
    assert res.exit_code == 0, res.output
    js = json.loads(_invoke("--bank", bank, "--controllers", "mmpc,smc", "--duration", TWO_SETPOINTS,
                            "--json").stdout)
    out = res.stdout
    for label in ("phi [deg]", "theta [deg]", "psi [deg]", "tau_x [N m]", "tau_y [N m]",
                  "tau_z [N m]", "settle max [s]", "step median [us]", "step p99 [us]",
                  "pred err N [deg]", "settling time to the 2 deg band", "largest overshoot",
                  "residual error at the end", "(30, 0, 0)", "(0, 30, 0)"):
        assert label in out, label
    row = next(ln for ln in out.splitlines() if ln.startswith("phi [deg]")).split()[2:]
    assert row == [f"{js['metrics'][n]['rms_error_deg'][0]:.4g}" for n in ("MMPC", "SMC")]
    settle = next(ln for ln in out.splitlines() if ln.startswith("(0, 30, 0)")).split()[3:]
    assert settle == [f"{js['metrics'][n]['segments'][1]['settling_time']:.3f}" for n in ("MMPC", "SMC")]
    # progress on stderr: controller k/n and the simulated time
    assert "[1/2] MMPC" in res.stderr and "[2/2] SMC" in res.stderr and f"/ {TWO_SETPOINTS:g} s" in res.stderr


def test_quiet_prints_nothing_and_json_is_one_object(bank):
    res = _invoke("--bank", bank, "--controllers", "smc", "--duration", 0.2, "--quiet")
    assert res.exit_code == 0 and res.stdout == "" and res.stderr == ""
    res = _invoke("--bank", bank, "--controllers", "smc", "--duration", 0.2, "--json")
    assert res.exit_code == 0 and res.stderr == ""
    assert len(res.stdout.strip().splitlines()) == 1 and json.loads(res.stdout)["controllers"] == ["SMC"]


def test_default_mode_and_lambda_are_the_banks(bank):
    rep = json.loads(_invoke("--bank", bank, "--controllers", "mmpc", "--duration", 0.1, "--json").stdout)
    b = load_bank(bank)
    assert (rep["mode"], rep["lam"]) == (b.mode, b.lam)


def test_helix_scores_position_and_writes_five_figures(bank, tmp_path):
    pytest.importorskip("matplotlib")
    res = _invoke("--bank", bank, "--scenario", "helix", "--duration", 1.0, "--plot", tmp_path, "--json")
    assert res.exit_code == 0, res.output
    rep = json.loads(res.stdout)
    assert rep["controllers"] == ["MMPC", "LMPC"] and rep["scenario"] == "helix"
    for name in rep["controllers"]:
        m = rep["metrics"][name]
        assert m["scenario"] == "position" and "segments" not in m
        assert m["rms_position_error_norm"] > 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(f"sim-small-helix-{t}.png" for t in
                           ("trajectory3d", "position", "attitude", "rates", "torques"))
    for p in tmp_path.iterdir():
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000
    assert rep["figures"] == [str(tmp_path / n) for n in
                              (f"sim-small-helix-{t}.png" for t in
                               ("trajectory3d", "position", "attitude", "rates", "torques"))]


def test_nmpc_runs_briefly(bank):
    pytest.importorskip("casadi")
    rep = json.loads(_invoke("--bank", bank, "--controllers", "nmpc", "--duration", 0.1, "--json").stdout)
    assert rep["controllers"] == ["NMPC"]
    assert rep["prediction"]["NMPC"]["model"].startswith("nonlinear")
    # its own RK4 model over one sample against the 1 kHz plant: tiny, not zero
    assert 0 < rep["prediction"]["NMPC"]["angle_max_deg"] < 1e-3


@pytest.mark.parametrize("args, says", [
    (["--scenario", "hover"], "--scenario"),
    (["--controllers", "mmpc,pid"], "unknown pid"),
    (["--controllers", "mmpc,mmpc"], "each controller once"),
    (["--controllers", ","], "at least one"),
    (["--lam", "1.5"], "--lam"),
    (["--mode", "blend"], "--mode"),
    (["--duration", "0"], "--duration"),
    (["--duration", "nan"], "--duration"),
])
def test_bad_options_exit_2_with_one_line(bank, args, says):
    line = _one_error_line(_invoke("--bank", bank, *args))
    assert says in line


def test_missing_corrupt_and_foreign_banks_exit_2(bank, tmp_path):
    line = _one_error_line(_invoke("--bank", tmp_path / "nope.h5", "--controllers", "smc"))
    assert "nope.h5" in line
    text = tmp_path / "text.h5"
    text.write_text("not a bank")
    assert "text.h5" in _one_error_line(_invoke("--bank", text, "--controllers", "smc"))
    truncated = tmp_path / "truncated.h5"
    truncated.write_bytes(Path(bank).read_bytes()[:4096])
    assert "truncated.h5" in _one_error_line(_invoke("--bank", truncated, "--controllers", "smc"))
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = np.zeros(3)
    assert "foreign.h5" in _one_error_line(_invoke("--bank", foreign, "--controllers", "smc"))


def test_bank_with_a_broken_stored_config_exits_2(bank, tmp_path):
    """A consistent bank (fresh digest) whose stored config no longer parses."""
    from bankc.compile.write import write_bank

    from helpers.h5 import read_bank_h5

    vals, _ = read_bank_h5(bank)
    vals["/provenance/config_toml"] = dump_toml(with_overrides(SMALL_CONFIG, {"vehicle.mass": -0.65}))
    broken = write_bank(tmp_path / "broken.h5", vals)
    load_bank(broken)  # the file itself is sound
    line = _one_error_line(_invoke("--bank", broken, "--controllers", "smc"))
    assert "broken.h5" in line and "/provenance/config_toml" in line and "vehicle.mass" in line


def test_no_bank_and_no_default_bank_exits_2(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    line = _one_error_line(_invoke("--controllers", "smc"))
    assert "banks/paper.h5" in line and "bankc build" in line


def test_missing_casadi_or_matplotlib_exit_2_naming_the_extra(bank, monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "casadi", None)  # import casadi -> ImportError
    line = _one_error_line(_invoke("--bank", bank, "--controllers", "mmpc,nmpc"))
    assert 'pip install ".[eval]"' in line
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    line = _one_error_line(_invoke("--bank", bank, "--controllers", "smc", "--plot", tmp_path))
    assert "pip install matplotlib" in line


def test_mirrored_helix_flies_the_yaw_steps_the_other_way(bank):
    """Up to t = 6 s the helix asks yaw 0 then +50 deg; the mirrored one 0 then -50 deg."""
    res = {}
    for key in ("helix", "helix-mirrored"):
        out = _invoke("--bank", bank, "--scenario", key, "--controllers", "smc", "--duration", 6.0, "--json")
        assert out.exit_code == 0, out.output
        res[key] = json.loads(out.stdout)
    assert res["helix-mirrored"]["scenario"] == "helix-mirrored"
    assert res["helix-mirrored"]["metrics"]["SMC"]["scenario"] == "position-mirrored"
    # the same helix, the same position error before the yaw step, roll/pitch RMS alike
    a, b = (res[k]["metrics"]["SMC"] for k in ("helix", "helix-mirrored"))
    assert a["rms_position_error_norm"] == pytest.approx(b["rms_position_error_norm"], rel=0.05)
    assert a["rms_error_deg"][2] == pytest.approx(b["rms_error_deg"][2], rel=0.05)


def test_evaluate_bank_records_sensor_noise_and_counts_controller_changes(bank):
    import math

    from bankc.sim.evaluate import evaluate_bank
    from bankc.sim.harness import SensorNoise

    noise = SensorNoise(math.radians(0.5), math.radians(1.0), seed=4)
    rep, res, _ = evaluate_bank(bank, "attitude", ["mmpc"], duration=1.0, noise=noise)
    assert rep["noise"] == {"angle_std_deg": pytest.approx(0.5), "rate_std_deg_s": pytest.approx(1.0), "seed": 4}
    log = res.logs["MMPC"]
    assert np.std(np.degrees(log.x_meas[:, :3] - log.x[:, :3])) == pytest.approx(0.5, rel=0.1)
    m = rep["metrics"]["MMPC"]
    changes = int(np.count_nonzero(np.diff(log.info["controller"])))
    assert m["controller_changes"] == changes and m["controller_changes_per_s"] == pytest.approx(changes / 1.0)
