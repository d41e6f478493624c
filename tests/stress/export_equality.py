"""Issue 16: the exported C step (``MMPC(bank, backend="c")``) against the Python runtime,
step by step, on the committed banks.

Each run feeds both controllers the same inputs: segments that sweep roll and pitch across
controller borders (soft switches, blended QPs) with a collective thrust that is absent
(hover), varies around hover or lies outside what the rotors produce (or is NaN/Inf),
segments of the hostile inputs of
:mod:`tests.stress.flight` (NaN/Inf, huge rates, pitch at and beyond +-90 deg, wrapped roll,
reference jumps, ties, denormals, rates in x_ref), and solver failures injected at random
steps into both, one code or a burst (every failing exit flag of
:data:`bankc.runtime.ACTIVESET_STATUS` and an unknown one; Python through
``tests/helpers/solvers.py``'s FlakyBankc, C through its fault hook, both planting a wrong
remembered active set). Each bank runs in the switching modes the C library runs for it
(mode "moves"; "weights" where the controllers share P, Q, R), and with another hysteresis
and lambda, which the C library takes at init.

Compared every step: status, controller, grid point, switching and envelope flags, solver
status (identical), and ``|u_C - u_Python|_inf``: double precision at most :data:`TOLERANCE`
N m, times ``max(1, |rate error|_inf / RATE_SCALE)`` for rate errors beyond
:data:`RATE_SCALE` rad/s. Why the factor: V_free = K e0 is summed in another order by numpy's
BLAS (vectorized, fused multiply-adds) than by the C loop; the two differ in the last bit,
which the QP passes on scaled by |K e0|, so at rate errors of 1e4..1e6 rad/s (a hostile
input family) the torques differ by up to ~1e-8 N m. Iteration counts are compared and
reported too (not required).

    python -m tests.stress.export_equality --steps 100000 --out benchmarks/results/export-equality.txt
    python -m tests.stress.export_equality --precision single --steps 20000 \
        --out benchmarks/results/export-equality-single.txt

``tests/test_export_equality.py`` runs a smaller version in the suite.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bankc.runtime import MMPC, load_bank

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT / "tests") not in sys.path:  # run as a script: stress/ and the test helpers
    sys.path.insert(0, str(ROOT / "tests"))
from stress import faults as fault_campaign  # noqa: E402
from stress import flight  # noqa: E402
from stress.common import publish, script_parser, table  # noqa: E402

BANKS = ("tuned", "paper", "tuned-odd", "flight", "flight-m4")
#: N m. Single precision: on realistic inputs (sweeps, thrust absent or around hover; no
#: hostile family: a float cannot hold 1e300 rad, splits +-pi differently and loses the
#: QP to rounding at 1e4 rad/s); see bankc.export.library.SINGLE_TOLERANCES.
TOLERANCE = {"double": 1e-9, "single": 1e-3}
RATE_SCALE = 1e2  # rad/s: above, the tolerance grows with the rate error (module docstring)
#: switching settings of the runs: (label, MMPC keyword arguments). The C library runs mode
#: "moves" (and "weights" where the controllers share P, Q, R: see exportable_modes)
VARIANTS = (("moves", {"mode": "moves"}), ("weights", {"mode": "weights"}),
            ("hysteresis", {"mode": "moves", "hysteresis": 0.03, "lam": 0.3}))
FIELDS = ("status", "controller", "grid_point", "switching", "in_envelope", "solver_status")


@dataclass
class Tally:
    """Counts of one comparison run."""

    steps: int = 0
    statuses: Counter = field(default_factory=Counter)
    mismatch: Counter = field(default_factory=Counter)
    switch_steps: int = 0
    switches: int = 0
    faults: int = 0
    iteration_mismatch: int = 0
    max_du: float = 0.0
    max_du_scaled: float = 0.0  # du / max(1, |rate error| / RATE_SCALE)
    over_raw: int = 0  # steps with du above the tolerance before the rate factor
    examples: list = field(default_factory=list)

    def merge(self, other: "Tally") -> None:
        self.steps += other.steps
        self.statuses.update(other.statuses)
        self.mismatch.update(other.mismatch)
        self.switch_steps += other.switch_steps
        self.switches += other.switches
        self.faults += other.faults
        self.iteration_mismatch += other.iteration_mismatch
        self.max_du = max(self.max_du, other.max_du)
        self.max_du_scaled = max(self.max_du_scaled, other.max_du_scaled)
        self.over_raw += other.over_raw
        self.examples += other.examples[: max(0, 5 - len(self.examples))]


class Inputs:
    """(family, x, x_ref, thrust, fault codes to inject before the step) of one run."""

    def __init__(self, bank, seed: int, hostile: bool = True):
        self.bank, self.rng, self.allow_hostile = bank, np.random.default_rng(seed), hostile
        self.hostile = flight.Inputs(bank, seed + 1)
        ops = np.asarray(bank.operating_points)
        self.reach = np.abs(ops).max(axis=0) + 0.15  # a little beyond the envelope
        self.left, self.kind, self.k = 0, "sweep", 0
        self.failures = fault_campaign.FAILURES["bankc"]

    def _segment(self) -> None:
        rng = self.rng
        self.left = int(rng.integers(50, 400))
        self.kind = "hostile" if rng.random() < 0.3 and self.allow_hostile else "sweep"
        self.amp = rng.uniform(0.2, 1.0, 2) * self.reach
        self.period = rng.uniform(0.4, 4.0, 2)
        self.phase = rng.uniform(0.0, 2 * math.pi, 3)
        self.center = rng.uniform(-0.3, 0.3, 2) * self.reach
        self.lead = rng.choice([0.0, 0.05, 0.2])  # the reference ahead by this (s), or a hold
        self.thrust_kind = rng.choice(["none", "none", "around hover", "hostile"][:4 if self.allow_hostile else 3])

    def _sweep(self):
        t = self.k * self.bank.sample_time
        w = 2 * math.pi / self.period
        ang = self.center + self.amp * np.sin(w * t + self.phase[:2])
        rate = self.amp * w * np.cos(w * t + self.phase[:2])
        yaw = 0.8 * math.sin(0.7 * t + self.phase[2])
        x = np.array([ang[0], ang[1], yaw, rate[0], rate[1], 0.5 * math.cos(0.7 * t)])
        x[3:] += self.rng.normal(0.0, 0.05, 3)
        ta = t + self.lead
        ref = self.center + self.amp * np.sin(w * ta + self.phase[:2]) if self.lead else np.zeros(2)
        return x, np.array([ref[0], ref[1], 0.0])

    def _thrust(self):
        t_lo, t_hi = self.bank.rotors.thrust_range
        hover = self.bank.hover_thrust
        if self.thrust_kind == "none":
            return None
        if self.thrust_kind == "around hover":
            return float(np.clip(hover * (1.0 + 0.6 * math.sin(0.9 * self.k * self.bank.sample_time)),
                                 t_lo, t_hi))
        return float(self.rng.choice([math.nan, math.inf, -1.0, t_hi * 1.5, t_lo, t_hi,
                                      self.rng.uniform(t_lo, t_hi)]))

    def draw(self):
        if self.left <= 0:
            self._segment()
        self.left -= 1
        self.k += 1
        thrust = self._thrust()
        codes = []
        if self.rng.random() < 0.004:
            burst = int(self.rng.choice([1, 1, 1, 2, self.bank.horizon - 1, self.bank.horizon + 1]))
            codes = [int(self.rng.choice(self.failures))] * burst
        if self.kind == "hostile":
            fam, x, ref = self.hostile.draw()
            return fam, x, ref, thrust, codes
        x, ref = self._sweep()
        return "sweep", x, ref, thrust, codes


def compare(bank, steps: int, seed: int, settings: dict, precision: str = "double",
            hostile: bool | None = None) -> Tally:
    """Run both backends on the same inputs; count what differs. Hostile input families:
    by default in double precision only."""
    tol = TOLERANCE[precision]
    hostile = precision == "double" if hostile is None else hostile
    py = MMPC(bank, **settings)
    pending = fault_campaign.arm(py)
    c = MMPC(bank, backend="c", precision=precision, fault_injection=True, **settings)
    gen = Inputs(bank, seed, hostile)
    out = Tally()
    prev = -1
    for _ in range(steps):
        fam, x, ref, thrust, codes = gen.draw()
        for code in codes:
            pending.append(code)
            c.inject_fault(code)
        out.faults += len(codes)
        rp, rc = py.step(x, ref, thrust), c.step(x, ref, thrust)
        out.steps += 1
        out.statuses[rp.status.name] += 1
        out.switch_steps += rp.switching
        out.switches += prev >= 0 and rp.controller != prev
        prev = rp.controller
        bad = [f for f in FIELDS if getattr(rp, f) != getattr(rc, f)]
        du = float(np.max(np.abs(rp.u - rc.u)))
        if not math.isfinite(du):
            du = math.inf
        out.max_du = max(out.max_du, du)
        rates = np.abs(x[3:] - (ref[3:] if ref.size == 6 else 0.0))
        scale = max(1.0, float(np.max(rates)) / RATE_SCALE) if np.all(np.isfinite(rates)) else 1.0
        out.max_du_scaled = max(out.max_du_scaled, du / scale)
        if du > tol:
            out.over_raw += 1
            if du > tol * scale:
                bad.append("u")
        out.iteration_mismatch += rp.iterations != rc.iterations
        for f in bad:
            out.mismatch[f] += 1
        if bad and len(out.examples) < 5:
            out.examples.append(dict(step=out.steps - 1, family=fam, fields=bad, du=du,
                                     python=(rp.status.name, rp.controller, rp.solver_status),
                                     c=(rc.status.name, rc.controller, rc.solver_status),
                                     x=x.tolist(), ref=ref.tolist(), thrust=thrust))
    return out


def campaign(banks, steps: int, seed: int = 16, precision: str = "double", variants=VARIANTS):
    """Rows (bank, variant, Tally): ``steps`` per bank, split over the variants the C library
    runs for it."""
    from bankc.export.constants import exportable_modes

    rows = []
    for b, name in enumerate(banks):
        bank = load_bank(ROOT / "banks" / f"{name}.h5")
        runnable = [(label, kw) for label, kw in variants if kw.get("mode", bank.mode) in exportable_modes(bank)]
        for v, (label, kw) in enumerate(runnable):
            n = steps // len(runnable) + (steps % len(runnable) if v == 0 else 0)
            rows.append((name, label, compare(bank, n, seed + 10 * b + v, kw, precision)))
    return rows


def report(rows, precision: str) -> str:
    head = ("bank", "settings", "steps", "switch steps", "controller changes", "faults injected",
            "OK", "OUTSIDE", "THRUST", "PLAN", "GAIN", "INVALID", "max |du| (N m)", "max |du| / rate factor",
            "|du| > tol (before factor)", "field mismatches", "iteration mismatches")
    body, total = [], Tally()
    for name, label, t in rows:
        total.merge(t)
        body.append((name, label, t.steps, t.switch_steps, t.switches, t.faults, t.statuses["OK"],
                     t.statuses["OUTSIDE_ENVELOPE"], t.statuses["THRUST_OUT_OF_RANGE"],
                     t.statuses["FALLBACK_PLAN"],
                     t.statuses["FALLBACK_GAIN"], t.statuses["INVALID_INPUT"], f"{t.max_du:.3g}",
                     f"{t.max_du_scaled:.3g}", t.over_raw, sum(t.mismatch.values()), t.iteration_mismatch))
    lines = [f"C step (MMPC(bank, backend='c'), {precision}) vs the Python runtime, step by step",
             "", table(body, head), "",
             f"total: {total.steps} steps, {total.switch_steps} in a switch, {total.faults} faults "
             f"injected; largest |u_C - u_Python| {total.max_du:.3g} N m ({total.max_du_scaled:.3g} "
             f"after the rate factor; {total.over_raw} steps above {TOLERANCE.get(precision)} N m before "
             f"it, all at rate errors > {RATE_SCALE:g} rad/s unless counted as mismatches); mismatched fields "
             f"{dict(total.mismatch) or 0}; iteration counts differ on {total.iteration_mismatch} steps"]
    for ex in total.examples:
        lines.append(f"  mismatch: {ex}")
    lines.append(json.dumps({"precision": precision, "steps": total.steps, "max_du": total.max_du,
                             "max_du_scaled": total.max_du_scaled, "over_tolerance_raw": total.over_raw,
                             "mismatches": dict(total.mismatch),
                             "iteration_mismatches": total.iteration_mismatch,
                             "faults": total.faults, "switch_steps": total.switch_steps}))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = script_parser(__doc__)
    ap.add_argument("--steps", type=int, default=100_000, help="steps per bank (default 100000)")
    ap.add_argument("--banks", nargs="+", default=list(BANKS))
    ap.add_argument("--seed", type=int, default=16)
    ap.add_argument("--precision", default="double", choices=["double", "single"])
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    rows = campaign(a.banks, a.steps, a.seed, a.precision)
    text = report(rows, a.precision) + f"\n{time.perf_counter() - t0:.0f} s"
    publish(text, "export_equality", argv, a.out)
    return 1 if sum(sum(t.mismatch.values()) for *_, t in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
