"""Margins of the served unconstrained loop (``bankc inspect --margins``, bankc.compile.margins),
checked against truth derived here from the bank's stored matrices alone: a dense numpy
frequency sweep of L(z) = -K0 (zI - A)^-1 B, the D-scaled bound of mu, state-space
loop-at-a-time loops, crossovers by bisection, and closed-loop eigenvalues with whole-sample
input delays."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from bankc.cli import app
from bankc.compile.margins import (
    FLOORS,
    bank_margins,
    disk_to_gain_phase,
    fine_points,
    loop_margins,
)
from bankc.runtime.read import load_bank

ROOT = Path(__file__).resolve().parents[1]
BANKS = sorted((ROOT / "banks").glob("*.h5"))
FLIGHT = ROOT / "banks" / "flight.h5"
#: The checked point: grid point 40 of banks/flight.h5 (roll -24, pitch -12 deg).
POINT = 40
#: Relative agreement of a refined minimum with a dense sweep's.
RTOL = 1e-5

runner = CliRunner()


@pytest.fixture(scope="module")
def flight():
    return load_bank(FLIGHT)


@pytest.fixture(scope="module")
def at_point(flight):
    """The bank's own matrices at POINT: model (A, B), the K0 of the controller serving it, Ts."""
    c = int(flight.assignment[POINT])
    return flight.model_A[POINT], flight.model_B[POINT], flight.K0[c], flight.sample_time


def _loop(A, B, K0, w, Ts):
    """L(e^{j w Ts}) = -K0 (zI - A)^-1 B, shape (len(w), 3, 3)."""
    z = np.exp(1j * w * Ts)
    return -K0 @ np.linalg.solve(z[:, None, None] * np.eye(6) - A, np.broadcast_to(B, (w.size, 6, 3)).astype(complex))


def _dense(Ts, n=200_001):
    return np.linspace(1e-3, math.pi / Ts, n)


def _channel_loop(A, B, K0, i):
    """Channel i broken, the other two closed (u_j = K0_j x): SISO (A_i, b_i, c_i) with L_i = -c_i (zI - A_i)^-1 b_i."""
    o = [j for j in range(3) if j != i]
    return A + B[:, o] @ K0[o], B[:, [i]], K0[[i]]


def _d_scaled_mu(M):
    """inf over positive diagonal D of sigma_max(D M D^-1): the mu upper bound for complex scalar blocks."""
    from scipy.optimize import minimize

    def f(x):
        d = np.exp(np.concatenate([[0.0], x]))
        return np.linalg.norm(d[:, None] * M / d[None, :], 2)

    return min(f(np.zeros(2)), minimize(f, np.zeros(2), method="Nelder-Mead",
                                         options={"xatol": 1e-10, "fatol": 1e-13, "maxiter": 4000}).fun)


def test_loop_at_a_time_disk_margins_match_a_dense_sweep_of_the_state_space_loops(at_point):
    A, B, K0, Ts = at_point
    got = loop_margins(A, B, K0, Ts)
    w = _dense(Ts)
    for i in range(3):
        Ai, bi, ci = _channel_loop(A, B, K0, i)
        Li = _loop(Ai, bi, ci, w, Ts)[:, 0, 0]
        alpha = 1.0 / np.abs(1.0 / (1.0 + Li) - 0.5).max()
        assert got.channel_disk[0, i] == pytest.approx(alpha, rel=RTOL)
        gm, pm = disk_to_gain_phase(alpha)
        assert got.channel_gain_db[0, i] == pytest.approx(gm, rel=RTOL)
        assert got.channel_phase_deg[0, i] == pytest.approx(pm, rel=RTOL)


def test_mimo_disk_margin_matches_the_d_scaled_mu_bound_of_a_dense_sweep(at_point):
    A, B, K0, Ts = at_point
    got = loop_margins(A, B, K0, Ts)
    w = _dense(Ts, 20_001)
    M = np.linalg.inv(np.eye(3) + _loop(A, B, K0, w, Ts)) - 0.5 * np.eye(3)
    sig = 1.0 / np.linalg.norm(M, 2, axis=(1, 2))  # unstructured: alpha <= the mu one everywhere
    assert got.disk[0] >= sig.min() * (1 - 1e-9)
    best = math.inf
    for k in np.argsort(sig):  # mu <= sigma_max: only where sigma leaves room
        if sig[k] >= best:
            break
        best = min(best, 1.0 / _d_scaled_mu(M[k]))
    assert got.disk[0] == pytest.approx(best, rel=1e-4)
    assert got.gain_db[0] == pytest.approx(20 * math.log10((1 + best / 2) / (1 - best / 2)), rel=1e-4)
    assert got.phase_deg[0] == pytest.approx(math.degrees(2 * math.atan(best / 2)), rel=1e-4)


