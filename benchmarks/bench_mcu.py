"""The flight code on Cortex-M: RAM, flash and instructions per step of the recommended banks,
against the targets a flight computer sets.

    python benchmarks/bench_mcu.py            # ~15,000 closed-loop steps per bank and target
    python benchmarks/bench_mcu.py --quick    # 300 steps (what CI runs)

Each row is one ``python -m benchmarks.mcu.qemu`` run (the bare-metal harness under QEMU,
instructions counted exactly; see benchmarks/mcu/README.md): the exported library of a bank,
cross-compiled for a Cortex-M7 (double precision, mps2-an500) or a Cortex-M4F (single
precision, mps2-an386). Two traces:

* ``closed-loop``: the inputs of every MMPC step of the closed-loop scenarios (scenario 1,
  its wide variant, the helix), flown by the Python runtime on the nonlinear plant: set-point
  steps, soft switches, the position loop's thrust. The worst case and the medians.
* ``sweep-thrust``: bench_runtime.py's trajectory across the controllers' borders (a third
  of its steps inside a soft switch): a switch step beside a steady one in the same run.
* ``hover``: errors of 1e-4 at hover, no row active: the steady step beside the floor,
  ``benchmarks/mcu/floor.c`` (the unconstrained plan V = K e and its rows against their
  bounds, nothing else) built on the bank's own constants and counted alike.
* ``envelope``: states sweeping the whole envelope, a random set point every 0.5 s, thrust
  between 0.5 and 1.6 times hover (harsher than any flight: the worst case's second witness).

The worst case is the largest step of the three traces.

Targets (memory: the library's flash, and all the RAM the program uses: static data, stack
and heap; time: instructions at the chip's clock, one instruction per cycle assumed):

* ``banks/flight.h5`` on the Cortex-M7: RAM <= 64 KiB, flash <= 512 KiB, every step
  <= 480,000 instructions (1 ms of the 4 ms period at 480 MHz);
* ``banks/flight-m4.h5`` on the Cortex-M4F: RAM <= 32 KiB, flash <= 256 KiB, every step
  <= 336,000 instructions (2 ms at 168 MHz);
* on both: a switch step's median <= 2x a steady step's (sweep trace), 0 bytes of heap,
  the torques of the Python runtime (qemu.TOLERANCE).

``banks/flight.h5`` on the Cortex-M4F is measured too (it is not meant for it: the row says
by how much it misses). Exit code 1 when a target is missed.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: the targets' clocks (Hz): STM32H743 (M7), STM32F405 (M4F)
TARGET_HZ = {"m7": 480e6, "m4": 168e6}

#: (bank, target, RAM KiB, flash KiB, max instructions, binding): a row that is not binding
#: is measured against the target's numbers for comparison only
RUNS = [("flight", "m7", 64, 512, 480_000, True),
        ("flight-m4", "m4", 32, 256, 336_000, True),
        ("flight", "m4", 32, 256, 336_000, False)]


def _run(bank: str, target: str, trace: str, steps: int | None, *extra: str) -> dict:
    cmd = [sys.executable, "-m", "benchmarks.mcu.qemu", "--bank", f"banks/{bank}.h5", "--target", target,
           "--trace", trace, *extra]
    if steps is not None:
        cmd += ["--steps", str(steps)]
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith('{"benchmark"')]
    if r.returncode not in (0, 1) or not lines:
        raise SystemExit(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stderr[-2000:]}")
    return json.loads(lines[-1])["rows"][0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="300 steps per trace")
    args = ap.parse_args(argv)
    steps = 300 if args.quick else None
    ok = True
    lines = []
    head = (f"{'bank':10s} {'target':6s} {'flash KiB':>10s} {'RAM KiB':>8s} {'heap':>5s} "
            f"{'steps':>6s} {'median':>8s} {'p99':>9s} {'max':>10s} {'unconstr.':>9s} "
            f"{'switch/steady':>13s} {'cap hits':>8s} {'max |du|':>9s}  verdict")
    lines.append(head)
    for bank, target, ram_kib, flash_kib, max_ins, binding in RUNS:
        cl = _run(bank, target, "closed-loop", steps)
        sw = _run(bank, target, "sweep-thrust", steps or 3000)
        env = _run(bank, target, "envelope", steps or 3000)
        hov = _run(bank, target, "hover", steps or 1000, "--floor")
        steady, floor = hov["step_kinds"]["unconstrained"]["median"], hov["floor"]["median"]
        worst = max(cl["instructions"]["max"], sw["instructions"]["max"], env["instructions"]["max"])
        ins = cl["instructions"]
        ratio = sw["step_kinds"]["ratio switch/steady"]
        unc = cl["step_kinds"]["unconstrained"]["median"]
        runs = (cl, sw, env, hov)
        checks = {"heap 0": all(r["heap"] == 0 for r in runs),
                  "torques": all(r["compare"]["steps_over"] == 0 for r in runs),
                  "switch <= 2x steady": ratio <= 2.0,
                  f"RAM <= {ram_kib} KiB": max(r["ram"] for r in runs) <= ram_kib * 1024,
                  f"flash <= {flash_kib} KiB": cl["library_flash"] <= flash_kib * 1024,
                  f"max <= {max_ins:,d}": worst <= max_ins}
        missed = [k for k, v in checks.items() if not v]
        if binding:
            ok &= not missed
        verdict = ("all targets met" if not missed else "missed: " + ", ".join(missed))
        if not binding:
            verdict = f"(for comparison: {target}'s targets) " + verdict
        lines.append(f"{bank:10s} {target:6s} {cl['library_flash'] / 1024:10.1f} {cl['ram'] / 1024:8.1f} "
                     f"{cl['heap']:5d} {cl['steps']:6d} {ins['median']:8,.0f} {ins['p99']:9,.0f} "
                     f"{ins['max']:10,.0f} {unc:9,.0f} {ratio:13.2f} {cl['iteration_cap']['hits']:8d} "
                     f"{max(r['compare']['max_du'] for r in runs):9.2g}  {verdict}")
        lines.append(f"{'':17s}sweep: median {sw['instructions']['median']:,.0f}, max "
                     f"{sw['instructions']['max']:,.0f}; steady {sw['step_kinds']['steady']['median']:,.0f} "
                     f"(n = {sw['step_kinds']['steady']['n']}), switch {sw['step_kinds']['switch']['median']:,.0f} "
                     f"(n = {sw['step_kinds']['switch']['n']}); iteration cap {cl['iteration_cap']['iter_limit']} "
                     f"per solve; time at CPI 1: median {cl['us_at_cpi1']['median']:.1f} us, max "
                     f"{cl['us_at_cpi1']['max']:.1f} us")
        lines.append(f"{'':17s}steady step at hover (no row active) {steady:,.0f} against the floor "
                     f"{floor:,.0f} (floor.c): {steady / floor:.2f}x")
        lines.append(f"{'':17s}envelope: median {env['instructions']['median']:,.0f}, p99 "
                     f"{env['instructions']['p99']:,.0f}, max {env['instructions']['max']:,.0f}; worst of the "
                     f"three traces {worst:,.0f} ({worst / TARGET_HZ[target] * 1e6:.0f} us at CPI 1)")
    lines.append("")
    lines.append("median, p99, max: instructions per step over the closed-loop trace; max |du|: over "
                 "the three traces; unconstr.: the "
                 "median step with no row active (the plan is K e0); switch/steady: medians of the sweep "
                 "trace's steps inside and outside a soft switch; max |du|: N m against the Python runtime")
    lines.append(f"command: python benchmarks/bench_mcu.py{' --quick' if args.quick else ''}")
    print("\n".join(lines))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
