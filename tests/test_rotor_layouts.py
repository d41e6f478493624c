"""Rotor layouts other than eq. 3's "+": the rows the compiler, the runtime and the C step use
against an independent extent of the rotor polytope, and the evaluation's mixer.

The truth: the torques the rotors make at thrust T are the image of the slice
{w in [w_min, w_max]^n : kT sum(w) = T} through the mixer's torque rows. Its vertices lie on
the edges of the box (one rotor free, the others at a limit, the free one fixed by the
thrust), so its support function in a direction u is the largest u . tau over those edge
points: enumerated here, with no facet, greedy or LP of bankc's. The rows' support (a linear
program over the rows) must equal it in every direction, and the two sets are then equal.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from bankc.errors import ConfigError
from bankc.quadrotor import LAYOUTS, Multirotor, Rotors, layout_geometry

ROOT = Path(__file__).resolve().parents[1]
KT, KQ = 1.22e-5, 1.952e-7
DIRECTIONS = 2000


def _mixer(positions, km, kT=KT):
    """[T, tau] = M w, written from the torque of a thrust along -z at (px, py) (body x
    forward, y right, z down): r x F = (-py f, px f, 0), plus km f about z."""
    px, py = np.asarray(positions, float).T
    return kT * np.vstack([np.ones_like(px), -py, px, np.asarray(km, float)])


def _edge_points(M, thrust, w_min, w_max):
    """Torques of the vertices of {w in box : M[0] w = T}, as points on the box's edges."""
    n = M.shape[1]
    out = []
    for free in range(n):
        others = [i for i in range(n) if i != free]
        for corner in itertools.product((w_min, w_max), repeat=n - 1):
            w = np.zeros(n)
            w[others] = corner
            w[free] = (thrust - M[0, others] @ np.array(corner)) / M[0, free]
            if w_min - 1e-9 * w_max <= w[free] <= w_max * (1 + 1e-12):
                out.append(M[1:] @ w)
    return np.array(out)


def _rows_vertices(G, lo, hi):
    """Vertices of {tau : lo <= G tau <= hi}: every triple of face planes, solved, kept when
    it satisfies all rows."""
    N = np.vstack([G, G])
    b = np.concatenate([lo, hi])
    T = np.array(list(itertools.combinations(range(N.shape[0]), 3)))
    A = N[T]  # (k, 3, 3)
    ok = np.abs(np.linalg.det(A)) > 1e-10
    V = np.linalg.solve(A[ok], b[T[ok]][..., None])[..., 0]
    g = V @ G.T
    tol = 1e-9 * max(1.0, float(np.abs(b).max()))
    return V[np.all((g >= lo - tol) & (g <= hi + tol), axis=1)]


def _rows_support(G, lo, hi, U):
    """max u . tau over lo <= G tau <= hi, for each row u of U (linear programs)."""
    from scipy.optimize import linprog

    A, b = np.vstack([G, -G]), np.concatenate([hi, -lo])
    out = []
    for u in U:
        r = linprog(-u, A_ub=A, b_ub=b, bounds=[(None, None)] * 3, method="highs")
        assert r.status == 0
        out.append(-r.fun)
    return np.array(out)


def _directions(seed=0, n=DIRECTIONS):
    U = np.random.default_rng(seed).normal(size=(n, 3))
    U = np.vstack([U / np.linalg.norm(U, axis=1, keepdims=True), np.eye(3), -np.eye(3)])
    return U


def _assert_rows_are_polytope(G, lo, hi, M, thrust, w_min, w_max, seed=0):
    """The rows' support equals the edge points' in every direction; returns the worst
    relative gap (N m per N m of the polytope's size)."""
    pts = _edge_points(M, thrust, w_min, w_max)
    U = _directions(seed)
    truth = (U @ pts.T).max(axis=1)
    rows = (U @ _rows_vertices(G, lo, hi).T).max(axis=1)
    size = float(np.abs(pts).max())
    gap = float(np.abs(rows - truth).max()) / size
    assert gap < 1e-9, gap
    return gap


# --- the polytope of each layout ---------------------------------------------------------------

