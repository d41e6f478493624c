"""Run an exported bankc library on QEMU's Cortex-M boards and count each step's instructions.

    python -m benchmarks.mcu.qemu --bank banks/tuned.h5 --target m7 --quick
    python -m benchmarks.mcu.qemu --bank banks/flight.h5 --target m7,m4 --determinism

The chain::

    bank.h5 -> bankc export (double for m7, single for m4)  -> PREFIX.h, PREFIX.c, ...
            -> toolchain.build_harness                        -> harness.elf + map (footprint)
    trace   -> write_trace                                     -> in.bin (README: "Trace files")
    qemu-system-arm -icount shift=10 + semihosting            -> out.bin: u, status, controller,
                                                                 iterations, instructions per step
            -> the Python runtime on the same inputs           -> equal torques within tolerance

Library use: :func:`run_library` (build + run), or :func:`toolchain.build_harness` once and
:func:`run_build` per trace. :func:`calibrate` checks the timer against loops of known
instruction counts. Time estimates assume a CPI of 1: QEMU models no pipeline, caches, flash
wait states or FPU latencies, so they are a floor, not a prediction.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

if __package__ in (None, ""):   # run as a script: python benchmarks/mcu/qemu.py
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    __package__ = "benchmarks.mcu"

from benchmarks.mcu import toolchain  # noqa: E402
from benchmarks.mcu.toolchain import TARGETS, BuildError, ToolchainMissing  # noqa: E402

__all__ = ["ICOUNT_SHIFT", "TICK_NS", "TOLERANCE", "HarnessError", "ToolchainMissing", "BuildError",
           "write_trace", "read_results", "qemu_command", "run_build", "run_library", "calibrate",
           "make_trace", "sweep_trace", "TRACES", "host_reference", "compare", "main"]

#: -icount shift: 2^10 ns of QEMU's virtual clock per instruction, 25.6 ticks of the 25 MHz timer.
ICOUNT_SHIFT = 10
#: ns per tick of the MPS2 timers (SYSCLK 25 MHz, hw/arm/mps2.c).
TICK_NS = 40
#: |u_mcu - u_python| allowed (N*m), by the library's precision.
TOLERANCE = {"double": 1e-9, "single": 1e-3}
FORMAT_VERSION = 1
FLAG_NO_THRUST = 1
SUMMARY_FIELDS = ("init_status", "init_instructions", "steps", "workspace_bytes", "heap_used",
                  "heap_size", "stack_used", "stack_size", "bracket_ticks", "calib_short_ticks",
                  "calib_long_ticks", "calib_short_n", "calib_long_n", "real_size")
EXIT_CODES = {2: "bad command line or input trace", 3: "the library's init failed",
              4: "the output file could not be written", 70: "a fault (see stderr)",
              71: "an unexpected interrupt"}
_REAL = {"double": "<f8", "single": "<f4"}


class HarnessError(RuntimeError):
    """QEMU or the harness failed: a timeout, an exit code, a malformed output file."""


# ---- trace files (harness.c's header comment; README "Trace files") ---------------------------

def _in_dtype(precision: str) -> np.dtype:
    r = _REAL[precision]
    return np.dtype([("x", r, 6), ("x_ref", r, 6), ("thrust", r), ("flags", "<u4")])


def _out_dtype(precision: str) -> np.dtype:
    r = _REAL[precision]
    return np.dtype([("u", r, 3), ("status", "<i4"), ("controller", "<i4"), ("iterations", "<i4"),
                     ("instructions", "<u4"), ("ticks", "<u8")])


def write_trace(path, precision: str, x, x_ref, thrust=None, no_thrust=None) -> int:
    """Write an input trace; returns the number of records.

    Parameters
    ----------
    x, x_ref : array_like, (n, 6)
        States [roll, pitch, yaw (rad), p, q, r (rad/s)] and references.
    thrust : array_like, (n,), optional
        Collective thrust (N) of PREFIX_step_thrust; None: every step is PREFIX_step (hover).
    no_thrust : array_like of bool, (n,), optional
        Steps to run with PREFIX_step instead (their thrust is ignored).
    """
    x = np.asarray(x, dtype=float)
    x_ref = np.asarray(x_ref, dtype=float)
    n = len(x)
    if x.shape != (n, 6) or x_ref.shape != (n, 6):
        raise ValueError(f"x and x_ref must be (n, 6); got {x.shape} and {x_ref.shape}")
    rec = np.zeros(n, _in_dtype(precision))
    rec["x"], rec["x_ref"] = x, x_ref
    if thrust is None:
        rec["flags"] = FLAG_NO_THRUST
    else:
        thrust = np.asarray(thrust, dtype=float)
        if thrust.shape != (n,):
            raise ValueError(f"thrust must be ({n},); got {thrust.shape}")
        rec["thrust"] = thrust
        if no_thrust is not None:
            mask = np.asarray(no_thrust, dtype=bool)
            if mask.shape != (n,):
                raise ValueError(f"no_thrust must be ({n},); got {mask.shape}")
            rec["flags"] = np.where(mask, FLAG_NO_THRUST, 0)
    header = b"BKCI" + struct.pack("<III", FORMAT_VERSION, rec.dtype["x"].base.itemsize, n)
    Path(path).write_bytes(header + rec.tobytes())
    return n


def read_results(path, precision: str) -> dict:
    """Parse an output file: per-step arrays and the run's summary (ints)."""
    data = Path(path).read_bytes()
    dt = _out_dtype(precision)
    if len(data) < 16 or data[:4] != b"BKCO":
        raise HarnessError(f"{path}: not a harness output file")
    version, real_size, count = struct.unpack("<III", data[4:16])
    if version != FORMAT_VERSION or real_size != dt["u"].base.itemsize:
        raise HarnessError(f"{path}: version {version}, real size {real_size}; expected "
                           f"{FORMAT_VERSION}, {dt['u'].base.itemsize}")
    tail = 4 + 4 * len(SUMMARY_FIELDS)
    body = data[16:len(data) - tail]
    if data[len(data) - tail:len(data) - tail + 4] != b"BKCS" or len(body) % dt.itemsize:
        raise HarnessError(f"{path}: truncated ({len(data)} bytes)")
    summary = dict(zip(SUMMARY_FIELDS, struct.unpack(f"<{len(SUMMARY_FIELDS)}I", data[len(data) - tail + 4:])))
    summary["init_status"] = struct.unpack("<i", struct.pack("<I", summary["init_status"]))[0]
    rec = np.frombuffer(body, dt)
    if len(rec) != summary["steps"]:
        raise HarnessError(f"{path}: {len(rec)} records but the summary says {summary['steps']}")
    out = {name: np.array(rec[name]) for name in dt.names}
    out["u"] = out["u"].astype(float)
    for name in ("status", "controller", "iterations", "instructions", "ticks"):
        out[name] = out[name].astype(np.int64)
    out["records"] = count
    out["summary"] = summary
    return out


