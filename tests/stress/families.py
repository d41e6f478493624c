"""The forgery families of the forged-bank campaign (:mod:`tests.stress.forged`).

:data:`FAMILIES` maps a family name to a function ``(base, rng) -> [(variant, values), ...]``:
each variant a map of layout values built from ``base.vals`` with the tools of
:mod:`tests.stress.forgeries`.
"""

from __future__ import annotations

import math

import numpy as np

from bankc.quadrotor import GRAVITY, Rotors

from .forgeries import (
    CONTROLLER_ARRAYS,
    close_axis,
    copy_values,
    ctl,
    grid_bank,
    list_bank,
    one_point,
    per_controller,
    relinearize,
    rotor_limits,
    vehicle,
    with_changes,
)


def f_weights_asymmetric(base, rng):
    c = int(rng.integers(0, ctl(base, "A").shape[0]))
    E = np.zeros((6, 6))
    E[0, 3] = 0.3 * float(ctl(base, "P")[c].max())
    return [("P non-symmetric, H = G'QG + R unsymmetrized",
             with_changes(base, {"/controllers/P": per_controller(base, "P", c, lambda P: P + E)}, condense=True, symmetrize=False)),
            ("P non-symmetric, H symmetrized", with_changes(base, {"/controllers/P": per_controller(base, "P", c, lambda P: P + E)},
                                                    condense=True)),
            ("Q non-symmetric", with_changes(base, {"/controllers/Q": per_controller(base, "Q", c, lambda Q: Q + 0.1 * E)},
                                      condense=True, symmetrize=False)),
            ("H non-symmetric alone", with_changes(base, {"/controllers/H": per_controller(base, "H", c, lambda H: H + np.triu(
                1e-3 * np.abs(H).max() * np.ones_like(H), 1))}))]


def f_weights_indefinite(base, rng):
    def neg(W, j=0):
        W = W.copy()
        W[j, j] = -abs(W[j, j]) - 1.0
        return W
    out = []
    for name in "QP":
        out.append((f"{name} indefinite", with_changes(base, {f"/controllers/{name}": per_controller(base, name, 0, neg)}, condense=True)))
    out.append(("Q, P negative definite", with_changes(base, {"/controllers/Q": -ctl(base, "Q"),
                                                       "/controllers/P": -ctl(base, "P")}, condense=True)))
    return out


def f_r_not_pd(base, rng):
    return [("R = 0", with_changes(base, {"/controllers/R": 0.0 * ctl(base, "R")}, condense=True)),
            ("R singular (yaw weight 0)", with_changes(base, {"/controllers/R": per_controller(base, "R", 0, lambda R: R * np.diag(
                [1.0, 1.0, 0.0])[None][0])}, condense=True)),
            ("R negative", with_changes(base, {"/controllers/R": -ctl(base, "R")}, condense=True))]


def f_qp_inconsistent(base, rng):
    c = int(rng.integers(0, ctl(base, "A").shape[0]))
    n = ctl(base, "H").shape[1]
    return [("H scaled by 1.01", with_changes(base, {"/controllers/H": per_controller(base, "H", c, lambda H: 1.01 * H)})),
            ("H = identity", with_changes(base, {"/controllers/H": per_controller(base, "H", c, lambda H: np.eye(n))})),
            ("F sign-flipped", with_changes(base, {"/controllers/F": per_controller(base, "F", c, lambda F: -F)})),
            ("K0 sign-flipped", with_changes(base, {"/controllers/K0": per_controller(base, "K0", c, lambda K: -K)})),
            ("Gamma of another controller", with_changes(base, {"/controllers/Gamma": per_controller(
                base, "Gamma", c, lambda G: ctl(base, "Gamma")[(c + 1) % ctl(base, "Gamma").shape[0]])})),
            ("Phi scaled", with_changes(base, {"/controllers/Phi": per_controller(base, "Phi", c, lambda P: 1.1 * P)}))]