@pytest.mark.parametrize("layout", [k for k in LAYOUTS if k != "plus"])
@pytest.mark.parametrize("w_min", [0.0, 150.0**2])
def test_layout_rows_equal_the_rotor_polytope_at_every_thrust(layout, w_min):
    pos, km = layout_geometry(layout, 0.225, KT, KQ)
    w_max = 700.0**2
    rot = Multirotor(pos, km, KT, math.sqrt(w_min), 700.0)
    M = _mixer(pos, km)
    assert np.allclose(rot.mixer_matrix(), M, rtol=1e-15, atol=0)
    n = km.size
    assert rot.thrust_range == pytest.approx((n * KT * w_min, n * KT * w_max), rel=1e-12)
    for frac in (0.05, 0.3, 0.5, 0.77, 0.95):
        T = n * KT * (w_min + frac * (w_max - w_min))
        lo, hi = rot.row_bounds(T)
        _assert_rows_are_polytope(rot.rows(), lo, hi, M, T, w_min, w_max, seed=int(frac * 100))
        # the greedy support (what torque_extent reports) agrees with the edge points too
        pts = _edge_points(M, T, w_min, w_max)
        for i in range(3):
            e = np.eye(3)[i]
            assert rot.support(T, e) == pytest.approx((pts @ e).max(), rel=1e-12)
            assert rot.torque_extent(T)[i] == pytest.approx(min((pts @ e).max(), -(pts @ e).min()), rel=1e-12)


def test_the_general_rows_of_plus_rotors_are_eq_3s():
    """Eq. 3's "+" written as four rotors (rear, left, front, right; yaw -kQ, +kQ, -kQ, +kQ):
    the facet construction gives the closed-form rows and bounds of :class:`Rotors`."""
    l, w_max = 0.225, 700.0**2
    plus = Rotors(l, KT, KQ, 0.0, 700.0)
    pos = [(-l, 0.0), (0.0, -l), (l, 0.0), (0.0, l)]
    km = np.array([-1.0, 1.0, -1.0, 1.0]) * KQ / KT
    gen = Multirotor(pos, km, KT, 0.0, 700.0)
    assert np.allclose(gen.mixer_matrix(), plus.mixer_matrix(), rtol=1e-14, atol=0)
    T = 0.65 * 9.81
    G, (lo, hi) = gen.rows(), gen.row_bounds(T)
    Gp, (lop, hip) = plus.rows(), plus.row_bounds(T)
    assert G.shape == Gp.shape == (4, 3)
    for g, a, b in zip(Gp, lop, hip):  # each "+" row is a general row, up to its sign
        j = int(np.argmax(np.abs(G @ g)))
        s = float(np.sign(G[j] @ g))
        assert np.allclose(s * G[j], g, atol=1e-12)
        assert sorted((s * lo[j], s * hi[j])) == pytest.approx([a, b], rel=1e-12)
    _assert_rows_are_polytope(G, lo, hi, plus.mixer_matrix(), T, 0.0, w_max)
    assert np.allclose(gen.torque_extent_any_thrust(), plus.torque_extent_any_thrust(), rtol=1e-12)
    assert np.allclose(gen.box_rule(T), plus.box_rule(T), rtol=1e-12)


def test_any_thrust_extent_is_the_largest_over_thrusts():
    """Compared with a fine sweep of the edge-point extent over the thrust range."""
    pos, km = layout_geometry("hexa_x", 0.25, KT, KQ)
    rot = Multirotor(pos, km, KT, 100.0, 700.0)
    M = _mixer(pos, km)
    t_lo, t_hi = rot.thrust_range
    best = np.zeros(3)
    for T in np.linspace(t_lo, t_hi, 601)[1:-1]:
        pts = _edge_points(M, T, 100.0**2, 700.0**2)
        best = np.maximum(best, np.minimum(pts.max(axis=0), -pts.min(axis=0)))
    ext = rot.torque_extent_any_thrust()
    assert np.all(ext >= best * (1 - 1e-12)) and np.all(ext <= best * (1 + 1e-2)), (ext, best)


# --- configs ------------------------------------------------------------------------------------

def _cfg(**vehicle):
    import tomllib

    from bankc.compile.config import parse_config

    data = tomllib.loads((ROOT / "examples" / "x-frame.toml").read_text())
    base = dict(mass=0.65, inertia=[0.021, 0.023, 0.032], k_thrust=KT, rotor_speed_max=700.0)
    return parse_config({**data, "vehicle": {**base, **vehicle}})


