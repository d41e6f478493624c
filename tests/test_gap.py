"""bankc.gap against published values, closed forms, a direct frequency sweep and a
second solver; plus the error contract and the public API.

Every expected number here comes from outside the code under test: a publication, a
formula worked by hand, an independent evaluation of the frequency response, or the
other solver.
"""

import math
import pickle
import subprocess
import sys

import control
import numpy as np
import pytest

from bankc import gap as G
from bankc.compile.linearize import linearize
from bankc.errors import BankcTypeError, NonFiniteError, SampleTimeError, ShapeError

from conftest import PAPER_INERTIA

SOLVERS = ("sdp", "hamiltonian")
PUBLISHED_TOL = 1e-4  # acceptance: published values to 1e-4
SOLVER_AGREEMENT = 1e-6  # acceptance: SDP vs Hamiltonian
TS = 0.004  # s, the paper's sample time

tf = control.tf


def chordal_sweep(P1, P2, omegas, discrete=False):
    """max over a grid of the pointwise chordal distance (Vinnicombe 2001, eq. 3.6)
    sigma_max((I + P2 P2^*)^-1/2 (P1 - P2) (I + P1^* P1)^-1/2), evaluated from the plants'
    own frequency responses (no coprime factors). A lower bound of the nu-gap."""

    def response(P, w):
        A, B, C, D = (np.atleast_2d(np.asarray(M, float)) for M in (P.A, P.B, P.C, P.D))
        s = np.exp(1j * w) if discrete else 1j * w
        return C @ np.linalg.solve(s * np.eye(A.shape[0]) - A, B) + D

    def inv_sqrt(H):
        w, V = np.linalg.eigh(H)
        return (V / np.sqrt(w)) @ V.conj().T

    best, arg = 0.0, None
    for w in omegas:
        H1, H2 = response(P1, w), response(P2, w)
        p, m = H1.shape
        K = (
            inv_sqrt(np.eye(p) + H2 @ H2.conj().T)
            @ (H1 - H2)
            @ inv_sqrt(np.eye(m) + H1.conj().T @ H1)
        )
        k = np.linalg.norm(K, 2)
        if k > best:
            best, arg = k, w
    return best, arg


# ----------------------------------------------------------------------------------------
# Published values and closed forms (acceptance 1)
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("k1, k2", [(2.0, 0.5), (0.0, 3.0), (-1.5, 4.0), (10.0, 10.5)])
def test_static_gains_closed_form(solver, k1, k2):
    # Vinnicombe (2001), sec. 3.2: for constants the nu-gap is the chordal distance
    # |k1 - k2| / sqrt((1 + k1^2)(1 + k2^2)); so is the gap (sine of the angle between the
    # two graph lines, reached by a constant Q).
    expected = abs(k1 - k2) / math.sqrt((1 + k1**2) * (1 + k2**2))
    assert G.nugap(k1, k2, solver=solver) == pytest.approx(expected, abs=1e-12)
    assert G.gap(k1, k2) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("solver", SOLVERS)
def test_gains_one_and_minus_one(solver):
    # The graphs of 1 and -1 are orthogonal: nu-gap 1, and det(G2^* G1) vanishes because
    # I + D2'D1 = 1 + (-1)(1) = 0.
    info = G.nugap_info(1.0, -1.0, solver=solver)
    assert info.value == 1.0
    assert not info.winding_ok
    assert "I + D2'D1" in info.reason
    assert math.isnan(info.peak_frequency)
    assert G.gap(1.0, -1.0) == pytest.approx(1.0, abs=1e-12)


# MATLAB Robust Control Toolbox, `gapmetric` reference page, "Compute Gap Metrics for
# Stable and Unstable Plant Models": P1 = tf(1,[1 -0.001]), P2 = tf(1,[1 0.001]) gives
# nugap = 0.0020; the further values are those of issue 2 (MATLAB gapmetric / DescriptorSystems.jl
# gnugap), 0.1390 published to 1e-3.
PUBLISHED = [
    pytest.param(
        tf(1, [1, -0.001]),
        tf(1, [1, 0.001]),
        0.0020,
        PUBLISHED_TOL,
        id="1/(s-0.001) vs 1/(s+0.001)",
    ),
    pytest.param(
        tf([1, 2], [1, 5, 10]),
        tf([1, 1], [1, 3, 10]),
        0.1390,
        1e-3,
        id="(s+2)/(s^2+5s+10) vs (s+1)/(s^2+3s+10)",
    ),
    pytest.param(
        tf(50, [1, 50]),
        tf(400, np.polymul([1, 50], [1, 8])),
        0.6147,
        PUBLISHED_TOL,
        id="50/(s+50) vs 400/((s+50)(s+8))",
    ),
    pytest.param(
        tf(1, [1, 0, 0]), tf(1, [1, 0]), 1 / math.sqrt(2), PUBLISHED_TOL, id="1/s^2 vs 1/s"
    ),
]


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("P1, P2, expected, tol", PUBLISHED)
def test_published_nugap(solver, P1, P2, expected, tol):
    info = G.nugap_info(P1, P2, solver=solver)
    assert info.winding_ok and info.reason == ""
    assert info.value == pytest.approx(expected, abs=tol)
    assert info.solver == solver


