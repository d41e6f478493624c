"""What a :class:`bankc.runtime.Bank` must mean to be flown, and the caps on its sizes.

:func:`validate` runs the families below in order, cheapest first, each refusing with a
:class:`bankc.errors.BankFormatError` that names the HDF5 key. They need nothing but the
bank itself and :mod:`bankc.quadrotor` / :mod:`bankc.mpc`: the models are recomputed from
the vehicle (eq. 5 linearized, ZOH), the controllers from the models (eq. 8-9 condensed),
the torque set compared with the rotors (eq. 3), and every controller's unconstrained law
u = K0 e must stabilize its own model and every model it serves (:func:`closed_loop_radius`
below :data:`MAX_CLOSED_LOOP_RADIUS`), recomputed here, never read from the stored health
figures; those figures must then equal the recomputed ones. Two meaning checks more: the
weights Q + P see every mode of a controller's model that does not decay by itself
(detectability, :func:`undetected_mode`: the angle errors are weighted), and the torque set
gives at least :data:`MIN_ANGULAR_ACCELERATION` about each axis from u = 0.

Caps (:data:`CAPS`): chosen so that :class:`bankc.runtime.MMPC` builds in well under a
second and stays light in memory on a 2-core machine (measured: ``MMPC()`` of a 15-controller
N = 30 bank in 40 ms, of a 4096-controller N = 1 bank in 0.43 s; a step's median time grows
from 9 us at N = 5 to ~1 ms at N = 40, so the compiler warns when the measured step exceeds
Ts). Loading is bounded by the bytes the reader verifies: the 4096-controller bank (550 MB,
two 4096 x 4096 gap matrices) takes 6-9 s in ``load_bank`` and 1.15 GB. The reader applies the caps to
the declared shapes before reading (:func:`beyond_caps`). A list envelope is searched in
O(M) per step, a grid in O(1).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from bankc import format as fmt
from bankc.format import INPUT_LIMITS, MIN_GRID_SPACING, SWITCHING_MODES
from bankc.mpc import time_constant
from bankc.quadrotor import jacobians, zoh

__all__ = ["CAPS", "MAX_HESSIAN", "MAX_CLOSED_LOOP_RADIUS", "MIN_ANGULAR_ACCELERATION", "MIN_GRID_SPACING",
           "HEALTH_RHO_TOL", "beyond_caps", "closed_loop_radius", "undetected_mode", "authority", "validate"]

#: Size caps of a bank the runtime flies (the compiler's config limits lie inside them).
CAPS = {
    "horizon": 50,               # N
    "grid_points": 250_000,      # M of a grid envelope
    "list_points": 4_096,        # M of a list envelope (searched per step)
    "controllers": 4_096,        # Mr
    "models": 250_000,           # K = M S
    "rotors": 8,                 # rotors of /vehicle
    "input_rows": 64,            # ni, rows on each input (8 rotors: at most C(8, 3) = 56)
    "qp_doubles": 2**24,         # Mr (3N)^2: the Hessians the runtime keeps (128 MiB)
}

_RTOL = 1e-9  # symmetry, definiteness and "equals" checks, relative to the matrix' scale
#: Largest |H| entry: a decade below where DAQP breaks (its infinity is 1e30; measured on a
#: paper-like bank: entries of 2.8e26 solve, 2.8e29 fail most solves, 1e100 fail the setup).
MAX_HESSIAN = 1e26
#: Largest spectral radius of A + B K0 a bank may carry: below 1 (asymptotically stable), with
#: room for eigenvalues computed 1 +- a few eps where the law leaves a mode alone (rates-only
#: weights keep the angle integrators' eigenvalue 1). banks/paper.h5's largest is 1 - 2.5e-6.
MAX_CLOSED_LOOP_RADIUS = 1.0 - 1e-9
#: Least angular acceleration (rad/s^2) the torque set must give about each body axis, both
#: signs, from u = 0: its reach along +-e_i divided by the inertia J_ii. At 0.1 rad/s^2 a
#: 45 deg attitude change takes at least 5.6 s (bang-bang, 2 sqrt(angle / acceleration)); the
#: committed banks give 3.2 (the flight vehicle's yaw) to 1,125 rad/s^2. It refuses the sets
#: that cannot correct the attitude (a zero box, rows that admit only u = 0), whatever the rest
#: of the bank says.
MIN_ANGULAR_ACCELERATION = 0.1
#: Largest difference between a stored health figure's spectral radius (for a time constant
#: tau: exp(-Ts / tau)) and the one recomputed here. The eigenvalues of a nearly defective
#: A + B K0 move by ~sqrt(round-off): a rebuild elsewhere (K0 1e-15 apart) moves rho by ~1e-8
#: and, near rho = 1, the time constant by percents, so the radii are compared, not the times.
HEALTH_RHO_TOL = 1e-6
#: A mode of A counts as not decaying by itself at |lambda| >= 1 - this; it is unseen by the
#: weights when the smallest singular value of [A - lambda I; W^1/2] is below this times
#: max(1, |A|, |W^1/2|) (an unseen eigenvalue 1 of a Jordan block is computed ~1e-8 off).
_DETECT_TOL = 1e-6


def validate(b, *, served: bool = True) -> None:
    """Run every check on a Bank (module docstring); raises BankFormatError. ``served=False``
    (:meth:`bankc.runtime.Bank.single`'s LMPC view): K0 on the models of the points a
    controller was not built to serve is not checked, its own model is."""
    dims = _sizes(b)
    _finite(b)
    _scalars(b)
    _envelope(b)
    _reduction(b, dims)
    _weights(b)
    _models(b, dims)
    _condensed(b)
    _detectability(b)
    _stability(b, dims, served)
    _inputs(b)
    _authority(b)
    _states(b, dims)


# --- sizes -----------------------------------------------------------------------------------

def _sizes(b) -> dict:
    """Shapes against the layout's symbolic shapes, and the caps, before any arithmetic."""
    N = b.horizon
    if not 1 <= N <= CAPS["horizon"]:
        b.bad("horizon", f"horizon must lie in 1..{CAPS['horizon']}, got {N}")
    ops, A = b.operating_points, b.A
    if ops.ndim != 2 or ops.shape[0] < 1:
        b.bad("operating_points", f"expected shape (M >= 1, 2), got {ops.shape}")
    if A.ndim != 3 or A.shape[0] < 1:
        b.bad("A", f"expected shape (Mr >= 1, 6, 6), got {A.shape}")
    M, Mr = ops.shape[0], A.shape[0]
    S = 1 if b.scenarios is None else (b.scenarios.shape[0] if b.scenarios.ndim == 2 else -1)
    one_d = {name: getattr(b, name).shape[0] if getattr(b, name).ndim >= 1 else -1
             for name in ("input_rows", "state_rows", "roll_values", "pitch_values")}
    blocks = b.move_blocks
    if blocks is not None and (blocks.ndim != 1 or blocks.size < 1 or np.any(blocks < 1)
                               or int(blocks.sum()) != N):
        b.bad("move_blocks", f"move blocks must be integers >= 1 adding up to the horizon {N}, "
              f"got {blocks.tolist()}")
    NB = N if blocks is None else int(blocks.size)
    dims = {"M": M, "Mr": Mr, "N": N, "NB": NB, "S": S, "K": M * S, "ni": one_d["input_rows"],
            "nc": one_d["state_rows"], "n_roll": one_d["roll_values"], "n_pitch": one_d["pitch_values"]}
    if (b.rotor_positions is None) != (b.rotor_moment_ratios is None):
        b.bad("rotor_positions", "rotor_positions and rotor_moment_ratios come together")
    if b.rotor_moment_ratios is not None:
        dims["n_rotors"] = b.rotor_moment_ratios.shape[0] if b.rotor_moment_ratios.ndim == 1 else -1
        if not 4 <= dims["n_rotors"] <= CAPS["rotors"]:
            b.bad("rotor_moment_ratios", f"expected 4..{CAPS['rotors']} rotors, got shape {b.rotor_moment_ratios.shape}")
    over = beyond_caps(dims, b.envelope_kind)
    if over is not None:
        b.bad(over[0], f"size {over[1]} exceeds the cap {over[2]} (bankc.runtime.checks.CAPS)")
    for name, item in fmt.BY_FIELD.items():
        value = getattr(b, name)
        if isinstance(value, np.ndarray) and name != "move_blocks":
            want = tuple(_dim(d, dims) for d in item.shape)
            if value.shape != want:
                b.bad(name, f"wrong shape; expected {want} instead of {value.shape}")
    return dims


def beyond_caps(dims: dict, envelope_kind: str):
    """The first size beyond its cap: (Bank field, size, cap), or None.

    ``dims`` maps the layout's symbols (M, Mr, N, K, ni, nc) to sizes; absent ones are not
    checked. The reader calls this on the *declared* shapes, before reading any data.
    """
    M, Mr, N = dims.get("M", 0), dims.get("Mr", 0), dims.get("N", 0)
    points = CAPS["list_points"] if envelope_kind == "list" else CAPS["grid_points"]
    for name, value, limit in (("horizon", N, CAPS["horizon"]), ("operating_points", M, points),
                               ("A", Mr, CAPS["controllers"]), ("model_A", dims.get("K", 0), CAPS["models"]),
                               ("input_rows", dims.get("ni", 0), CAPS["input_rows"]),
                               ("state_rows", dims.get("nc", 0), 6 * max(N, 1)),
                               ("H", Mr * (3 * dims.get("NB", N)) ** 2, CAPS["qp_doubles"])):
        if value > limit:
            return name, value, limit
    return None


def _dim(sym, dims: dict) -> int:
    if isinstance(sym, int):
        return sym
    name = sym.lstrip("0123456789")
    return int(sym[:len(sym) - len(name)] or 1) * dims[name]


def _finite(b) -> None:
    for name in ("operating_points", "roll_values", "pitch_values", "model_A", "model_B", "A", "B", "Q",
                 "R", "P", "Phi", "Gamma", "H", "F", "K0", "u_min", "u_max", "input_rows", "input_min",
                 "input_max", "inertia", "scenarios"):
        value = getattr(b, name)
        if value is not None and not np.all(np.isfinite(value)):
            b.bad(name, "holds NaN or Inf")
    if np.any(np.isnan(b.state_min)) or np.any(np.isnan(b.state_max)):
        b.bad("state_min", "holds NaN")


def _scalars(b) -> None:
    """Sample time, switching settings, kinds, and the vehicle's physical values."""
    for name in ("sample_time", "lam", "hysteresis", "mass", "arm_length", "k_thrust", "k_torque",
                 "rotor_speed_min", "rotor_speed_max"):
        if not math.isfinite(getattr(b, name)):
            b.bad(name, f"{name} is not finite")
    if not 0.0 < b.sample_time <= 1.0:
        b.bad("sample_time", f"sample time must lie in (0, 1] s, got {b.sample_time}")
    if not fmt.LAM_RANGE[0] <= b.lam <= fmt.LAM_RANGE[1]:
        b.bad("lam", f"lambda must lie in [0, 1], got {b.lam}")
    if b.mode not in SWITCHING_MODES:
        b.bad("mode", f"switching mode must be one of {', '.join(SWITCHING_MODES)}, got {b.mode!r}")
    if not 0.0 <= b.hysteresis < 0.5 * math.pi:
        b.bad("hysteresis", f"hysteresis must lie in [0, pi/2) rad, got {b.hysteresis}")
    if b.envelope_kind not in ("grid", "list"):
        b.bad("envelope_kind", f"envelope kind must be 'grid' or 'list', got {b.envelope_kind!r}")
    if b.input_limits not in INPUT_LIMITS:
        b.bad("input_limits", f"input limits must be one of {', '.join(INPUT_LIMITS)}, got {b.input_limits!r}")
    for name in ("mass", "arm_length", "k_thrust", "k_torque", "rotor_speed_max"):
        if not getattr(b, name) > 0:
            b.bad(name, f"{name} must be > 0, got {getattr(b, name)}")
    if not 0.0 <= b.rotor_speed_min < b.rotor_speed_max:
        b.bad("rotor_speed_min", "need 0 <= rotor_speed_min < rotor_speed_max")
    _rotor_numbers(b)
    J = b.inertia
    if np.abs(J - J.T).max() > _RTOL * np.abs(J).max() or np.linalg.eigvalsh(0.5 * (J + J.T)).min() <= 0:
        b.bad("inertia", "inertia must be symmetric positive definite")
    if b.scenarios is not None and not np.all(b.scenarios > 0):
        b.bad("scenarios", "scenario scale factors must be > 0")


def _rotor_numbers(b) -> None:
    """Every number eq. 3 derives from /vehicle is finite and non-zero: Omega_max^2, the thrust
    range 4 kT Omega^2, the row coefficients k = 1 / (2 l kT), q = 1 / (4 kQ) and their norm
    (a k_torque of 5e-324 makes q infinite and the rotor rows NaN, which every comparison of the
    torque-set check would pass)."""
    with np.errstate(all="ignore"):
        w_max = np.float64(b.rotor_speed_max) ** 2
        k = 1.0 / (2.0 * np.float64(b.arm_length) * np.float64(b.k_thrust))
        q = 1.0 / (4.0 * np.float64(b.k_torque))
        for name, value in (("rotor_speed_max", w_max), ("rotor_speed_max", 4.0 * b.k_thrust * w_max),
                            ("k_thrust", k), ("k_torque", q), ("k_torque", np.hypot(k, q)),
                            ("mass", b.hover_thrust / (4.0 * np.float64(b.k_thrust)))):
            if not (np.isfinite(value) and value > 0.0):
                b.bad(name, f"the rotor numbers of eq. 3 (Omega_max^2, 4 kT Omega_max^2, 1 / (2 l kT), "
                      f"1 / (4 kQ), the hover level) must be finite and > 0; {name} makes one {value}")


# --- envelope and reduction -----------------------------------------------------------------

def _envelope(b) -> None:
    """A grid is its axes (sorted, distinct, roll-major); a list is distinct points."""
    ops = b.operating_points
    if np.any(np.abs(ops[:, 1]) >= 0.5 * math.pi):
        b.bad("operating_points", "an operating pitch reaches +-pi/2 (Euler singularity)")
    if b.envelope_kind == "list":
        if b.roll_values.size or b.pitch_values.size:
            b.bad("roll_values", "a list envelope has no grid axes")
        if np.unique(ops, axis=0).shape[0] != ops.shape[0]:
            b.bad("operating_points", "operating points of a list must be distinct")
        return
    r, p = b.roll_values, b.pitch_values
    for name, axis in (("roll_values", r), ("pitch_values", p)):
        if axis.size < 1 or not np.all(np.diff(axis) >= MIN_GRID_SPACING):
            b.bad(name, f"grid axis values must be strictly increasing, at least {MIN_GRID_SPACING:g} rad apart")
    if r.size * p.size != ops.shape[0]:
        b.bad("roll_values", f"a grid of {r.size} roll x {p.size} pitch values needs "
              f"{r.size * p.size} operating points, the bank has {ops.shape[0]}")
    if b.roll_periodic and (r[0] <= -math.pi or r[-1] > math.pi):
        b.bad("roll_values", "a periodic roll axis must lie in (-pi, pi]")
    rr, pp = np.meshgrid(r, p, indexing="ij")
    if not np.array_equal(ops, np.column_stack([rr.ravel(), pp.ravel()])):
        b.bad("operating_points", "the operating points are not the roll-major nodes of the grid axes")


def _reduction(b, dims: dict) -> None:
    """Indices in range; distinct representatives, each serving points; models consistent."""
    M, Mr, S = dims["M"], dims["Mr"], dims["S"]
    reps, models, asg = b.representatives, b.representative_models, b.assignment
    if np.any((asg < 0) | (asg >= Mr)):
        b.bad("assignment", f"controller indices must lie in 0..{Mr - 1}")
    if np.any((reps < 0) | (reps >= M)):
        b.bad("representatives", f"grid indices must lie in 0..{M - 1}")
    if np.any((models < 0) | (models >= M * S)) or np.any(models // S != reps):
        b.bad("representative_models", "each representative model must be a model of its grid point")
    if np.unique(models).size != Mr:
        b.bad("representative_models" if S > 1 else "representatives", "representatives must be distinct")
    if np.any(np.bincount(asg, minlength=Mr) == 0):
        b.bad("assignment", "every controller must serve at least one grid point")
    if S == 1 and np.any(asg[reps] != np.arange(Mr)):
        b.bad("assignment", "a representative's own grid point must be served by its controller")
    gaps, th = b.values.get("/gap/matrix"), b.values.get("/gap@threshold")
    if gaps is not None and th is not None and np.shape(gaps) == (M * S, M * S):
        worst = np.asarray(gaps, float)[:, models].reshape(M, S, Mr).max(axis=1)[np.arange(M), asg]
        if not np.all(worst < float(th)):
            i = int(np.argmax(worst >= float(th)))
            b.bad("assignment", f"grid point {i} is served by a controller whose model lies at gap "
                  f"{worst[i]:.4g} >= the threshold {float(th):g} (the bank's own cover)")


# --- the linear models and the controllers ------------------------------------------------------

def _models(b, dims: dict) -> None:
    """/models are eq. 5 linearized with ZOH at each point (inertia per scenario); the
    controllers' prediction models are their representatives' models."""
    S, Ts = dims["S"], b.sample_time
    scales = np.ones(1) if b.scenarios is None else b.scenarios[:, 0]
    for k in range(dims["K"]):
        roll, pitch = b.operating_points[k // S]
        Ad, Bd = zoh(*jacobians(roll, pitch, b.inertia * scales[k % S]), Ts)
        for name, want in (("model_A", Ad), ("model_B", Bd)):
            got = getattr(b, name)[k]
            if np.abs(got - want).max() > _RTOL * max(1.0, np.abs(want).max()):
                b.bad(name, f"model {k} is not eq. 5 linearized at its operating point with the "
                      f"vehicle's inertia and Ts (largest difference {np.abs(got - want).max():.3g})")
    for name, models in (("A", b.model_A), ("B", b.model_B)):
        want = models[b.representative_models]
        got = getattr(b, name)
        if np.abs(got - want).max() > _RTOL * max(1.0, np.abs(want).max()):
            c = int(np.argmax(np.abs(got - want).reshape(got.shape[0], -1).max(axis=1)))
            b.bad(name, f"controller {c}'s prediction model is not the model of its representative")


def _weights(b) -> None:
    """Q, P symmetric PSD; R symmetric PD (relative tolerances)."""
    for name, strict in (("Q", False), ("R", True), ("P", False)):
        for c, W in enumerate(getattr(b, name)):
            scale = max(float(np.abs(W).max()), np.finfo(float).tiny)
            if np.abs(W - W.T).max() > _RTOL * scale:
                b.bad(name, f"{name} of controller {c} is not symmetric")
            low = float(np.linalg.eigvalsh(0.5 * (W + W.T)).min())
            if (low <= 0.0) if strict else (low < -_RTOL * scale):
                b.bad(name, f"{name} of controller {c} is not positive {'' if strict else 'semi-'}definite "
                      f"(smallest eigenvalue {low:.3g})")


def _condensed(b) -> None:
    """H symmetric PD; Phi, Gamma, H, F, K0 the condensation of A, B, Q, R, P in the move
    blocks (bankc.mpc)."""
    from bankc.mpc import condense_lti, first_move_gain

    N, blocks = b.horizon, b.blocks
    for c in range(b.A.shape[0]):
        H = b.H[c]
        if np.abs(H - H.T).max() > _RTOL * np.abs(H).max():
            b.bad("H", f"H of controller {c} is not symmetric")
        try:
            np.linalg.cholesky(H)
        except np.linalg.LinAlgError:
            b.bad("H", f"H of controller {c} is not positive definite")
        ref = dict(zip(("Phi", "Gamma", "H", "F"),
                       condense_lti(b.A[c], b.B[c], b.Q[c], b.R[c], b.P[c], N, blocks)))
        ref["K0"] = first_move_gain(ref["H"], ref["F"])
        kappa = float(np.linalg.cond(ref["H"]))  # K0 is a solve with H: ~cond(H) eps apart
        if not np.abs(ref["H"]).max() <= MAX_HESSIAN:
            b.bad("H", f"H of controller {c} is numerically unusable: its largest entry "
                  f"{np.abs(ref['H']).max():.3g} exceeds {MAX_HESSIAN:g} (the QP solver's infinity is 1e30)")
        for name, want in ref.items():
            got = getattr(b, name)[c]
            scale = max(1.0, float(np.abs(want).max()))
            rtol = 1e-7 if name != "K0" else max(1e-7, 64.0 * kappa * np.finfo(float).eps)
            if not np.allclose(got, want, rtol=rtol, atol=1e-2 * rtol * scale):
                b.bad(name, f"{name} of controller {c} is not the condensation of A, B, Q, R, P "
                      f"(largest difference {float(np.abs(got - want).max()):.3g})")


# --- the closed loop ----------------------------------------------------------------------------

def closed_loop_radius(A, B, K0) -> float:
    """Spectral radius of A + B K0: the unconstrained law u = K0 e on the model (A, B).

    Parameters
    ----------
    A : ndarray, shape (6, 6)
    B : ndarray, shape (6, 3)
    K0 : ndarray, shape (3, 6)
    """
    return float(np.max(np.abs(np.linalg.eigvals(A + B @ K0))))


def undetected_mode(A, W):
    """A mode of A that does not decay by itself and that the weight W does not see, or None.

    The PBH test of detectability of (W^1/2, A): for each eigenvalue lambda of A with
    |lambda| >= 1 - 1e-6, [A - lambda I; W^1/2] must have full column rank.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    W : ndarray, shape (n, n)
        Symmetric positive semidefinite.

    Returns
    -------
    None, or (lambda, v): the eigenvalue and the unit direction (shape (n,)) the weight misses.
    """
    n = A.shape[0]
    w, V = np.linalg.eigh(0.5 * (W + W.T))
    Wh = (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T
    scale = max(1.0, float(np.linalg.norm(A, 2)), float(np.linalg.norm(Wh, 2)))
    for lam in np.linalg.eigvals(A):
        if abs(lam) < 1.0 - _DETECT_TOL:
            continue
        _, sv, Vh = np.linalg.svd(np.vstack([A - lam * np.eye(n), Wh]))
        if sv[-1] <= _DETECT_TOL * scale:
            v = Vh[-1].conj()
            return complex(lam), np.real(v / np.linalg.norm(v))
    return None


def _detectability(b) -> None:
    """Q + P see every mode of each controller's model that does not decay by itself: the
    angle errors (integrators of the rates) are weighted."""
    for c in range(b.A.shape[0]):
        miss = undetected_mode(b.A[c], b.Q[c] + b.P[c])
        if miss is not None:
            lam, v = miss
            ev = f"{lam.real:.6g}" if lam.imag == 0.0 else f"{lam.real:.6g}{lam.imag:+.3g}j"
            b.bad("Q", f"controller {c}'s weights Q + P leave a mode of its model unweighted that does "
                  f"not decay by itself (eigenvalue {ev}, direction "
                  f"{np.round(v, 3).tolist()} in [roll, pitch, yaw, p, q, r]): weight the angle errors")


def _rho_of(tau: float, Ts: float) -> float:
    """The spectral radius a time constant stands for: exp(-Ts / tau) (1 for tau = inf)."""
    return math.exp(-Ts / tau) if tau > 0.0 else 0.0  # NaN stays NaN


def _same_rho(stored: float, want: float) -> bool:
    return abs(stored - want) <= HEALTH_RHO_TOL  # False for NaN


def _stability(b, dims: dict, served: bool) -> None:
    """Each controller's K0 stabilizes its own model and the scenario models of every point
    it is assigned (a Q that weights a mix the law can hold still while the attitude drifts
    fails here); the stored health figures then stand for these spectral radii to
    :data:`HEALTH_RHO_TOL` (a time constant tau for exp(-Ts / tau)), NaN exactly where a
    controller does not serve."""
    S, Ts = dims["S"], b.sample_time
    for c in range(b.A.shape[0]):
        rho = closed_loop_radius(b.A[c], b.B[c], b.K0[c])
        if not rho < MAX_CLOSED_LOOP_RADIUS:
            b.bad("K0", f"controller {c}'s unconstrained law does not stabilize its own model: spectral "
                  f"radius of A + B K0 = {rho:.12g} (must be < {MAX_CLOSED_LOOP_RADIUS!r}); its Q, P leave a "
                  "mode of the attitude unweighted")
        if served and not _same_rho(_rho_of(float(b.health_own_time_constant[c]), Ts), rho):
            tau = float(b.health_own_time_constant[c])
            b.bad("health_own_time_constant", f"controller {c}: stored {tau!r} s (spectral radius "
                  f"{_rho_of(tau, Ts)!r}), recomputed from its model and K0 {time_constant(rho, Ts)!r} s "
                  f"(spectral radius {rho!r}; they may differ by {HEALTH_RHO_TOL:g})")
    if not served:
        return
    rho_st, tau_st = b.health_spectral_radius, b.health_time_constant
    for j, c in enumerate(b.assignment):
        rho = -math.inf
        for k in range(j * S, (j + 1) * S):
            r = closed_loop_radius(b.model_A[k], b.model_B[k], b.K0[c])
            if not r < MAX_CLOSED_LOOP_RADIUS:
                b.bad("K0", f"controller {int(c)} does not stabilize model {k} of point {j}, which it "
                      f"serves: spectral radius of A + B K0 = {r:.12g} (must be < {MAX_CLOSED_LOOP_RADIUS!r})")
            rho = max(rho, r)
        if not _same_rho(float(rho_st[c, j]), rho):
            b.bad("health_spectral_radius", f"[{int(c)}, {j}] is {float(rho_st[c, j])!r}, recomputed {rho!r} "
                  f"(they may differ by {HEALTH_RHO_TOL:g})")
        if not _same_rho(_rho_of(float(tau_st[c, j]), Ts), rho):
            b.bad("health_time_constant", f"[{int(c)}, {j}] is {float(tau_st[c, j])!r} s, -Ts/ln(rho) of the "
                  f"recomputed rho {rho!r} gives {time_constant(rho, Ts)!r} s (the radii they stand for may "
                  f"differ by {HEALTH_RHO_TOL:g})")
    served_by = np.asarray(b.assignment)[None, :] == np.arange(b.A.shape[0])[:, None]
    for name, stored in (("health_spectral_radius", rho_st), ("health_time_constant", tau_st)):
        stray = np.argwhere(~served_by & ~np.isnan(stored))
        if stray.size:
            c, j = (int(x) for x in stray[0])
            b.bad(name, f"[{c}, {j}] is a number although controller {c} does not serve point {j} (NaN there)")


# --- the input set ------------------------------------------------------------------------------

def _inputs(b) -> None:
    """0 in the box and the rows; unit rows; the set inside what the rotors deliver at hover."""
    if np.any(b.u_min > 0.0) or np.any(b.u_max < 0.0):
        b.bad("u_min" if np.any(b.u_min > 0.0) else "u_max", "the torque box must contain u = 0")
    G = b.input_rows
    if G.shape[0]:
        if np.abs(np.sqrt(np.sum(G * G, axis=1)) - 1.0).max() > 1e-9:
            b.bad("input_rows", "input rows must have unit norm")
        if np.any(b.input_min > 0.0) or np.any(b.input_max < 0.0):
            b.bad("input_min" if np.any(b.input_min > 0.0) else "input_max",
                  "the input rows must hold u = 0 (input_min <= 0 <= input_max)")
    rotors = b.rotors
    t_lo, t_hi = rotors.thrust_range
    if not t_lo < b.hover_thrust < t_hi:
        b.bad("mass", f"the rotors cannot hover: m g = {b.hover_thrust:.6g} N outside ({t_lo:.6g}, {t_hi:.6g}) N")
    lo, hi = rotors.row_bounds(b.hover_thrust)
    tol = 1e-9 * max(1.0, float(np.abs(lo).max()), float(np.abs(hi).max()))
    if b.input_limits == "rotor":
        if G.shape != rotors.rows().shape or not np.allclose(G, rotors.rows(), rtol=0, atol=1e-9):
            b.bad("input_rows", f"with input_limits 'rotor' the input rows must be the {len(rotors.rows())} "
                  "rotor rows of /vehicle")
        if not (np.all(b.input_min >= lo - tol) and np.all(b.input_max <= hi + tol)):
            b.bad("input_max" if not np.all(b.input_max <= hi + tol) else "input_min",
                  f"the input rows promise more than the rotors deliver at hover: bounds "
                  f"{b.input_min.tolist()}..{b.input_max.tolist()} N*m outside {lo.tolist()}..{hi.tolist()}")
        return
    # fixed bounds (1.0/1.1): every vertex of box and rows must be realizable at hover
    g = rotors.rows()
    for v in _vertices(b.u_min, b.u_max, G, b.input_min, b.input_max):
        d = g @ v
        if not (np.all(d >= lo - tol) and np.all(d <= hi + tol)):  # False for NaN too
            b.bad("u_max", f"the torque set promises {np.round(v, 6).tolist()} N*m, which the rotors "
                  f"cannot deliver at hover thrust")


def authority(u_min, u_max, G, g_lo, g_hi, *, binding: bool = False):
    """Reach of {u_min <= u <= u_max, g_lo <= G u <= g_hi} from u = 0 along +e_i and -e_i.

    Returns
    -------
    ndarray, shape (3, 2)
        [axis, (+, -)]: the largest t >= 0 with +-t e_i in the set, N*m (inf if unbounded);
        the set must hold u = 0.
    names : list of list of str
        With ``binding``: [axis][sign] the bound that stops it first (``"u_max"``, ``"u_min"``,
        ``"input_max"`` or ``"input_min"``).
    """
    out = np.empty((3, 2))
    names = [["", ""] for _ in range(3)]
    for i in range(3):
        for s, sign in enumerate((1.0, -1.0)):
            t, name = (float(u_max[i]), "u_max") if sign > 0 else (-float(u_min[i]), "u_min")
            for g, lo, hi in zip(G, g_lo, g_hi):
                gi = sign * float(g[i])
                if gi > 0.0 and float(hi) / gi < t:
                    t, name = float(hi) / gi, "input_max"
                elif gi < 0.0 and float(lo) / gi < t:
                    t, name = float(lo) / gi, "input_min"
            out[i, s], names[i][s] = t, name
    return (out, names) if binding else out


def _authority(b) -> None:
    """About each axis and sign the torque set gives >= MIN_ANGULAR_ACCELERATION from u = 0
    (:func:`authority`, divided by the inertia's diagonal)."""
    have, names = authority(b.u_min, b.u_max, b.input_rows, b.input_min, b.input_max, binding=True)
    accel = have / np.diag(np.asarray(b.inertia, dtype=float))[:, None]
    i, s = np.unravel_index(int(np.argmin(accel)), accel.shape)
    if not accel[i, s] >= MIN_ANGULAR_ACCELERATION:  # False for NaN
        axis = ("roll", "pitch", "yaw")[i]
        b.bad(names[i][s], f"the torque set reaches {have[i, s]:.6g} N*m along {'+-'[s]}{axis} from u = 0: "
              f"{accel[i, s]:.3g} rad/s^2 on its inertia, below the {MIN_ANGULAR_ACCELERATION:g} rad/s^2 "
              "a bank must give about each axis")


def _vertices(u_min, u_max, G, g_lo, g_hi) -> list:
    """Vertices of {u : u_min <= u <= u_max, g_lo <= G u <= g_hi} (3-D, by triples of faces)."""
    E = np.eye(3)
    planes = ([(E[i], u_min[i]) for i in range(3)] + [(E[i], u_max[i]) for i in range(3)]
              + [(G[i], g_lo[i]) for i in range(G.shape[0])] + [(G[i], g_hi[i]) for i in range(G.shape[0])])
    out = []
    for (a, x), (c, y), (d, z) in itertools.combinations(planes, 3):
        M = np.array([a, c, d])
        if abs(np.linalg.det(M)) < 1e-12:
            continue
        v = np.linalg.solve(M, [x, y, z])
        tol = 1e-9 * max(1.0, float(np.abs(v).max()))
        if (np.all(v >= u_min - tol) and np.all(v <= u_max + tol)
                and np.all(G @ v >= g_lo - tol) and np.all(G @ v <= g_hi + tol)):
            out.append(v)
    return out


def _states(b, dims: dict) -> None:
    rows = b.state_rows
    if np.any((rows < 0) | (rows >= 6 * dims["N"])) or np.unique(rows).size != rows.size:
        b.bad("state_rows", f"rows must be distinct and lie in 0..{6 * dims['N'] - 1}")
    if np.any(b.state_min > b.state_max):
        b.bad("state_min", "state_min exceeds state_max")
