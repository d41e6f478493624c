"""Banks for the runtime tests, built independently of the compiler's condense stage.

``bank_values`` linearizes the paper vehicle with ``bankc.compile.linearize`` and condenses
eq. 8-9 here with explicit matrix powers, returning a map of layout paths (what
``bankc.compile.write.bank_values`` returns; ``bankc.compile.write.write_bank`` writes it).
``tests/test_runtime_banks.py`` checks these helpers.
"""

from __future__ import annotations

import numpy as np

from bankc.compile.linearize import linearize

J = np.diag([0.021, 0.023, 0.032])  # kg m^2, the paper vehicle
TS = 0.004  # s
N = 5
Q_PAPER = np.diag([10.0, 10.0, 10.0, 150.0, 150.0, 150.0])
R_PAPER = np.eye(3)
U_MAX = np.array([0.72, 0.72, 0.2])  # N m: jointly inside the rotor polytope of BOX_VEHICLE at hover
# the vehicle of box-only banks: the paper's kQ, 0..1000 rad/s, 0.7 kg, whose rotors can make
# every corner of the box U_MAX at hover thrust (a reader refuses a box they cannot)
BOX_VEHICLE = dict(mass=0.7, arm_length=0.225, k_thrust=1.22e-5, k_torque=6.89e-5,
                   rotor_speed_min=0.0, rotor_speed_max=1000.0)
# the vehicle of mixer banks: the paper's, with a realistic kQ (kQ/kT = 0.016 m), 0..700 rad/s
MIXER_VEHICLE = dict(mass=0.65, arm_length=0.225, k_thrust=1.22e-5, k_torque=1.952e-7,
                     rotor_speed_min=0.0, rotor_speed_max=700.0)


def mixer_matrix(v=MIXER_VEHICLE):
    """Eq. 3 as a 4 x 4 map from Omega_i^2 to [T, tau_x, tau_y, tau_z]."""
    lkT, kT, kQ = v["arm_length"] * v["k_thrust"], v["k_thrust"], v["k_torque"]
    return np.array([[kT, kT, kT, kT], [0.0, lkT, 0.0, -lkT], [-lkT, 0.0, lkT, 0.0],
                     [-kQ, kQ, -kQ, kQ]])


def any_thrust_extent(v=MIXER_VEHICLE):
    """The per-axis extent of the rotor polytope over every producible thrust: linear programs
    over (tau, level L) with Omega_i^2 = L + delta_i, delta = D tau (eq. 3 inverted here)."""
    from scipy.optimize import linprog

    D = np.linalg.inv(mixer_matrix(v))[:, 1:]
    A = np.hstack([D, np.ones((4, 1))])
    A_ub = np.vstack([A, -A])
    b_ub = np.concatenate([np.full(4, v["rotor_speed_max"] ** 2), np.full(4, -v["rotor_speed_min"] ** 2)])
    return np.array([-linprog(-np.eye(4)[j], A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * 4,
                              method="highs").fun for j in range(3)])


def rotor_rows(v=MIXER_VEHICLE):
    """Rotor limits on u at hover thrust, from the inverse of eq. 3 (numerically, not the
    compiler's closed form): unit rows G and bounds lo, hi in N m, and the per-axis extent
    of the polytope by linear programming."""
    from scipy.optimize import linprog

    h = v["mass"] * 9.81 / (4.0 * v["k_thrust"])
    D = np.linalg.inv(mixer_matrix(v))[:, 1:]  # delta Omega^2 = D tau at constant thrust
    norm = np.linalg.norm(D, axis=1)
    G, lo, hi = D / norm[:, None], (v["rotor_speed_min"]**2 - h) / norm, (v["rotor_speed_max"]**2 - h) / norm
    A_ub, b_ub = np.vstack([G, -G]), np.concatenate([hi, -lo])
    extent = np.array([-linprog(-np.eye(3)[j], A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * 3,
                                method="highs").fun for j in range(3)])
    return G, lo, hi, extent