def test_mimo_disk_margin_agrees_with_python_control(at_point):
    control = pytest.importorskip("control")
    pytest.importorskip("slycot", reason="python-control's MIMO disk_margins needs slycot")
    A, B, K0, Ts = at_point
    got = loop_margins(A, B, K0, Ts)
    w = np.linspace(1.0, math.pi / Ts, 3000)
    dm, dgm, dpm = control.disk_margins(control.ss(A, B, -K0, np.zeros((3, 3)), Ts), w)
    assert got.disk[0] <= dm * (1 + 1e-9)  # a refined minimum is at most the grid's
    assert got.disk[0] == pytest.approx(dm, rel=1e-4)
    assert got.phase_deg[0] == pytest.approx(dpm, rel=1e-4)


def test_delay_margin_matches_the_crossover_found_by_bisection(at_point):
    A, B, K0, Ts = at_point
    got = loop_margins(A, B, K0, Ts)
    w = _dense(Ts, 20_001)
    for i in range(3):
        Ai, bi, ci = _channel_loop(A, B, K0, i)

        def log_gain(x):
            return math.log(abs(_loop(Ai, bi, ci, np.array([x]), Ts)[0, 0, 0]))

        g = np.log(np.abs(_loop(Ai, bi, ci, w, Ts)[:, 0, 0]))
        ks = np.flatnonzero(np.sign(g[:-1]) != np.sign(g[1:]))
        assert ks.size >= 1
        delays = []
        for k in ks:
            lo, hi = w[k], w[k + 1]
            for _ in range(80):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if np.sign(log_gain(mid)) == np.sign(g[k]) else (lo, mid)
            wc = 0.5 * (lo + hi)
            phase = np.angle(_loop(Ai, bi, ci, np.array([wc]), Ts)[0, 0, 0])
            delays.append((np.mod(phase + math.pi, 2 * math.pi) / wc, wc))
        tau, wc = min(delays)
        assert got.channel_delay_s[0, i] == pytest.approx(tau, rel=1e-7)
        assert got.channel_crossover[0, i] == pytest.approx(wc, rel=1e-7)
        assert got.channel_delay_samples[0, i] == pytest.approx(tau / Ts, rel=1e-7)


def _delayed_radius(A, B, K0, i, d):
    """Spectral radius of u = K0 x with channel i's torque applied d samples late."""
    if d == 0:
        return float(np.abs(np.linalg.eigvals(A + B @ K0)).max())
    n = 6 + d
    F = np.zeros((n, n))
    o = [j for j in range(3) if j != i]
    F[:6, :6] = A + B[:, o] @ K0[o]
    F[:6, 6 + d - 1] = B[:, i]          # the oldest stored command acts now
    F[6, :6] = K0[i]                    # the newest command enters the line
    for k in range(1, d):
        F[6 + k, 6 + k - 1] = 1.0
    return float(np.abs(np.linalg.eigvals(F)).max())


def test_delay_margin_in_samples_separates_stable_from_unstable_whole_sample_delays(at_point):
    """A channel whose delay margin is between d and d + 1 samples stays stable with d samples
    of input delay and goes unstable with d + 1 (phase lag grows with delay at every crossover)."""
    A, B, K0, Ts = at_point
    got = loop_margins(A, B, K0, Ts)
    for i in range(3):
        d = int(math.floor(got.channel_delay_samples[0, i]))
        assert _delayed_radius(A, B, K0, i, d) < 1.0
        assert _delayed_radius(A, B, K0, i, d + 1) > 1.0


def test_disk_margin_closed_form_values():
    """Balanced disk: alpha = 2/3 is +-6.02 dB (gain 2) with 2 atan(1/3) = 36.87 deg; alpha >= 2 is (inf, 90)."""
    gm, pm = disk_to_gain_phase(np.array([2.0 / 3.0, 2.0, 0.0]))
    assert gm[0] == pytest.approx(20 * math.log10(2.0), rel=1e-12)
    assert pm[0] == pytest.approx(math.degrees(2 * math.atan(1.0 / 3.0)), rel=1e-12)
    assert math.isinf(gm[1]) and pm[1] == 90.0
    assert gm[2] == 0.0 and pm[2] == 0.0


def test_an_unstable_loop_has_no_margin(at_point):
    A, B, _, Ts = at_point
    got = loop_margins(A, B, np.zeros((3, 6)), Ts)  # no feedback: the integrators stay at z = 1
    assert got.spectral_radius[0] >= 1.0 - 1e-12
    assert got.disk[0] == 0.0 and got.gain_db[0] == 0.0 and np.all(got.channel_delay_s == 0.0)