# ---- running QEMU -------------------------------------------------------------------------------

def qemu_command(machine: str, elf, args: list[str]) -> list[str]:
    """The QEMU command line: deterministic instruction counting, semihosting, no devices used."""
    sh = ",".join(["enable=on", "target=native"] + [f"arg={a}" for a in args])
    return [toolchain.find_tools()["qemu"], "-M", machine, "-nodefaults", "-display", "none",
            "-monitor", "none", "-serial", "null",
            "-icount", f"shift={ICOUNT_SHIFT},align=off,sleep=off",
            "-semihosting-config", sh, "-kernel", str(elf)]


def _qemu(machine, elf, args, cwd, timeout_s) -> tuple[subprocess.CompletedProcess, float]:
    cmd = qemu_command(machine, elf, args)
    t0 = time.perf_counter()
    try:
        res = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise HarnessError(f"QEMU did not finish within {timeout_s} s: {' '.join(cmd)}") from None
    return res, time.perf_counter() - t0


def _stderr(text: str) -> str:
    """QEMU's stderr less the board's warning about its unconnected ethernet."""
    lines = [ln for ln in text.splitlines() if "has no peer" not in ln]
    return "\n".join(lines)[-2000:]


def _fault_functions(elf, stderr: str) -> str:
    """' in F (called from G)': the functions of the fault report's pc and lr (addr2line)."""
    m = re.search(r"fault pc=([0-9a-f]{8}) lr=([0-9a-f]{8})", stderr)
    tool = shutil.which("arm-none-eabi-addr2line")
    if m is None or tool is None:
        return ""
    res = subprocess.run([tool, "-f", "-e", str(elf), "0x" + m.group(1), "0x" + m.group(2)],
                         capture_output=True, text=True, timeout=60)
    names = res.stdout.splitlines()[0::2]
    return f" in {names[0]} (called from {names[1]})" if len(names) == 2 else ""