def condense_reference(A, B, Q, R, P, N):
    """Phi, Gamma, H, F by explicit powers (independent of bankc.runtime.qp)."""
    n, m = B.shape
    Phi = np.vstack([np.linalg.matrix_power(A, i + 1) for i in range(N)])
    Gamma = np.zeros((n * N, m * N))
    for i in range(N):
        for j in range(i + 1):
            Gamma[n * i:n * (i + 1), m * j:m * (j + 1)] = np.linalg.matrix_power(A, i - j) @ B
    Qbar = np.zeros((n * N, n * N))
    for i in range(N):
        Qbar[n * i:n * (i + 1), n * i:n * (i + 1)] = Q if i < N - 1 else P
    Rbar = np.kron(np.eye(N), R)
    H = Gamma.T @ Qbar @ Gamma + Rbar
    H = 0.5 * (H + H.T)
    F = Gamma.T @ Qbar @ Phi
    return Phi, Gamma, H, F


def grid(n_roll=6, n_pitch=3, pitch_deg=(-50.0, 50.0), periodic=True, roll_deg=None):
    """Roll x pitch grid, roll-major (index = i_roll * n_pitch + i_pitch); ``roll_deg``: the
    roll values themselves (ascending)."""
    if roll_deg is not None:
        roll = np.asarray(roll_deg, dtype=float)
    elif periodic:
        roll = -180.0 + 360.0 * (np.arange(n_roll) + 1.0) / n_roll
    else:
        roll = np.linspace(-60.0, 60.0, n_roll)
    pitch = np.linspace(*pitch_deg, n_pitch) if n_pitch > 1 else np.array([0.0])
    rr, pp = np.meshgrid(roll, pitch, indexing="ij")
    ops = np.deg2rad(np.column_stack([rr.ravel(), pp.ravel()]))
    return ops, np.deg2rad(roll), np.deg2rad(pitch)


