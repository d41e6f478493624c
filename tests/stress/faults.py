"""Issue 7, item 7: every solver exit flag injected mid-trajectory, in closed loop on the
nonlinear plant (``bankc.sim``), for both QP backends.

A 40 deg roll / -25 deg pitch step on the committed bank; at step ``k`` the backend reports
one failure code (through ``tests/helpers/solvers.py``'s wrappers of the real solvers,
which also wreck the real workspace). A twin controller, never faulted, is fed the same
states. Checked: the faulted step falls back (``FALLBACK_PLAN``: the shifted plan; with
``--burst`` failures in a row, ``FALLBACK_GAIN`` after N - 1 steps), and the next step solves
(status OK or OUTSIDE_ENVELOPE, as the twin) with the twin's torque.

    python -m tests.stress.faults --at 5 20 60 --burst 1 6

prints one row per backend and code. ``tests/test_reliability_flight.py`` runs a subset.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

from bankc.compile.config import load_config
from bankc.errors import Status
from bankc.runtime import ACTIVESET_STATUS, CLARABEL_STATUS, DAQP_STATUS, MMPC, load_bank
from bankc.sim.plant import Plant
from bankc.sim.vehicle import Vehicle

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))
from helpers.solvers import FlakyBankc, FlakyClarabel, FlakyDaqp  # noqa: E402

#: Failure codes per backend: every code its table maps to a fallback, and one it does not know.
FAILURES = {
    "bankc": [c for c, (_, s) in ACTIVESET_STATUS.items() if s is not Status.OK] + [-99],
    "daqp": [c for c, (_, s) in DAQP_STATUS.items() if s is not Status.OK] + [-99],
    "clarabel": [n for n, s in CLARABEL_STATUS.items() if s is not Status.OK] + ["Weird"],
}
TOLERANCE = {"bankc": 1e-9, "daqp": 1e-9, "clarabel": 1e-7}  # N m: recovered torque vs the twin's
REFERENCE = np.radians([40.0, -25.0, 10.0])


def arm(ctl: MMPC) -> list:
    """Wrap every workspace of ``ctl`` (blended one included); returns the one shared list of
    pending failure codes: append a code and the next solve, on whichever workspace, fails."""
    pending: list = []
    qps = [w.qp for w in ctl.workspaces] + ([ctl.blend.qp] if ctl.blend is not None else [])
    for qp in qps:
        if ctl.solver == "bankc":
            qp.solver = FlakyBankc(qp.solver, [])
            qp.solver.flags = pending
        elif ctl.solver == "daqp":
            qp.model = FlakyDaqp(qp.model, [])
            qp.model.flags = pending
        else:  # a Clarabel reset builds a new solver: wrap each new one too
            def setup(qp=qp, real_setup=qp._setup):
                real_setup()
                qp._solver = FlakyClarabel(qp._solver, [])
                qp._solver.names = pending
            qp._setup = setup
            setup(real_setup=lambda: None)
    return pending


def expected_name(solver: str, code) -> str:
    if solver in ("bankc", "daqp"):
        table = ACTIVESET_STATUS if solver == "bankc" else DAQP_STATUS
        return table[code][0] if code in table else f"EXIT_UNKNOWN({code})"
    return code


def trajectory(bank, vehicle, solver: str, code, at: int, burst: int, steps: int):
    """One closed-loop run; returns a list of problems ('' entries are fine) and the statuses seen."""
    ctl, twin = MMPC(bank, solver=solver), MMPC(bank, solver=solver)
    pending = arm(ctl)
    plant = Plant(vehicle)
    Ts, N = bank.sample_time, bank.horizon
    problems, statuses = [], Counter()
    for k in range(steps):
        x = plant.attitude_state
        if k == at:
            pending.extend([code] * burst)
        r, t = ctl.step(x, REFERENCE), twin.step(x, REFERENCE)
        statuses[r.status.name] += 1
        j = k - at
        if 0 <= j < burst:
            want = Status.FALLBACK_PLAN if j < N - 1 else Status.FALLBACK_GAIN
            if r.status is not want:
                problems.append(f"step {k}: fault {j + 1} of {burst} gave {r.status.name}, not {want.name}")
            if r.solver_status != expected_name(solver, code):
                problems.append(f"step {k}: solver_status {r.solver_status!r}")
        elif j == burst:
            if not (r.status.ok and r.status is t.status):
                problems.append(f"step {k}: after the fault {r.status.name} (twin {t.status.name})")
            elif np.max(np.abs(r.u - t.u)) > TOLERANCE[solver]:
                problems.append(f"step {k}: u differs from the twin's by {np.max(np.abs(r.u - t.u)):.3g}")
        if not (np.all(np.isfinite(r.u)) and np.all(r.u >= bank.u_min - 1e-9)
                and np.all(r.u <= bank.u_max + 1e-9)):
            problems.append(f"step {k}: u = {r.u}")
        plant.advance(vehicle.rotors.allocate(vehicle.hover_thrust, r.u), Ts)
    return problems, statuses


def campaign(bank_name: str, solvers, ats, bursts, steps: int | None = None):
    """Every (solver, code, at, burst); returns rows (solver, code, at, burst, problems, statuses)."""
    bank = load_bank(ROOT / "banks" / f"{bank_name}.h5")
    vehicle = Vehicle.from_config(load_config(ROOT / "examples" / f"{bank_name}.toml").vehicle)
    rows = []
    for solver in solvers:
        for code in FAILURES[solver]:
            for at in ats:
                for burst in bursts:
                    n = steps or at + burst + 3
                    p, s = trajectory(bank, vehicle, solver, code, at, burst, n)
                    rows.append((solver, code, at, burst, p, s))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--banks", nargs="+", default=["tuned", "paper", "flight"])
    ap.add_argument("--solvers", nargs="+", default=["bankc", "daqp", "clarabel"])
    ap.add_argument("--at", nargs="+", type=int, default=[5, 20, 60], help="steps at which to inject")
    ap.add_argument("--burst", nargs="+", type=int, default=[1, 6],
                    help="failures in a row (N + 1 = 6 reaches the gain fallback on N = 5 banks)")
    ap.add_argument("--quick", action="store_true", help="tuned bank, --at 20, --burst 1")
    a = ap.parse_args(argv)
    if a.quick:
        a.banks, a.at, a.burst = ["tuned"], [20], [1]
    t0 = time.perf_counter()
    failures = 0
    print("solver faults injected mid-trajectory (closed loop, nonlinear plant), "
          f"reference {np.degrees(REFERENCE).round(1).tolist()} deg")
    print("recovered = fallback status on every faulted step, then the twin's status and torque\n")
    head = f"{'bank':<6} {'solver':<9} {'code':<28} {'runs':>5} {'injected':>9} {'recovered':>10} {'problems':>9}  statuses"
    print(head)
    print("-" * len(head))
    total = Counter()
    for b in a.banks:
        rows = campaign(b, a.solvers, a.at, a.burst)
        by_code: dict = {}
        for solver, code, at, burst, p, s in rows:
            e = by_code.setdefault((solver, code), [0, 0, 0, 0, Counter()])
            e[0] += 1
            e[1] += burst
            e[2] += not p
            e[3] += len(p)
            e[4].update(s)
            failures += len(p)
            for msg in p[:2]:
                print(f"  {b} {solver} {code} at {at} burst {burst}: {msg}")
        for (solver, code), (runs, inj, rec, prob, st) in by_code.items():
            name = expected_name(solver, code)
            sts = ", ".join(f"{k} {v}" for k, v in sorted(st.items()))
            print(f"{b:<6} {solver:<9} {name:<28} {runs:>5} {inj:>9} {rec:>10} {prob:>9}  {sts}")
            total.update(runs=runs, injected=inj, recovered=rec, problems=prob)
    print(f"\ntotal: {total['runs']} trajectories, {total['injected']} injected failures, "
          f"{total['recovered']} recovered, {total['problems']} problems; {time.perf_counter() - t0:.1f} s")
    print(json.dumps(dict(total)))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