@pytest.mark.parametrize("solver", SOLVERS)
def test_double_integrator_vs_integrator_peak(solver):
    # chordal distance of 1/s^2 and 1/s at omega: omega / sqrt(omega^4 + 1) (worked by
    # hand), maximal 1/sqrt(2) at omega = 1 rad/s.
    info = G.nugap_info(tf(1, [1, 0, 0]), tf(1, [1, 0]), solver=solver)
    assert info.value == pytest.approx(1 / math.sqrt(2), abs=1e-8)
    assert info.peak_frequency == pytest.approx(1.0, rel=1e-3)


@pytest.mark.parametrize("solver", SOLVERS)
def test_unstable_vs_stable_first_order(solver):
    # 1/(s - a) vs 1/(s + a): chordal distance 2a / (1 + a^2 + omega^2), largest at 0.
    # Vinnicombe's condition wno det(1 + P2^* P1) + eta(P1) - eta(P2) - eta0(P2) = 0:
    # 1 + P2^* P1 = ((s - a)^2 - 1) / (s - a)^2 has zeros a +/- 1, a double pole at a and
    # eta(P1) = 1. a = 0.5: one RHP zero, wno = 1 - 2 = -1, condition holds: 0.8.
    # a = 2: two RHP zeros, wno = 0, condition fails: 1.
    ok = G.nugap_info(tf(1, [1, -0.5]), tf(1, [1, 0.5]), solver=solver)
    assert ok.winding_ok and ok.value == pytest.approx(0.8, abs=1e-7)
    assert ok.peak_frequency == pytest.approx(0.0, abs=1e-6)
    bad = G.nugap_info(tf(1, [1, -2]), tf(1, [1, 2]), solver=solver)
    assert not bad.winding_ok and bad.value == 1.0 and bad.status == "winding"
    assert "winding number" in bad.reason


def test_sweep_agrees_with_solvers_on_published_pairs():
    # an independent lower bound: the plants' own chordal distance on a dense grid
    omegas = np.logspace(-6, 3, 3001)  # omega = 0 is a pole of 1/s
    for param in PUBLISHED:
        P1, P2, _, _ = param.values
        sweep, _ = chordal_sweep(control.ss(P1), control.ss(P2), omegas)
        value = G.nugap(P1, P2, solver="hamiltonian")
        assert sweep <= value + 1e-12
        assert sweep == pytest.approx(value, abs=1e-5)


def test_gap_metric_published_pair():
    # MATLAB's page prints gap = 0.0021 for 1/(s -+ 0.001) (computed to its default relative
    # accuracy 1e-3). The true value is 0.0020: the constant Q = q below already achieves
    # ||G1 - G2 q||_inf = 0.0020 on a dense grid, and the gap can't be below the nu-gap.
    P1, P2 = tf(1, [1, -0.001]), tf(1, [1, 0.001])
    g1, g2 = G.prepare(P1), G.prepare(P2)
    omegas = np.concatenate([[0.0], np.logspace(-5, 4, 2000)])

    def resp(sys):  # (len(omegas), 2) column responses of the SISO graph symbols
        A, B, C, D = sys
        return np.array(
            [(C @ np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B) + D)[:, 0] for w in omegas]
        )

    G1, G2 = resp(g1.right), resp(g2.right)
    qs = np.linspace(0.99990, 1.0, 101)
    # a valid upper bound on the directed gap: the best constant (stable) Q = q on the grid
    upper = min(np.linalg.norm(G1 - G2 * q, axis=1).max() for q in qs)
    nu = G.nugap(P1, P2, solver="hamiltonian")
    for d in (G.directed_gap(P1, P2), G.directed_gap(P2, P1), G.gap(P1, P2)):
        assert nu - 1e-9 <= d <= upper + 1e-7
    assert G.gap(P1, P2) == pytest.approx(0.0020, abs=PUBLISHED_TOL)


