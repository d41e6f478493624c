"""The distributions as a user gets them: ``python -m build`` makes the sdist of ``bankc`` (the
repository root) and of ``bankc-runtime`` (runtime/) and the wheel of each from its sdist;
``twine check --strict`` passes their metadata and README; each wheel holds every file its
package reads at run time. The bankc wheel, installed in a fresh venv with its dependencies
from the index and run from a folder outside the repository (so this tree cannot shadow the
install), prints its version, builds the embedded default config and flies the bank; that
build is the committed banks/paper.h5 but for round-off, as ``bankc diff --check`` (the check
the README offers) says with exit 0, and a bank of another threshold fails that check.

Slow: the builds fetch setuptools for their isolated environment and the venv fetches the
dependencies the first time (their wheels are kept in pytest's cache folder, so later runs
install offline); the venv's build is the 100-model SDP bank. One venv serves the module.
"""

from __future__ import annotations

import contextlib
import json
import re
import subprocess
import sys
import tarfile
import textwrap
import time
import zipfile
from pathlib import Path

import pytest

from helpers.dists import (
    ROOT,
    build_dists,
    clean_env,
    fresh_venv,
    runtime_modules,
    tree_copy,
    venv_python,
    venv_script,
    wheel_house,
)

pytestmark = pytest.mark.slow

VERSION = re.search(r'__version__ = "([^"]+)"', (ROOT / "bankc" / "_version.py").read_text()).group(1)
#: Files of the bankc package that it reads at run time (importlib.resources), not imports.
DATA_FILES = ("bankc/data/paper.toml", "bankc/data/build-config.schema.json",
              "bankc/export/c/bkc.c", "bankc/export/c/bkc.h", "bankc/export/c/example.c",
              "bankc/py.typed")
#: What every sdist holds beside the package: the wheel is built from these.
SDIST_MINIMUM = ("PKG-INFO", "pyproject.toml", "README.md", "LICENSE")
#: The committed bank of the embedded config (tests/test_golden_banks.py: the same config).
PAPER = ROOT / "banks" / "paper.h5"


def _package_files(folder: Path) -> set[str]:
    """Every file of the source package below ``folder`` (``bankc/...``), caches left out."""
    return {p.relative_to(ROOT).as_posix() for p in folder.rglob("*")
            if p.is_file() and "__pycache__" not in p.parts}


def _wheel_files(wheel: Path) -> set[str]:
    return {n for n in zipfile.ZipFile(wheel).namelist() if not n.endswith("/")}


def _sdist_files(sdist: Path) -> set[str]:
    """Member paths below the sdist's top folder (``name-version/``)."""
    with tarfile.open(sdist) as tar:
        return {m.name.split("/", 1)[1] for m in tar.getmembers() if m.isfile() and "/" in m.name}


def _run(args, cwd, timeout=900) -> subprocess.CompletedProcess:
    return subprocess.run([str(a) for a in args], capture_output=True, text=True, cwd=cwd,
                          env=clean_env(), timeout=timeout)


@pytest.fixture(scope="module")
def clock(request):
    """Seconds per stage of the module (and notes), printed at its end."""
    stages: dict[str, float | str] = {}
    start = time.perf_counter()
    yield stages
    stages["module total"] = time.perf_counter() - start
    line = "test_packaging: " + ", ".join(f"{k} {v:.1f} s" if isinstance(v, float) else f"{k}: {v}"
                                          for k, v in stages.items())
    capture = request.config.pluginmanager.get_plugin("capturemanager")  # None: -p no:capture
    with capture.global_and_fixture_disabled() if capture else contextlib.nullcontext():
        print(f"\n{line}", file=sys.stderr)


@pytest.fixture(scope="module")
def dists(tmp_path_factory, clock):
    """{"bankc": (sdist, wheel), "bankc-runtime": (sdist, wheel)}, built from a copy of the
    tree (a build leaves its egg-info in the source folder)."""
    t = time.perf_counter()
    tmp = tmp_path_factory.mktemp("dists")
    src = tree_copy(tmp / "src")
    out = {"bankc": build_dists(src, tmp / "bankc"),
           "bankc-runtime": build_dists(src / "runtime", tmp / "bankc-runtime")}
    clock["python -m build (2 sdists, 2 wheels)"] = time.perf_counter() - t
    return out