def run_build(build, x, x_ref, thrust=None, *, no_thrust=None, timeout_s: float = 1800.0,
              work_dir=None) -> dict:
    """Run a built harness on one trace.

    Returns
    -------
    dict
        ``u`` (n, 3) N*m, ``status``, ``controller``, ``iterations``, ``instructions`` (per
        step, exact), ``ticks`` (n,); ``summary`` (init status and instructions, heap and
        stack high-water, workspace bytes, the calibration's ticks); ``ticks_per_instruction``;
        ``qemu_s`` (wall time of QEMU).

    Raises
    ------
    HarnessError
        QEMU timed out or the harness exited non-zero (its exit code explained).
    """
    with tempfile.TemporaryDirectory(prefix="bankc-mcu-") as tmp:
        wd = Path(work_dir) if work_dir is not None else Path(tmp)
        wd.mkdir(parents=True, exist_ok=True)
        write_trace(wd / "in.bin", build.precision, x, x_ref, thrust, no_thrust)
        res, seconds = _qemu(build.target.machine, Path(build.elf).resolve(),
                             ["harness", "in.bin", "out.bin"], wd, timeout_s)
        try:
            out = read_results(wd / "out.bin", build.precision)
        except (OSError, HarnessError):
            if res.returncode == 0:
                raise
            out = None
    if res.returncode != 0:
        why = EXIT_CODES.get(res.returncode, "unknown")
        extra = ""
        if res.returncode == 3 and out is not None:
            s = out["summary"]
            extra = (f" (PREFIX_init returned {s['init_status']}; heap used {s['heap_used']} of "
                     f"{s['heap_size']} bytes)")
        if res.returncode == 70:
            extra = _fault_functions(build.elf, res.stderr)
        raise HarnessError(f"harness on {build.target.machine} exited {res.returncode}: {why}{extra}\n"
                           f"{_stderr(res.stderr)}")
    s = out["summary"]
    out["ticks_per_instruction"] = ((s["calib_long_ticks"] - s["calib_short_ticks"])
                                    / (2.0 * (s["calib_long_n"] - s["calib_short_n"])))
    out["qemu_s"] = seconds
    return out


def run_library(lib_dir, prefix: str, target: str, x, x_ref, thrust=None, *, no_thrust=None,
                timeout_s: float = 1800.0, build_dir=None, stack_size: int | None = None) -> dict:
    """Compile an exported library with the harness, run a trace on QEMU, parse the results.

    Parameters
    ----------
    lib_dir : path
        The output folder of ``bankc export``.
    prefix : str
    target : {"m7", "m4"}
        ``m7``: mps2-an500, Cortex-M7 with the double FPU; ``m4``: mps2-an386, Cortex-M4F.
    x, x_ref : array_like, (n, 6)
    thrust : array_like, (n,), optional
        N; None: PREFIX_step on every step.
    no_thrust : array_like of bool, (n,), optional
        Steps run with PREFIX_step.
    build_dir : path, optional
        Keep objects, ELF and map there (default: a temporary folder).

    Returns
    -------
    dict
        :func:`run_build`'s, plus ``footprint`` (:func:`toolchain.footprint`), ``target``,
        ``precision`` and ``commands`` (the compiler and linker lines).

    Raises
    ------
    ToolchainMissing
        arm-none-eabi-gcc or qemu-system-arm is absent.
    BuildError, HarnessError
    """
    with tempfile.TemporaryDirectory(prefix="bankc-mcu-build-") as tmp:
        bd = Path(build_dir) if build_dir is not None else Path(tmp)
        build = toolchain.build_harness(lib_dir, prefix, target, bd, stack_size=stack_size)
        fp = toolchain.footprint(build)
        out = run_build(build, x, x_ref, thrust, no_thrust=no_thrust, timeout_s=timeout_s)
    out.update(footprint=fp, target=target, precision=build.precision, commands=build.commands)
    return out


