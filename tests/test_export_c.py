"""The generated C library itself: it compiles under -std=c99 -Wall -Wextra -Werror -pedantic
(and -Wdouble-promotion in single precision), runs under AddressSanitizer +
UndefinedBehaviorSanitizer, two banks (double and single precision) link into one program and
step with the Python runtime's results, nothing allocates, every external symbol carries the
prefix, init refuses corrupted data and bad settings, and the README example is the one
compiled here. Skipped, with the reason, without a C compiler."""

from __future__ import annotations

import math
import re
import shutil
import subprocess

import numpy as np
import pytest
from stress import export_equality as eq

from bankc.export import build, export_bank
from bankc.export.readme import example
from bankc.runtime import MMPC, load_bank

pytestmark = pytest.mark.slow
ROOT = eq.ROOT


@pytest.fixture(scope="module")
def cc():
    compiler = build.find_compiler()
    if compiler is None:
        pytest.skip("no C compiler (cc, gcc, clang or $CC)")
    return compiler


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    """tuned.h5 in double precision (prefix tuned), paper.h5 in single (prefix paper), both
    in mode "moves" (their stored mode "models" is the Python runtime's only)."""
    root = tmp_path_factory.mktemp("exports")
    return {name: export_bank(ROOT / "banks" / f"{name}.h5", root / name, precision=prec,
                              prefix=name, mode="moves")
            for name, prec in (("tuned", "double"), ("paper", "single"))}


def _run(cmd, **kw):
    res = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=600, **kw)
    assert res.returncode == 0, (res.stdout[-2000:], res.stderr[-4000:])
    return res.stdout


def test_strict_build_and_the_readme_example_give_the_python_runtimes_torques(cc, exports, tmp_path):
    ex = exports["tuned"]
    d = ex.directory
    exe = tmp_path / "example"
    build.compile_program([d / "example.c", *build.library_sources(d, "tuned")], exe,
                          flags=[*build.STRICT, *build.OPT], compiler=cc)
    lines = _run([exe]).splitlines()
    bank = load_bank(ROOT / "banks" / "tuned.h5")
    ctl = MMPC(bank, mode="moves")
    x = np.array([0.05, -0.03, 0.10, 0.0, 0.0, 0.0])  # as example.c
    assert len(lines) == 5
    for k, line in enumerate(lines):
        r = ctl.step(x, np.zeros(6), bank.hover_thrust)
        m = re.search(r"u = (\S+) (\S+) (\S+) N\*m, controller (\d+), (\w+)", line)
        np.testing.assert_allclose([float(v) for v in m.groups()[:3]], r.u, rtol=0, atol=2e-9)
        assert (int(m.group(4)), m.group(5)) == (r.controller, r.status.name)
        x[0] *= 0.9
        x[3] = -0.5 * x[0]
    readme = (d / "README.md").read_text()
    block = re.search(r"```c\n(.*?)```", readme, re.S).group(1)
    assert block == (d / "example.c").read_text() == example("tuned")


def _sequence(bank, steps: int, seed: int):
    gen = eq.Inputs(bank, seed)
    seq = []
    for _ in range(steps):
        _, x, ref, thrust, _ = gen.draw()
        ref = np.concatenate([ref, np.zeros(3)]) if ref.size == 3 else ref
        seq.append((x, ref, thrust))
    return seq


def _c(v: float) -> str:
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "-INFINITY"
    return repr(float(v))


_DRIVER = r"""
#include <float.h>
#include <math.h>
#include <stdio.h>
#include "tuned.h"
#include "paper.h"
static const double input[][14] = {
%(rows)s
};
static tuned_workspace wt;
static paper_workspace wp;
static float to_float(double v) { return v > FLT_MAX ? INFINITY : (v < -FLT_MAX ? -INFINITY : (float)v); }
int main(void)
{
    tuned_settings st; paper_settings sp; tuned_result rt; paper_result rp;
    size_t k; int i;
    tuned_default_settings(&st);
    paper_default_settings(&sp);
    if (tuned_init(&wt, &st) != 0 || paper_init(&wp, &sp) != 0) return 1;
    for (k = 0; k < sizeof input / sizeof input[0]; k++) {
        const double *in = input[k];
        float xf[6], rf[6];
        for (i = 0; i < 6; i++) { xf[i] = to_float(in[i]); rf[i] = to_float(in[6 + i]); }
        if (in[13] != 0) {
            tuned_step_thrust(&wt, in, in + 6, in[12], &rt);
            paper_step_thrust(&wp, xf, rf, to_float(in[12]), &rp);
        } else {
            tuned_step(&wt, in, in + 6, &rt);
            paper_step(&wp, xf, rf, &rp);
        }
        printf("%%.17g %%.17g %%.17g %%d %%d %%.9g %%.9g %%.9g %%d\n", rt.u[0], rt.u[1], rt.u[2],
               rt.status, rt.controller, rp.u[0], rp.u[1], rp.u[2], rp.status);
    }
    return 0;
}
"""