def bank_values(*, n_roll=6, n_pitch=3, roll_group=2, periodic=True, lam=0.5, mode="weights",
                hysteresis=0.0, Q_scale=None, u_max=None, pitch_bounds=None, horizon=N,
                mixer=False, roll_deg=None, thrust_aware=False):
    """Layout path -> value of a test bank.

    ``mixer``: rotor-limit input rows of :data:`MIXER_VEHICLE` (:func:`rotor_rows`), with
    their per-axis extent as the box unless ``u_max`` is given; else no input rows and the
    box ``u_max`` (default :data:`U_MAX`).

    Controllers: grid points are grouped by pitch index and by ``roll_group`` neighbouring
    roll values; the first point of each group is its representative.
    ``Q_scale``: optional per-controller factor on Q and P (different weights).
    ``pitch_bounds``: (lo, hi) rad on predicted absolute pitch, all N stages.
    ``roll_deg``: explicit roll values (deg, ascending; ``n_roll`` is then their count).
    ``thrust_aware``: with ``mixer``, a format 1.2 bank whose rows follow the thrust
    (``/controllers@input_limits = "rotor"``).
    """
    ops, roll, pitch = grid(n_roll, n_pitch, periodic=periodic, roll_deg=roll_deg)
    M = ops.shape[0]
    lin = linearize(ops, J, TS)
    assignment = np.empty(M, dtype=np.int64)
    reps = {}
    for i in range(n_roll):
        for j in range(n_pitch):
            g = (i // roll_group) * n_pitch + j
            assignment[i * n_pitch + j] = g
            reps.setdefault(g, i * n_pitch + j)
    Mr = len(reps)
    representatives = np.array([reps[g] for g in range(Mr)], dtype=np.int64)
    ctl = {k: [] for k in ("A", "B", "Q", "R", "P", "Phi", "Gamma", "H", "F", "K0")}
    for c, j in enumerate(representatives):
        s = 1.0 if Q_scale is None else float(Q_scale[c])
        A, B, Q, R, P = lin.A[j], lin.B[j], s * Q_PAPER, R_PAPER.copy(), s * Q_PAPER
        Phi, Gamma, H, F = condense_reference(A, B, Q, R, P, horizon)
        K0 = -np.linalg.solve(H, F)[:3]
        for k, v in zip(ctl, (A, B, Q, R, P, Phi, Gamma, H, F, K0)):
            ctl[k].append(v)
    rows, lo, hi = [], [], []
    if pitch_bounds is not None:
        for i in range(horizon):
            rows.append(6 * i + 1)
            lo.append(pitch_bounds[0])
            hi.append(pitch_bounds[1])
    if mixer:
        G, g_lo, g_hi, extent = rotor_rows()
        if u_max is None:  # a 1.2 bank's box never cuts the rows at any thrust
            u_max = any_thrust_extent() if thrust_aware else extent
    else:
        G, g_lo, g_hi = np.zeros((0, 3)), np.zeros(0), np.zeros(0)
        u_max = U_MAX if u_max is None else u_max
    vals = {
        "/provenance@bankc_version": "test",
        "/provenance@numpy_version": np.__version__,
        "/provenance@h5py_version": "test",
        "/provenance@hdf5_version": "test",
        "/provenance@created_utc": "2026-01-01T00:00:00Z",
        "/provenance@config_sha256": "0" * 64,
        "/provenance/config_toml": "# test bank\n",
        **{f"/vehicle/{k}": v for k, v in BOX_VEHICLE.items()},
        "/vehicle/inertia": J,
        "/envelope/operating_points": ops,
        "/envelope@kind": "grid",
        "/envelope/roll_values": roll,
        "/envelope/pitch_values": pitch,
        "/envelope@roll_periodic": bool(periodic),
        "/models/sample_time": TS,
        "/models/A": lin.A,
        "/models/B": lin.B,
        "/models/A_continuous": lin.A_continuous,
        "/models/B_continuous": lin.B_continuous,
        "/gap/matrix": np.zeros((M, M)),
        "/gap/peak_frequency": np.full((M, M), np.nan),
        "/gap@metric": "nugap",
        "/gap@solver": "hamiltonian",
        "/gap@threshold": 0.2,
        "/reduction/representatives": representatives,
        "/reduction/assignment": assignment,
        "/reduction/coverage_radius": np.zeros(Mr),
        "/reduction@method": "exact",
        "/controllers@horizon": int(horizon),
        "/controllers/u_min": -np.asarray(u_max, float),
        "/controllers/u_max": np.asarray(u_max, float),
        "/controllers/input_rows": G,
        "/controllers/input_min": g_lo,
        "/controllers/input_max": g_hi,
        "/controllers/state_rows": np.array(rows, dtype=np.int64),
        "/controllers/state_min": np.array(lo, dtype=float),
        "/controllers/state_max": np.array(hi, dtype=float),
        "/controllers/health_spectral_radius": np.full((Mr, M), np.nan),
        "/controllers/health_time_constant": np.full((Mr, M), np.nan),
        "/controllers/health_own_time_constant": np.zeros(Mr),
        "/switching@lam": float(lam),
        "/switching@mode": mode,
        "/switching/hysteresis": float(hysteresis),
    }
    for k, v in ctl.items():
        vals[f"/controllers/{k}"] = np.array(v)
    if mixer:
        for k, v in MIXER_VEHICLE.items():
            vals[f"/vehicle/{k}"] = v
    if thrust_aware:
        vals["/controllers@input_limits"] = "rotor"
    return with_health(vals)


def with_health(vals: dict) -> dict:
    """``vals`` with the health figures its models and first-move gains give, as the compiler
    writes them (:func:`bankc.mpc.closed_loop_health`): call after editing a controller, so that
    a forgery meant to fail elsewhere stays consistent here."""
    from bankc.mpc import closed_loop_health

    A, B, K0 = vals["/controllers/A"], vals["/controllers/B"], vals["/controllers/K0"]
    mA, mB = vals["/models/A"], vals["/models/B"]
    assign = np.asarray(vals["/reduction/assignment"])
    Ts = float(vals["/models/sample_time"])
    Mr, M = A.shape[0], assign.shape[0]
    S = mA.shape[0] // M
    rho, tau = np.full((Mr, M), np.nan), np.full((Mr, M), np.nan)
    for j, c in enumerate(assign):
        rho[c, j], tau[c, j] = max(closed_loop_health(mA[k], mB[k], K0[c], Ts) for k in range(j * S, (j + 1) * S))
    out = dict(vals)
    out["/controllers/health_spectral_radius"] = rho
    out["/controllers/health_time_constant"] = tau
    out["/controllers/health_own_time_constant"] = np.array([closed_loop_health(A[c], B[c], K0[c], Ts)[1]
                                                             for c in range(Mr)])
    return out


def make_bank(**kw):
    """An in-memory :class:`bankc.runtime.Bank` (see :func:`bank_values`)."""
    from bankc.runtime import Bank

    return Bank.from_values(bank_values(**kw))
