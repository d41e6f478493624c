"""Flight code in C: the exported C step beside the Python step and the raw DAQP solve.

Plain script::

    python benchmarks/bench_export.py              # 30,000 steps per round, 3 rounds
    python benchmarks/bench_export.py --quick      # 6,000
    python benchmarks/bench_export.py --bank banks/flight.h5 [--mode moves]

Prints a table, then one JSON line. One run measures, on the trajectory of
``bench_runtime.py`` (roll and pitch sweeping the envelope: many controller changes and
soft switches), in the switching mode ``--mode`` (default: the bank's when the C library
runs it, else "moves"; :func:`bankc.export.constants.exportable_modes`):

* ``python step``: ``MMPC.step`` and ``raw solve``: ``daqp.Model.update`` + ``solve`` of the
  same QPs, both from ``bench_runtime.timed_run`` (its definitions, interleaved by blocks);
  ``steady`` and ``switch``: the steps outside and inside a soft switch;
* ``C step``: ``bench_step`` of the exported library (``-O2 -ffp-contract=off``) in a plain
  C program, each step timed with ``clock_gettime(CLOCK_MONOTONIC)``; ``C steady`` and
  ``C switch``: its steps outside and inside a soft switch (mode "moves": both controllers'
  QPs solved, their first moves blended);
* ``python-on-C step``: ``MMPC(bank, backend="c").step`` (cffi), timed as the Python step;
* ``steady step at hover``: the C step on ``hover_trace`` of benchmarks/mcu/qemu.py (errors of
  1e-4, no row active) against ``benchmarks/mcu/floor.c`` built on the same export (V = K e
  and its rows against their bounds: the least work of an unconstrained step), as the MCU
  benchmark counts them on the Cortex-M targets; a step takes ~100 ns, so blocks of 64 steps
  are timed and the median of their means is reported (stretch target: within 3x).

Targets: C step median <= 1.5 us, C switch step <= 10 us, python-on-C <= 3 us and >= 3x
faster than the Python step; the switch-step median <= 2x the steady-step median, in
Python and in C, of the same run.

The rounds alternate the four so that machine load hits all alike; medians and p99 are over
every round's samples. Wall times on a shared machine are noisy: read the medians and the
ratios of this run.
"""

from __future__ import annotations

import argparse
import gc
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_runtime import default_mode, timed_run, trajectory  # noqa: E402

#: target name -> (sample, largest median in us)
TARGETS = {"c_step_median_le_1.5us": ("c_step", 1.5), "c_switch_median_le_10us": ("c_switch", 10.0),
           "python_on_c_median_le_3us": ("python_on_c", 3.0)}
#: target name -> (switch sample, steady sample, largest ratio of their medians)
RATIO_TARGETS = {"python_switch_le_2x_steady": ("python_switch", "python_steady", 2.0),
                 "c_switch_le_2x_steady": ("c_switch", "c_steady", 2.0)}

_DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "bench.h"
static bench_workspace ws;
int main(int argc, char **argv)
{
    FILE *f = fopen(argv[1], "rb");
    long n, k, warm;
    double *in;
    long long *out;
    bench_settings s;
    bench_result r;
    struct timespec a, b;
    if (f == NULL || fread(&n, sizeof n, 1, f) != 1) return 2;
    in = malloc((size_t)n * 12 * sizeof *in);
    out = malloc((size_t)n * 2 * sizeof *out);
    if (in == NULL || out == NULL || fread(in, sizeof *in, (size_t)n * 12, f) != (size_t)n * 12) return 2;
    fclose(f);
    bench_default_settings(&s);
    if (bench_init(&ws, &s) != 0) return 3;
    warm = n < 2000 ? n : 2000;  /* caches and branch predictors warm; then from scratch */
    for (k = 0; k < warm; k++) bench_step(&ws, in + 12 * k, in + 12 * k + 6, &r);
    bench_reset(&ws);
    for (k = 0; k < n; k++) {
        clock_gettime(CLOCK_MONOTONIC, &a);
        bench_step(&ws, in + 12 * k, in + 12 * k + 6, &r);
        clock_gettime(CLOCK_MONOTONIC, &b);
        out[2 * k] = (long long)(b.tv_sec - a.tv_sec) * 1000000000LL + (b.tv_nsec - a.tv_nsec);
        out[2 * k + 1] = r.switching;
    }
    f = fopen(argv[2], "wb");
    if (f == NULL || fwrite(out, sizeof *out, (size_t)n * 2, f) != (size_t)n * 2) return 4;
    fclose(f);
    return 0;
}
"""


#: steady step against its floor on this machine: steps per timed block (a step is ~100 ns,
#: near the clock's resolution, so blocks of steps are timed and their means' median taken)
FLOOR_BLOCK = 64

_FLOOR_DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include PREFIX_HEADER
static WS ws;
int main(int argc, char **argv)
{
    FILE *f = fopen(argv[1], "rb");
    long n, k, b, nb, rep;
    double *in, *out;
    SETTINGS s;
    RESULT r;
    struct timespec t0, t1;
    if (f == NULL || fread(&n, sizeof n, 1, f) != 1) return 2;
    in = malloc((size_t)n * 12 * sizeof *in);
    nb = n / BLOCK;
    out = malloc((size_t)nb * sizeof *out);
    if (in == NULL || out == NULL || fread(in, sizeof *in, (size_t)n * 12, f) != (size_t)n * 12) return 2;
    fclose(f);
    DEFAULTS(&s);
    if (INIT(&ws, &s) != 0) return 3;
    for (rep = 0; rep < 2; rep++)  /* the first pass warms caches and branch predictors */
        for (b = 0; b < nb; b++) {
            clock_gettime(CLOCK_MONOTONIC, &t0);
            for (k = b * BLOCK; k < (b + 1) * BLOCK; k++) STEP(&ws, in + 12 * k, in + 12 * k + 6, &r);
            clock_gettime(CLOCK_MONOTONIC, &t1);
            out[b] = ((double)(t1.tv_sec - t0.tv_sec) * 1e9 + (double)(t1.tv_nsec - t0.tv_nsec)) / BLOCK;
        }
    f = fopen(argv[2], "wb");
    if (f == NULL || fwrite(out, sizeof *out, (size_t)nb, f) != (size_t)nb) return 4;
    fclose(f);
    return 0;
}
"""


def build_floor_pair(bank, folder: Path, mode: str) -> tuple[Path, Path]:
    """Two host programs timing blocks of steps: the exported library's step, and
    benchmarks/mcu/floor.c built on the same export's header and constants (the least work of
    an unconstrained step, as on the Cortex-M targets), both -O2."""
    import shutil

    from bankc.export import build, export_bank

    exes = []
    for prefix in ("steady", "floor"):
        ex = export_bank(bank, folder / f"{prefix}-lib", prefix=prefix, mode=mode)
        sources = build.library_sources(ex.directory, prefix)
        flags = ["-std=c99", *build.OPT, f"-I{ex.directory}", f'-DPREFIX_HEADER="{prefix}.h"',
                 f"-DWS={prefix}_workspace", f"-DSETTINGS={prefix}_settings", f"-DRESULT={prefix}_result",
                 f"-DDEFAULTS={prefix}_default_settings", f"-DINIT={prefix}_init", f"-DSTEP={prefix}_step",
                 f"-DBLOCK={FLOOR_BLOCK}"]
        if prefix == "floor":  # floor.c in place of the library's step source
            shutil.copyfile(ROOT / "benchmarks" / "mcu" / "floor.c", ex.directory / "floor.c")
            flags.append("-DFLOOR_PREFIX=floor")
        driver = folder / f"{prefix}_driver.c"
        driver.write_text(_FLOOR_DRIVER)
        exe = folder / f"{prefix}_bench"
        build.compile_program([driver, *sources], exe, flags=flags)
        exes.append(exe)
    return exes[0], exes[1]


def block_times(exe: Path, x, ref, folder: Path) -> np.ndarray:
    """Mean ns per step of each block of FLOOR_BLOCK steps (second pass) on the trace."""
    n = len(x) - len(x) % FLOOR_BLOCK
    inputs = np.zeros((n, 12))
    inputs[:, :6], inputs[:, 6:6 + ref.shape[1]] = x[:n], ref[:n]
    src, dst = folder / f"{exe.name}.in", folder / f"{exe.name}.out"
    with open(src, "wb") as fh:
        fh.write(np.int64(n).tobytes())
        fh.write(inputs.tobytes())
    subprocess.run([str(exe), str(src), str(dst)], check=True, timeout=600)
    return np.fromfile(dst, dtype=np.float64)