def _sanitizer_flags(cc, tmp_path) -> list:
    probe = tmp_path / "probe.c"
    probe.write_text("int main(void) { return 0; }\n")
    flags = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer"]
    try:
        build.compile_program([probe], tmp_path / "probe", flags=flags, compiler=cc)
        _run([tmp_path / "probe"])
    except (build.CompileError, AssertionError):
        pytest.skip(f"{cc} cannot build and run with -fsanitize=address,undefined here")
    return flags


def test_two_banks_in_one_program_under_sanitizers(cc, exports, tmp_path):
    """tuned (double) and paper (single) link into one program built with -Werror and
    ASan + UBSan, and step 800 hostile and ordinary inputs with and without thrust: tuned's
    results are the Python runtime's, paper's torques finite and inside its bounds."""
    flags = _sanitizer_flags(cc, tmp_path)
    tuned, paper = (load_bank(ROOT / "banks" / f"{n}.h5") for n in ("tuned", "paper"))
    seq = _sequence(tuned, 800, seed=5)
    rows = ",\n".join("    {" + ", ".join(_c(v) for v in [*x, *ref, thrust or 0.0, thrust is not None])
                      + "}" for x, ref, thrust in seq)
    driver = tmp_path / "driver.c"
    driver.write_text(_DRIVER % {"rows": rows})
    dirs = [exports[n].directory for n in ("tuned", "paper")]
    sources = [driver, *build.library_sources(dirs[0], "tuned"), *build.library_sources(dirs[1], "paper")]
    exe = tmp_path / "driver"
    build.compile_program(sources, exe, flags=[*build.STRICT, "-O0", "-g", *flags,
                                               *(f"-I{d}" for d in dirs)], compiler=cc)
    out = _run([exe], env={"ASAN_OPTIONS": "detect_leaks=1", "UBSAN_OPTIONS": "halt_on_error=1",
                           "PATH": "/usr/bin:/bin"}).splitlines()
    assert len(out) == len(seq)
    py = MMPC(tuned, mode="moves")
    for (x, ref, thrust), line in zip(seq, out):
        f = line.split()
        r = py.step(x, ref, thrust)
        assert (int(f[3]), int(f[4])) == (int(r.status), r.controller)
        rates = np.abs(x[3:] - ref[3:])
        scale = max(1.0, float(np.max(rates)) / eq.RATE_SCALE) if np.all(np.isfinite(rates)) else 1.0
        np.testing.assert_allclose([float(v) for v in f[:3]], r.u, rtol=0, atol=1e-9 * scale)
        up = np.array([float(v) for v in f[5:8]])
        assert np.all(np.isfinite(up)) and np.all(np.abs(up) <= paper.u_max * (1 + 1e-6))


def test_every_external_symbol_carries_the_prefix(cc, exports, tmp_path):
    """nm of the two objects: every defined external symbol starts with ``tuned_``."""
    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("no nm (binutils)")
    d = exports["tuned"].directory
    for s in build.library_sources(d, "tuned"):
        obj = build.compile_object(s, tmp_path / (s.stem + ".o"), flags=["-O0"], compiler=cc)
        out = _run([nm, "-g", "--defined-only", obj])
        defined = {ln.split()[-1] for ln in out.splitlines() if len(ln.split()) == 3}
        assert defined and all(n.startswith("tuned_") for n in defined), sorted(defined)[:10]


def test_nothing_allocates_and_the_footprint_is_measured(cc, exports):
    for ex in exports.values():
        m = build.measure_footprint(ex.directory, ex.prefix, compiler=cc, opt=["-O0"])
        assert m["allocators"] == [] and m["workspace_bytes"] > 0
    assert exports["paper"].data_bytes < exports["tuned"].data_bytes  # float halves the data


