"""The NMPC baseline against an independently condensed linear MPC and a second NLP solver."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import lsq_linear, minimize

from bankc.compile.linearize import jacobians, zoh
from bankc.sim.controllers import MPCSettings, wrap_angle
from bankc.sim.metrics import prediction_error
from bankc.sim.vehicle import Vehicle

pytest.importorskip("casadi")
from bankc.sim.nmpc import NMPC  # noqa: E402

VEHICLE = Vehicle()
# the paper's weights and the vehicle's box, no rotor rows: the BVLS comparison below is a box QP
SETTINGS = MPCSettings()


@pytest.fixture(scope="module")
def nmpc():
    return NMPC(VEHICLE, SETTINGS)


def condensed_lmpc_first_move(e0: np.ndarray, s: MPCSettings) -> np.ndarray:
    """Eq. 8-9 with the hover model, condensed here and solved as a box QP by BVLS.

    X = Phi e0 + Gamma U over steps 1..N; the cost sum_{i<N} e_i'Q e_i + u_i'R u_i + e_N'P e_N
    is U'HU + 2 (F e0)'U + const with H = Gamma' Qbar Gamma + Rbar, F = Gamma' Qbar Phi.
    """
    A, B = zoh(*jacobians(0.0, 0.0, VEHICLE.inertia), s.sample_time)
    N, n, m = s.horizon, 6, 3
    Phi = np.vstack([np.linalg.matrix_power(A, i) for i in range(1, N + 1)])
    Gamma = np.zeros((n * N, m * N))
    for i in range(N):
        for j in range(i + 1):
            Gamma[i * n:(i + 1) * n, j * m:(j + 1) * m] = np.linalg.matrix_power(A, i - j) @ B
    Qbar = np.kron(np.eye(N), s.Q)
    Qbar[-n:, -n:] = s.P
    H = Gamma.T @ Qbar @ Gamma + np.kron(np.eye(N), s.R)
    f = Gamma.T @ Qbar @ Phi @ e0
    # U'HU + 2 f'U = |L'U + L^-1 f|^2 - const with H = L L'
    L = np.linalg.cholesky(H)
    res = lsq_linear(L.T, -np.linalg.solve(L, f), bounds=(np.tile(s.u_min, N), np.tile(s.u_max, N)),
                     method="bvls", tol=1e-14)
    return res.x[:3]


@pytest.mark.parametrize("e0", [
    np.array([0.02, -0.015, 0.03, 0.01, -0.005, 0.008]),
    np.array([-0.01, 0.03, -0.02, -0.02, 0.01, 0.0]),
])
def test_nmpc_first_move_matches_linear_mpc_at_hover(nmpc, e0):
    """Small errors about hover: the nonlinear and the linear MPC agree (few percent)."""
    x_ref = np.zeros(6)
    nmpc.reset()
    u_nl = nmpc.step(0.0, e0, x_ref)
    u_lin = condensed_lmpc_first_move(e0, SETTINGS)
    assert np.all(np.abs(u_lin) > 1e-4)  # a real move on every axis, not a trivial match
    np.testing.assert_allclose(u_nl, u_lin, rtol=0.02)


def test_nmpc_and_linear_mpc_saturate_alike(nmpc):
    """Rate errors that saturate the torque box: the same active bounds, the same move."""
    x = np.array([0.01, 0.02, -0.01, 0.4, -0.3, 0.5])
    nmpc.reset()
    u_nl = nmpc.step(0.0, x, np.zeros(6))
    u_lin = condensed_lmpc_first_move(x, SETTINGS)
    assert u_lin[0] == pytest.approx(SETTINGS.u_min[0]) and u_lin[1] == pytest.approx(SETTINGS.u_max[1])
    np.testing.assert_allclose(u_nl[:2], u_lin[:2], rtol=1e-6)
    assert u_nl[2] == pytest.approx(u_lin[2], rel=0.05)


def nmpc_cost(nmpc, x0, x_ref, U):
    s = nmpc.settings
    X = nmpc.predict(x0, U)
    E = X - x_ref
    E[:, :3] = wrap_angle(E[:, :3])
    stage = sum(E[i] @ s.Q @ E[i] + U[i] @ s.R @ U[i] for i in range(s.horizon))
    return stage + E[-1] @ s.P @ E[-1]


def test_nmpc_solution_is_optimal_against_a_second_solver():
    """Far from hover (nonlinear regime): IPOPT's plan is at least as good as L-BFGS-B's
    single-shooting optimum of the same cost, and the two plans agree."""
    c = NMPC(VEHICLE, MPCSettings(Q=np.diag([2e3, 2e3, 2e3, 5, 5, 5])))
    x0 = np.array([0.6, -0.9, 0.3, 2.0, -1.5, 3.0])
    x_ref = np.array([0.1, 0.2, -0.4, 0.0, 0.0, 0.0])
    c.step(0.0, x0, x_ref)
    _, U_ipopt = c.plan()
    s = c.settings
    res = minimize(lambda u: nmpc_cost(c, x0, x_ref, u.reshape(-1, 3)), np.zeros(3 * s.horizon),
                   method="L-BFGS-B", bounds=list(zip(np.tile(s.u_min, s.horizon), np.tile(s.u_max, s.horizon))),
                   options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 5000})
    j_ipopt = nmpc_cost(c, x0, x_ref, U_ipopt)
    assert j_ipopt <= res.fun * (1 + 1e-6)
    np.testing.assert_allclose(U_ipopt, res.x.reshape(-1, 3), atol=2e-3 * np.max(s.u_max[:2]))


def test_nmpc_model_is_eq5_integrated():
    """The NMPC's discrete model equals the quaternion plant on the same torques."""
    c = NMPC(VEHICLE, SETTINGS)
    x0 = np.array([0.5, -0.7, 1.0, 1.0, -2.0, 0.5])
    U = np.array([[0.2, -0.1, 0.05], [0.0, 0.3, -0.1], [-0.2, 0.0, 0.0]])
    plant = prediction_error(np.eye(6), np.zeros((6, 3)), x0, U, VEHICLE, SETTINGS.sample_time).nonlinear
    np.testing.assert_allclose(c.predict(x0, U), plant, atol=1e-6)