def f_models(base, rng):
    B = ctl(base, "B")
    mB = np.array(base.vals["/models/B"], float)
    swapped = B[:, :, [1, 0, 2]]
    one = np.repeat(ctl(base, "A")[:1], B.shape[0], axis=0), np.repeat(B[:1], B.shape[0], axis=0)
    return [("B sign-flipped (controllers)", with_changes(base, {"/controllers/B": -B}, condense=True)),
            ("B sign-flipped (controllers and /models)", with_changes(base, {"/controllers/B": -B, "/models/B": -mB},
                                                               condense=True)),
            ("roll/pitch torque axes swapped", with_changes(base, {"/controllers/B": swapped}, condense=True)),
            ("every controller on one model", with_changes(base, {"/controllers/A": one[0], "/controllers/B": one[1]},
                                                    condense=True)),
            ("/models all equal to model 0", with_changes(base, {"/models/A": np.repeat(
                np.asarray(base.vals["/models/A"])[:1], mB.shape[0], axis=0)}))]


def f_reduction(base, rng):
    reps = np.array(base.vals["/reduction/representatives"])
    asg = np.array(base.vals["/reduction/assignment"])
    M, Mr = asg.size, reps.size
    dup = reps.copy()
    dup[-1] = dup[0]
    perm = rng.permutation(Mr)
    out = [("every point on controller 0", with_changes(base, {"/reduction/assignment": np.zeros(M, np.int64)})),
           ("representative out of range (M)", with_changes(base, {"/reduction/representatives": np.where(
               np.arange(Mr) == 0, M, reps)})),
           ("representative -1", with_changes(base, {"/reduction/representatives": np.where(np.arange(Mr) == 0, -1, reps)})),
           ("duplicated representative", with_changes(base, {"/reduction/representatives": dup})),
           ("assignment out of range", with_changes(base, {"/reduction/assignment": np.where(np.arange(M) == 0, Mr, asg)})),
           ("controllers permuted (assignment kept)", with_changes(base, {
               "/reduction/representatives": reps[perm], **{f"/controllers/{k}": ctl(base, k)[perm]
                                                           for k in CONTROLLER_ARRAYS}}))]
    if Mr > 1:  # points reassigned at random, the gap matrix forged to agree
        shuffled = asg.copy()
        others = np.setdiff1d(np.arange(M), reps)
        shuffled[others] = rng.integers(0, Mr, others.size)
        out.append(("assignment shuffled", with_changes(base, {"/reduction/assignment": shuffled})))
        out.append(("assignment shuffled, gap matrix zeroed", with_changes(base, {
            "/reduction/assignment": shuffled, "/gap/matrix": np.zeros((M, M))})))
    return out


def f_non_finite(base, rng):
    def put(key, value, j=0):
        a = np.array(base.vals[key], float)
        a.flat[j] = value
        return with_changes(base, {key: a})
    return [("NaN in /models/A", put("/models/A", np.nan, 9)), ("Inf in /models/B", put("/models/B", np.inf, 21)),
            ("NaN in /controllers/H", put("/controllers/H", np.nan)),
            ("NaN in u_max", put("/controllers/u_max", np.nan)),
            ("Inf in u_min", put("/controllers/u_min", -np.inf)),
            ("NaN in the inertia", put("/vehicle/inertia", np.nan, 4)),
            ("NaN sample time", with_changes(base, {"/models/sample_time": math.nan})),
            ("Inf mass", with_changes(base, {"/vehicle/mass": math.inf}))]


def f_models_vs_vehicle(base, rng):
    J = np.array(base.vals["/vehicle/inertia"], float)
    mA = np.array(base.vals["/models/A"], float)
    mA[0, 0, 3] += 1e-6
    return [("inertia x 1.1, models kept", with_changes(base, {"/vehicle/inertia": 1.1 * J})),
            ("Ts x 2, models kept", with_changes(base, {"/models/sample_time": 2 * float(base.vals["/models/sample_time"])})),
            ("one model entry + 1e-6", with_changes(base, {"/models/A": mA})),
            ("inertia x 1.5, everything relinearized", relinearize(copy_values(base.vals), inertia=1.5 * J)),
            ("Ts = 10 ms, everything relinearized", relinearize(copy_values(base.vals), sample_time=0.01))]