def test_single_precision_has_no_double_in_it(cc, exports, tmp_path):
    """-Wdouble-promotion: no float is promoted to double anywhere in the step (on a
    Cortex-M4F every double is a library call)."""
    d = exports["paper"].directory
    for s in build.library_sources(d, "paper"):
        build.compile_object(s, tmp_path / (s.stem + ".o"),
                             flags=[*build.STRICT[1:], "-O2", "-Wdouble-promotion"], compiler=cc)


_INIT = r"""
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "tuned.h"
static tuned_workspace ws;
int main(int argc, char **argv)
{
    tuned_settings s;
    tuned_default_settings(&s);
    if (argc > 1 && !strcmp(argv[1], "lam")) s.lam = (tuned_real)atof(argv[2]);
    if (argc > 1 && !strcmp(argv[1], "mode")) s.mode = atoi(argv[2]);
    if (argc > 1 && !strcmp(argv[1], "hysteresis")) s.hysteresis = (tuned_real)atof(argv[2]);
    if (argc > 1 && !strcmp(argv[1], "primal_tol")) s.primal_tol = (tuned_real)atof(argv[2]);
    if (argc > 1 && !strcmp(argv[1], "zero_tol")) s.zero_tol = (tuned_real)atof(argv[2]);
    if (argc > 1 && !strcmp(argv[1], "iter_limit")) s.iter_limit = atoi(argv[2]);
    printf("%d\n", tuned_init(&ws, &s));
    return 0;
}
"""


@pytest.mark.parametrize("name,value,code", [
    (None, None, 0), ("lam", "1.5", -2), ("lam", "nan", -2), ("lam", "-0.1", -2),
    ("mode", "1", -3), ("mode", "7", -3), ("mode", "-1", -3),
    ("hysteresis", "1e300", -4), ("hysteresis", "-1", -4), ("hysteresis", "nan", -4), ("hysteresis", "inf", -4),
    ("primal_tol", "nan", -5), ("primal_tol", "0", -5), ("primal_tol", "2", -5),
    ("zero_tol", "nan", -6), ("zero_tol", "-1", -6), ("zero_tol", "1e-3", -6),
    ("iter_limit", "-5", -7), ("iter_limit", "100001", -7), ("iter_limit", "0", 0), ("iter_limit", "7", 0),
])
def test_init_refuses_every_bad_setting_with_its_code(cc, exports, tmp_path, name, value, code):
    d = exports["tuned"].directory
    prog = tmp_path / "init.c"
    prog.write_text(_INIT.replace("#include <math.h>", "#include <math.h>\n#include <stdlib.h>"))
    exe = tmp_path / "init"
    build.compile_program([prog, *build.library_sources(d, "tuned")], exe, flags=["-std=c99", "-O1", f"-I{d}"],
                          compiler=cc)
    out = _run([exe] + ([name, value] if name else []))
    assert int(out.strip()) == code


def test_init_refuses_corrupted_data(cc, exports, tmp_path):
    """A flipped bit in any const array (a corrupted flash image, a patched binary) is
    BKC_INIT_BAD_DATA: the library checks the CRC-32 of its data before anything else."""
    d = exports["tuned"].directory
    data = (d / "tuned_data.c").read_text()
    exe_ok = tmp_path / "ok"
    prog = tmp_path / "init.c"
    prog.write_text(_INIT.replace("#include <math.h>", "#include <math.h>\n#include <stdlib.h>"))
    build.compile_program([prog, *build.library_sources(d, "tuned")], exe_ok, flags=["-std=c99", f"-I{d}"],
                          compiler=cc)
    assert int(_run([exe_ok]).strip()) == 0
    rng = np.random.default_rng(3)
    numbers = list(re.finditer(r"(?<![\w.])-?\d+\.\d+(?:e-?\d+)?", data))
    for trial in range(3):
        m = numbers[int(rng.integers(len(numbers)))]
        bad = data[:m.start()] + repr(float(m.group()) * (1 + 1e-12) + 1e-300) + data[m.end():]
        (tmp_path / "tuned_data.c").write_text(bad)
        exe = tmp_path / f"bad{trial}"
        build.compile_program([prog, d / "tuned.c", tmp_path / "tuned_data.c"], exe,
                              flags=["-std=c99", f"-I{d}"], compiler=cc)
        assert int(_run([exe]).strip()) == -1