@pytest.mark.parametrize("factor", [1, 2, 3])
def test_fine_grid_holds_the_build_points_and_stays_inside_the_envelope(flight, factor):
    from bankc.runtime.selector import Selector

    pts, (r, p) = fine_points(flight, factor)
    node_r, node_p = np.sort(flight.roll_values), np.sort(flight.pitch_values)
    assert np.all(np.isin(np.round(node_r, 12), np.round(r, 12)))
    assert np.all(np.isin(np.round(node_p, 12), np.round(p, 12)))
    assert np.allclose(np.diff(r), np.diff(node_r)[0] / factor)
    assert r.size == (node_r.size - 1) * factor + 1 + 2 * (factor // 2)
    sel = Selector(flight)
    assert all(sel.nearest(float(a), float(b))[1] for a, b in pts)


def test_a_point_on_a_cell_border_is_checked_with_every_controller_the_selector_may_hold(flight):
    """refine 2 puts points half-way between grid points: with hysteresis the runtime may fly
    either neighbour's controller there, so both are evaluated (brute-force distances here)."""
    m = bank_margins(flight, 2)
    ops = flight.operating_points
    for j in range(0, m.points.shape[0], 7):
        d = np.hypot(ops[:, 0] - m.points[j, 0], ops[:, 1] - m.points[j, 1])
        want = set(int(c) for c in flight.assignment[d <= d.min() + 2 * flight.hysteresis + 1e-12])
        assert set(m.pair_controller[m.pair_point == j].tolist()) == want


def test_inspect_margins_json_reports_every_controller_and_the_floor_warnings():
    res = runner.invoke(app, ["inspect", str(FLIGHT), "--margins", "--refine", "1", "--json"])
    assert res.exit_code == 0, res.output
    m = json.loads(res.stdout)["margins"]
    flight = load_bank(FLIGHT)
    assert [c["controller"] for c in m["controllers"]] == list(range(flight.n_controllers))
    assert m["points"] == flight.n_points and m["loops"] >= flight.n_points
    worst = min(c["delay"]["samples"] for c in m["controllers"])
    assert m["worst"]["delay"]["samples"] == worst
    below = worst < FLOORS.delay_samples
    assert any("delay margin" in w for w in m["warnings"]) == below


@pytest.mark.parametrize("path", [pytest.param(b, marks=() if b.name == "flight.h5" else pytest.mark.slow)
                                  for b in BANKS], ids=[b.name for b in BANKS])
def test_inspect_margins_runs_on_every_committed_bank(path, tmp_path):
    """The recommended bank in the README's suite, the other committed banks in the slow set."""
    res = runner.invoke(app, ["inspect", str(path), "--margins", "--refine", "1", "--plot", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert "worst MIMO" in res.stdout and "worst delay" in res.stdout
    assert (tmp_path / "margins.png").stat().st_size > 0


def test_validate_warns_below_the_delay_floor_and_still_passes():
    """banks/flight.h5's worst delay margin is under 2 samples (measured above): a warning, exit 0."""
    res = runner.invoke(app, ["inspect", str(FLIGHT), "--validate"])
    assert res.exit_code == 0, res.output
    assert "delay margin" in res.stdout and "below the floor of 2 samples" in res.stdout


def test_refine_without_margins_is_refused():
    res = runner.invoke(app, ["inspect", str(FLIGHT), "--refine", "2"])
    assert res.exit_code == 2 and "--refine: only with --margins" in res.output


def test_floor_warnings_follow_the_floors(flight):
    from dataclasses import replace

    from bankc.compile.margins import MarginFloors

    m = bank_margins(flight, 1)
    assert replace(m, floors=MarginFloors(0.0, 0.0, 0.0)).warnings() == []
    both = replace(m, floors=MarginFloors(math.inf, math.inf, math.inf)).warnings()
    assert len(both) == 2 and "MIMO disk margin" in both[0] and "delay margin" in both[1]


def test_build_reports_the_margins_of_the_bank_it_wrote(tmp_path):
    from helpers.configs import default_config, dump_toml, with_overrides

    cfg = tmp_path / "small.toml"
    cfg.write_text(dump_toml(with_overrides(default_config(), {
        "envelope.roll_count": 4, "envelope.pitch_count": 3, "gap.solver": "hamiltonian"})))
    out = tmp_path / "b.h5"
    res = runner.invoke(app, ["build", str(cfg), "-o", str(out), "--jobs", "1"])
    assert res.exit_code == 0, res.output
    line = next(ln for ln in res.output.splitlines() if ln.strip().startswith("margins "))
    m = bank_margins(load_bank(out))
    assert m.summary_line() in line
    for w in m.warnings():
        assert w in res.output


def test_a_one_point_bank_is_checked_at_its_point(tmp_path):
    """The LMPC baseline's bank (``points_deg = [[0, 0]]``): no point lies between points."""
    from bankc.sim.evaluate import hover_bank, load_evaluation_bank

    bank = hover_bank(load_evaluation_bank(FLIGHT).config, tmp_path)
    m = bank_margins(bank)
    assert m.points.shape == (1, 2) and np.allclose(m.points, bank.operating_points)
    own = loop_margins(bank.model_A[0], bank.model_B[0], bank.K0[0], bank.sample_time)
    assert m.worst["mimo"]["disk"] == own.disk[0]


def test_build_and_validate_refine_as_far_as_the_point_cap_allows(flight):
    """11 x 11 points: 3x is 33 x 33 = 1089, 2x is 23 x 23 = 529, 1x the 121 points themselves."""
    from bankc.compile.margins import default_refine

    assert default_refine(flight) == 3
    assert default_refine(flight, max_points=1088) == 2
    assert default_refine(flight, max_points=528) == 1
    assert default_refine(flight, max_points=120) is None