def _hexa_rotors(r=0.25, km=0.016):
    return [dict(px=r * math.cos(math.radians(30 + 60 * k)), py=r * math.sin(math.radians(30 + 60 * k)),
                 km=km if k % 2 == 0 else -km) for k in range(6)]


def test_config_layouts_and_explicit_rotors():
    from bankc.compile.config import parse_config

    plus = _cfg(arm_length=0.225, k_torque=KQ)
    assert plus.vehicle.layout == "plus" and plus.vehicle.rotor_positions is None
    assert "layout" not in plus.to_toml() and "rotors" not in plus.to_toml()  # "+" text unchanged
    x = _cfg(layout="x", arm_length=0.225, k_torque=KQ)
    assert isinstance(x.vehicle.rotors, Multirotor) and x.vehicle.rotors.n_rotors == 4
    assert np.allclose(np.hypot(*x.vehicle.rotor_positions.T), 0.225)
    assert 'layout = "x"' in x.to_toml()
    h = _cfg(rotors=_hexa_rotors())
    assert h.vehicle.layout == "rotors" and h.vehicle.rotors.n_rotors == 6
    assert h.vehicle.arm_length == pytest.approx(0.25) and h.vehicle.k_torque == pytest.approx(0.016 * KT)
    again = parse_config(h.to_toml())
    assert np.array_equal(again.vehicle.rotor_positions, h.vehicle.rotor_positions)
    assert again.to_toml() == h.to_toml()
    # the explicit hexa equals the preset at the same geometry
    preset = _cfg(layout="hexa_x", arm_length=0.25, k_torque=0.016 * KT)
    assert np.allclose(preset.vehicle.rotors.rows(), h.vehicle.rotors.rows(), atol=1e-12)


@pytest.mark.parametrize("vehicle, path, words", [
    (dict(layout="y6", arm_length=0.2, k_torque=KQ), "vehicle.layout", "plus, x, hexa_x"),
    (dict(layout="x", k_torque=KQ), "vehicle.arm_length", "required"),
    (dict(rotors=_hexa_rotors(), arm_length=0.25), "vehicle.arm_length", "not both"),
    (dict(rotors=_hexa_rotors(), layout="x"), "vehicle.layout", "not both"),
    (dict(rotors=_hexa_rotors()[:3]), "vehicle.rotors", "short"),
    (dict(rotors=[dict(px=0.2 * k, py=0.0, km=0.01 * (-1) ** k) for k in range(1, 5)]), "vehicle.rotors", "rank 3"),
    (dict(rotors=[*_hexa_rotors()[:5], dict(px=0.0, py=0.0, km=0.01)]), "vehicle.rotors[5].px", "0 < hypot"),
    (dict(rotors=[*_hexa_rotors()[:5], dict(px=0.1, py=0.1, km=2.0)]), "vehicle.rotors[5].km", "[-1, 1]"),
    (dict(rotors=[{**r, "kq": 1.0} for r in _hexa_rotors()]), "vehicle.rotors.0.kq", "unknown key"),
    # all rotors on one side of the centre of mass: no thrust makes zero torque
    (dict(rotors=[dict(px=0.2 + 0.05 * k, py=0.1 * (-1) ** k, km=0.016 * (-1) ** k) for k in range(4)]),
     "vehicle.rotors", "rank"),
])
def test_config_errors_name_the_field(vehicle, path, words):
    with pytest.raises(ConfigError) as e:
        _cfg(**vehicle)
    assert e.value.path == path and words in str(e.value), str(e.value)


def test_an_unbalanced_layout_that_cannot_hover_without_torque_is_refused():
    # rank 4, but every rotor ahead of the centre of mass: zero pitch torque needs zero thrust
    rotors = [dict(px=0.1, py=0.2, km=0.016), dict(px=0.2, py=-0.2, km=-0.016),
              dict(px=0.3, py=-0.1, km=0.016), dict(px=0.15, py=0.1, km=-0.016)]
    with pytest.raises(ConfigError) as e:
        _cfg(rotors=rotors)
    assert e.value.path == "vehicle.rotors" and "zero torque" in str(e.value)


# --- built banks: stored rows, runtime rows, the plant's mixer, the C step -----------------------

