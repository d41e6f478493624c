"""The bare-metal harness (benchmarks/mcu): the exported library of banks/tuned.h5 on QEMU's
Cortex-M7 (double) and Cortex-M4F (single) boards gives the Python runtime's torques, its
instruction counts are exact and the same on every run, the footprint adds up, the library
allocates nothing (no malloc linked, heap 0) and runs in a RAM that holds only its static
data and stack, and another library of the same ABI plugs in unchanged. No timing
thresholds: instruction counts are deterministic, wall times are not looked at. The QEMU tests are skipped, with the
reason, without arm-none-eabi-gcc or qemu-system-arm."""

from __future__ import annotations

import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bankc.export import export_bank  # noqa: E402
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
    """tuned.h5 exported (mode "moves") in double (built for m7) and single (built for m4)."""
    root = tmp_path_factory.mktemp("mcu")
    out = {}
    for target in ("m7", "m4"):
        precision = toolchain.TARGETS[target].precision
        lib = root / precision
        export_bank(bank, lib, precision=precision, prefix="tuned", mode="moves")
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
                              no_thrust, mode="moves")
    cmp = qemu.compare(a, ref, build.precision)
    assert cmp["steps_over"] == 0, cmp
    assert cmp["status_equal"] == STEPS and cmp["controller_equal"] == STEPS, cmp
    assert cmp["iterations_equal"] == STEPS, cmp
    # the same library compiled for this host (cc, glibc): the MCU's build runs it alike (measured:
    # bit for bit on 3,000 steps of both precisions), so a deviation from the Python runtime is the
    # library's precision, not the cross toolchain's
    host = qemu.compare(a, qemu.host_reference(bank, *(np.asarray(v, real).astype(float) for v in (x, x_ref, thrust)),
                                               no_thrust, precision=build.precision, mode="moves"),
                        build.precision)
    assert host["max_du"] <= (1e-12 if build.precision == "double" else 1e-6), host
    assert host["status_equal"] == host["controller_equal"] == host["iterations_equal"] == STEPS, host
    s = a["summary"]
    assert s["init_status"] == 0 and s["steps"] == STEPS
    assert s["heap_used"] == 0         # nothing allocated, ever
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
    assert roles["bank data"]["rodata"] > 0 and roles["step"]["text"] > 0
    assert roles["workspace"]["bss"] >= 8   # the harness's static tuned_workspace
    symbols = subprocess.run([toolchain.find_tools()["nm"], str(builds["m7"].elf)], capture_output=True,
                             text=True, check=True).stdout.split()
    assert "malloc" not in symbols and "_malloc_r" not in symbols and "calloc" not in symbols
    assert fp["soft_double"] == []          # the M7 has a double FPU: no soft-float routine


@needs_qemu
@pytest.mark.slow
def test_it_runs_in_a_ram_of_its_static_data_and_stack_only(builds, trace, tmp_path):
    """No heap at all (the stack takes every byte after .data and .bss): init and the steps run,
    and the torques are those of the full-RAM build."""
    build = builds["m7"]
    fp = toolchain.footprint(build)
    small = toolchain.build_harness(build.lib_dir, "tuned", "m7", tmp_path,
                                    stack_size=4 * 1024 * 1024 - fp["ram"])
    x, x_ref, thrust, no_thrust = (v[:20] for v in trace)
    a = qemu.run_build(small, x, x_ref, thrust, no_thrust=no_thrust)
    b = qemu.run_build(build, x, x_ref, thrust, no_thrust=no_thrust)
    assert a["summary"]["init_status"] == 0 and a["summary"]["heap_used"] == 0
    assert np.array_equal(a["u"], b["u"])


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
    libc = sum(v for k, v in prof["functions"].items() if k in ("memcpy", "memset", "memmove", "fmod", "__ieee754_fmod",
                                                               "hypot", "__ieee754_hypot", "sqrt", "pow"))
    # the steps run the library's functions and a few libc ones (the harness also calls memcpy)
    assert library < counted <= library + libc
    assert "tuned_step_thrust" in prof["library"] and "mcu_stack_used" not in prof["library"]


