"""The bare-metal harness (benchmarks/mcu): the exported library of banks/tuned.h5 on QEMU's
Cortex-M7 (double) and Cortex-M4F (single) boards gives the Python runtime's torques, its
instruction counts are exact and the same on every run, the footprint adds up, and a
library that cannot get its memory is reported as such (init's -2, or the fault of a store
through NULL). No timing thresholds: instruction
counts are deterministic, wall times are not looked at. The QEMU tests are skipped, with the
reason, without arm-none-eabi-gcc or qemu-system-arm."""

from __future__ import annotations

import shutil
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bankc.export import export_bank  # noqa: E402
from bankc.export.daqp_source import DaqpSourceError, daqp_source  # noqa: E402
from bankc.runtime import load_bank  # noqa: E402
from benchmarks.mcu import qemu, toolchain  # noqa: E402

STEPS = 300
TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-nm", "qemu-system-arm")
needs_qemu = pytest.mark.skipif(
    any(shutil.which(t) is None for t in TOOLS),
    reason=f"needs {', '.join(TOOLS)} (Debian: apt-get install -y {toolchain.APT_PACKAGES})")


@pytest.fixture(scope="module")
def bank():
    return load_bank(ROOT / "banks" / "tuned.h5")


@pytest.fixture(scope="module")
def trace(bank):
    return qemu.make_trace(bank, STEPS, seed=1)


@pytest.fixture(scope="module")
def builds(tmp_path_factory, bank):
    """tuned.h5 exported in double (built for m7) and single (built for m4)."""
    try:
        src = daqp_source()
    except DaqpSourceError as exc:
        pytest.skip(f"DAQP's C sources unavailable: {exc}")
    root = tmp_path_factory.mktemp("mcu")
    out = {}
    for target in ("m7", "m4"):
        precision = toolchain.TARGETS[target].precision
        lib = root / precision
        export_bank(bank, lib, precision=precision, prefix="tuned", daqp=src)
        out[target] = toolchain.build_harness(lib, "tuned", target, root / f"build-{target}")
    return out


@needs_qemu
@pytest.mark.slow
@pytest.mark.parametrize("target", ["m7", "m4"])
def test_torques_equal_the_python_runtime_and_two_concurrent_runs_count_alike(builds, bank, trace, target):
    build = builds[target]
    x, x_ref, thrust, no_thrust = trace
    with ThreadPoolExecutor(2) as pool:   # two QEMUs at once: each loads the other core
        runs = list(pool.map(lambda _: qemu.run_build(build, x, x_ref, thrust, no_thrust=no_thrust),
                             range(2)))
    a, b = runs
    assert len(a["u"]) == STEPS
    assert np.array_equal(a["ticks"], b["ticks"])
    assert np.array_equal(a["instructions"], b["instructions"])
    assert a["summary"] == b["summary"]
    assert np.array_equal(a["u"], b["u"])
    real = np.float64 if build.precision == "double" else np.float32
    ref = qemu.host_reference(bank, *(np.asarray(v, real).astype(float) for v in (x, x_ref, thrust)),
                              no_thrust)
    cmp = qemu.compare(a, ref, build.precision)
    assert cmp["steps_over"] == 0, cmp
    assert cmp["status_equal"] == STEPS and cmp["controller_equal"] == STEPS, cmp
    if build.precision == "double":
        assert cmp["iterations_equal"] == STEPS, cmp
    # the same library compiled for this host (cc, glibc): the MCU's build runs it alike (measured:
    # bit for bit on 3,000 steps of both precisions), so a deviation from the Python runtime is the
    # library's precision, not the cross toolchain's
    host = qemu.compare(a, qemu.host_reference(bank, *(np.asarray(v, real).astype(float) for v in (x, x_ref, thrust)),
                                               no_thrust, precision=build.precision), build.precision)
    assert host["max_du"] <= (1e-12 if build.precision == "double" else 1e-6), host
    assert host["status_equal"] == host["controller_equal"] == host["iterations_equal"] == STEPS, host
    s = a["summary"]
    assert s["init_status"] == 0 and s["steps"] == STEPS
    assert s["heap_used"] > 0          # today's library mallocs DAQP's workspaces in init
    assert 0 < s["stack_used"] < s["stack_size"]
    assert (a["instructions"] > 0).all()