@pytest.fixture(scope="module")
def banks(tmp_path_factory):
    from bankc.compile.pipeline import build_bank
    from bankc.runtime import load_bank

    out = {}
    for name in ("x-frame", "hexa"):
        path = tmp_path_factory.mktemp("layouts") / f"{name}.h5"
        build_bank(ROOT / "examples" / f"{name}.toml", path)
        out[name] = load_bank(path)
    return out


def _truth_mixer(bank):
    return _mixer(bank.rotor_positions, bank.rotor_moment_ratios, bank.k_thrust)


@pytest.mark.parametrize("name, n", [("x-frame", 4), ("hexa", 6)])
def test_bank_rows_at_hover_are_the_rotor_polytope(banks, name, n):
    b = banks[name]
    assert b.rotor_positions.shape == (n, 2) and b.input_limits == "rotor"
    w_min, w_max = b.rotor_speed_min**2, b.rotor_speed_max**2
    _assert_rows_are_polytope(b.input_rows, b.input_min, b.input_max, _truth_mixer(b), b.hover_thrust, w_min, w_max)
    # a second method for the rows' side: a linear program per direction
    U = _directions(7, 200)
    pts = _edge_points(_truth_mixer(b), b.hover_thrust, w_min, w_max)
    lp = _rows_support(b.input_rows, b.input_min, b.input_max, U)
    assert np.abs(lp - (U @ pts.T).max(axis=1)).max() < 1e-9 * float(np.abs(pts).max())
    # the torque box ("mixer") never cuts the rows: it contains every edge point at hover
    pts = _edge_points(_truth_mixer(b), b.hover_thrust, w_min, w_max)
    assert np.all(np.abs(pts) <= b.u_max * (1 + 1e-12))


@pytest.mark.parametrize("name", ["x-frame", "hexa"])
def test_runtime_rows_follow_the_thrust(banks, name):
    from bankc.runtime import MMPC

    b = banks[name]
    ctl = MMPC(b)
    w_min, w_max = b.rotor_speed_min**2, b.rotor_speed_max**2
    t_lo, t_hi = b.rotors.thrust_range
    ni = b.input_rows.shape[0]
    x = np.array([0.3, -0.2, 0.1, 2.0, -1.0, 0.5])
    for frac in (0.1, 0.35, 0.6, 0.9):
        T = t_lo + frac * (t_hi - t_lo)
        r = ctl.step(x, np.zeros(6), T)
        lo, hi = (a.reshape(-1, ni) for a in ctl.state.input_bounds(ctl.settings))
        assert np.array_equal(lo[0], lo[-1]) and np.array_equal(hi[0], hi[-1])
        _assert_rows_are_polytope(b.input_rows, lo[0], hi[0], _truth_mixer(b), T, w_min, w_max, seed=int(10 * frac))
        # the step's torque is one the rotors make at T
        pts = _edge_points(_truth_mixer(b), T, w_min, w_max)
        assert _inside_hull(r.u, pts)


def _inside_hull(u, pts, tol=1e-9):
    """u in the convex hull of pts (a feasibility LP over convex weights)."""
    from scipy.optimize import linprog

    k = pts.shape[0]
    r = linprog(np.zeros(k), A_eq=np.vstack([pts.T, np.ones(k)]), b_eq=np.concatenate([u, [1.0]]),
                bounds=[(0, None)] * k, method="highs")
    return r.status == 0


