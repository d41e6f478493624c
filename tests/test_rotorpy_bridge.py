"""bankc.sim.rotorpy_bridge: the frames against closed forms and scipy (RotorPy reads its
quaternions with scipy), the vehicle reading against RotorPy's parameter files and
mixer, the "+" stand-in against the X frame's rotor limits, the torch-free Dryden wind,
and a short hover flown in RotorPy. The RotorPy parts skip when it is not installed."""

from __future__ import annotations

import importlib.util
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bankc.errors import BankcValueError
from bankc.sim import rotorpy_bridge as rb

HAVE_ROTORPY = importlib.util.find_spec("rotorpy") is not None
needs_rotorpy = pytest.mark.skipif(not HAVE_ROTORPY, reason="rotorpy is not installed "
                                   "(pip install rotorpy, or the [eval] extra)")

C = math.sqrt(0.5)
#: The Hummingbird's parameter file, typed in (rotorpy/vehicles/hummingbird_params.py, 3.0.0).
HUMMINGBIRD = {
    "mass": 0.5, "Ixx": 3.65e-3, "Iyy": 3.68e-3, "Izz": 7.03e-3, "Ixy": 0.0, "Iyz": 0.0, "Ixz": 0.0,
    "num_rotors": 4,
    "rotor_pos": {"r1": 0.17 * np.array([C, C, 0]), "r2": 0.17 * np.array([C, -C, 0]),
                  "r3": 0.17 * np.array([-C, -C, 0]), "r4": 0.17 * np.array([-C, C, 0])},
    "rotor_directions": np.array([1, -1, 1, -1]),
    "k_eta": 5.57e-06, "k_m": 1.36e-07, "tau_m": 0.005, "rotor_speed_min": 0, "rotor_speed_max": 1500,
}


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _hamilton(a, b):
    """Quaternion product a * b, both [x, y, z, w]."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def _axis_quat(axis, angle):
    q = np.zeros(4)
    q[axis] = math.sin(angle / 2)
    q[3] = math.cos(angle / 2)
    return q


# ---- frames ---------------------------------------------------------------------------------

@pytest.mark.parametrize("axis, rot", [(0, _rx), (1, _ry), (2, _rz)])
@pytest.mark.parametrize("angle", [-2.5, -0.7, 0.3, 1.2])
def test_a_scalar_last_axis_quaternion_is_the_closed_form_rotation(axis, rot, angle):
    R = rb.rotation_from_quat(_axis_quat(axis, angle))
    assert np.allclose(R, rot(angle), atol=1e-15)


def test_the_scalar_comes_last():
    assert np.allclose(rb.rotation_from_quat([0, 0, 0, 1]), np.eye(3))
    assert np.allclose(rb.rotation_from_quat([1, 0, 0, 0]), np.diag([1, -1, -1]))  # pi about x


@pytest.mark.parametrize("roll, pitch, yaw", [(0.4, -0.3, 1.1), (-1.0, 1.2, -2.9), (0.0, 0.0, 3.0),
                                              (2.5, 0.5, -0.5)])
def test_zyx_euler_angles_of_a_composed_quaternion(roll, pitch, yaw):
    # qz * qy * qx is the quaternion of Rz Ry Rx (eq. 1), body to world
    q = _hamilton(_hamilton(_axis_quat(2, yaw), _axis_quat(1, pitch)), _axis_quat(0, roll))
    assert np.allclose(rb.rotation_from_quat(q), _rz(yaw) @ _ry(pitch) @ _rx(roll), atol=1e-14)
    assert np.allclose(rb.euler_from_quat(q), [roll, pitch, yaw], atol=1e-12)


def test_quaternions_read_as_rotorpy_reads_them(rng):
    """RotorPy turns its state's q into a matrix with scipy's Rotation.from_quat (scalar
    last); bankc's angles are scipy's intrinsic ZYX sequence, reversed."""
    for q in rng.normal(size=(200, 4)):
        q /= np.linalg.norm(q)
        ref = Rotation.from_quat(q)
        assert np.allclose(rb.rotation_from_quat(q), ref.as_matrix(), atol=1e-14)
        yaw, pitch, roll = ref.as_euler("ZYX")
        assert np.allclose(rb.euler_from_quat(q), [roll, pitch, yaw], atol=1e-9)


def test_positive_pitch_puts_the_nose_down_and_positive_roll_the_right_side_down():
    R = rb.rotation_from_quat(_axis_quat(1, 0.2))
    assert R[2, 0] < 0  # body x points below the horizon (z up)
    R = rb.rotation_from_quat(_axis_quat(0, 0.2))
    assert R[2, 1] > 0  # body y (left) rises: the right side goes down


def test_the_attitude_state_and_the_euler_inputs():
    q = _hamilton(_axis_quat(2, 0.5), _axis_quat(0, -0.25))
    x = rb.attitude_state({"q": q, "w": np.array([0.1, -0.2, 0.3])})
    assert np.allclose(x, [-0.25, 0.0, 0.5, 0.1, -0.2, 0.3], atol=1e-14)
    xs, xr = rb.EulerInputs()(_rz(0.5) @ _rx(-0.25), np.array([0.1, -0.2, 0.3]), _ry(0.4),
                              np.array([0.0, 0.0, 0.7]))
    assert np.allclose(xs, x) and np.allclose(xr, [0.0, 0.4, 0.0, 0.0, 0.0, 0.7])


def _se3_rotation(b3, yaw):
    """SE3Control's R_d for a thrust direction and heading: b2 = b3 x c1 normalized."""
    b3 = np.asarray(b3, float) / np.linalg.norm(b3)
    b2 = np.cross(b3, [math.cos(yaw), math.sin(yaw), 0.0])
    b2 /= np.linalg.norm(b2)
    return np.column_stack([np.cross(b2, b3), b2, b3])