def _flaky_solve(monkeypatch, failures):
    """Make cvxpy's Problem.solve raise SolverError ``failures`` times (each call), then work;
    returns the list of tolerances Clarabel was asked for."""
    import cvxpy as cp

    asked, real = [], cp.Problem.solve

    def solve(self, *args, **kwargs):
        asked.append(kwargs.get("tol_gap_rel"))
        if len(asked) <= failures:
            raise cp.error.SolverError("Solver 'CLARABEL' failed.")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(cp.Problem, "solve", solve)
    return asked


def test_sdp_retries_at_a_looser_tolerance(monkeypatch):
    # an interior-point stall at tol is retried at 100 x tol; the value still agrees with the
    # Hamiltonian iteration to that accuracy and the status says which tolerance was met
    P1, P2 = tf([1, 2], [1, 5, 10]), tf([1, 1], [1, 3, 10])
    exact = G.nugap(P1, P2, solver="hamiltonian")
    asked = _flaky_solve(monkeypatch, 1)
    info = G.nugap_info(P1, P2, solver="sdp", tol=1e-8)
    assert asked == [1e-8, 1e-6]
    assert info.status.endswith("(tol 1e-06)")
    assert info.value == pytest.approx(exact, abs=1e-5)
    asked.clear()
    assert G.directed_gap(P1, P2) == pytest.approx(G.directed_gap(P2, P1), abs=1e-5)


def test_sdp_that_never_converges_names_every_attempt(monkeypatch):
    from bankc.errors import NumericalError

    _flaky_solve(monkeypatch, 99)
    with pytest.raises(NumericalError, match=r"tol 1e-08.*tol 1e-06.*tol 0.0001"):
        G.nugap(tf(1, [1, 1]), tf(1, [1, 2]), solver="sdp")


def test_directed_gaps_equal_below_one():
    # Georgiou (1988): if the gap is < 1 the two directed gaps coincide
    pairs = [
        (tf([1, 2], [1, 5, 10]), tf([1, 1], [1, 3, 10])),
        (tf(50, [1, 50]), tf(400, np.polymul([1, 50], [1, 8]))),
        (tf(1, [1, 0, 0]), tf(1, [1, 0])),
    ]
    for P1, P2 in pairs:
        a, b = G.directed_gap(P1, P2), G.directed_gap(P2, P1)
        assert max(a, b) < 1
        assert a == pytest.approx(b, abs=1e-6)
        assert G.nugap(P1, P2, solver="hamiltonian") <= max(a, b) + 1e-9


# ----------------------------------------------------------------------------------------
# Factorizations: independent checks of the definitions
# ----------------------------------------------------------------------------------------


def _eval(sys, s):
    A, B, C, D = sys
    return C @ np.linalg.solve(s * np.eye(A.shape[0]) - A, B) + D


@pytest.mark.parametrize("dt", [0.0, 0.1])
def test_factors_are_normalized_coprime(dt, rng):
    # random 3-state 2x2 plant with an integrator (continuous) or a pole at z = 1 (discrete)
    n, p, m = 3, 2, 2
    A = rng.standard_normal((n, n)) * 0.3
    A[0, :] = 0.0
    A[0, 0] = 1.0 if dt else 0.0
    B, C, D = rng.standard_normal((n, m)), rng.standard_normal((p, n)), rng.standard_normal((p, m))
    g = G.prepare((A, B, C, D), dt=dt)
    for Ag in (g.right[0], g.left[0]):  # stable factors
        ev = np.linalg.eigvals(Ag)
        assert (np.abs(ev).max() < 1.0) if dt else (ev.real.max() < 0.0)
    for w in (0.3, 1.0, 2.5):
        s = np.exp(1j * w) if dt else 1j * w
        Gr, Gl = _eval(g.right, s), _eval(g.left, s)
        np.testing.assert_allclose(Gr.conj().T @ Gr, np.eye(m), atol=1e-10)  # inner
        np.testing.assert_allclose(Gl @ Gl.conj().T, np.eye(p), atol=1e-10)  # co-inner
        np.testing.assert_allclose(Gl @ Gr, 0.0, atol=1e-10)
        Pz = C @ np.linalg.solve(s * np.eye(n) - A, B) + D
        N, M = Gr[:p], Gr[p:]
        np.testing.assert_allclose(N @ np.linalg.inv(M), Pz, atol=1e-9)  # P = N M^-1
        Mt, Nt = -Gl[:, :p], Gl[:, p:]
        np.testing.assert_allclose(np.linalg.inv(Mt) @ Nt, Pz, atol=1e-9)  # P = M~^-1 N~