def build_c_bench(bank, folder: Path, mode: str) -> Path:
    """The exported library of ``bank`` in ``mode`` (prefix ``bench``) and the timing driver, -O2."""
    from bankc.export import build, export_bank

    ex = export_bank(bank, folder / "lib", prefix="bench", mode=mode)
    (folder / "driver.c").write_text(_DRIVER)
    exe = folder / "c_bench"
    build.compile_program([folder / "driver.c", *build.library_sources(ex.directory, "bench")], exe,
                          flags=["-std=c99", *build.OPT, f"-I{ex.directory}"])
    return exe


def c_step_times(exe: Path, x, ref, folder: Path):
    """(times in us, switching flags) of the C program on the trajectory."""
    n = len(x)
    inputs = np.zeros((n, 12))
    inputs[:, :6], inputs[:, 6:9] = x, ref
    src, dst = folder / "in.bin", folder / "out.bin"
    with open(src, "wb") as fh:
        fh.write(np.int64(n).tobytes())
        fh.write(inputs.tobytes())
    subprocess.run([str(exe), str(src), str(dst)], check=True, timeout=600)
    out = np.fromfile(dst, dtype=np.int64).reshape(n, 2)
    return out[:, 0] / 1e3, out[:, 1].astype(bool)


def python_on_c_times(bank, mode: str, x, ref):
    from bankc.runtime import MMPC

    ctl = MMPC(bank, backend="c", mode=mode)
    t = np.empty(len(x))
    pc = time.perf_counter_ns
    gc_was = gc.isenabled()
    gc.disable()
    try:
        for k in range(len(x)):
            xk, rk = x[k], ref[k]
            t0 = pc()
            ctl.step(xk, rk)
            t[k] = pc() - t0
    finally:
        if gc_was:
            gc.enable()
    return t / 1e3


def _stats(a) -> dict:
    a = np.asarray(a)
    if not a.size:
        return dict(median_us=float("nan"), p99_us=float("nan"), n=0)
    return dict(median_us=float(np.median(a)), p99_us=float(np.percentile(a, 99)), n=int(a.size))