@pytest.mark.parametrize("b3, yaw_d, yaw", [((0.5, 0.5, 0.7), 0.0, 0.1), ((-0.3, 0.6, 0.8), 1.0, 0.9),
                                            ((0.0, 0.0, 1.0), -2.0, 0.0)])
def test_thrust_direction_inputs_keep_the_thrust_direction_and_the_heading(b3, yaw_d, yaw):
    R_des = _se3_rotation(b3, yaw_d)
    x, x_ref = rb.ThrustDirectionInputs()(_rz(yaw), np.zeros(3), R_des, np.array([0, 0, 0.5]))
    roll_d, pitch_d, yaw_ref = x_ref[:3]
    assert np.allclose(_rz(yaw) @ _ry(pitch_d) @ _rx(roll_d) @ [0, 0, 1], R_des[:, 2], atol=1e-12)
    assert yaw_ref == pytest.approx(yaw_d, abs=1e-12) and np.allclose(x_ref[3:], [0, 0, 0.5])
    assert x[2] == pytest.approx(yaw)
    # the plain ZYX angles of the same R_des carry another yaw once the vehicle is tilted
    zyx = rb.EulerInputs()(np.eye(3), np.zeros(3), R_des, np.zeros(3))[1]
    assert np.allclose(_rz(zyx[2]) @ _ry(zyx[1]) @ _rx(zyx[0]), R_des, atol=1e-12)


@pytest.mark.parametrize("angle", [0.0, 0.3, -1.7, 3.0])
def test_rotation_angle_is_the_closed_form_angle(angle):
    assert rb.rotation_angle(np.eye(3), _ry(angle)) == pytest.approx(abs(angle), abs=1e-7)
    assert rb.rotation_angle(_rz(1.0), _rz(1.0) @ _rx(angle)) == pytest.approx(abs(angle), abs=1e-7)


@pytest.mark.parametrize("acc, yaw", [((3.0, 0.0, 0.0), 0.0), ((0.0, -4.0, 1.0), 0.0),
                                      ((2.0, 2.0, -1.0), 0.6)])
def test_the_initial_attitude_points_the_thrust_along_the_feed_forward(acc, yaw):
    flat0 = {"x": np.ones(3), "x_dot": np.array([0.5, 0.0, 0.0]), "x_ddot": np.array(acc),
             "yaw": yaw}
    s = rb.initial_state(HUMMINGBIRD, flat0)
    f = np.array(acc) + [0, 0, 9.81]
    R = rb.rotation_from_quat(s["q"])
    assert np.allclose(R[:, 2], f / np.linalg.norm(f), atol=1e-12)
    # SE3Control's construction: body y is normal to the heading c1 = (cos yaw, sin yaw, 0)
    assert abs(R[:, 1] @ [math.cos(yaw), math.sin(yaw), 0.0]) < 1e-12
    if acc[1] == 0.0 and yaw == 0.0:  # a pure pitch: theta = atan(a_x / (g + a_z))
        assert np.allclose(rb.euler_from_quat(s["q"]), [0, math.atan2(acc[0], 9.81 + acc[2]), 0],
                           atol=1e-12)
    thrust = HUMMINGBIRD["k_eta"] * s["rotor_speeds"] ** 2  # per rotor, N
    assert np.allclose(thrust.sum(), HUMMINGBIRD["mass"] * np.linalg.norm(f))
    assert np.allclose(s["x"], 1.0) and np.allclose(s["v"], [0.5, 0, 0])