@pytest.fixture(scope="module")
def venv(tmp_path_factory, request, dists, clock):
    """A fresh venv holding the bankc wheel and its dependencies: its folder."""
    t = time.perf_counter()
    folder = tmp_path_factory.mktemp("bankc-venv") / "venv"
    fresh_venv(folder, dists["bankc"][1], wheel_house(request, tmp_path_factory, "bankc-wheels"))
    clock["venv + install"] = time.perf_counter() - t
    return folder


@pytest.fixture(scope="module")
def outside(tmp_path_factory):
    """The working folder of every command run in the venv: not inside the repository."""
    cwd = tmp_path_factory.mktemp("outside")
    assert not cwd.resolve().is_relative_to(ROOT)
    return cwd


@pytest.fixture(scope="module")
def built_bank(venv, outside, clock):
    """``bankc build -o bank.h5`` in the venv (the README's first command, after its
    ``pip install .``): the embedded paper config."""
    t = time.perf_counter()
    res = _run([venv_script(venv, "bankc"), "build", "-o", "bank.h5", "--jobs", "2"], outside)
    clock["bankc build (paper config)"] = time.perf_counter() - t
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return outside / "bank.h5"


# ---- the distributions ----------------------------------------------------------------------

def test_twine_check_strict_passes_every_distribution(dists):
    files = [f for pair in dists.values() for f in pair]
    res = subprocess.run([sys.executable, "-m", "twine", "check", "--strict", *map(str, files)],
                         capture_output=True, text=True, env=clean_env())
    assert res.returncode == 0, res.stdout + res.stderr
    assert res.stdout.count("PASSED") == 4, res.stdout


def test_the_bankc_wheel_holds_every_file_of_the_package(dists):
    """Every module and every file the package reads at run time (the embedded config and its
    schema, the C export's sources, py.typed), the licence, and the entry points."""
    wheel = dists["bankc"][1]
    assert wheel.name == f"bankc-{VERSION}-py3-none-any.whl"
    names = _wheel_files(wheel)
    package = {n for n in names if n.startswith("bankc/")}
    assert package == _package_files(ROOT / "bankc"), sorted(package ^ _package_files(ROOT / "bankc"))
    missing = [f for f in DATA_FILES if f not in names]
    assert not missing, f"the wheel misses {missing}: add them to [tool.setuptools.package-data]"
    assert {"bankc/cli/__init__.py", "bankc/cli/build.py", "bankc/__main__.py"} <= names
    info = f"bankc-{VERSION}.dist-info"
    assert f"{info}/licenses/LICENSE" in names
    entry_points = zipfile.ZipFile(wheel).read(f"{info}/entry_points.txt").decode()
    assert "bankc = bankc.__main__:main" in entry_points
    assert "c = bankc.export.cbackend:CMMPC" in entry_points


def test_the_runtime_wheel_holds_the_runtime_and_what_it_imports_of_bankc(dists):
    sdist, wheel = dists["bankc-runtime"]
    assert wheel.name == f"bankc_runtime-{VERSION}-py3-none-any.whl"
    expected = (_package_files(ROOT / "bankc" / "runtime") | {"bankc/py.typed"}
                | {f"bankc/{m}.py" for m in runtime_modules()})
    names = _wheel_files(wheel)
    assert {n for n in names if n.startswith("bankc/")} == expected
    assert f"bankc_runtime-{VERSION}.dist-info/licenses/LICENSE" in names
    # the wheel was built from the sdist: the sdist holds the same modules
    assert {n for n in _sdist_files(sdist) if n.startswith("bankc/")} == expected


@pytest.mark.parametrize("name, extra", [("bankc", ()), ("bankc-runtime", ("setup.py",))])
def test_each_sdist_holds_the_project_files(dists, name, extra):
    sdist = dists[name][0]
    assert sdist.name == f"{name.replace('-', '_')}-{VERSION}.tar.gz"
    files = _sdist_files(sdist)
    missing = [f for f in (*SDIST_MINIMUM, *extra) if f not in files]
    assert not missing, f"{sdist.name} misses {missing}"
    readme = ROOT / ("README.md" if name == "bankc" else "runtime/README.md")
    with tarfile.open(sdist) as tar:
        top = tar.getnames()[0].split("/")[0]
        assert tar.extractfile(f"{top}/README.md").read() == readme.read_bytes()
        assert tar.extractfile(f"{top}/LICENSE").read() == (ROOT / "LICENSE").read_bytes()


# ---- the bankc wheel installed -------------------------------------------------------------