def f_vehicle(base, rng):
    out = []
    for key, factor in (("mass", 2.0), ("mass", 0.5), ("k_thrust", 0.5), ("k_torque", 3.0),
                        ("rotor_speed_max", 0.8), ("arm_length", 2.0)):
        v = float(base.vals[f"/vehicle/{key}"])
        out.append((f"{key} x {factor:g}, limits kept", with_changes(base, {f"/vehicle/{key}": v * factor})))
    for key, factor in (("mass", 1.5), ("k_thrust", 2.0), ("k_torque", 0.5), ("rotor_speed_max", 1.2)):
        v = float(base.vals[f"/vehicle/{key}"])
        out.append((f"{key} x {factor:g}, limits recomputed", rotor_limits(
            with_changes(base, {f"/vehicle/{key}": v * factor}))))
    out.append(("rotor_speed_min 300 rad/s, limits recomputed",
                rotor_limits(with_changes(base, {"/vehicle/rotor_speed_min": 300.0}))))
    out.append(("mass beyond what the rotors lift", rotor_limits(with_changes(base, {"/vehicle/mass": 10.0}),
                                                                 keep_box=True)))
    out.append(("rotor_speed_min = rotor_speed_max", with_changes(base, {"/vehicle/rotor_speed_min": float(
        base.vals["/vehicle/rotor_speed_max"])})))
    out.append(("inertia not symmetric", with_changes(base, {"/vehicle/inertia": np.array(
        base.vals["/vehicle/inertia"], float) + np.triu(np.full((3, 3), 1e-3), 1)})))
    return out


def f_torque_set(base, rng):
    u_max, u_min = ctl(base, "u_max"), ctl(base, "u_min")
    lo, hi = ctl(base, "input_min"), ctl(base, "input_max")
    none = {"/controllers/input_rows": np.zeros((0, 3)), "/controllers/input_min": np.zeros(0),
            "/controllers/input_max": np.zeros(0), "/controllers@input_limits": None}
    rot = Rotors.of(vehicle(base.vals))
    hover = float(base.vals["/vehicle/mass"]) * GRAVITY
    return [("box excluding 0", with_changes(base, {"/controllers/u_min": np.abs(u_max) * 0.1})),
            ("rows missing the box (input_min > 0)", with_changes(base, {"/controllers/input_min": np.abs(lo) * 0.5})),
            ("box excluding 0 and rows missing it", with_changes(base, {"/controllers/u_min": 0.5 * u_max,
                                                                 "/controllers/input_max": 0.2 * hi})),
            ("u_max = 1000 N m without rows", with_changes(base, {"/controllers/u_max": np.full(3, 1000.0),
                                                          "/controllers/u_min": np.full(3, -1000.0), **none})),
            ("u_max = 1000 N m with the rows", with_changes(base, {"/controllers/u_max": np.full(3, 1000.0),
                                                           "/controllers/u_min": np.full(3, -1000.0)})),
            ("rows promise 1.5 x the rotors", with_changes(base, {"/controllers/input_max": 1.5 * hi,
                                                          "/controllers/input_min": 1.5 * lo})),
            ("box-only bank, box = rotor extent at hover", with_changes(base, {
                "/controllers/u_max": rot.torque_extent(hover), "/controllers/u_min": -rot.torque_extent(hover),
                **none})),
            ("box-only bank, box = one-axis box at hover", with_changes(base, {
                "/controllers/u_max": rot.box_rule(hover) / 3.0, "/controllers/u_min": -rot.box_rule(hover) / 3.0,
                **none})),
            ("rows scaled to 1.01", with_changes(base, {"/controllers/input_rows": 1.01 * ctl(base, "input_rows")})),
            ("rows half the rotors', box kept", with_changes(base, {"/controllers/input_max": 0.5 * hi,
                                                             "/controllers/input_min": 0.5 * lo})),
            ("box 0 on yaw", with_changes(base, {"/controllers/u_max": u_max * [1, 1, 0], "/controllers/u_min": u_min * [1, 1, 0]})),
            ("near-parallel extra row", with_changes(base, _near_parallel(base)))]