# ---- vehicle ----------------------------------------------------------------------------------

def test_the_hummingbird_facts_as_typed_in():
    f = rb.vehicle_facts(HUMMINGBIRD)
    assert f.layout == "x" and f.mass == 0.5
    assert np.allclose(f.inertia, np.diag([3.65e-3, 3.68e-3, 7.03e-3]))
    assert f.arm_length == pytest.approx(0.17) and f.plus_arm_length == pytest.approx(0.17 / math.sqrt(2))
    assert (f.k_eta, f.k_m, f.tau_m) == (5.57e-06, 1.36e-07, 0.005)
    assert (f.rotor_speed_min, f.rotor_speed_max) == (0.0, 1500.0)
    assert f.spin_directions.tolist() == [1, -1, 1, -1]
    # the closed form of the X frame's mixer in the file's rotor order: tau = r x (0, 0, f)
    c, k = 0.17 * C, 1.36e-07 / 5.57e-06
    M = np.array([[1, 1, 1, 1], [c, -c, -c, c], [-c, -c, c, c], [k, -k, k, -k]])
    assert np.allclose(f.mixer_matrix(), M)


@needs_rotorpy
@pytest.mark.parametrize("module, d, tau_m, speed_max", [("hummingbird_params", 0.17, 0.005, 1500),
                                                         ("crazyflie_params", 0.043, 0.072, 2500)])
def test_the_facts_read_from_rotorpy_parameter_files(module, d, tau_m, speed_max):
    params = importlib.import_module(f"rotorpy.vehicles.{module}").quad_params
    f = rb.vehicle_facts(params)
    assert f.layout == "x"
    assert f.arm_length == pytest.approx(d, rel=1e-9) and f.tau_m == tau_m
    assert f.rotor_speed_max == speed_max and f.mass == params["mass"]
    assert f.k_eta == params["k_eta"] and f.k_m == params["k_m"]
    assert np.allclose(np.diag(f.inertia), [params["Ixx"], params["Iyy"], params["Izz"]])
    from rotorpy.vehicles.multirotor import Multirotor
    assert np.allclose(f.mixer_matrix(), Multirotor(params).f_to_TM)  # RotorPy's own allocation


@needs_rotorpy
def test_the_build_config_is_a_valid_bankc_config():
    from rotorpy.vehicles.hummingbird_params import quad_params

    from bankc.compile.config import parse_config
    tuning = {"envelope": {"points_deg": [[0.0, 0.0]]}, "mpc": {"horizon": 5}}
    cfg = rb.vehicle_facts(quad_params).build_config(tuning)
    assert cfg["envelope"] == tuning["envelope"] and cfg["envelope"] is not tuning["envelope"]
    parsed = parse_config(cfg)
    assert parsed.vehicle.arm_length == pytest.approx(0.17 / math.sqrt(2), rel=1e-9)
    assert parsed.vehicle.k_thrust == 5.57e-06 and parsed.vehicle.k_torque == 1.36e-07
    with pytest.raises(BankcValueError, match="vehicle"):
        rb.vehicle_facts(quad_params).build_config({"vehicle": {}})


def _x_rotor_thrusts(facts, thrust, torque):
    return np.linalg.solve(facts.mixer_matrix(), np.concatenate([[thrust], torque]))


@pytest.mark.parametrize("thrust_factor", [0.3, 1.0, 2.5, 6.0])
def test_the_plus_stand_in_lies_inside_the_x_frame_at_zero_yaw(thrust_factor, rng):
    f = rb.vehicle_facts(HUMMINGBIRD)
    plus = f.plus_stand_in()
    T = thrust_factor * f.mass * 9.81
    lo, hi = plus.row_bound_values(T)
    G = plus.rows()
    f_lo, f_hi = f.k_eta * f.rotor_speed_min**2, f.k_eta * f.rotor_speed_max**2
    worst = 0.0
    for direction in rng.normal(size=(400, 2)):
        tau = np.array([direction[0], direction[1], 0.0])
        g = G @ tau  # scale tau onto the boundary of the "+" polytope
        s = min(hi / v if v > 0 else lo / v for v in g if v != 0)
        fi = _x_rotor_thrusts(f, T, s * tau)
        worst = max(worst, float(np.max(fi - f_hi)), float(np.max(f_lo - fi)))
    assert worst <= 1e-9 * f_hi
    # on one axis alone: the X frame moves all four rotors by +-d, d = min(f_hi - T/4, T/4 - f_lo)
    x_extent = 4 * f.arm_length * C * min(f_hi - T / 4, T / 4 - f_lo)
    fi = _x_rotor_thrusts(f, T, [x_extent, 0, 0])
    assert fi.min() >= f_lo - 1e-9 and fi.max() <= f_hi * (1 + 1e-9)
    fi = _x_rotor_thrusts(f, T, [1.01 * x_extent, 0, 0])
    assert fi.min() < f_lo or fi.max() > f_hi
    # the stand-in moves rotors 2 and 4 only (1 and 3 stay at T/4 for zero yaw): half as much
    plus_extent = 2 * f.plus_arm_length * min(f_hi - T / 4, T / 4 - f_lo)
    assert plus_extent == pytest.approx(x_extent / 2, rel=1e-12)
    assert plus.contains(T, [0.999 * plus_extent, 0, 0]) and not plus.contains(T, [1.001 * plus_extent, 0, 0])


