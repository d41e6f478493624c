"""Helpers shared by the test files and the campaigns in ``tests/stress/`` (plain modules, no
tests and no fixtures: those stay in the test files and ``tests/conftest.py``).

- :mod:`helpers.banks`: synthetic banks for the runtime tests (``bank_values``, ``make_bank``)
- :mod:`helpers.solvers`: fault-injecting wrappers of the real QP solvers
- :mod:`helpers.h5`: a bank file read with plain h5py (``read_bank_h5``)
- :mod:`helpers.configs`: build configs as dicts (``load_example``, ``with_overrides``,
  ``dump_toml``)
- :mod:`helpers.dists`: this tree's sdists and wheels built, and a fresh venv holding one
  (``build_dists``, ``fresh_venv``)

``tests/`` is on ``sys.path`` under pytest (``[tool.pytest.ini_options] pythonpath`` in
pyproject.toml) and in the stress scripts, so these import as ``helpers.NAME``.
"""
