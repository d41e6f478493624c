"""The runtime-only distribution (runtime/pyproject.toml, ``bankc-runtime``): what it ships is
what the flight runtime imports, its dependencies are the root's runtime ones, and installed
alone in a fresh venv (no cvxpy, scipy, python-control, typer) it loads and flies a
committed bank."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib

from helpers.dists import clean_env, fresh_venv, pip, runtime_modules, tree_copy, wheel_house

ROOT = Path(__file__).resolve().parents[1]
RUNTIME = ROOT / "runtime"
BANK = ROOT / "banks" / "tuned.h5"
#: The offline side's dependencies (and the CLI's): none may reach a runtime-only install.
HEAVY = ("cvxpy", "scipy", "control", "typer", "clarabel", "jsonschema", "matplotlib", "casadi")

_FLY_CODE = """
import sys
import numpy as np
import bankc.runtime as rt
bank = rt.load_bank(sys.argv[1])
ctl = rt.MMPC(bank)
ctl.step(np.zeros(6), np.zeros(3))
"""


def _dist_name(requirement: str) -> str:
    return re.match(r"[A-Za-z0-9_.\-]+", requirement).group(0).lower()


def _pyproject(path: Path) -> dict:
    return tomllib.loads(path.read_text())


def _imported_by_the_runtime() -> tuple[list[str], set[str]]:
    """(bankc modules, top-level modules) in sys.modules after loading and stepping a bank in
    a fresh interpreter."""
    code = _FLY_CODE + "print(__import__('json').dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code, str(BANK)], capture_output=True, text=True,
                         check=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    names = json.loads(out.stdout)
    return sorted(n for n in names if n.split(".")[0] == "bankc"), {n.split(".")[0] for n in names}


# ---- fast: the distribution's definition against the code ----------------------------------

def test_the_shipped_modules_are_what_the_runtime_imports():
    bankc_modules, _ = _imported_by_the_runtime()
    cfg = _pyproject(RUNTIME / "pyproject.toml")["tool"]["setuptools"]
    assert cfg["packages"] == ["bankc", "bankc.runtime"]
    top = sorted("bankc" if m == "__init__" else f"bankc.{m}" for m in runtime_modules())
    whole = sorted(f"bankc.runtime.{p.stem}".removesuffix(".__init__")
                   for p in (ROOT / "bankc" / "runtime").glob("*.py"))
    missing = sorted(set(bankc_modules) - set(top) - set(whole))
    assert not missing, (f"bankc.runtime now imports {missing}: add them to RUNTIME_MODULES in "
                         "runtime/setup.py")
    assert sorted(set(top) | set(whole)) == bankc_modules  # and nothing the runtime does not need


def test_the_dependencies_are_the_roots_runtime_ones():
    """Every requirement of bankc-runtime is written as in the root pyproject, and they are
    exactly the root's requirements whose module the flight runtime imports."""
    root = _pyproject(ROOT / "pyproject.toml")["project"]["dependencies"]
    runtime = _pyproject(RUNTIME / "pyproject.toml")["project"]
    assert set(runtime["dependencies"]) <= set(root)
    _, top = _imported_by_the_runtime()
    assert {_dist_name(r) for r in runtime["dependencies"]} == {_dist_name(r) for r in root} & top
    assert not top & set(HEAVY)
    assert runtime["license"] == _pyproject(ROOT / "pyproject.toml")["project"]["license"]
    assert (RUNTIME / "LICENSE").read_text() == (ROOT / "LICENSE").read_text()


# ---- slow: a real venv ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def runtime_venv(tmp_path_factory, request):
    """A venv holding bankc-runtime built from this tree and its dependencies, nothing else
    (helpers.dists; the dependencies' wheels are kept in pytest's cache folder between runs)."""
    tmp = tmp_path_factory.mktemp("runtime-only")
    # from a copy: pip wheel leaves build/ and egg-info in runtime/, and a later build there
    # would ship what build/lib still holds
    pip("wheel", "--no-deps", "-w", tmp / "dist", tree_copy(tmp / "src") / "runtime")
    wheel = next((tmp / "dist").glob("bankc_runtime-*.whl"))
    house = wheel_house(request, tmp_path_factory, "runtime-only-wheels")
    return fresh_venv(tmp / "venv", wheel, house), wheel


def test_the_wheel_holds_the_runtime_and_nothing_of_the_compiler(runtime_venv):
    _, wheel = runtime_venv
    names = zipfile.ZipFile(wheel).namelist()
    modules = sorted(n[:-3].replace("/", ".").removesuffix(".__init__") for n in names if n.endswith(".py"))
    assert modules == _imported_by_the_runtime()[0]
    assert "bankc/py.typed" in names
    assert any(n.endswith("licenses/LICENSE") for n in names)


def test_a_runtime_only_venv_flies_a_committed_bank(runtime_venv, tmp_path):
    python, _ = runtime_venv
    code = textwrap.dedent("""
        import importlib.metadata as md, importlib.util, json, sys
        import numpy as np
        import bankc, bankc.runtime as rt

        bank = rt.load_bank(sys.argv[1])
        ctl = rt.MMPC(bank)
        x = np.radians([20.0, -10.0, 5.0, 0.0, 0.0, 0.0])
        ref = np.zeros(3)
        steps, bad, switches, worst_u = 500, [], 0, 0.0       # 2 s at Ts = 4 ms
        for k in range(steps):
            res = ctl.step(x, ref)
            if res.status is not rt.Status.OK:
                bad.append(str(res.status))
            switches += res.switching
            worst_u = max(worst_u, float(np.max(np.abs(res.u) - bank.u_max)))
            c = res.controller                      # plant: the model of the controller in use
            x = bank.A[c] @ x + bank.B[c] @ res.u
        print(json.dumps({
            "bankc_file": bankc.__file__, "prefix": sys.prefix,
            "final_deg": np.degrees(x[:3]).tolist(), "bad": bad, "switches": switches,
            "worst_u_over_bound": worst_u,
            "heavy_loaded": sorted(m for m in sys.argv[2:] if m in sys.modules),
            "heavy_installed": sorted(m for m in sys.argv[2:] if importlib.util.find_spec(m)),
            "compiler_installed": importlib.util.find_spec("bankc.compile") is not None,
            "distributions": sorted(d.metadata["Name"].lower() for d in md.distributions()),
        }))
    """)
    out = subprocess.run([python, "-I", "-c", code, str(BANK), *HEAVY], capture_output=True,
                         text=True, cwd=tmp_path, env=clean_env())
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    assert Path(r["bankc_file"]).is_relative_to(r["prefix"])  # the installed copy, not this tree
    assert r["heavy_loaded"] == [] and r["heavy_installed"] == [] and not r["compiler_installed"]
    requires = _pyproject(RUNTIME / "pyproject.toml")["project"]["dependencies"]
    assert set(r["distributions"]) == {"bankc-runtime"} | {_dist_name(q) for q in requires}
    # the closed loop settles from (20, -10, 5) deg on the level reference, switching on the way
    assert r["bad"] == [] and r["switches"] >= 1
    assert max(abs(a) for a in r["final_deg"]) < 0.5, r["final_deg"]
    assert r["worst_u_over_bound"] <= 1e-9
