"""Robustness of the served unconstrained loop: disk, gain, phase and delay margins.

The loop is broken at the torque command. Plant: the discrete attitude model (A, B) of
eq. 7 at an operating point (eq. 5 linearized by :func:`bankc.compile.linearize.linearize`,
nominal vehicle). Controller: the unconstrained first move u = K0 e of the controller the
runtime selects there (:class:`bankc.runtime.selector.Selector`). In the negative-feedback
convention the loop transfer function seen at the torque input is

    L(z) = -K0 (zI - A)^-1 B                       (3 x 3),

with sensitivity S = (I + L)^-1 and complementary sensitivity T = I - S; its zeros of
det(I + L) are the eigenvalues of A + B K0.

Disk margins (balanced, skew 0; Seiler, Packard and Gahinet, "An Introduction to Disk
Margins", IEEE Control Systems 40(5), 2020): alpha = 1 / max_w mu(S - I/2). A loop
tolerates every gain/phase perturbation f with |(f - 1)/(f + 1)| < alpha/2 at once, so

    gain margin  = 20 log10((1 + alpha/2) / (1 - alpha/2)) dB,  phase margin = 2 atan(alpha/2).

* MIMO: independent complex perturbations in all three channels at once, mu over the
  diagonal structure: the upper bound of SLICOT AB13MD (``slycot``), the bound python-control's
  ``disk_margins`` uses. Without slycot the unstructured sigma_max(S - I/2) stands in (a
  lower bound on alpha, so conservative); :func:`mimo_bound` says which.
* Loop at a time: channel i perturbed, the other two loops closed. Its SISO loop is
  L_i = T_ii / S_ii (so its sensitivity is S_ii) and alpha_i = 1 / max_w |S_ii - 1/2|.

Delay margin per channel (loop at a time): at each gain crossover w_c of L_i (|L_i| = 1),
the lag the loop can still take is phi = (arg L_i + pi) mod 2 pi and the delay phi / w_c (s);
the delay margin is the smallest over the crossovers (inf without one), also given in samples
of Ts. For the single-crossover loops of a bank this is phase margin / crossover frequency.

Frequencies: a log grid of :data:`N_FREQUENCIES` points over [1e-4, 1] x pi/Ts rad/s, the
minimum of each margin refined on finer grids around the grid's argmin, crossovers by
bisection. AB13MD (1 ms a call) runs only where sigma_max says the minimum can be (mu <=
sigma_max, so a frequency whose unstructured alpha is above the best mu-alpha cannot hold
the minimum): on the grid this equals the sweep with AB13MD at every frequency; the MIMO
minimum is then refined by parabolic steps in log w through the three best values.

Floors (:data:`FLOORS`): 6 dB gain and 45 deg phase, the classical flight-control margins
of MIL-F-9490D (3.1.3.6), which Seiler et al. recommend to read as disk-based margins; and a
delay margin of 2 samples, this project's choice (one sample of computation delay, as a step
computed in one period and applied at the next, plus one of sensing and filtering), since
MIL-F-9490D sets none. A bank whose worst margin is below a floor gets a warning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from bankc.compile.linearize import linearize
from bankc.quadrotor import SINGULARITY_MARGIN, attitude_distance

__all__ = ["FLOORS", "MAX_POINTS", "mimo_bound", "N_FREQUENCIES", "REFINE", "MarginFloors", "LoopMargins", "BankMargins",
           "loop_margins", "fine_points", "default_refine", "bank_margins", "disk_to_gain_phase"]

#: Log-spaced frequencies of the first sweep.
N_FREQUENCIES = 600
#: Default fine-grid factor: each grid spacing of the build is cut into this many.
REFINE = 3
#: Most fine points ``bankc build`` and ``--validate`` evaluate (~7 ms a loop: under a minute).
MAX_POINTS = 5_000
_REFINE_ROUNDS, _REFINE_POINTS = 3, 17
_PARABOLAS = 3  # parabolic steps on the MIMO (AB13MD) minimum
_BISECTIONS = 60
_CHUNK = 32  # loops per batched frequency response (memory: 32 x 600 x 6 x 6 complex)

_MU_BOUND = "mu upper bound (SLICOT AB13MD)"
_SIGMA_BOUND = "unstructured sigma_max(S - I/2) (slycot missing; conservative)"


def _slycot_ab13md():
    """slycot's AB13MD, or None where slycot is not installed (imported on first use)."""
    try:
        from slycot import ab13md
    except ImportError:
        return None
    return ab13md