# ----------------------------------------------------------------------------------------
# Discrete time: both routes agree
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("solver", SOLVERS)
def test_discrete_bilinear_route_agrees_with_continuous(solver):
    # The nu-gap is invariant under the bilinear (Tustin) map, and the peak frequency maps
    # by theta = 2 arctan(omega Ts / 2).
    Ts = 0.5
    P1, P2 = tf([1, 2], [1, 5, 10]), tf([1, 1], [1, 3, 10])
    c = G.nugap_info(P1, P2, solver=solver)
    d = G.nugap_info(
        control.sample_system(P1, Ts, method="bilinear"),
        control.sample_system(P2, Ts, method="bilinear"),
        solver=solver,
    )
    assert d.value == pytest.approx(c.value, abs=1e-7)
    assert d.peak_frequency == pytest.approx(2 * math.atan(c.peak_frequency * Ts / 2), rel=1e-3)


def test_discrete_direct_sweep_on_unit_circle():
    # ZOH models evaluated directly on the unit circle (no bilinear map anywhere)
    Ts = 0.1
    P1 = control.sample_system(control.ss(tf(1, [1, 0, 0])), Ts, method="zoh")  # z = 1 twice
    P2 = control.sample_system(control.ss(tf(1, [1, 0])), Ts, method="zoh")  # z = 1
    thetas = np.concatenate([np.geomspace(1e-6, 0.1, 2000), np.linspace(0.1, math.pi, 4000)])
    sweep, theta = chordal_sweep(P1, P2, thetas, discrete=True)
    info = G.nugap_info(P1, P2, solver="hamiltonian")
    assert info.winding_ok
    assert sweep <= info.value + 1e-12
    assert sweep == pytest.approx(info.value, abs=1e-6)
    assert 0.0 <= info.peak_frequency <= math.pi
    assert G.nugap(P1, P2, solver="sdp") == pytest.approx(info.value, abs=SOLVER_AGREEMENT)


# ----------------------------------------------------------------------------------------
# The paper's attitude models (acceptance 3)
# ----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def attitude_models():
    rng = np.random.default_rng(7)
    ops = np.column_stack([rng.uniform(-math.pi, math.pi, 100), rng.uniform(-1.5, 1.5, 100)])
    ops[:, 0] = np.where(ops[:, 0] == -math.pi, math.pi, ops[:, 0])  # roll in (-pi, pi]
    return linearize(ops, PAPER_INERTIA, TS)


def test_attitude_models_solvers_agree_on_50_pairs(attitude_models):
    lm = attitude_models
    rng = np.random.default_rng(11)
    pairs = set()
    while len(pairs) < 50:
        i, j = sorted(rng.choice(len(lm), size=2, replace=False))
        pairs.add((int(i), int(j)))
    symbols = {}
    worst, n_ok = 0.0, 0
    for i, j in sorted(pairs):
        for k in (i, j):
            if k not in symbols:
                symbols[k] = G.prepare((lm.A[k], lm.B[k], lm.C, lm.D), dt=TS)
        h = G.nugap_info(symbols[i], symbols[j], solver="hamiltonian")
        s = G.nugap_info(symbols[i], symbols[j], solver="sdp")
        # distant operating points are nearly orthogonal at low frequency (nu-gap -> 1):
        # both solvers take the same decision unless the value is 1 to their accuracy
        assert h.winding_ok == s.winding_ok or min(h.value, s.value) >= 1 - SOLVER_AGREEMENT
        assert 0.0 <= h.value <= 1.0
        if h.winding_ok:
            assert s.status == "optimal"
            assert 0.0 <= h.peak_frequency <= math.pi
            n_ok += 1
        worst = max(worst, abs(h.value - s.value))
    assert worst <= SOLVER_AGREEMENT
    assert n_ok >= 25  # most pairs are not at the boundary case