def test_with_yaw_torque_the_plus_stand_in_reaches_beyond_the_x_frame():
    """Roll with some yaw: the stand-in's rows allow what the X frame's rotors cannot make."""
    f = rb.vehicle_facts(HUMMINGBIRD)
    plus = f.plus_stand_in()
    T = f.mass * 9.81
    tau = np.array([0.5, 0.0, 0.1])
    assert plus.contains(T, tau)
    fi = _x_rotor_thrusts(f, T, tau)
    assert fi.min() < 0.0  # a rotor would have to push down


def test_a_plus_frame_keeps_its_arm_and_odd_frames_are_refused():
    plus = dict(HUMMINGBIRD, rotor_pos={"r1": [0.2, 0, 0], "r2": [0, -0.2, 0], "r3": [-0.2, 0, 0],
                                        "r4": [0, 0.2, 0]})
    f = rb.vehicle_facts(plus)
    assert f.layout == "+" and f.plus_arm_length == pytest.approx(0.2)
    wide = dict(HUMMINGBIRD, rotor_pos={"r1": [0.2, 0.1, 0], "r2": [0.2, -0.1, 0],
                                        "r3": [-0.2, -0.1, 0], "r4": [-0.2, 0.1, 0]})
    with pytest.raises(BankcValueError, match="diagonals"):
        rb.vehicle_facts(wide)
    same_spin = dict(HUMMINGBIRD, rotor_directions=np.array([1, 1, -1, -1]))
    with pytest.raises(BankcValueError, match="opposite"):
        rb.vehicle_facts(same_spin)
    with pytest.raises(BankcValueError, match="quadrotors"):
        rb.vehicle_facts(dict(HUMMINGBIRD, num_rotors=6))


# ---- wind -------------------------------------------------------------------------------------

