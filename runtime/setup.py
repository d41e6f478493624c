"""Build hook of bankc-runtime: of the ``bankc`` package itself, ship the runtime's modules only.

setuptools ships every module of a listed package; ``bankc`` must be listed (its ``py.typed``
is package data, and package data belongs to listed packages), so this filter drops the
compiler's modules (``gap``, ``inspect``, ``__main__``, ...). Everything else is in
pyproject.toml.
"""

from setuptools import setup
from setuptools.command.build_py import build_py

#: Modules of the top-level ``bankc`` package that ``import bankc.runtime`` loads.
RUNTIME_MODULES = ("__init__", "_version", "errors", "format", "mpc", "quadrotor")


class RuntimeModulesOnly(build_py):
    def find_package_modules(self, package, package_dir):
        modules = super().find_package_modules(package, package_dir)
        if package != "bankc":
            return modules
        return [m for m in modules if m[1] in RUNTIME_MODULES]


# egg_info's metadata goes here, not to package-dir "..": a bankc_runtime.egg-info in the
# repository root would make every interpreter started there see bankc-runtime installed
setup(cmdclass={"build_py": RuntimeModulesOnly}, options={"egg_info": {"egg_base": "."}})
