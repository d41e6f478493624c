"""Shared fixtures and named tolerances of the test suite."""

import os

# one BLAS thread, as the CLI does (see bankc/cli/__init__.py); before numpy is imported
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

#: ``HYPOTHESIS_PROFILE=ci`` (set by .ci/run): the same examples on every run, so a CI result
#: is reproducible; without it hypothesis draws new examples each run and keeps looking.
settings.register_profile("ci", derandomize=True, database=None)
if os.environ.get("HYPOTHESIS_PROFILE"):
    settings.load_profile(os.environ["HYPOTHESIS_PROFILE"])

#: Tolerances, kept as named data (cvxpy / OSQP habit).
TOL = {
    "jacobian_fd": 1e-6,  # analytic vs central finite-difference Jacobian
    "rollout": 1e-12,  # condensed prediction vs simulated rollout
    "qp_vs_cvxpy": 1e-6,  # condensed QP vs independent eq. 8-9 solve
    "golden_gap": 1e-6,  # fresh build vs committed bank: gap matrix
    "golden_qp": 1e-9,  # fresh build vs committed bank: QP matrices
}

PAPER_INERTIA = np.diag([0.021, 0.023, 0.032])


@pytest.fixture
def tol():
    return TOL


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)