@needs_rotorpy
def test_the_dryden_wind_runs_without_torch_on_its_own_seed():
    code = ("import sys, numpy as np\n"
            "from bankc.sim.rotorpy_bridge import WindSpec, dryden_wind\n"
            "spec = WindSpec(avg_wind=(2.0, 1.0, 0.0), sig_wind=(75.0, 75.0, 30.0), seed=3)\n"
            "a, b = dryden_wind(spec, 0.002), dryden_wind(spec, 0.002)\n"
            "c = dryden_wind(WindSpec(avg_wind=(2.0, 1.0, 0.0), sig_wind=(75.0, 75.0, 30.0), seed=4), 0.002)\n"
            "wa = []\n"
            "for k in range(500):\n"
            "    np.random.normal(size=7)  # other users of the global stream change nothing\n"
            "    wa.append(a.update(k * 0.002, np.zeros(3)))\n"
            "wb = [b.update(k * 0.002, np.zeros(3)) for k in range(500)]\n"
            "wc = [c.update(k * 0.002, np.zeros(3)) for k in range(500)]\n"
            "assert np.array_equal(wa, wb) and not np.array_equal(wa, wc)\n"
            "still = dryden_wind(WindSpec(avg_wind=(2.0, 1.0, 0.5), sig_wind=(0, 0, 0)), 0.002)\n"
            "assert np.array_equal(still.update(0.0, np.zeros(3)), [2.0, 1.0, 0.5])\n"
            "assert 'torch' not in sys.modules\n"
            "print('ok')\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stdout + res.stderr


def test_importing_the_bridge_does_not_import_rotorpy():
    code = "import sys, bankc.sim.rotorpy_bridge; print('rotorpy' in sys.modules)"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and res.stdout.strip() == "False", res.stderr


# ---- a short hover in RotorPy -----------------------------------------------------------------

@pytest.fixture(scope="module")
def hover_bank(tmp_path_factory):
    if not HAVE_ROTORPY:
        pytest.skip("rotorpy is not installed")
    from rotorpy.vehicles.hummingbird_params import quad_params

    import bankc
    from bankc.runtime import load_bank
    cfg = rb.vehicle_facts(quad_params).build_config({
        "envelope": {"points_deg": [[0.0, 0.0]]},
        "gap": {"solver": "hamiltonian"},
        "mpc": {"horizon": 5, "Q": [1e4, 1e4, 1e4, 50.0, 50.0, 50.0], "P": "dare", "R": [1.0, 1.0, 1.0]}})
    return load_bank(bankc.build(cfg, tmp_path_factory.mktemp("bank") / "hover.h5"))


@needs_rotorpy
def test_the_bridge_flies_a_short_hover(hover_bank):
    from rotorpy.trajectories.hover_traj import HoverTraj
    from rotorpy.vehicles.hummingbird_params import quad_params

    from bankc.runtime import MMPC
    spec = rb.TrajectorySpec("hover", "hover at (0.3, -0.2, 1)", 0.6,
                             lambda: HoverTraj(x0=np.array([0.3, -0.2, 1.0])))
    loop = rb.BankcAttitudeLoop(quad_params, MMPC(hover_bank), "LMPC")
    res, series = rb.run_case(quad_params, spec, loop)
    assert not res.diverged and res.exit == "TIMEOUT"
    assert res.duration_s == pytest.approx(0.6, abs=0.003)
    assert res.position_rms_m < 1e-3 and res.max_tilt_deg < 0.5 and res.thrust_direction_rms_deg < 0.5
    assert res.statuses == {"OK": len(loop.log.t)} and res.controller_changes == 0
    # 250 Hz under a 500 Hz simulation: one step every 4 ms, the torque held in between
    assert np.allclose(np.diff(loop.log.t), 0.004, atol=1e-9)
    assert len(loop.log.t) == 151
    assert all(abs(T - 0.5 * 9.81) < 0.05 for T in loop.log.thrust)


@needs_rotorpy
def test_the_bridge_holds_a_position_in_wind_and_se3_runs_the_same_case(hover_bank):
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.trajectories.hover_traj import HoverTraj
    from rotorpy.vehicles.hummingbird_params import quad_params

    from bankc.runtime import MMPC
    spec = rb.TrajectorySpec("hover", "hover at the origin", 0.5, lambda: HoverTraj())
    wind = rb.WindSpec(avg_wind=(2.0, 0.0, 0.0), sig_wind=(75.0, 75.0, 30.0), seed=1)
    res, _ = rb.run_case(quad_params, spec, rb.BankcAttitudeLoop(quad_params, MMPC(hover_bank)),
                         wind=wind)
    se3, _ = rb.run_case(quad_params, spec, SE3Control(quad_params), wind=wind)
    held, _ = rb.run_case(quad_params, spec, rb.HeldSE3(quad_params, 0.004), wind=wind)
    for r in (res, se3, held):
        assert not r.diverged and r.position_rms_m < 0.05
        assert r.wind_speed_mean[0] == pytest.approx(2.0, abs=0.5)
    assert res.wind_speed_mean == se3.wind_speed_mean == held.wind_speed_mean  # one seed, one wind
    assert se3.controller_changes == -1 and se3.step_cpu_us is None


@needs_rotorpy
def test_a_controller_slower_than_whole_simulation_steps_is_refused(hover_bank):
    from rotorpy.vehicles.hummingbird_params import quad_params
    spec = rb.trajectories(quick=True)["circle"]
    with pytest.raises(BankcValueError, match="whole number"):
        rb.run_case(quad_params, spec, rb.HeldSE3(quad_params, 0.003), sim_rate=500)


@pytest.mark.slow  # a campaign: the slow set (README)
@needs_rotorpy
def test_the_study_runs_in_quick_mode(tmp_path):
    import json
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    res = subprocess.run([sys.executable, str(root / "examples" / "rotorpy_study.py"), "--quick",
                          "--jobs", "2", "--out", str(tmp_path)], capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    data = json.loads((tmp_path / "rotorpy.json").read_text())
    flights = data["flights"]
    assert len(flights) == 4 * 2 * 3  # trajectories x (no wind, one seed) x controllers
    assert {f["controller"] for f in flights} == {"SE3", "LMPC", "MMPC"}
    assert not any(f["diverged"] for f in flights)
    assert data["banks"]["lmpc"]["controllers"] == 1
    page = (tmp_path / "rotorpy.md").read_text()
    assert "quick mode" in page and "| MMPC |" in page and (tmp_path / "rotorpy-fast-circle.png").is_file()