def test_warm_start_finds_the_cold_start_solution(nmpc):
    x_ref = np.array([0.3, -0.2, 0.5, 0.0, 0.0, 0.0])
    x1 = np.array([0.0, 0.0, 0.0, 0.5, 0.2, -0.3])
    x2 = np.array([0.002, 0.001, -0.001, 0.45, 0.22, -0.28])
    nmpc.reset()
    nmpc.step(0.0, x1, x_ref)
    warm = nmpc.step(0.004, x2, x_ref)
    assert nmpc.last_info["success"]
    nmpc.reset()
    cold = nmpc.step(0.004, x2, x_ref)
    np.testing.assert_allclose(warm, cold, atol=1e-7)


def test_angle_errors_are_wrapped(nmpc):
    """A yaw set point one turn away, or across +-180 deg, is the same set point."""
    x = np.array([0.1, -0.05, np.radians(179.0), 0.0, 0.0, 0.0])
    ref = np.array([0.0, 0.0, np.radians(-179.0), 0.0, 0.0, 0.0])
    nmpc.reset()
    u_across = nmpc.step(0.0, x, ref)
    shifted_x = x.copy()
    shifted_x[2] = np.radians(-1.0)
    shifted_ref = ref.copy()
    shifted_ref[2] = np.radians(1.0) + 2 * np.pi
    nmpc.reset()
    u_near = nmpc.step(0.0, shifted_x, shifted_ref)
    np.testing.assert_allclose(u_across, u_near, rtol=1e-6, atol=1e-12)
    assert u_across[2] > 0  # turns the short way, through 180 deg


class FailingAfterFirst:
    """Wraps the IPOPT function: the first solve is real, later ones report failure."""

    def __init__(self, solver):
        self.solver, self.calls, self._stats = solver, 0, None

    def __call__(self, **args):
        self.calls += 1
        out = self.solver(**args)
        self._stats = dict(self.solver.stats())
        if self.calls > 1:
            self._stats.update(success=False, return_status="Maximum_Iterations_Exceeded")
        return out

    def stats(self):
        return self._stats


def test_failed_solves_fall_back_to_the_last_plan():
    c = NMPC(VEHICLE, SETTINGS)
    c._solver = FailingAfterFirst(c._solver)
    x, ref = np.array([0.0, 0.0, 0.0, 0.5, -0.4, 0.3]), np.zeros(6)
    c.step(0.0, x, ref)
    _, U = c.plan()
    for j in range(1, SETTINGS.horizon):
        u = c.step(j * 0.004, x, ref)
        assert c.last_info["fallback"] and not c.last_info["success"]
        np.testing.assert_array_equal(u, np.clip(U[j], SETTINGS.u_min, SETTINGS.u_max))
    c.step(1.0, x, ref)  # the plan is used up: IPOPT's own iterate, not a stale move
    assert not c.last_info["fallback"]


def test_nmpc_respects_the_rotor_rows_of_the_bank():
    """With the bank's rotor-limit rows, NMPC's plan stays inside the rotor polytope (eq. 3):
    every planned torque maps to rotor speeds within the limits."""
    from bankc.compile.config import parse_config

    from helpers.configs import default_config, dump_toml, with_overrides

    cfg = parse_config(dump_toml(with_overrides(default_config(), {"vehicle.k_torque": 1.952e-7})))
    rows, lo, hi = cfg.vehicle.torque_polytope()
    t = cfg.vehicle.torque_limits()
    s = MPCSettings(Q=np.diag([1e4, 1e4, 1e4, 50, 50, 50]), P=np.diag([1e4, 1e4, 1e4, 50, 50, 50]),
                    u_min=-t, u_max=t, input_rows=rows, input_min=lo, input_max=hi)
    nm = NMPC(Vehicle.from_config(cfg.vehicle), s)
    x = np.zeros(6)
    u = nm.step(0.0, x, np.array([0.8, -0.6, 1.0, 0, 0, 0]))
    _, U = nm._split(nm._w)
    for ui in list(U) + [u]:
        v = rows @ ui
        assert np.all(v <= hi + 1e-6) and np.all(v >= lo - 1e-6)
    # the rows bind: the box alone would allow more
    free = NMPC(Vehicle.from_config(cfg.vehicle), MPCSettings(Q=s.Q, P=s.P, u_min=-t, u_max=t))
    uf = free.step(0.0, x, np.array([0.8, -0.6, 1.0, 0, 0, 0]))
    assert np.any(rows @ uf > hi + 1e-3) or np.any(rows @ uf < lo - 1e-3)
