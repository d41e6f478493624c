"""The runtime tests' banks (``tests/helpers/banks.py``): the condensed matrices equal a
simulated rollout and every required layout item is there."""

from __future__ import annotations

import numpy as np

from bankc import format as fmt

from helpers.banks import N, bank_values


def test_condensed_matrices_equal_a_simulated_rollout():
    vals = bank_values()
    rng = np.random.default_rng(1)
    for c in range(vals["/controllers/A"].shape[0]):
        A, B = vals["/controllers/A"][c], vals["/controllers/B"][c]
        Phi, Gamma = vals["/controllers/Phi"][c], vals["/controllers/Gamma"][c]
        e0, U = rng.standard_normal(6), rng.standard_normal(3 * N)
        e, X = e0, []
        for i in range(N):
            e = A @ e + B @ U[3 * i:3 * i + 3]
            X.append(e)
        np.testing.assert_allclose(Phi @ e0 + Gamma @ U, np.concatenate(X), rtol=1e-12, atol=1e-14)


def test_fixture_covers_every_required_layout_item():
    vals = bank_values()
    missing = [it.path for it in fmt.LAYOUT if it.required and it.path not in vals]
    assert missing == []