def _near_parallel(base) -> dict:
    """An extra row almost parallel to the roll face of the box, cutting a corner the
    vertex enumeration might skip (a triple of planes with a determinant below 1e-12)."""
    G, lo, hi = ctl(base, "input_rows"), ctl(base, "input_min"), ctl(base, "input_max")
    u_max = ctl(base, "u_max")
    g = np.array([1.0, 0.0, 1e-13])
    g /= np.linalg.norm(g)
    return {"/controllers/input_rows": np.vstack([G, g]), "/controllers/input_min": np.append(lo, -u_max[0]),
            "/controllers/input_max": np.append(hi, 2.0 * u_max[0]), "/controllers@input_limits": None}


def f_thrust_aware(base, rng):
    G, lo, hi = ctl(base, "input_rows"), ctl(base, "input_min"), ctl(base, "input_max")
    rot = Rotors.of(vehicle(base.vals))
    out = [("'rotor' with permuted rows", with_changes(base, {"/controllers/input_rows": G[[1, 0, 2, 3]] if G.shape[0] == 4 else G,
                                                        "/controllers@input_limits": "rotor"})),
           ("'rotor' with the box as rows", with_changes(base, {"/controllers/input_rows": np.vstack([np.eye(3), [[0, 0, 1.0]]]),
                                                          "/controllers@input_limits": "rotor"})),
           ("'rotor' with no rows", with_changes(base, {"/controllers/input_rows": np.zeros((0, 3)), "/controllers/input_min": np.zeros(0),
                                                  "/controllers/input_max": np.zeros(0), "/controllers@input_limits": "rotor"})),
           ("'rotor' hover bounds 1.2 x", with_changes(base, {"/controllers/input_rows": rot.rows(), "/controllers/input_max": 1.2 * hi,
                                                       "/controllers@input_limits": "rotor"})),
           ("'rotor' hover bounds 0", with_changes(base, {"/controllers/input_rows": rot.rows(), "/controllers/input_max": 0.0 * hi,
                                                   "/controllers/input_min": 0.0 * lo, "/controllers@input_limits": "rotor"})),
           ("input_limits 'Rotor'", with_changes(base, {"/controllers@input_limits": "Rotor"})),
           ("input_limits 'fixed' on a thrust-aware bank", with_changes(base, {"/controllers@input_limits": "fixed"}))]
    return out


def f_envelope(base, rng):
    out = []
    if base.vals["/envelope@kind"] == "grid":
        r, p = np.array(base.vals["/envelope/roll_values"]), np.array(base.vals["/envelope/pitch_values"])
        ops = np.array(base.vals["/envelope/operating_points"])
        out += [("roll axis unsorted", with_changes(base, {"/envelope/roll_values": r[::-1].copy()})),
                ("pitch value duplicated", with_changes(base, {"/envelope/pitch_values": np.where(np.arange(p.size) == 1, p[0], p)})),
                ("one operating point moved", with_changes(base, {"/envelope/operating_points": ops + np.where(
                    np.arange(ops.size).reshape(ops.shape) == 0, 1e-3, 0.0)})),
                ("roll and pitch of the points swapped", with_changes(base, {"/envelope/operating_points": ops[:, ::-1].copy()})),
                ("grid labelled periodic", with_changes(base, {"/envelope@roll_periodic": True})),
                ("grid relabelled a list", with_changes(base, {"/envelope@kind": "list", "/envelope/roll_values": np.zeros(0),
                                                        "/envelope/pitch_values": np.zeros(0)})),
                ("a list with grid axes", with_changes(base, {"/envelope@kind": "list"})),
                ("envelope kind 'cloud'", with_changes(base, {"/envelope@kind": "cloud"}))]
        p2 = p.copy()
        p2[-1] = math.pi / 2
        rr, pp = np.meshgrid(r, p2, indexing="ij")
        out.append(("pitch axis reaching pi/2, relinearized", _relin(base, {"/envelope/pitch_values": p2,
                    "/envelope/operating_points": np.column_stack([rr.ravel(), pp.ravel()])})))
    return out


