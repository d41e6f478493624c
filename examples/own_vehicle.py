"""A worked example, top to bottom: a bank for your own vehicle, reviewed, simulated, flown.

    python examples/own_vehicle.py [--out DIR] [--quick]

1. **Describe the vehicle** (here a heavier 1.2 kg quadrotor with 10-inch props, not the
   paper's) and the envelope it must fly, as a config dict (the same keys as a TOML file).
2. **Build** the bank with :func:`bankc.build` (``bankc build`` does the same from a file).
3. **Review** it: :mod:`bankc.review` (``bankc inspect``): controllers, coverage, health.
4. **Simulate** it on the nonlinear plant: :mod:`bankc.sim` (``bankc simulate``), MMPC
   against the LMPC of its hover controller, scenario 1's attitude steps.
5. **Fly** it the way flight code does: :class:`bankc.runtime.MMPC` in a loop, one
   ``step(x, x_ref, thrust)`` per 4 ms tick, the torque mixed into rotor speeds.

``--quick`` shrinks the grid and the runs (the test suite runs it that way). The bank is
written to ``--out`` (default: ``own-vehicle/`` in the current folder), and each stage says
what it does and how long it took.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np


def vehicle_config(quick: bool) -> dict:
    """Step 1: the vehicle and the envelope. Every key is documented in the README."""
    n = 5 if quick else 9  # an odd count puts a grid node at hover
    return {
        "vehicle": {
            "mass": 1.2,                          # kg
            "inertia": [0.028, 0.029, 0.052],     # kg m^2 (diagonal of J)
            "arm_length": 0.25,                   # m
            "k_thrust": 1.8e-5,                   # N s^2/rad^2
            "k_torque": 2.9e-7,                   # N m s^2/rad^2 (kQ/kT = 0.016 m)
            "rotor_speed_min": 100.0,             # rad/s
            "rotor_speed_max": 850.0,             # rad/s
        },
        "envelope": {"roll_deg": [-45.0, 45.0], "roll_count": n,
                     "pitch_deg": [-45.0, 45.0], "pitch_count": n},
        "gap": {"solver": "hamiltonian", "threshold": 0.2},   # the exact nu-gap: seconds, not minutes
        "reduction": {"method": "exact", "pinned_deg": [[0.0, 0.0]]},  # hover is always a controller
        "mpc": {"horizon": 5, "Q": [1e4, 1e4, 1e4, 50.0, 50.0, 50.0], "P": "dare", "R": [1.0, 1.0, 1.0]},
    }


def build(out: Path, quick: bool) -> Path:
    """Step 2: compile the bank (linearize, gap matrix, reduce, condense, write)."""
    import bankc

    return bankc.build(vehicle_config(quick), out / "own.h5", jobs=1)


def review(path: Path) -> dict:
    """Step 3: what a reviewer checks before flying it (``bankc inspect``)."""
    from bankc import review as rv

    view = rv.open_bank(path)
    problems, notes = rv.review(view)
    s = rv.summary(view)
    print(f"bank {path.name}: {s['M']} operating points -> {s['M_reduced']} controllers, coverage "
          f"radius {s['coverage_radius']:.3f} (threshold {s['threshold']:g}), slowest closed loop "
          f"{s['slowest_time_constant_s']:.3g} s")
    for w in s["warnings"]:
        print(f"  WARNING {w}")
    for p in problems:
        print(f"  PROBLEM {p.key}: {p.message}")
    if problems:
        raise SystemExit("the review found problems; do not fly this bank")
    return s


def simulate(path: Path, quick: bool):
    """Step 4: MMPC vs the LMPC of the hover controller on the nonlinear plant."""
    from bankc.runtime import LMPC, MMPC, load_bank
    from bankc.sim import AttitudeScenario, RuntimeController, Vehicle, run

    bank = load_bank(path)
    vehicle = Vehicle.from_config(bank)
    steps = ((20, 0, 0), (0, -20, 30)) if quick else ((30, 0, 0), (0, 30, 0), (-25, -25, 45), (0, 0, 0))
    scenario = AttitudeScenario("own-vehicle steps", steps, hold=1.0 if quick else 3.0)
    res = run(scenario, [RuntimeController(MMPC(bank), "MMPC"), RuntimeController(LMPC(bank), "LMPC")],
              vehicle=vehicle)
    print(res.table())
    return res


def fly(path: Path, seconds: float) -> None:
    """Step 5: the flight loop: estimate -> step -> mix -> rotors (here the plant stands in
    for the vehicle and the estimator)."""
    from bankc.runtime import MMPC, Status, load_bank
    from bankc.sim import Plant, Vehicle

    bank = load_bank(path)
    ctl = MMPC(bank)
    vehicle = Vehicle.from_config(bank)
    plant = Plant(vehicle)
    x_ref = np.radians([15.0, -10.0, 20.0])
    thrust = vehicle.hover_thrust            # what the position loop would ask for, N
    worst = 0.0
    for k in range(int(round(seconds / bank.sample_time))):
        x = plant.attitude_state              # [roll, pitch, yaw, p, q, r]
        res = ctl.step(x, x_ref, thrust)      # never raises for a numerical reason
        if res.status is not Status.OK:
            print(f"  step {k}: {res.status.name}")
        w = vehicle.rotors.allocate(thrust, res.u)   # the mixer: exact inside the rotor limits
        plant.advance(w, bank.sample_time)
        worst = max(worst, float(np.abs(res.u).max()))
    err = np.degrees(np.abs(plant.attitude_state[:3] - x_ref))
    print(f"flew {seconds:g} s: attitude error at the end {np.round(err, 2).tolist()} deg, "
          f"largest torque {worst:.3f} N m")
    if err.max() > 2.0:
        raise SystemExit("the vehicle did not reach its set point")


STAGES = ("build the bank (linearize, gap matrix, reduce, condense, write)", "review it",
          "simulate MMPC and LMPC on the nonlinear plant", "fly it in a loop, step by step")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("own-vehicle"),
                    help="folder for the bank (default: own-vehicle/ in the current folder)")
    ap.add_argument("--quick", action="store_true", help="a 5 x 5 grid and short runs (the test suite)")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "own.h5"
    steps = (lambda: build(args.out, args.quick), lambda: review(path), lambda: simulate(path, args.quick),
             lambda: fly(path, 1.5 if args.quick else 3.0))
    for i, (what, run_stage) in enumerate(zip(STAGES, steps), 1):
        print(f"[{i}/{len(STAGES)}] {what} ...", flush=True)
        t0 = time.perf_counter()
        run_stage()
        print(f"[{i}/{len(STAGES)}] done in {time.perf_counter() - t0:.1f} s", flush=True)
    print(f"the bank: {path.resolve()} (fly it with bankc.runtime.MMPC(load_bank(path)))")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