def test_the_installed_cli_prints_its_version(venv, outside):
    res = _run([venv_script(venv, "bankc"), "--version"], outside)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith(f"bankc {VERSION} (bank format "), res.stdout


def test_the_installed_bankc_builds_the_embedded_config_and_flies_it(venv, outside, built_bank):
    """A few MMPC steps from bankc.runtime of the install on the bank it built: finite torques
    inside the box, status OK."""
    code = textwrap.dedent("""
        import importlib.metadata as md, json, sys
        import numpy as np
        import bankc, bankc.runtime as rt

        bank = rt.load_bank(sys.argv[1])
        ctl = rt.MMPC(bank)
        x = np.radians([10.0, -5.0, 3.0, 0.0, 0.0, 0.0])
        statuses, finite, over = [], True, 0.0
        for k in range(25):                             # 0.1 s at Ts = 4 ms
            res = ctl.step(x, np.zeros(3), bank.hover_thrust)
            statuses.append(res.status.name)
            finite = finite and bool(np.all(np.isfinite(res.u)))
            over = max(over, float(np.max(np.abs(res.u) - bank.u_max)))
            c = res.controller                          # plant: the model of the controller in use
            x = bank.A[c] @ x + bank.B[c] @ res.u
        print(json.dumps({
            "bankc_file": bankc.__file__, "prefix": sys.prefix, "statuses": sorted(set(statuses)),
            "finite": finite, "over_bound": over, "version": md.version("bankc"),
            "backends": sorted(e.name for e in md.entry_points(group="bankc.backends")),
        }))
    """)
    res = _run([venv_python(venv), "-I", "-c", code, built_bank], outside)
    assert res.returncode == 0, res.stderr
    r = json.loads(res.stdout)
    assert Path(r["bankc_file"]).is_relative_to(r["prefix"])  # the installed copy, not this tree
    assert r["version"] == VERSION and r["backends"] == ["c"]
    assert r["statuses"] == ["OK"] and r["finite"] and r["over_bound"] <= 1e-9


# ---- what a rebuild reproduces ----------------------------------------------------------------

def test_the_venv_s_build_is_the_committed_paper_bank_as_diff_check_says(venv, outside, built_bank, clock):
    """The README's check, from the install: exit 0 against banks/paper.h5. The digests may
    differ (other library versions than the committed build's); the report says whether."""
    bankc = venv_script(venv, "bankc")
    res = _run([bankc, "diff", PAPER, built_bank, "--check", "--json"], outside)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]
    d = json.loads(res.stdout)
    assert d["check"]["equal"] and d["config"] == {"changed": {}, "only_a": {}, "only_b": {}}
    assert d["representatives"]["removed_deg"] == d["representatives"]["added_deg"] == []
    clock["paper rebuild"] = ("same content digest" if d["identical_content"] else
                              f"digest differs, largest gap difference {d['gap']['max_abs_difference']:.2g}")
    text = _run([bankc, "diff", PAPER, built_bank, "--check"], outside)
    assert text.returncode == 0 and "check       equal within tolerance" in text.stdout, text.stdout


def test_a_bank_of_another_threshold_fails_diff_check(venv, outside, clock):
    """A real difference: the paper config at threshold 0.25 (Hamiltonian gaps, for time):
    exit 1, naming the config and the representatives."""
    bankc = venv_script(venv, "bankc")
    t = time.perf_counter()
    built = _run([bankc, "build", "-o", "other.h5", "--threshold", "0.25", "--solver", "hamiltonian",
                  "--jobs", "2"], outside)
    clock["bankc build (threshold 0.25)"] = time.perf_counter() - t
    assert built.returncode == 0, built.stderr[-3000:]
    res = _run([bankc, "diff", PAPER, "other.h5", "--check", "--json", "--top", "100"], outside)
    assert res.returncode == 1, res.stdout[-3000:] + res.stderr[-2000:]
    d = json.loads(res.stdout)
    assert d["config"]["changed"] == {"gap.solver": ["sdp", "hamiltonian"], "gap.threshold": [0.2, 0.25]}
    paths = [x["path"] for x in d["check"]["differences"]]
    assert {"/provenance/config_toml", "/gap@threshold", "/reduction/representatives"} <= set(paths)
    text = _run([bankc, "diff", PAPER, "other.h5", "--check"], outside)
    assert text.returncode == 1 and "check       NOT EQUAL" in text.stdout, text.stdout