def _relin(base, changes):
    try:
        return relinearize(with_changes(base, changes))
    except (ValueError, np.linalg.LinAlgError, ZeroDivisionError):
        return with_changes(base, changes)


def f_extremes(base, rng):
    """Values at the edges of floating point: derived quantities that overflow or vanish."""
    J = np.array(base.vals["/vehicle/inertia"], float)
    out = [("k_torque 5e-324 (1 / 4 kQ overflows), limits kept", with_changes(base, {"/vehicle/k_torque": 5e-324})),
           ("k_thrust 5e-324, limits kept", with_changes(base, {"/vehicle/k_thrust": 5e-324})),
           ("rotor_speed_max 1e200 (its square overflows), limits kept", with_changes(base, {"/vehicle/rotor_speed_max": 1e200})),
           ("rotor_speed_max 1e200, box 1e6 N m without rows", with_changes(base, {
               "/vehicle/rotor_speed_max": 1e200, "/controllers/u_max": np.full(3, 1e6), "/controllers/u_min": np.full(3, -1e6),
               "/controllers/input_rows": np.zeros((0, 3)), "/controllers/input_min": np.zeros(0),
               "/controllers/input_max": np.zeros(0), "/controllers@input_limits": None})),
           ("Q, P x 1e150, recondensed", with_changes(base, {"/controllers/Q": 1e150 * ctl(base, "Q"),
                                                      "/controllers/P": 1e150 * ctl(base, "P")}, condense=True)),
           ("R = 1e-12 (ill-conditioned H), K0 forged", _forged_k0(base)),
           ("Ts = 1e-300, relinearized", _relin_safe(base, sample_time=1e-300)),
           ("inertia x 1e-100, relinearized", _relin_safe(base, inertia=1e-100 * J))]
    if base.vals["/envelope@kind"] == "grid":
        for name, sp in (("pitch", 1e-308), ("pitch", 5e-324), ("roll", 1e-308)):
            out.append((f"{name} axis 2 values {sp:g} rad apart, relinearized", close_axis(base, name, sp)))
    return out


def _forged_k0(base) -> dict:
    vals = with_changes(base, {"/controllers/R": 1e-12 * ctl(base, "R")}, condense=True)
    vals["/controllers/K0"] = 1e3 * np.asarray(vals["/controllers/K0"])
    return vals


def _relin_safe(base, **kw) -> dict:
    try:
        with np.errstate(all="ignore"):
            return relinearize(copy_values(base.vals), **kw)
    except (ValueError, np.linalg.LinAlgError):
        return with_changes(base, {"/models/sample_time": kw.get("sample_time", base.vals["/models/sample_time"])})


def f_sizes(base, rng, big: bool = False):
    n_rows = 17
    G = rng.normal(size=(n_rows, 3))
    G /= np.linalg.norm(G, axis=1, keepdims=True)
    out = [("horizon 51 (cap 50), 1 point", one_point(base, horizon=51)),
           ("horizon 0", with_changes(base, {"/controllers@horizon": 0})),
           ("17 input rows (cap 16)", with_changes(base, {"/controllers/input_rows": G, "/controllers/input_min": np.full(n_rows, -1e-3),
                                                   "/controllers/input_max": np.full(n_rows, 1e-3),
                                                   "/controllers@input_limits": None})),
           ("horizon 50 (at the cap), 1 point", one_point(base, horizon=50)),
           ("1 point, 1 controller", one_point(base))]
    if big:
        out += [("list of 4097 points (cap 4096)", list_bank(base, 4097)),
                ("4097 controllers (cap 4096) on a 17 x 241 grid", grid_bank(base, 17, 241)),
                ("746 controllers x N = 50 (Mr (3N)^2 > 2^24)", list_bank(base, 746, 746, horizon=50))]
    return out