_FAKE_H = """/* a library of the exported ABI that allocates nothing: u = -K (x - x_ref) */
#ifndef FAKE_H
#define FAKE_H
#define FAKE_SINGLE {single}
typedef {real} fake_real;
typedef struct {{ fake_real scale; }} fake_settings;
typedef struct {{ fake_real scale; long k; }} fake_workspace;
typedef struct {{ fake_real u[3]; int controller, switching, status, iterations; }} fake_result;
void fake_default_settings(fake_settings *s);
int fake_init(fake_workspace *ws, const fake_settings *s);
void fake_step(fake_workspace *ws, const fake_real x[6], const fake_real x_ref[6], fake_result *r);
void fake_step_thrust(fake_workspace *ws, const fake_real x[6], const fake_real x_ref[6],
                      fake_real thrust, fake_result *r);
extern const fake_real fake_K[3][6];
int fake_iterations(long k);
#endif
"""
_FAKE_C = """#include "fake.h"
void fake_default_settings(fake_settings *s) { s->scale = 1; }
int fake_init(fake_workspace *ws, const fake_settings *s) { ws->scale = s->scale; ws->k = 0; return 0; }
void fake_step_thrust(fake_workspace *ws, const fake_real x[6], const fake_real x_ref[6],
                      fake_real thrust, fake_result *r)
{
    int i, j;
    for (i = 0; i < 3; i++) {
        fake_real acc = 0;
        for (j = 0; j < 6; j++) acc += fake_K[i][j] * (x[j] - x_ref[j]);
        r->u[i] = -acc * thrust * ws->scale;
    }
    r->controller = 0;
    r->switching = 0;
    r->status = 0;
    r->iterations = fake_iterations(ws->k++);
}
void fake_step(fake_workspace *ws, const fake_real x[6], const fake_real x_ref[6], fake_result *r)
{
    fake_step_thrust(ws, x, x_ref, 1, r);
}
"""
_FAKE_DATA = """#include "fake.h"
const fake_real fake_K[3][6] = {{1, 0, 0, 0.25, 0, 0}, {0, 2, 0, 0, 0.5, 0}, {0, 0, 3, 0, 0, 0.75}};
"""
_FAKE_ITER = """#include "fake.h"
int fake_iterations(long k) { return (int)(k % 7); }
"""


@needs_qemu
@pytest.mark.slow
@pytest.mark.parametrize("target", ["m7", "m4"])
def test_a_library_without_malloc_plugs_in_and_reports_no_heap(tmp_path, target):
    single = toolchain.TARGETS[target].precision == "single"
    lib = tmp_path / "fake"
    lib.mkdir()
    (lib / "fake.h").write_text(_FAKE_H.format(single=int(single), real="float" if single else "double"))
    (lib / "fake_data.c").write_text(_FAKE_DATA + _FAKE_ITER)
    for name, text in (("fake.c", _FAKE_C),):
        (lib / name).write_text(text)
    build = toolchain.build_harness(lib, "fake", target, tmp_path / "build")
    rng = np.random.default_rng(0)
    x, x_ref = rng.normal(size=(40, 6)), rng.normal(size=(40, 6))
    thrust, no_thrust = rng.uniform(1, 10, 40), np.arange(40) % 4 == 0
    out = qemu.run_build(build, x, x_ref, thrust, no_thrust=no_thrust)
    real = np.float32 if single else np.float64
    xs, rs, ts = (np.asarray(v, real) for v in (x, x_ref, thrust))
    K = np.array([[1, 0, 0, 0.25, 0, 0], [0, 2, 0, 0, 0.5, 0], [0, 0, 3, 0, 0, 0.75]], real)
    for k in range(40):                                        # the C loop's order, no FMA
        t = real(1) if no_thrust[k] else ts[k]
        for i in range(3):
            acc = real(0)
            for j in range(6):
                acc = real(acc + K[i, j] * real(xs[k, j] - rs[k, j]))
            assert out["u"][k, i] == real(real(-acc) * t), (k, i)
    assert out["iterations"].tolist() == [k % 7 for k in range(40)]
    s = out["summary"]
    assert s["heap_used"] == 0 and s["init_status"] == 0
    nm = toolchain.find_tools()["nm"]
    symbols = subprocess.run([nm, str(build.elf)], capture_output=True, text=True, check=True).stdout.split()
    assert "malloc" not in symbols and "_malloc_r" not in symbols and "_sbrk" not in symbols
    fp = toolchain.footprint(build)
    assert fp["by_role"]["workspace"]["bss"] == s["workspace_bytes"]


@needs_qemu
@pytest.mark.slow
def test_the_floor_is_the_unconstrained_plan_and_the_step_does_at_least_its_work(builds, bank, tmp_path):
    """floor.c's torque is the first move of K e (numpy, from the runtime's K of controller 0);
    at hover no row is active, and the exported step's count is above the floor's."""
    from bankc.runtime import MMPC

    x, x_ref, thrust, no_thrust = qemu.hover_trace(bank, 20)
    fl = qemu.run_build(qemu.floor_build(bank, "m7", tmp_path), x, x_ref, thrust, no_thrust=no_thrust)
    K = MMPC(bank, mode="moves").workspaces[0].K
    np.testing.assert_allclose(fl["u"], (x - x_ref) @ K[:3].T, rtol=0, atol=1e-12)
    assert (fl["status"] == 0).all()   # every bound and rotor row holds
    step = qemu.run_build(builds["m7"], x, x_ref, thrust, no_thrust=no_thrust)
    assert (step["iterations"] == 0).all()
    assert np.median(step["instructions"]) > np.median(fl["instructions"]) > 0