def mimo_bound() -> str:
    """How the MIMO disk margin is bounded here: AB13MD's mu upper bound, or sigma_max without slycot."""
    return _MU_BOUND if _slycot_ab13md() is not None else _SIGMA_BOUND


@dataclass(frozen=True)
class MarginFloors:
    """The margins below which a bank is warned about.

    Attributes
    ----------
    gain_db : float
        Disk-based gain margin, dB.
    phase_deg : float
        Disk-based phase margin, deg.
    delay_samples : float
        Loop-at-a-time delay margin, samples of Ts.
    """

    gain_db: float = 6.0
    phase_deg: float = 45.0
    delay_samples: float = 2.0


#: MIL-F-9490D's 6 dB / 45 deg, and 2 samples of delay (module docstring).
FLOORS = MarginFloors()


def disk_to_gain_phase(alpha):
    """Balanced disk margin alpha -> (gain margin dB, phase margin deg); alpha >= 2: (inf, 90).

    Parameters
    ----------
    alpha : float or ndarray
    """
    a = 0.5 * np.asarray(alpha, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        gm = np.where(a < 1.0, 20.0 * np.log10((1.0 + a) / (1.0 - a)), np.inf)
    pm = np.where(a < 1.0, np.rad2deg(2.0 * np.arctan(a)), 90.0)
    return gm, pm


@dataclass(frozen=True)
class LoopMargins:
    """Margins of n loops (A, B, K0).

    Attributes
    ----------
    spectral_radius : ndarray, shape (n,)
        Of A + B K0; the margins of a loop with radius >= 1 are 0.
    disk, gain_db, phase_deg : ndarray, shape (n,)
        MIMO disk margin alpha, its gain (dB) and phase (deg) margins.
    disk_frequency : ndarray, shape (n,)
        rad/s where the MIMO disk margin is smallest.
    channel_disk, channel_gain_db, channel_phase_deg : ndarray, shape (n, 3)
        Loop-at-a-time disk margins per torque channel.
    channel_crossover : ndarray, shape (n, 3)
        Gain crossover (rad/s) that sets the delay margin (NaN without one).
    channel_classical_phase_deg : ndarray, shape (n, 3)
        Classical phase margin at the worst crossover, deg (inf without one).
    channel_delay_s : ndarray, shape (n, 3)
        Delay margin per channel, s.
    sample_time : float
        Ts, s.
    """

    spectral_radius: np.ndarray
    disk: np.ndarray
    gain_db: np.ndarray
    phase_deg: np.ndarray
    disk_frequency: np.ndarray
    channel_disk: np.ndarray
    channel_gain_db: np.ndarray
    channel_phase_deg: np.ndarray
    channel_crossover: np.ndarray
    channel_classical_phase_deg: np.ndarray
    channel_delay_s: np.ndarray
    sample_time: float

    @property
    def channel_delay_samples(self) -> np.ndarray:
        """Delay margin per channel in samples of Ts, shape (n, 3)."""
        return self.channel_delay_s / self.sample_time


def _sensitivity(A, B, K0, w, Ts) -> np.ndarray:
    """S(e^{j w Ts}) = (I - K0 (zI - A)^-1 B)^-1 of loops (n, ...) at frequencies w (n, k): (n, k, 3, 3)."""
    z = np.exp(1j * np.asarray(w, float) * Ts)
    nx, nu = B.shape[-2], B.shape[-1]
    lhs = z[..., None, None] * np.eye(nx) - A[:, None]
    X = np.linalg.solve(lhs, np.broadcast_to(B[:, None], lhs.shape[:2] + (nx, nu)).astype(complex))
    return np.linalg.inv(np.eye(nu) + (-K0[:, None]) @ X)


def _bracket(w: np.ndarray, i: np.ndarray):
    """Neighbours of the argmin i on each row of w (n, k)."""
    r = np.arange(w.shape[0])
    return w[r, np.maximum(i - 1, 0)], w[r, np.minimum(i + 1, w.shape[1] - 1)]


def _refined_min(A, B, K0, Ts, w, values, fun):
    """min over frequency of fun(S) (n, k), refined around the argmin of values (n, k)."""
    best = values.min(axis=1)
    lo, hi = _bracket(w, values.argmin(axis=1))
    for _ in range(_REFINE_ROUNDS):
        wr = np.linspace(lo, hi, _REFINE_POINTS, axis=1)
        v = fun(_sensitivity(A, B, K0, wr, Ts))
        best = np.minimum(best, v.min(axis=1))
        lo, hi = _bracket(wr, v.argmin(axis=1))
    return best


def _sigma_alpha(S) -> np.ndarray:
    return 1.0 / np.linalg.svd(S - 0.5 * np.eye(S.shape[-1]), compute_uv=False)[..., 0]


def _mu_alpha(M) -> float:
    n = M.shape[-1]
    return 1.0 / _slycot_ab13md()(np.ascontiguousarray(M), np.ones(n, dtype=np.int64), 2 * np.ones(n, dtype=np.int64))[0]


def _mimo_disk(A, B, K0, Ts, w, S) -> tuple[np.ndarray, np.ndarray]:
    """MIMO disk margin and its frequency of each loop (module docstring)."""
    n = A.shape[0]
    sig = _sigma_alpha(S)
    if _slycot_ab13md() is None:
        return _refined_min(A, B, K0, Ts, w, sig, _sigma_alpha), w[np.arange(n), sig.argmin(axis=1)]
    alpha, where = np.full(n, np.inf), np.full(n, np.nan)
    half = 0.5 * np.eye(S.shape[-1])
    for q in range(n):
        vals = np.full(w.shape[1], np.inf)
        for k in np.argsort(sig[q]):  # AB13MD where the unstructured bound leaves room (mu <= sigma_max)
            if sig[q, k] >= alpha[q]:
                break
            vals[k] = _mu_alpha(S[q, k] - half)
            alpha[q] = min(alpha[q], vals[k])
        k = int(np.argmin(vals))
        where[q] = w[q, k]
        if 0 < k < w.shape[1] - 1:  # a smooth minimum: parabolas in log w through the three best
            x = list(np.log(w[q, k - 1:k + 2]))
            y = [vals[k - 1] if np.isfinite(vals[k - 1]) else _mu_alpha(S[q, k - 1] - half), vals[k],
                 vals[k + 1] if np.isfinite(vals[k + 1]) else _mu_alpha(S[q, k + 1] - half)]
            for _ in range(_PARABOLAS):
                xv = _vertex(x, y)
                if xv is None:
                    break
                sv = _sensitivity(A[q:q + 1], B[q:q + 1], K0[q:q + 1], np.exp([[xv]]), Ts)[0, 0]
                yv = _mu_alpha(sv - half)
                if yv < alpha[q]:
                    alpha[q], where[q] = yv, math.exp(xv)
                worst = int(np.argmax(y))
                x[worst], y[worst] = xv, yv
    return alpha, where


def _vertex(x, y):
    """Abscissa of the parabola's minimum through three points, None if it has none in their span."""
    (x0, x1, x2), (y0, y1, y2) = x, y
    den = (x1 - x0) * (y1 - y2) - (x1 - x2) * (y1 - y0)
    if den == 0.0:
        return None
    xv = x1 - 0.5 * ((x1 - x0) ** 2 * (y1 - y2) - (x1 - x2) ** 2 * (y1 - y0)) / den
    return xv if min(x) < xv < max(x) and xv not in x else None


def _log_open_gain(S, ch):
    """log |L_i| = log |(1 - S_ii) / S_ii| for channel ch."""
    s = S[..., ch, ch]
    with np.errstate(divide="ignore"):  # L_i = 0 (no feedback in the channel): log 0 = -inf, no crossover
        return np.log(np.abs(1.0 - s)) - np.log(np.abs(s))


def _delays(A, B, K0, Ts, w, S):
    """Per channel: delay margin (s), its crossover (rad/s), classical phase margin (deg)."""
    n = A.shape[0]
    delay = np.full((n, 3), np.inf)
    cross = np.full((n, 3), np.nan)
    pm = np.full((n, 3), np.inf)
    for ch in range(3):
        g = _log_open_gain(S, ch)
        q, k = np.nonzero(np.signbit(g[:, :-1]) != np.signbit(g[:, 1:]))
        if q.size == 0:
            continue
        lo, hi = w[q, k].copy(), w[q, k + 1].copy()
        glo = g[q, k]
        for _ in range(_BISECTIONS):
            mid = 0.5 * (lo + hi)
            gm = _log_open_gain(_sensitivity(A[q], B[q], K0[q], mid[:, None], Ts)[:, 0], ch)
            same = np.signbit(gm) == np.signbit(glo)
            lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
            glo = np.where(same, gm, glo)
        wc = 0.5 * (lo + hi)
        s = _sensitivity(A[q], B[q], K0[q], wc[:, None], Ts)[:, 0, ch, ch]
        phase = np.angle((1.0 - s) / s)
        lag = np.mod(phase + np.pi, 2.0 * np.pi)            # lag the loop can still take, [0, 2 pi)
        margin = np.rad2deg(np.abs(np.mod(phase, 2.0 * np.pi) - np.pi))  # distance to -180 deg
        tau = lag / wc
        for j in range(q.size):
            a = q[j]
            if tau[j] < delay[a, ch]:
                delay[a, ch], cross[a, ch] = tau[j], wc[j]
            pm[a, ch] = min(pm[a, ch], margin[j])
    return delay, cross, pm


def loop_margins(A, B, K0, Ts: float) -> LoopMargins:
    """Disk, gain, phase and delay margins of the loops u = K0 e on (A, B), broken at u.

    Parameters
    ----------
    A : ndarray, shape (n, 6, 6) or (6, 6)
        Discrete plant, rad and rad/s states.
    B : ndarray, shape (n, 6, 3) or (6, 3)
        Torque input, N*m.
    K0 : ndarray, shape (n, 3, 6) or (3, 6)
        Unconstrained first move u = K0 e (closed loop A + B K0).
    Ts : float
        Sample time, s.

    Returns
    -------
    LoopMargins
    """
    A = np.asarray(A, float).reshape(-1, 6, 6)
    B = np.asarray(B, float).reshape(-1, 6, 3)
    K0 = np.asarray(K0, float).reshape(-1, 3, 6)
    parts = [_chunk(A[a:a + _CHUNK], B[a:a + _CHUNK], K0[a:a + _CHUNK], float(Ts))
             for a in range(0, A.shape[0], _CHUNK)]
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    gm, pm = disk_to_gain_phase(cat["disk"])
    cgm, cpm = disk_to_gain_phase(cat["channel_disk"])
    return LoopMargins(cat["rho"], cat["disk"], gm, pm, cat["disk_frequency"], cat["channel_disk"], cgm, cpm,
                       cat["cross"], cat["pm"], cat["delay"], float(Ts))


def _chunk(A, B, K0, Ts) -> dict:
    n = A.shape[0]
    w = np.broadcast_to(np.logspace(-4.0, 0.0, N_FREQUENCIES) * (math.pi / Ts), (n, N_FREQUENCIES))
    S = _sensitivity(A, B, K0, w, Ts)
    rho = np.abs(np.linalg.eigvals(A + B @ K0)).max(axis=1)
    disk, where = _mimo_disk(A, B, K0, Ts, w, S)
    cdisk = np.stack([_refined_min(A, B, K0, Ts, w, 1.0 / np.abs(S[..., c, c] - 0.5),
                                   lambda Sr, c=c: 1.0 / np.abs(Sr[..., c, c] - 0.5)) for c in range(3)], axis=1)
    delay, cross, pm = _delays(A, B, K0, Ts, w, S)
    bad = rho >= 1.0  # an unstable loop has no margin
    disk[bad], cdisk[bad], delay[bad], pm[bad] = 0.0, 0.0, 0.0, 0.0
    return {"rho": rho, "disk": disk, "disk_frequency": where, "channel_disk": cdisk, "delay": delay,
            "cross": cross, "pm": pm}


def _refine_axis(values: np.ndarray, factor: int, periodic: bool, lo_limit: float, hi_limit: float) -> np.ndarray:
    """Axis values cut into ``factor`` per spacing, extended by factor // 2 steps at open ends."""
    v = np.sort(np.asarray(values, float))
    if v.size < 2:
        return v
    t = np.arange(factor) / factor
    inner = (v[:-1, None] + np.diff(v)[:, None] * t[None, :]).ravel()
    if periodic:
        wrap = v[-1] + (2.0 * math.pi - (v[-1] - v[0])) * t[1:]
        out = np.concatenate([inner, [v[-1]], wrap])
        return np.sort(np.mod(out + math.pi, 2.0 * math.pi) - math.pi)
    ext = np.arange(1, factor // 2 + 1) / factor
    left = v[0] - (v[1] - v[0]) * ext[::-1]
    right = v[-1] + (v[-1] - v[-2]) * ext
    out = np.concatenate([left, inner, [v[-1]], right])
    return out[(out >= lo_limit) & (out <= hi_limit)]


def fine_points(bank, factor: int = REFINE):
    """Attitudes between the build's operating points where the margins are evaluated.

    A grid: each axis spacing cut into ``factor`` (so the build's points are included) and
    extended by ``factor // 2`` fine steps past the outermost values (within the half spacing
    the envelope reaches); pitch kept within ``SINGULARITY_MARGIN`` of +-90 deg. A list: a
    lattice over its bounding box with ``factor`` steps per largest nearest-neighbour distance
    (a single point: itself).

    Parameters
    ----------
    bank : bankc.runtime.Bank
    factor : int
        >= 1.

    Returns
    -------
    points : ndarray, shape (P, 2)
        [roll, pitch] in rad, roll-major.
    axes : (ndarray, ndarray)
        Fine roll and pitch values (rad).
    """
    if not (isinstance(factor, (int, np.integer)) and factor >= 1):
        raise ValueError(f"refine factor must be an integer >= 1, got {factor!r}")
    p_lim = 0.5 * math.pi - SINGULARITY_MARGIN
    if bank.envelope_kind == "grid":
        r = _refine_axis(bank.roll_values, int(factor), bool(bank.roll_periodic), -math.pi, math.pi)
        p = _refine_axis(bank.pitch_values, int(factor), False, -p_lim, p_lim)
    elif np.asarray(bank.operating_points).shape[0] < 2:  # one point: nothing lies between points
        ops = np.asarray(bank.operating_points, float)
        return ops.copy(), (ops[:, 0].copy(), ops[:, 1].copy())
    else:
        from bankc.runtime.selector import _largest_nearest_neighbour_distance

        ops = np.asarray(bank.operating_points, float)
        step = max(_largest_nearest_neighbour_distance(ops, bool(bank.roll_periodic)), 1e-3) / factor
        lo, hi = ops.min(axis=0) - 0.5 * step * factor, ops.max(axis=0) + 0.5 * step * factor
        r = np.arange(lo[0], hi[0] + 0.5 * step, step)
        p = np.arange(max(lo[1], -p_lim), min(hi[1], p_lim) + 0.5 * step, step)
    R, P = np.meshgrid(r, p, indexing="ij")
    return np.column_stack([R.ravel(), P.ravel()]), (r, p)


def _served(bank, points: np.ndarray, block: int = 256) -> list[list[int]]:
    """Controllers the runtime may fly at each point: the nearest point's (the selector's own
    choice), and with hysteresis h every controller whose point lies within 2 h of the nearest
    distance (the selector may still hold it)."""
    from bankc.runtime.selector import Selector

    sel = Selector(bank, 0.0)
    h2 = 2.0 * float(bank.hysteresis)
    ops = np.asarray(bank.operating_points, float)
    nearest = [sel.nearest(float(r), float(p))[0] for r, p in points]
    out = [[int(bank.assignment[m])] for m in nearest]
    if h2 > 0.0:
        for a in range(0, points.shape[0], block):
            d = attitude_distance(points[a:a + block], ops, bool(bank.roll_periodic))
            for i, row in enumerate(d):
                held = bank.assignment[row - row[nearest[a + i]] <= h2]
                out[a + i] = sorted(set(out[a + i]) | {int(c) for c in held})
    return out


def default_refine(bank, max_points: int = MAX_POINTS) -> int | None:
    """The fine-grid factor of ``bankc build`` and ``--validate``: the largest one up to
    :data:`REFINE` whose grid has at most ``max_points`` points; None when even the build's
    own points are more (the margins are then left to an explicit ``inspect --margins``)."""
    for f in range(REFINE, 0, -1):
        if fine_points(bank, f)[0].shape[0] <= max_points:
            return f
    return None


@dataclass(frozen=True)
class BankMargins:
    """Margins of a bank's served loops over a fine grid (:func:`bank_margins`).

    Attributes
    ----------
    points : ndarray, shape (P, 2)
        [roll, pitch] rad of each fine point.
    axes : (ndarray, ndarray)
        Fine roll and pitch values, rad (the points are their roll-major product on a grid).
    refine : int
        Fine-grid factor.
    pair_point, pair_controller : ndarray of int, shape (Q,)
        Each evaluated loop: fine point and controller (a point has several with hysteresis).
    loops : LoopMargins
        The Q loops' margins.
    floors : MarginFloors
    """

    points: np.ndarray
    axes: tuple
    refine: int
    pair_point: np.ndarray
    pair_controller: np.ndarray
    loops: LoopMargins
    n_controllers: int
    floors: MarginFloors = field(default=FLOORS)

    def _per_point(self, values: np.ndarray) -> np.ndarray:
        out = np.full(self.points.shape[0], np.inf)
        np.minimum.at(out, self.pair_point, values)
        return out

    @property
    def point_gain_db(self) -> np.ndarray:
        """Worst MIMO disk gain margin at each fine point, dB, shape (P,)."""
        return self._per_point(self.loops.gain_db)

    @property
    def point_phase_deg(self) -> np.ndarray:
        """Worst MIMO disk phase margin at each fine point, deg, shape (P,)."""
        return self._per_point(self.loops.phase_deg)

    @property
    def point_delay_samples(self) -> np.ndarray:
        """Worst loop-at-a-time delay margin (over channels) at each fine point, samples, shape (P,)."""
        return self._per_point(self.loops.channel_delay_samples.min(axis=1))

    def _worst(self, sel: np.ndarray) -> dict:
        lp = self.loops
        if not sel.any():
            return {"loops": 0}
        idx = np.flatnonzero(sel)

        def at(k):
            j = int(self.pair_point[k])
            return {"roll_deg": float(np.rad2deg(self.points[j, 0])), "pitch_deg": float(np.rad2deg(self.points[j, 1])),
                    "controller": int(self.pair_controller[k])}

        d = idx[np.argmin(lp.disk[idx])]
        cd = lp.channel_disk[idx]
        kc, cc = np.unravel_index(np.argmin(cd), cd.shape)
        ds = lp.channel_delay_samples[idx]
        kd, cdl = np.unravel_index(np.argmin(ds), ds.shape)
        return {
            "loops": int(idx.size),
            "max_spectral_radius": float(lp.spectral_radius[idx].max()),
            "mimo": {"disk": float(lp.disk[d]), "gain_db": float(lp.gain_db[d]),
                     "phase_deg": float(lp.phase_deg[d]), "frequency_rad_s": float(lp.disk_frequency[d]), **at(d)},
            "loop_at_a_time": {"disk": float(cd[kc, cc]), "gain_db": float(lp.channel_gain_db[idx[kc], cc]),
                               "phase_deg": float(lp.channel_phase_deg[idx[kc], cc]), "channel": int(cc),
                               **at(idx[kc])},
            "delay": {"seconds": float(lp.channel_delay_s[idx[kd], cdl]), "samples": float(ds[kd, cdl]),
                      "channel": int(cdl), "crossover_rad_s": float(lp.channel_crossover[idx[kd], cdl]),
                      "phase_margin_deg": float(lp.channel_classical_phase_deg[idx[kd], cdl]), **at(idx[kd])},
        }

    @property
    def worst(self) -> dict:
        """The worst margins over every evaluated loop (and where they occur)."""
        return self._worst(np.ones(self.pair_point.size, dtype=bool))

    def per_controller(self) -> list[dict]:
        """The worst margins of each controller over the fine points it may serve."""
        return [{"controller": c, **self._worst(self.pair_controller == c)} for c in range(self.n_controllers)]

    def warnings(self) -> list[str]:
        """One line per floor the worst margin falls below (:data:`FLOORS`)."""
        w, f, out = self.worst, self.floors, []
        if w["loops"] == 0:
            return out

        def where(x):
            return f"roll {x['roll_deg']:.1f}, pitch {x['pitch_deg']:.1f} deg, controller {x['controller']}"

        m, d = w["mimo"], w["delay"]
        if m["gain_db"] < f.gain_db or m["phase_deg"] < f.phase_deg:
            out.append(f"MIMO disk margin {m['disk']:.3f} ({m['gain_db']:.2f} dB, {m['phase_deg']:.1f} deg) at "
                       f"{where(m)}: below the {f.gain_db:g} dB / {f.phase_deg:g} deg floor (MIL-F-9490D)")
        if d["samples"] < f.delay_samples:
            out.append(f"delay margin {d['seconds'] * 1e3:.2f} ms = {d['samples']:.2f} samples (channel "
                       f"{'xyz'[d['channel']]}) at {where(d)}: below the floor of {f.delay_samples:g} samples")
        return out

    def summary_line(self) -> str:
        """One line: the worst MIMO disk margin and the worst delay margin, with the grid."""
        w = self.worst
        m, d = w["mimo"], w["delay"]
        return (f"worst MIMO disk margin {m['disk']:.3f} ({m['gain_db']:.2f} dB, {m['phase_deg']:.1f} deg), "
                f"worst delay margin {d['seconds'] * 1e3:.2f} ms ({d['samples']:.2f} samples) over "
                f"{self.points.shape[0]} points ({self.refine}x the grid)")

    def to_dict(self) -> dict:
        """Floors, method, worst overall and per controller (JSON-ready but for non-finite floats)."""
        return {"refine": self.refine, "points": int(self.points.shape[0]), "loops": int(self.pair_point.size),
                "mimo_bound": mimo_bound(), "skew": 0.0,
                "floors": {"gain_db": self.floors.gain_db, "phase_deg": self.floors.phase_deg,
                           "delay_samples": self.floors.delay_samples},
                "sample_time_s": self.loops.sample_time,
                "worst": self.worst, "controllers": self.per_controller(), "warnings": self.warnings()}


def bank_margins(bank, refine: int = REFINE) -> BankMargins:
    """Margins of the loops the runtime flies over a grid ``refine`` times finer than the build's.

    Each fine point is linearized (nominal inertia, the bank's Ts) and closed with the K0 of
    every controller the selector may hold there (:func:`_served`).

    Parameters
    ----------
    bank : bankc.runtime.Bank
    refine : int
        Fine-grid factor, >= 1 (1: the build's own points).

    Returns
    -------
    BankMargins
    """
    points, axes = fine_points(bank, refine)
    served = _served(bank, points)
    pair_point = np.array([j for j, cs in enumerate(served) for _ in cs], dtype=np.int64)
    pair_ctl = np.array([c for cs in served for c in cs], dtype=np.int64)
    models = linearize(points, bank.inertia, bank.sample_time)
    loops = loop_margins(models.A[pair_point], models.B[pair_point], bank.K0[pair_ctl], bank.sample_time)
    return BankMargins(points, axes, int(refine), pair_point, pair_ctl, loops, int(bank.n_controllers))