def f_states(base, rng):
    N = int(base.vals["/controllers@horizon"])
    rows = np.array([0, 1, 6 * N - 1], np.int64)
    lo, hi = np.full(3, -0.5), np.full(3, 0.5)
    st = {"/controllers/state_min": lo, "/controllers/state_max": hi}
    return [("state row 6N", with_changes(base, {"/controllers/state_rows": np.array([0, 1, 6 * N]), **st})),
            ("state row -1", with_changes(base, {"/controllers/state_rows": np.array([-1, 1, 2]), **st})),
            ("state rows duplicated", with_changes(base, {"/controllers/state_rows": np.array([0, 0, 1]), **st})),
            ("state_min > state_max", with_changes(base, {"/controllers/state_rows": rows, "/controllers/state_min": hi,
                                                   "/controllers/state_max": lo})),
            ("state bounds +inf..+inf", with_changes(base, {"/controllers/state_rows": rows, "/controllers/state_min": np.full(3, np.inf),
                                                     "/controllers/state_max": np.full(3, np.inf)})),
            ("state bounds that no state meets (0..0 on a rate)", with_changes(base, {"/controllers/state_rows": np.array([3, 9, 15]),
                                                                            "/controllers/state_min": np.zeros(3),
                                                                            "/controllers/state_max": np.zeros(3)})),
            ("NaN state bound", with_changes(base, {"/controllers/state_rows": rows, "/controllers/state_min": np.full(3, np.nan),
                                             "/controllers/state_max": hi}))]


def _with_scenarios(base, scales, pick=0) -> dict:
    """The base with S uncertainty scenarios [inertia scale, mass scale], everything relinearized;
    each controller on scenario ``pick`` of its point, a zero gap matrix of the K = M S models."""
    vals = copy_values(base.vals)
    sc = np.asarray(scales, float)
    S, M = sc.shape[0], np.asarray(vals["/reduction/assignment"]).size
    reps = np.asarray(vals["/reduction/representatives"])
    vals["/envelope/scenarios"] = sc
    vals["/reduction/representative_models"] = reps * S + pick
    vals["/reduction/worst_case_gap"] = np.zeros(M)
    vals["/gap/matrix"], vals["/gap/peak_frequency"] = np.zeros((M * S, M * S)), np.zeros((M * S, M * S))
    vals.pop("/gap/computed", None)
    vals.pop("/gap/pivots", None)
    with np.errstate(all="ignore"):
        return relinearize(vals)


def f_scenarios(base, rng):
    if "/envelope/scenarios" in base.vals:
        return []
    good = [[0.8, 1.0], [1.25, 1.0]]
    wrong_model = _with_scenarios(base, good)
    wrong_model["/reduction/representative_models"] = np.roll(wrong_model["/reduction/representative_models"], 1)
    stale = _with_scenarios(base, good)
    stale["/envelope/scenarios"] = np.array([[0.8, 1.0], [1.5, 1.0]])
    zero = _with_scenarios(base, good)
    zero["/envelope/scenarios"] = np.array([[0.8, 1.0], [0.0, 1.0]])
    return [("2 inertia scenarios, relinearized", _with_scenarios(base, good)),
            ("controllers on the second scenario", _with_scenarios(base, good, pick=1)),
            ("scenario scale 0", zero),
            ("scenario scale 1e-300, relinearized", _with_scenarios(base, [[1.0, 1.0], [1e-300, 1.0]])),
            ("representative model of another point", wrong_model),
            ("scenario scales changed, models kept", stale)]


def f_switching(base, rng):
    out = [(f"hysteresis {h:g}", with_changes(base, {"/switching/hysteresis": h})) for h in (math.pi / 2, -0.1, 1e300)]
    out += [(f"lambda {x:g}", with_changes(base, {"/switching@lam": x})) for x in (-0.1, 1.5, math.nan, 0.0, 1.0)]
    out += [("mode 'blend'", with_changes(base, {"/switching@mode": "blend"})),
            ("mode 'weights'", with_changes(base, {"/switching@mode": "weights"})),
            ("hysteresis 1.5 rad", with_changes(base, {"/switching/hysteresis": 1.5}))]
    return out