def test_attitude_model_direct_sweep(attitude_models):
    # two attitude models (double integrators, all poles at z = 1, C = I): the
    # Hamiltonian value against the MIMO chordal distance swept on the unit circle
    lm = attitude_models
    P1, P2 = lm.statespace(0), lm.statespace(1)
    value = G.nugap(P1, P2, solver="hamiltonian")
    sweep, _ = chordal_sweep(P1, P2, np.geomspace(1e-6, math.pi, 3000), discrete=True)
    assert sweep <= value + 1e-9
    assert sweep == pytest.approx(value, abs=1e-4)
    assert G.nugap(P1, P1, solver="sdp") <= 1e-7
    assert G.gap(P1, P1) <= 1e-7


# ----------------------------------------------------------------------------------------
# Inputs, prepared path, determinism
# ----------------------------------------------------------------------------------------


def test_input_kinds_agree():
    P = tf([1, 2], [1, 5, 10])
    ss = control.ss(P)
    tup = (ss.A, ss.B, ss.C, ss.D)
    ref = G.nugap(P, tf(1, [1, 0]), solver="hamiltonian")
    assert G.nugap(ss, tf(1, [1, 0]), solver="hamiltonian") == pytest.approx(ref, abs=1e-12)
    assert G.nugap(tup, tf(1, [1, 0]), solver="hamiltonian") == pytest.approx(ref, abs=1e-12)
    assert G.nugap(G.prepare(tup), G.prepare(tf(1, [1, 0])), solver="hamiltonian") == pytest.approx(
        ref, abs=1e-12
    )


def test_mimo_transfer_function_without_slycot():
    # a 2x2 transfer matrix (each entry realized separately) vs its own state space
    num = [[[1.0], [1.0, 2.0]], [[3.0], [1.0]]]
    den = [[[1.0, 1.0], [1.0, 3.0, 2.0]], [[1.0, 5.0], [1.0, 0.0]]]
    P = tf(num, den)
    A = np.diag([-1.0, -1.0, -5.0, 0.0])
    B = np.array([[1.0, 0], [0, 1.0], [1.0, 0], [0, 1.0]])
    C = np.array([[1.0, 1.0, 0, 0], [0, 0, 3.0, 1.0]])
    # entry (0, 1) = (s + 2)/((s + 1)(s + 2)) = 1/(s + 1)
    assert G.nugap(P, (A, B, C, np.zeros((2, 2))), solver="hamiltonian") <= 1e-8
    # McMillan degree 3: the two 1/(s + 1) entries of row 1 share one state
    assert G.prepare(P).order == 3


@pytest.mark.parametrize("solver", SOLVERS)
def test_not_strictly_proper_and_static_mix(solver):
    # P1 = (s + 3)/(s + 1) vs the static gain 1: chordal distance |2/(jw + 1)| /
    # sqrt((1 + |P1|^2) * 2), largest at w = 0 where P1 = 3: 2 / sqrt(10 * 2).
    info = G.nugap_info(tf([1, 3], [1, 1]), 1.0, solver=solver)
    assert info.value == pytest.approx(2 / math.sqrt(20), abs=1e-7)


def test_prepared_symbols_pickle_and_match(attitude_models):
    lm = attitude_models
    g1 = G.prepare(lm.statespace(3))
    g2 = G.prepare((lm.A[4], lm.B[4], lm.C, lm.D), dt=TS)
    h1, h2 = pickle.loads(pickle.dumps(g1)), pickle.loads(pickle.dumps(g2))
    for solver in SOLVERS:
        direct = G.nugap_info(lm.statespace(3), lm.statespace(4), solver=solver)
        assert G.nugap_info(h1, h2, solver=solver) == G.nugap_info(g1, g2, solver=solver)
        assert G.nugap(g1, g2, solver=solver) == pytest.approx(direct.value, abs=1e-12)
    assert g1.order == 6 and g1.dt == TS and (g1.n_outputs, g1.n_inputs) == (6, 3)