@needs_qemu
@pytest.mark.slow
@pytest.mark.parametrize("target", ["m7", "m4"])
def test_the_timer_counts_every_instruction_of_a_known_loop(target):
    cal = qemu.calibrate(target)
    assert cal["exit_code"] == 0, cal["stderr"]
    # 2^10 ns per instruction of a 40 ns timer tick: 25.6 ticks per instruction
    assert cal["ticks_per_instruction"] == pytest.approx(25.6, abs=1e-6)
    # the bracket (first timer read, bl) costs the same whatever N: every loop instruction counted,
    # also over the 200 M instructions of a loop past timer 0's wrap (unwrapped by the coarse counter)
    assert set(cal["overhead"].values()) == {2} and 100_000_000 in cal["overhead"]
    assert all(abs(r * 256 - 1) < 1e-4 for r in cal["coarse_per_tick"].values())
    assert cal["bracket_instructions"] == 1
    # SysTick on the processor clock ticks with the timer (24 bits); DWT_CYCCNT is not emulated
    assert all(cal["ticks"][f"loop_{n}_systick"] in (cal["ticks"][f"loop_{n}_timer"] + d for d in (-1, 0, 1))
               for n in (1, 10, 100, 1000, 10000))
    dwt = qemu.calibrate(target, dwt=True)
    assert dwt["exit_code"] == 0 and all(dwt["ticks"][f"loop_{n}_dwt"] == 0 for n in (1, 10, 100))


@needs_qemu
@pytest.mark.slow
def test_the_footprint_attributes_every_byte_and_the_workspace(builds):
    fp = toolchain.footprint(builds["m7"])
    roles = fp["by_role"]
    assert fp["flash"] == fp["size"]["text"] + fp["size"]["data"]
    assert fp["ram"] == fp["size"]["data"] + fp["size"]["bss"]
    assert roles["bank data"]["rodata"] > 0 and roles["DAQP"]["text"] > 0 and roles["step"]["text"] > 0
    assert roles["workspace"]["bss"] >= 8   # the harness's static tuned_workspace
    assert fp["soft_double"] == []          # the M7 has a double FPU: no soft-float routine


@needs_qemu
@pytest.mark.slow
@pytest.mark.parametrize("heap, message", [
    # the library's own first calloc fails: init says so
    (0, r"exited 3: the library's init failed \(PREFIX_init returned -2"),
    # a DAQP malloc inside init fails (unchecked): its store through NULL hits the read-only flash
    (16 * 1024, r"exited 70: a fault .* in \w+.*\n.*mmfar=0000.*\n.*the heap ran out before the fault"),
])
def test_a_heap_too_small_for_init_is_reported(builds, trace, tmp_path, heap, message):
    build = builds["m7"]
    fp = toolchain.footprint(build)
    small = toolchain.build_harness(build.lib_dir, "tuned", "m7", tmp_path,
                                    stack_size=4 * 1024 * 1024 - fp["ram"] - heap)
    x, x_ref, thrust, no_thrust = trace
    with pytest.raises(qemu.HarnessError, match=message):
        qemu.run_build(small, x[:5], x_ref[:5], thrust[:5], no_thrust=no_thrust[:5])


def test_a_missing_toolchain_is_named_with_its_packages(monkeypatch):
    monkeypatch.setattr(toolchain.shutil, "which", lambda name: None)
    with pytest.raises(toolchain.ToolchainMissing, match="arm-none-eabi-gcc.*qemu-system-arm.*apt-get install"):
        toolchain.find_tools()


def test_trace_files_round_trip_their_layout(tmp_path):
    x = np.arange(12.0).reshape(2, 6)
    n = qemu.write_trace(tmp_path / "in.bin", "single", x, -x, [1.5, 2.5], [False, True])
    data = (tmp_path / "in.bin").read_bytes()
    assert n == 2 and data[:4] == b"BKCI" and len(data) == 16 + 2 * (13 * 4 + 4)
    rec = np.frombuffer(data[16:], qemu._in_dtype("single"))
    assert rec["flags"].tolist() == [0, qemu.FLAG_NO_THRUST]
    assert rec["thrust"].tolist() == [1.5, 2.5] and np.array_equal(rec["x_ref"], -x)
    with pytest.raises(ValueError, match=r"x and x_ref must be \(n, 6\)"):
        qemu.write_trace(tmp_path / "bad.bin", "double", x[:, :5], x)


@needs_qemu
@pytest.mark.slow
def test_the_execution_log_profile_accounts_for_the_timer_s_counts(builds, trace):
    from benchmarks.mcu.profile import profile_build

    build = builds["m7"]
    x, x_ref, thrust, no_thrust = (v[:10] for v in trace)
    counted = qemu.run_build(build, x, x_ref, thrust, no_thrust=no_thrust)["instructions"].sum()
    prof = profile_build(build, x, x_ref, thrust, no_thrust=no_thrust)
    library = sum(prof["library"].values())
    libc = sum(v for k, v in prof["functions"].items() if k in ("memcpy", "memset", "fmod", "__ieee754_fmod",
                                                               "hypot", "__ieee754_hypot", "sqrt", "pow"))
    # the steps run the library's functions and a few libc ones (the harness also calls memcpy)
    assert library < counted <= library + libc
    assert "tuned_step_thrust" in prof["library"] and "mcu_stack_used" not in prof["library"]