def calibrate(target: str, *, dwt: bool = False, timeout_s: float = 120.0) -> dict:
    """Time loops of 2 N + 1 known instructions with each counter of the board.

    Returns
    -------
    dict
        ``ticks``: name -> ticks as calibrate.c writes them; ``ticks_per_instruction``
        (timer 0, from the two longest loops); ``instructions``: N -> timer ticks converted
        and rounded (the longest loop, 200 M instructions, is past timer 0's wrap and
        unwrapped with the coarse counter); ``overhead``: those minus 2 N + 1 (the bracket's
        own instructions, the same for every N when counting is exact);
        ``coarse_per_tick``: the dual timer's ticks per timer-0 tick (1/256);
        ``bracket_instructions``; ``exit_code``, ``stderr``. With ``dwt``, ``ticks`` also
        holds ``loop_N_dwt``, DWT_CYCCNT's count (0: QEMU does not emulate it).

    Raises
    ------
    HarnessError
        The program faulted or wrote nothing.
    """
    tgt = TARGETS[target]
    with tempfile.TemporaryDirectory(prefix="bankc-mcu-cal-") as tmp:
        elf = toolchain.build_calibration(target, tmp)
        args = ["calibrate", "cal.txt"] + (["dwt"] if dwt else [])
        res, _ = _qemu(tgt.machine, elf, args, tmp, timeout_s)
        text = (Path(tmp) / "cal.txt").read_text() if (Path(tmp) / "cal.txt").is_file() else ""
    if res.returncode != 0 or not text:
        raise HarnessError(f"calibrate on {tgt.machine} exited {res.returncode}: {_stderr(res.stderr)}")
    ticks = {name: int(v) for name, v in (ln.split() for ln in text.splitlines())}
    loops = sorted(int(k.split("_")[1]) for k in ticks if k.endswith("_timer") and k.startswith("loop_"))
    a, b = loops[-2], loops[-1]
    tpi = (ticks[f"loop_{b}_timer"] - ticks[f"loop_{a}_timer"]) / (2.0 * (b - a))
    instr = {n: round(ticks[f"loop_{n}_timer"] / tpi) for n in loops}
    wide = sorted(int(k.split("_")[1]) for k in ticks if k.endswith("_wide"))
    instr.update({n: round(ticks[f"loop_{n}_wide"] / tpi) for n in wide})
    return dict(ticks=ticks, ticks_per_instruction=tpi, expected_ticks_per_instruction=2 ** ICOUNT_SHIFT / TICK_NS,
                instructions=instr, overhead={n: instr[n] - (2 * n + 1) for n in instr},
                coarse_per_tick={n: ticks[f"loop_{n}_coarse"] / ticks[f"loop_{n}_timer"]
                                 for n in loops if f"loop_{n}_coarse" in ticks},
                bracket_instructions=round(ticks["bracket_timer"] / tpi), exit_code=res.returncode,
                stderr=_stderr(res.stderr))


# ---- the benchmark: trace, Python reference, report ---------------------------------------------

