"""The distributions of this tree as a user gets them, for the install tests.

:func:`tree_copy` copies the tree without its caches and build output, so that a build writes
nothing into the checkout; :func:`build_dists` runs ``python -m build`` (the sdist, then the
wheel from it); :func:`runtime_modules` is what bankc-runtime ships of ``bankc`` itself.
:func:`fresh_venv` creates a venv holding one wheel and its dependencies, nothing else; the
dependencies' wheels are kept in a folder the caller names (pytest's cache folder in the
install tests), fetched from the index the first time, so later runs install offline.
:func:`clean_env` is this environment without ``PYTHONPATH``, so that nothing of this tree
looks installed to a process started with it.
"""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: What a checkout holds that is not source: never copied by :func:`tree_copy`.
NOT_SOURCE = (".git", "__pycache__", "*.egg-info", "build", "dist", ".pytest_cache",
              ".hypothesis", ".ruff_cache")


def clean_env() -> dict:
    """This environment without PYTHONPATH: nothing of this tree may look installed."""
    return {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


def pip(*args, check=True) -> subprocess.CompletedProcess:
    """This interpreter's pip; a failure raises with pip's output when ``check``."""
    res = subprocess.run([sys.executable, "-m", "pip", *map(str, args)], capture_output=True,
                         text=True, env=clean_env())
    if check and res.returncode != 0:
        raise AssertionError(f"pip {' '.join(map(str, args))} failed:\n{res.stdout}\n{res.stderr}")
    return res


def pip_has_python_option() -> bool:
    """pip >= 22.3 installs into another interpreter (``pip --python``)."""
    version = pip("--version").stdout.split()[1]
    return tuple(int(x) for x in version.split(".")[:2]) >= (22, 3)


def venv_python(venv: Path) -> Path:
    return venv / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def venv_script(venv: Path, name: str) -> Path:
    """A console script the venv's installs put on its PATH (``bin/bankc``)."""
    return venv / ("Scripts" if os.name == "nt" else "bin") / (name + (".exe" if os.name == "nt" else ""))


def wheel_house(request, tmp_path_factory, name: str) -> Path:
    """The folder ``name`` of pytest's cache (a fresh temporary one under
    ``-p no:cacheprovider``) that keeps the dependencies' wheels between runs."""
    cache = getattr(request.config, "cache", None)
    return Path(cache.mkdir(name)) if cache is not None else Path(tmp_path_factory.mktemp(name))


def fresh_venv(venv: Path, wheel: Path, house: Path) -> Path:
    """Create a venv at ``venv`` holding ``wheel`` and its dependencies; return its python.

    The dependencies come from ``house`` when it has them all (offline), otherwise they are
    downloaded into it first. ``wheel`` itself is never kept there: it is built fresh each run.
    With pip >= 22.3 this interpreter's pip installs into the venv, which then has no pip.
    """
    lean = pip_has_python_option()
    subprocess.run([sys.executable, "-m", "venv", *(["--without-pip"] if lean else []), venv],
                   check=True)
    python = venv_python(venv)

    def install(*args, check=True):
        if lean:
            return pip("--python", python, *args, check=check)
        res = subprocess.run([python, "-m", "pip", *map(str, args)], capture_output=True,
                             text=True, env=clean_env())
        assert res.returncode == 0 or not check, res.stdout + res.stderr
        return res

    offline = ("install", "--no-index", "--find-links", house, wheel)
    if install(*offline, check=False).returncode != 0:
        pip("download", "-d", house, wheel)  # the dependencies' wheels, once
        (house / wheel.name).unlink(missing_ok=True)
        install(*offline)
    return python


def tree_copy(dst: Path) -> Path:
    """This tree at ``dst`` without :data:`NOT_SOURCE` (links kept as links); returns ``dst``.

    A build in the checkout would leave its ``*.egg-info`` there, which every interpreter
    started in that folder then reads as an installed distribution.
    """
    shutil.copytree(ROOT, dst, symlinks=True, ignore=shutil.ignore_patterns(*NOT_SOURCE))
    return dst


def build_dists(project: Path, out: Path) -> tuple[Path, Path]:
    """``python -m build`` of ``project`` into ``out``: (sdist, wheel), the wheel built from
    the unpacked sdist, as ``build`` does by default."""
    res = subprocess.run([sys.executable, "-m", "build", "--outdir", out, project],
                         capture_output=True, text=True, env=clean_env())
    if res.returncode != 0:
        raise AssertionError(f"python -m build {project} failed:\n{res.stdout[-4000:]}\n{res.stderr}")
    return next(out.glob("*.tar.gz")), next(out.glob("*.whl"))


def runtime_modules() -> tuple[str, ...]:
    """RUNTIME_MODULES of runtime/setup.py (what bankc-runtime ships of ``bankc`` itself), read
    without running setup()."""
    tree = ast.parse((ROOT / "runtime" / "setup.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and node.targets[0].id == "RUNTIME_MODULES":
            return ast.literal_eval(node.value)
    raise AssertionError("runtime/setup.py defines no RUNTIME_MODULES")