@pytest.mark.parametrize("name", ["x-frame", "hexa"])
def test_plant_uses_the_banks_mixer(banks, name):
    """The evaluation's vehicle from the bank: its rotors are the bank's, the mixer realizes
    every torque inside the polytope exactly, and a demand outside is reduced into it."""
    from bankc.sim.mixer import allocate
    from bankc.sim.plant import Plant
    from bankc.sim.vehicle import Vehicle

    b = banks[name]
    v = Vehicle.from_config(b)
    rot = v.rotors
    assert isinstance(rot, Multirotor) and np.allclose(rot.rows(), b.input_rows, atol=1e-12)
    M = _truth_mixer(b)
    w_min, w_max = b.rotor_speed_min**2, b.rotor_speed_max**2
    rng = np.random.default_rng(3)
    T = b.hover_thrust
    pts = _edge_points(M, T, w_min, w_max)
    worst = 0.0
    for _ in range(60):  # random points of the polytope: convex combinations of its vertices
        c = rng.dirichlet(np.ones(pts.shape[0]) * 0.3)
        tau = c @ pts
        w = allocate(rot, T, tau)
        assert np.all(w >= w_min) and np.all(w <= w_max)
        got = M @ w
        assert got[0] == pytest.approx(T, rel=1e-9)
        worst = max(worst, float(np.abs(got[1:] - tau).max()))
    assert worst < 1e-9 * float(np.abs(pts).max()), worst
    for _ in range(30):  # far outside: what is realized lies in the polytope, thrust kept
        tau = rng.normal(size=3) * 5.0
        w = allocate(rot, T, tau)
        got = M @ w
        assert got[0] == pytest.approx(T, rel=1e-9) and _inside_hull(got[1:], pts, 1e-7)
    # the plant integrates the same mixer: n rotor speeds, its wrench is M w
    p = Plant(v)
    assert p.rotor_speeds.size == b.rotor_moment_ratios.size
    w = allocate(rot, T, 0.5 * pts[0])
    p.advance(w, 0.004)
    Tp, taup = p.wrench()
    assert np.allclose(np.concatenate([[Tp], taup]), M @ w, rtol=1e-12, atol=1e-15)


def test_closed_loop_on_an_x_frame(banks):
    """The evaluation's harness with the X bank flying its own vehicle: every torque the plant
    received is the mixer's output for the logged rotor speeds, inside the rotor limits, and
    the 30 deg roll set point is reached."""
    from bankc.runtime import MMPC
    from bankc.sim import AttitudeScenario, RuntimeController, Vehicle, simulate

    b = banks["x-frame"]
    v = Vehicle.from_config(b)
    ctl = RuntimeController(MMPC(b), "MMPC", sample_time=b.sample_time)
    log = simulate(AttitudeScenario("roll-30", ((30, 0, 0),), hold=1.5), ctl, vehicle=v)
    assert log.rotor_speeds.shape[1] == 4
    made = (_truth_mixer(b) @ (log.rotor_speeds**2).T).T
    assert np.allclose(made[:, 1:], log.tau, rtol=1e-9, atol=1e-12)
    assert np.allclose(made[:, 0], log.thrust, rtol=1e-9)
    assert np.all(log.rotor_speeds <= b.rotor_speed_max * (1 + 1e-12))
    assert abs(log.x[-1, 0] - math.radians(30)) < math.radians(1.0)


@pytest.mark.parametrize("name", ["x-frame", "hexa"])
def test_exported_c_step_equals_the_python_runtime(banks, name):
    """tests/stress/export_equality.py's comparison, a few hundred steps per switching mode:
    sweeps across controller borders with the thrust absent, around hover or hostile, and
    injected solver failures. Identical statuses, controllers and flags; torques within 1e-9."""
    pytest.importorskip("cffi", reason="the C backend needs cffi")
    from bankc.export.build import find_compiler
    from bankc.export.constants import exportable_modes

    if find_compiler() is None:
        pytest.skip("no C compiler (cc, gcc, clang or $CC)")
    from stress import export_equality as eq

    b = banks[name]
    thrust_steps = 0
    for v, (_, kw) in enumerate(eq.VARIANTS):
        if kw["mode"] not in exportable_modes(b):
            continue
        t = eq.compare(b, 300, seed=40 + v, settings=kw)
        assert t.mismatch == {}, t.examples[:3]
        assert t.max_du_scaled <= eq.TOLERANCE["double"]
        thrust_steps += t.statuses["THRUST_OUT_OF_RANGE"]
    assert thrust_steps > 0  # the thrust rule ran, the clamping included


def test_inspect_shows_the_rotors(banks):
    import json

    from typer.testing import CliRunner

    from bankc.cli import app

    b = banks["hexa"]
    r = CliRunner().invoke(app, ["inspect", b.file, "--json"])
    assert r.exit_code == 0, r.output
    ve = json.loads(r.output)["vehicle"]
    assert ve["rotor_positions_m"] == b.rotor_positions.tolist()
    assert ve["rotor_moment_ratios_m"] == b.rotor_moment_ratios.tolist()
    text = CliRunner().invoke(app, ["inspect", b.file]).output
    assert "6 rotors" in text
    plus = CliRunner().invoke(app, ["inspect", str(ROOT / "banks" / "paper.h5"), "--json"])
    assert "rotor_positions_m" not in json.loads(plus.output)["vehicle"]
