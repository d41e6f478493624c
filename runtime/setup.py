"""Build hooks of bankc-runtime: where the modules lie, which of ``bankc``'s own ship, and an
sdist that holds them.

The modules lie in the repository's ``bankc/`` beside this folder (``..``; one source tree for
both distributions). An sdist cannot hold files outside its root, so :class:`SdistWithModules`
copies them into it as ``bankc/...``, and a build from the unpacked sdist (recognised by its
``PKG-INFO``) takes them from there: ``python -m build runtime`` builds the wheel from the sdist.

setuptools ships every module of a listed package; ``bankc`` must be listed (its ``py.typed``
is package data, and package data belongs to listed packages), so :class:`RuntimeModulesOnly`
drops the compiler's modules (``gap``, ``inspect``, ``__main__``, ...). Everything else is in
pyproject.toml.
"""

import os
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.command.sdist import sdist

#: Modules of the top-level ``bankc`` package that ``import bankc.runtime`` loads.
RUNTIME_MODULES = ("__init__", "_version", "errors", "format", "mpc", "quadrotor")

#: Where ``bankc/`` lies: beside this file in an unpacked sdist, in the parent in the repository.
SOURCE = "." if (Path(__file__).resolve().parent / "PKG-INFO").is_file() else ".."


class RuntimeModulesOnly(build_py):
    def find_package_modules(self, package, package_dir):
        modules = super().find_package_modules(package, package_dir)
        if package != "bankc":
            return modules
        return [m for m in modules if m[1] in RUNTIME_MODULES]


class SdistWithModules(sdist):
    """The files from ``../bankc`` go into the sdist as ``bankc/...``: setuptools would put
    them at ``../bankc`` of its release tree, outside the archive, into this folder."""

    def make_release_tree(self, base_dir, files):
        outside = [f for f in files if Path(f).parts[0] == ".."]
        super().make_release_tree(base_dir, [f for f in files if f not in outside])
        for f in outside:
            dest = os.path.join(base_dir, *Path(f).parts[1:])
            self.mkpath(os.path.dirname(dest))
            self.copy_file(f, dest)


# egg_info's metadata goes here, not to package-dir "..": a bankc_runtime.egg-info in the
# repository root would make every interpreter started there see bankc-runtime installed
setup(cmdclass={"build_py": RuntimeModulesOnly, "sdist": SdistWithModules},
      package_dir={"": SOURCE}, options={"egg_info": {"egg_base": "."}})