def test_deterministic_across_processes(attitude_models):
    lm = attitude_models
    here = [G.nugap(lm.statespace(5), lm.statespace(6), solver=s) for s in SOLVERS]
    code = (
        "import math, numpy as np\n"
        "from bankc import gap as G\n"
        "from bankc.compile.linearize import linearize\n"
        "PAPER_INERTIA = np.diag([0.021, 0.023, 0.032])\n"
        "rng = np.random.default_rng(7)\n"
        "ops = np.column_stack([rng.uniform(-math.pi, math.pi, 100), rng.uniform(-1.5, 1.5, 100)])\n"
        f"lm = linearize(ops, PAPER_INERTIA, {TS})\n"
        "print(repr([G.nugap(lm.statespace(5), lm.statespace(6), solver=s) for s in ('sdp', 'hamiltonian')]))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    there = eval(out.stdout.strip())
    assert there == pytest.approx(here, abs=1e-12)


def test_import_is_light():
    code = (
        "import sys, bankc.gap\n"
        "heavy = [m for m in ('cvxpy', 'control', 'scipy', 'clarabel') if m in sys.modules]\n"
        "print(heavy)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_public_api():
    assert G.__all__ == [
        "GraphSymbol",
        "NugapInfo",
        "prepare",
        "nugap",
        "nugap_info",
        "gap",
        "directed_gap",
    ]
    fields = set(G.NugapInfo.__dataclass_fields__)
    assert {"value", "peak_frequency", "winding_ok", "reason", "solver", "status"} <= fields


# ----------------------------------------------------------------------------------------
# Errors (acceptance 5): one valid input, break one thing per test
# ----------------------------------------------------------------------------------------

A0 = np.array([[0.0, 1.0], [0.0, 0.0]])
B0 = np.array([[0.0], [1.0]])
C0 = np.array([[1.0, 0.0]])
D0 = np.zeros((1, 1))


def test_valid_reference_input():
    assert G.nugap((A0, B0, C0, D0), (A0, B0, C0, D0), solver="hamiltonian") <= 1e-8


def test_mismatched_plant_shapes():
    with pytest.raises(ShapeError, match=r"P1 is 1x1.*P2 is 2x1"):
        G.nugap((A0, B0, C0, D0), (A0, B0, np.eye(2), np.zeros((2, 1))))


@pytest.mark.parametrize(
    "which, bad, pattern",
    [
        (0, np.zeros((2, 3)), "A must be square"),
        (1, np.zeros((3, 1)), r"B has shape \(3, 1\); expected \(2, 1\)"),
        (2, np.zeros((1, 3)), r"C has shape \(1, 3\); expected \(1, 2\)"),
        (3, np.zeros((1, 2)), r"B has shape \(2, 1\); expected \(2, 2\)"),
    ],
)
def test_mismatched_matrix_shapes(which, bad, pattern):
    mats = [A0, B0, C0, D0]
    mats[which] = bad
    with pytest.raises(ShapeError, match=pattern):
        G.prepare(tuple(mats))


def test_mixed_continuous_and_discrete():
    with pytest.raises(
        SampleTimeError, match=r"P1 is continuous \(dt=0\), P2 is discrete \(dt=0.1 s\)"
    ):
        G.nugap(tf(1, [1, 1]), tf(1, [1, -0.5], 0.1))
    assert issubclass(SampleTimeError, ValueError)


def test_different_sample_times():
    with pytest.raises(SampleTimeError, match=r"dt=0.1 s, P2 has dt=0.2 s"):
        G.nugap(tf(1, [1, -0.5], 0.1), tf(1, [1, -0.5], 0.2))


def test_keyword_dt_conflicts_with_system():
    with pytest.raises(SampleTimeError, match="disagrees"):
        G.prepare(tf(1, [1, -0.5], 0.1), dt=0.2)


@pytest.mark.parametrize("dt", [-0.1, math.nan, True])
def test_invalid_sample_time(dt):
    with pytest.raises(SampleTimeError, match="expected"):
        G.prepare((A0, B0, C0, D0), dt=dt)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("which", range(4))
def test_non_finite_entries(which, value):
    mats = [M.copy() for M in (A0, B0, C0, D0)]
    mats[which][0, 0] = value
    with pytest.raises(NonFiniteError, match="NaN or Inf; expected finite"):
        G.nugap(tuple(mats), (A0, B0, C0, D0))


def test_non_finite_transfer_function():
    with pytest.raises(NonFiniteError):
        G.prepare(tf([1.0, math.nan], [1.0, 1.0]))


@pytest.mark.parametrize("bad", ["plant", {"A": 1}, None, (A0, B0, C0), (A0, "x", C0, D0), 1j])
def test_non_numeric_input(bad):
    with pytest.raises(BankcTypeError, match="expected|must be"):
        G.nugap(bad, (A0, B0, C0, D0))


def test_unknown_solver_and_tolerance():
    with pytest.raises(ValueError, match="solver must be one of"):
        G.nugap(1.0, 2.0, solver="bisection")
    with pytest.raises(ValueError, match="tol must be"):
        G.nugap(1.0, 2.0, tol=0.5)