def make_trace(bank, steps: int, seed: int = 0):
    """States sweeping roll and pitch across the bank's envelope, set-point steps, varying thrust.

    Returns ``(x, x_ref, thrust, no_thrust)``: (n, 6), (n, 6) rad and rad/s; (n,) N, between
    0.5 and 1.6 times hover; every 10th step runs without thrust (PREFIX_step, hover).
    """
    rng = np.random.default_rng(seed)
    ts = float(bank.sample_time)
    t = np.arange(steps) * ts
    pts = np.asarray(bank.operating_points, dtype=float)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid, half = (lo + hi) / 2, np.maximum((hi - lo) / 2, np.deg2rad(5.0))
    x = np.zeros((steps, 6))
    x[:, 0] = mid[0] + 0.95 * half[0] * np.sin(2 * np.pi * t / 3.0)
    x[:, 1] = mid[1] + 0.95 * half[1] * np.sin(2 * np.pi * t / 4.1 + 0.5)
    x[:, 2] = 0.3 * np.sin(t)
    if steps > 1:
        x[:, 3] = np.gradient(x[:, 0], ts)
        x[:, 4] = np.gradient(x[:, 1], ts)
    x[:, 3:] += rng.normal(0.0, 0.05, (steps, 3))
    x_ref = np.zeros((steps, 6))
    hold = 125                                     # a new set point every 0.5 s
    sets = mid + half * rng.uniform(-0.8, 0.8, (steps // hold + 1, 2))
    x_ref[:, :2] = np.repeat(sets, hold, axis=0)[:steps]
    x_ref[:, 2] = np.repeat(rng.uniform(-0.5, 0.5, steps // hold + 1), hold)[:steps]
    hover = float(bank.mass) * 9.80665
    thrust = hover * (1.05 + 0.55 * np.sin(2 * np.pi * t / 1.7))
    no_thrust = (np.arange(steps) % 10) == 9
    return x, x_ref, thrust, no_thrust


def sweep_trace(bank, steps: int, *, thrust: bool, seed: int = 0):
    """bench_runtime.py's trajectory (roll +-55, pitch +-50 deg sines, references 50 ms ahead):
    the trace of the repository's host step timings. ``thrust``: its thrust sine (hover
    +-30 %) through PREFIX_step_thrust; else PREFIX_step (hover) on every step."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import bench_runtime

    x, ref3 = bench_runtime.trajectory(steps, seed)
    x_ref = np.zeros((steps, 6))
    x_ref[:, :3] = ref3
    if not thrust:
        return x, x_ref, None, None
    hover = float(bank.mass) * 9.80665
    t = np.arange(steps) * float(bank.sample_time)
    return x, x_ref, hover * (1.0 + 0.3 * np.sin(2 * np.pi * t / 1.7)), None


#: the scenarios of closed_loop_trace, in this order
CLOSED_LOOP_SCENARIOS = ("attitude", "attitude-wide", "position")


def closed_loop_trace(bank_path, steps: int | None = None):
    """The inputs of every MMPC step of bankc's closed-loop scenarios, flown on the nonlinear
    plant by the Python runtime: scenario 1, its wide variant and scenario 2 (the helix,
    thrust from its position loop), in that order. The MCU's library takes the same
    decisions on the same inputs (checked step by step), so replaying them is the closed loop
    flown on the chip.

    Returns ``(x, x_ref, thrust, no_thrust)`` as :func:`make_trace` (no_thrust: the attitude
    scenarios' steps without a thrust), the first ``steps`` of them (default all).
    """
    from bankc.runtime.controller import MMPC
    from bankc.sim.evaluate import evaluate_bank

    rec: list = []
    orig = MMPC.step

    def recording(self, x, x_ref, thrust=None):
        rec.append((np.array(x, dtype=float), np.resize(np.asarray(x_ref, dtype=float), 6)
                    if np.size(x_ref) == 6 else np.r_[np.asarray(x_ref, dtype=float), 0.0, 0.0, 0.0],
                    np.nan if thrust is None else float(thrust)))
        return orig(self, x, x_ref, thrust)

    MMPC.step = recording
    try:
        for scenario in CLOSED_LOOP_SCENARIOS:
            evaluate_bank(bank_path, scenario, ["mmpc"])
            if steps is not None and len(rec) >= steps:
                break
    finally:
        MMPC.step = orig
    rec = rec[:steps]
    x = np.array([r[0] for r in rec])
    x_ref = np.array([r[1] for r in rec])
    thrust = np.array([r[2] for r in rec])
    no_thrust = np.isnan(thrust)
    return x, x_ref, np.where(no_thrust, 0.0, thrust), no_thrust


def hover_trace(bank, steps: int, seed: int = 0):
    """Steps at hover with errors of 1e-4 rad and rad/s: no row active, the steady step."""
    rng = np.random.default_rng(seed)
    x = rng.normal(0.0, 1e-4, (steps, 6))
    thrust = np.full(steps, float(bank.mass) * 9.80665)
    return x, np.zeros((steps, 6)), thrust, np.zeros(steps, bool)


def floor_build(bank, target: str, out_dir, *, mode: str = "moves"):
    """The harness with floor.c (the least work of an unconstrained step: V = K e and its
    rows against their bounds) in place of the exported step, on the bank's own constants."""
    from bankc.export import export_bank

    precision = TARGETS[target].precision
    lib = Path(out_dir) / "floor-lib"
    export_bank(bank, lib, precision=precision, prefix="floor", mode=mode)
    shutil.copyfile(Path(__file__).with_name("floor.c"), lib / "floor.c")
    return toolchain.build_harness(lib, "floor", target, Path(out_dir) / f"floor-{target}",
                                   library_cflags=["-DFLOOR_PREFIX=floor"])


TRACES = {"envelope": lambda bank, steps, seed: make_trace(bank, steps, seed),
          "hover": lambda bank, steps, seed: hover_trace(bank, steps, seed),
          "sweep": lambda bank, steps, seed: sweep_trace(bank, steps, thrust=False, seed=seed),
          "sweep-thrust": lambda bank, steps, seed: sweep_trace(bank, steps, thrust=True, seed=seed)}


def host_reference(bank, x, x_ref, thrust=None, no_thrust=None, *, precision: str | None = None,
                   mode: str | None = None) -> dict:
    """``bankc.runtime.MMPC(bank, mode=mode).step`` on the same inputs: u, status, controller,
    iterations.

    ``precision``: instead the exported C step on this host (``MMPC(bank, backend="c",
    precision=...)``, cc -O2 -ffp-contract=off): the same library as the MCU's, another
    compiler, libm and core.
    """
    from bankc.runtime import MMPC

    ctl = (MMPC(bank, mode=mode) if precision is None
           else MMPC(bank, backend="c", precision=precision, mode=mode))
    n = len(x)
    u = np.zeros((n, 3))
    status, controller, iterations = (np.zeros(n, np.int64) for _ in range(3))
    switching, free = np.zeros(n, bool), np.zeros(n, bool)
    solver_status = []
    for k in range(n):
        xk, rk = [float(v) for v in x[k]], [float(v) for v in x_ref[k]]
        if thrust is None or (no_thrust is not None and no_thrust[k]):
            r = ctl.step(xk, rk)
        else:
            r = ctl.step(xk, rk, float(thrust[k]))
        u[k], status[k], controller[k], iterations[k] = r.u, int(r.status), r.controller, r.iterations
        switching[k] = r.switching
        solver_status.append(r.solver_status)
        if precision is None and r.controller >= 0:  # no row active: the unconstrained plan
            free[k] = r.iterations == 0 and ctl.workspaces[r.controller].qp.solver.n_last == 0
    return dict(u=u, status=status, controller=controller, iterations=iterations,
                switching=switching, free=free, solver_status=np.array(solver_status))


def compare(mcu: dict, ref: dict, precision: str) -> dict:
    """Torque deviation of the MCU run from the Python runtime, and the other fields' agreement."""
    du = np.abs(mcu["u"] - ref["u"]).max(axis=1) if len(ref["u"]) else np.zeros(0)
    tol = TOLERANCE[precision]
    return dict(max_du=float(du.max()) if len(du) else 0.0, tolerance=tol,
                steps_over=int((du > tol).sum()), worst_step=int(du.argmax()) if len(du) else -1,
                status_equal=int((mcu["status"] == ref["status"]).sum()),
                controller_equal=int((mcu["controller"] == ref["controller"]).sum()),
                iterations_equal=int((mcu["iterations"] == ref["iterations"]).sum()), steps=len(du))


def _stats(counts: np.ndarray) -> dict:
    c = np.asarray(counts, dtype=float)
    return dict(median=float(np.median(c)), p99=float(np.percentile(c, 99)), max=float(c.max()),
                min=float(c.min()), mean=float(c.mean()))


def _kib(n) -> str:
    return f"{n / 1024:.1f} KiB"


def _busy_other_core():
    """A busy loop on the host (loads the other core); the caller ends it by its pid."""
    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


def step_kinds(instructions, ref) -> dict:
    """Median instructions by kind of step (labels from the Python runtime's run of the same
    inputs): ``unconstrained`` (no row active: the plan is K e0), ``steady`` (no soft switch
    in progress), ``switch`` (a soft switch in progress: two QPs), and their ratio."""
    ins = np.asarray(instructions, dtype=float)
    sw, free = np.asarray(ref["switching"], bool), np.asarray(ref["free"], bool)
    out = {}
    for name, mask in (("unconstrained", free & ~sw), ("steady", ~sw), ("switch", sw)):
        out[name] = dict(n=int(mask.sum()), median=float(np.median(ins[mask])) if mask.any() else math.nan)
    out["ratio switch/steady"] = out["switch"]["median"] / out["steady"]["median"]
    return out


def _report(bank_path, mode, target, out, cmp, fp, steps, det, kinds=None, caps=None) -> dict:
    tgt = TARGETS[target]
    s = out["summary"]
    st = _stats(out["instructions"])
    r = fp["by_role"]
    ram_total = fp["ram"] + s["heap_used"] + s["stack_used"]
    print(f"\n{bank_path} on {tgt.machine} ({target}, {out['precision']}), {steps} steps, "
          f"QEMU {out['qemu_s']:.1f} s")
    print(f"  flash  {_kib(fp['flash']):>12}   library {_kib(fp['library_flash'])} (step "
          f"{_kib(r['step']['flash'])}, bank data {_kib(r['bank data']['flash'])}); "
          f"harness {_kib(r['harness']['flash'])}; "
          f"libc/libm/libgcc {_kib(r['libc/libm/libgcc']['flash'])}")
    print(f"  RAM    {_kib(ram_total):>12}   workspace {_kib(r['workspace']['ram'])}, heap "
          f"{_kib(s['heap_used'])} (of {_kib(s['heap_size'])}), stack {_kib(s['stack_used'])}, "
          f"other static {_kib(fp['ram'] - r['workspace']['ram'])}")
    print(f"  init   {s['init_instructions']:>12,d} instructions")
    if kinds:
        print("  steps  " + "; ".join(f"{name} median {v['median']:,.0f} (n = {v['n']})"
                                      for name, v in kinds.items() if isinstance(v, dict) and v["n"])
              + f"; switch / steady {kinds['ratio switch/steady']:.2f}")
    print(f"  step   median {st['median']:,.0f}  p99 {st['p99']:,.0f}  max {st['max']:,.0f} "
          f"instructions")
    us = {k: st[k] / tgt.clock_hz * 1e6 for k in ("median", "p99", "max")}
    print(f"  time   median {us['median']:.1f} us  p99 {us['p99']:.1f} us  max {us['max']:.1f} us "
          f"at {tgt.clock_hz / 1e6:.0f} MHz, ASSUMING CPI = 1 (QEMU models no pipeline or caches)")
    verdict = "OK" if cmp["steps_over"] == 0 else f"{cmp['steps_over']} steps OVER"
    print(f"  vs Python runtime: max |du| {cmp['max_du']:.3g} N m (tolerance {cmp['tolerance']:g}: "
          f"{verdict}); status equal {cmp['status_equal']}/{cmp['steps']}, controller "
          f"{cmp['controller_equal']}, iterations {cmp['iterations_equal']}")
    if "host_c" in cmp:
        h = cmp["host_c"]
        print(f"  vs the same library on this host (cc): max |du| {h['max_du']:.3g} N m, "
              f"status equal {h['status_equal']}/{h['steps']}, controller {h['controller_equal']}, "
              f"iterations {h['iterations_equal']}")
    if caps is not None:
        print(f"  iteration cap (iter_limit {caps['iter_limit']} per solve) hit on {caps['hits']} steps")
    if fp["soft_double"]:
        print(f"  soft-float double routines linked: {', '.join(fp['soft_double'])}")
    if det is not None:
        print(f"  determinism: {det}")
    return dict(bank=str(bank_path), mode=mode, target=target, machine=tgt.machine, precision=out["precision"],
                steps=steps, flash=fp["flash"], library_flash=fp["library_flash"], ram=ram_total,
                ram_static=fp["ram"], heap=s["heap_used"], stack=s["stack_used"],
                workspace=r["workspace"]["ram"], init_instructions=s["init_instructions"],
                instructions=st, us_at_cpi1=us, clock_hz=tgt.clock_hz, compare=cmp,
                determinism=det, soft_double=fp["soft_double"], qemu_s=out["qemu_s"],
                icount_shift=ICOUNT_SHIFT, ticks_per_instruction=out["ticks_per_instruction"],
                step_kinds=kinds, iteration_cap=caps)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.mcu.qemu", description=__doc__.split("\n\n")[0])
    ap.add_argument("--bank", default="banks/tuned.h5", help="bank file (.h5)")
    ap.add_argument("--target", default="m7", help="m7, m4 or both: m7,m4")
    ap.add_argument("--precision", choices=("double", "single"),
                    help="export precision (default: double on m7, single on m4)")
    ap.add_argument("--mode", choices=("moves", "weights"),
                    help="switching mode of the export (default: the bank's, else moves)")
    ap.add_argument("--steps", type=int, help="trace length (default: 3000; closed-loop: all of it)")
    ap.add_argument("--quick", action="store_true", help="300 steps")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--trace", choices=sorted([*TRACES, "closed-loop"]), default="closed-loop",
                    help="closed-loop: closed_loop_trace (the inputs of the closed-loop scenarios' "
                         "MMPC steps: scenario 1, its wide variant, the helix); envelope: "
                         "make_trace (set-point steps, thrust 0.5-1.6 hover, every 10th step "
                         "without thrust); sweep / sweep-thrust: bench_runtime.py's trajectory")
    ap.add_argument("--determinism", action="store_true",
                    help="run the trace a second time with the host's other core busy; compare counts")
    ap.add_argument("--library-cflags", default="",
                    help="extra compiler flags for the library's files (experiments)")
    ap.add_argument("--ram-kib", type=int,
                    help="use only this much of the board's RAM (a smaller part's, contiguous)")
    ap.add_argument("--stack-kib", type=int, help="stack size (default 64 KiB)")
    ap.add_argument("--profile", type=int, default=0, metavar="STEPS",
                    help="also profile the first STEPS steps: instructions by library function")
    ap.add_argument("--floor", action="store_true",
                    help="also count floor.c (V = K e and its rows against their bounds) on the trace")
    ap.add_argument("--keep", help="keep the exports and builds in this folder")
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds per QEMU run")
    args = ap.parse_args(argv)
    from bankc.export import export_bank
    from bankc.export.constants import exportable_modes
    from bankc.runtime import load_bank

    try:
        toolchain.find_tools()
    except ToolchainMissing as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    steps = 300 if args.quick else args.steps
    bank = load_bank(args.bank)
    mode = args.mode or (bank.mode if bank.mode in exportable_modes(bank) else "moves")
    if args.trace == "closed-loop":
        x, x_ref, thrust, no_thrust = closed_loop_trace(args.bank, steps)
    else:
        x, x_ref, thrust, no_thrust = TRACES[args.trace](bank, steps or 3000, args.seed)
    steps = len(x)
    from bankc.runtime import MMPC

    iter_limit = MMPC(bank, mode=mode).workspaces[0].qp.solver.iter_limit  # the default cap, per solve
    rows, ok = [], True
    with tempfile.TemporaryDirectory(prefix="bankc-mcu-") as tmp:
        root = Path(args.keep) if args.keep else Path(tmp)
        refs: dict = {}
        for target in args.target.split(","):
            precision = args.precision or TARGETS[target].precision
            lib = root / f"{Path(args.bank).stem}-{precision}"
            if not (lib / "bank.h").is_file():
                root.mkdir(parents=True, exist_ok=True)  # --keep may name a new folder
                export_bank(bank, lib, precision=precision, prefix="bank", mode=mode)
            try:
                build = toolchain.build_harness(
                    lib, "bank", target, root / f"build-{target}-{precision}",
                    library_cflags=args.library_cflags.split(),
                    stack_size=None if args.stack_kib is None else args.stack_kib * 1024,
                    ram_limit=None if args.ram_kib is None else args.ram_kib * 1024)
                fp = toolchain.footprint(build)
                out = run_build(build, x, x_ref, thrust, no_thrust=no_thrust, timeout_s=args.timeout)
            except (BuildError, HarnessError) as exc:
                print(f"\n{args.bank} on {TARGETS[target].machine} ({target}, {precision}): {exc}")
                rows.append(dict(bank=str(args.bank), target=target, precision=precision,
                                 error=str(exc).splitlines()[0][-300:]))
                ok = False
                continue
            out["precision"] = precision
            det = None
            if args.determinism:
                busy = _busy_other_core()
                try:
                    again = run_build(build, x, x_ref, thrust, no_thrust=no_thrust, timeout_s=args.timeout)
                finally:
                    busy.kill()
                    busy.wait()
                same = bool(np.array_equal(out["ticks"], again["ticks"])
                            and out["summary"] == again["summary"]
                            and np.array_equal(out["u"], again["u"]))
                det = ("identical ticks, counts, torques and summary on a second run with the other "
                       "core busy" if same else "DIFFERENT counts on a second run")
                ok &= same
            if precision not in refs:
                xi, ri = (np.asarray(a, dtype=_REAL[precision]).astype(float) for a in (x, x_ref))
                ti = None if thrust is None else np.asarray(thrust, dtype=_REAL[precision]).astype(float)
                refs[precision] = host_reference(bank, xi, ri, ti, no_thrust, mode=mode)
            cmp = compare(out, refs[precision], precision)
            key = f"host C {precision}"   # the same library built for this host
            if key not in refs:
                refs[key] = host_reference(bank, xi, ri, ti, no_thrust, precision=precision, mode=mode)
            cmp["host_c"] = compare(out, refs[key], precision)
            ok &= cmp["steps_over"] == 0
            ref = refs[precision]
            kinds = step_kinds(out["instructions"], ref)
            caps = dict(iter_limit=iter_limit, hits=int((ref["solver_status"] == "EXIT_ITERLIMIT").sum()))
            rows.append(_report(args.bank, mode, target, out, cmp, fp, steps, det, kinds, caps))
            if args.floor:
                fl = run_build(floor_build(bank, target, root, mode=mode), x, x_ref, thrust,
                               no_thrust=no_thrust, timeout_s=args.timeout)
                rows[-1]["floor"] = _stats(fl["instructions"])
                print(f"  floor  median {rows[-1]['floor']['median']:,.0f} instructions (floor.c: "
                      f"V = K e and its rows against their bounds, on the same trace)")
            if args.profile:
                from benchmarks.mcu.profile import profile_build

                k = min(args.profile, steps)
                prof = profile_build(build, x[:k], x_ref[:k], None if thrust is None else thrust[:k],
                                     no_thrust=None if no_thrust is None else no_thrust[:k])
                lib = sorted(prof["library"].items(), key=lambda kv: -kv[1])
                total = sum(prof["library"].values())
                print(f"  profile of steps 0-{k - 1}: {total:,d} library instructions "
                      f"({total / k:,.0f} per step); top functions:")
                for name, count in lib[:12]:
                    print(f"    {name:40s} {count:12,d}  {100 * count / total:5.1f} %")
                rows[-1]["profile"] = dict(steps=k, library=prof["library"])
            rows[-1]["trace"] = args.trace
    print(json.dumps(dict(benchmark="mcu_qemu", rows=rows)))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