def f_sample_time(base, rng):
    return [(f"sample time {t:g} s", with_changes(base, {"/models/sample_time": t})) for t in (0.0, -0.004, 2.0)]


def f_unchecked(base, rng):
    """Elements the runtime does not read in flight: provenance, the config text, per-controller
    weights; and the health figures, which it does not fly with but checks at load (refused)."""
    M = np.asarray(base.vals["/reduction/assignment"]).size
    Mr = ctl(base, "A").shape[0]
    return [("provenance version changed (not digested)", with_changes(base, {"/provenance@bankc_version": "0.0-forged"})),
            ("config text replaced", with_changes(base, {"/provenance/config_toml": "# forged\n"})),
            ("health figures NaN", with_changes(base, {"/controllers/health_spectral_radius": np.full((Mr, M), np.nan)})),
            ("per-controller weights (Q x 1..3), recondensed", with_changes(base, {
                "/controllers/Q": ctl(base, "Q") * np.linspace(1, 3, Mr)[:, None, None],
                "/controllers/P": ctl(base, "P") * np.linspace(1, 3, Mr)[:, None, None]}, condense=True))]


def f_cannot_fly(base, rng):
    """Consistent banks that cannot fly: weights blind to the angles or to a mode the law can
    hold still while the attitude drifts, a torque set with no authority, health figures that
    vouch for a loop the controllers do not give."""
    Mr = ctl(base, "A").shape[0]
    rates = np.diag([0.0, 0.0, 0.0, 150.0, 150.0, 150.0])
    v = np.hstack([np.eye(3), -0.2 * np.eye(3)])  # angle - 0.2 rate, per axis
    mix = 150.0 * v.T @ v
    lo, hi = ctl(base, "input_min"), ctl(base, "input_max")
    rho = np.array(base.vals["/controllers/health_spectral_radius"], float)
    out = [("rates-only Q and P, recondensed", with_changes(base, {
                "/controllers/Q": np.repeat(rates[None], Mr, axis=0),
                "/controllers/P": np.repeat(rates[None], Mr, axis=0)}, condense=True)),
           ("Q = P = v v' (v = angle - 0.2 rate), recondensed", with_changes(base, {
                "/controllers/Q": np.repeat(mix[None], Mr, axis=0),
                "/controllers/P": np.repeat(mix[None], Mr, axis=0)}, condense=True)),
           ("zero torque box", with_changes(base, {"/controllers/u_max": np.zeros(3), "/controllers/u_min": np.zeros(3)})),
           ("health figures claim rho = 0.5", with_changes(base, {
                "/controllers/health_spectral_radius": np.where(np.isnan(rho), np.nan, 0.5)}))]
    if hi.size:
        out.append(("rows admit only u = 0", with_changes(base, {"/controllers/input_max": 0.0 * hi,
                                                                 "/controllers/input_min": 0.0 * lo})))
    return out


#: Family name -> function (base, rng) -> [(variant, values)].
FAMILIES = {
    "weights not symmetric": f_weights_asymmetric,
    "weights indefinite": f_weights_indefinite,
    "R not positive definite": f_r_not_pd,
    "QP inconsistent with A, B, Q, R, P": f_qp_inconsistent,
    "controllers vs models": f_models,
    "reduction": f_reduction,
    "NaN / Inf": f_non_finite,
    "models vs vehicle": f_models_vs_vehicle,
    "vehicle changed": f_vehicle,
    "torque set": f_torque_set,
    "thrust-aware rows": f_thrust_aware,
    "envelope": f_envelope,
    "floating-point extremes": f_extremes,
    "sizes": f_sizes,
    "state rows": f_states,
    "uncertainty scenarios": f_scenarios,
    "switching": f_switching,
    "sample time": f_sample_time,
    "cannot fly": f_cannot_fly,
    "not read in flight": f_unchecked,
}