def main(argv=None) -> int:
    from bankc.export.constants import exportable_modes
    from bankc.runtime.bank import SWITCHING_MODES

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="6,000 steps per round instead of 30,000")
    ap.add_argument("--bank", default="banks/tuned.h5", help="bank file (relative to the repository or absolute)")
    ap.add_argument("--mode", choices=SWITCHING_MODES,
                    help="soft-switching mode (default: the bank's when the C library runs it, else moves)")
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args(argv)
    from bankc.export.build import OPT, find_compiler
    from bankc.runtime import load_bank

    bank = load_bank(a.bank if Path(a.bank).is_absolute() or Path(a.bank).exists() else ROOT / a.bank)
    mode = a.mode or default_mode(bank)
    if mode not in exportable_modes(bank):
        ap.error(f"the C library of this bank runs mode {' or '.join(exportable_modes(bank))}, not {mode}")
    steps = 6_000 if a.quick else 30_000
    x, ref = trajectory(steps)
    keys = ("python", "python_steady", "python_switch", "raw", "c_step", "c_steady", "c_switch",
            "python_on_c")
    samples = {k: [] for k in keys}
    switch_steps = c_switch_steps = 0
    with tempfile.TemporaryDirectory(prefix="bench-export-") as tmp:
        exe = build_c_bench(bank, Path(tmp), mode)
        python_on_c_times(bank, mode, x[:500], ref[:500])  # build (or load) the cffi module first
        for _ in range(a.rounds):
            r = timed_run(bank, steps, mode)
            sw = r["switching"]
            samples["python"].append(r["step"])
            samples["python_steady"].append(r["step"][~sw])
            samples["python_switch"].append(r["step"][sw])
            samples["raw"].append(r["raw"])
            switch_steps = int(sw.sum())
            tc, csw = c_step_times(exe, x, ref, Path(tmp))
            samples["c_step"].append(tc)
            samples["c_steady"].append(tc[~csw])
            samples["c_switch"].append(tc[csw])
            c_switch_steps = int(csw.sum())
            samples["python_on_c"].append(python_on_c_times(bank, mode, x, ref))
        # the steady step at hover (no row active) against floor.c, as on the Cortex-M targets
        sys.path.insert(0, str(ROOT / "benchmarks" / "mcu"))
        from qemu import hover_trace

        hx, href, _, _ = hover_trace(bank, 1000 * FLOOR_BLOCK)
        steady_exe, floor_exe = build_floor_pair(bank, Path(tmp), mode)
        hover = {"c_hover_steady": [], "c_floor": []}
        for _ in range(a.rounds):
            hover["c_hover_steady"].append(block_times(steady_exe, hx, href, Path(tmp)))
            hover["c_floor"].append(block_times(floor_exe, hx, href, Path(tmp)))
    res = {k: _stats(np.concatenate(v)) for k, v in samples.items()}
    # block means in ns -> us, medians over blocks
    res.update({k: _stats(np.concatenate(v) / 1e3) for k, v in hover.items()})
    floor_ratio = res["c_hover_steady"]["median_us"] / res["c_floor"]["median_us"]
    speedup = res["python"]["median_us"] / res["python_on_c"]["median_us"]
    ratios = {name: res[sw]["median_us"] / res[st]["median_us"] for name, (sw, st, _) in RATIO_TARGETS.items()}
    targets = {name: res[key]["median_us"] <= limit for name, (key, limit) in TARGETS.items()}
    targets["python_on_c_ge_3x_faster"] = speedup >= 3.0
    targets.update({name: ratios[name] <= limit for name, (_, _, limit) in RATIO_TARGETS.items()})
    targets["c_hover_steady_le_3x_floor"] = floor_ratio <= 3.0
    label = {"python": "python step (MMPC.step)", "python_steady": "python steady step",
             "python_switch": "python switch step", "raw": "raw DAQP solve (daqp.Model)",
             "c_step": "C step", "c_steady": "C steady step", "c_switch": "C switch step",
             "python_on_c": "python-on-C step"}
    print(f"bank {a.bank}; mode {mode}; N = {bank.horizon}, {bank.n_blocks} blocks, {bank.n_controllers} "
          f"controllers; {a.rounds} rounds x {steps} steps ({switch_steps} steps per round in a soft switch, "
          f"{c_switch_steps} in C); C: {find_compiler()} {' '.join(OPT)}; python {platform.python_version()}")
    print()
    print(f"{'':30s} {'median':>8s} {'p99':>8s}   (us)")
    for key, name in label.items():
        print(f"{name:30s} {res[key]['median_us']:8.2f} {res[key]['p99_us']:8.2f}")
    print(f"\npython step / python-on-C step: {speedup:.2f}x; python step / C step: "
          f"{res['python']['median_us'] / res['c_step']['median_us']:.1f}x")
    print(f"switch / steady step medians: python {ratios['python_switch_le_2x_steady']:.2f}x, "
          f"C {ratios['c_switch_le_2x_steady']:.2f}x")
    print(f"steady step at hover (no row active, medians of {FLOOR_BLOCK}-step block means): C "
          f"{res['c_hover_steady']['median_us'] * 1e3:.0f} ns against the floor "
          f"{res['c_floor']['median_us'] * 1e3:.0f} ns (benchmarks/mcu/floor.c): {floor_ratio:.2f}x")
    print("targets: " + ", ".join(f"{k}={'yes' if v else 'NO'}" for k, v in targets.items()))
    print(json.dumps({"benchmark": "bench_export", "bank": a.bank, "mode": mode, "rounds": a.rounds,
                      "steps": steps, "switch_steps_per_round": switch_steps,
                      "c_switch_steps_per_round": c_switch_steps, "results": res,
                      "speedup_python_over_python_on_c": speedup, "switch_to_steady": ratios,
                      "hover_steady_to_floor": floor_ratio, "floor_block": FLOOR_BLOCK,
                      "targets": targets, "compiler": find_compiler(), "flags": OPT,
                      "python": platform.python_version()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
