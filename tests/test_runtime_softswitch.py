"""The alpha/beta schedule of section III-D and the folding of overlapping switches."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bankc.runtime import MMPC, alpha_schedule
from bankc.runtime.softswitch import SoftSwitch

from helpers.banks import make_bank

lams = st.floats(0.0, 1.0)
horizons = st.integers(1, 12)


def paper(k, k_s, N, lam):
    """The paper's piecewise formula, term by term."""
    a = np.empty(N + 1)
    for i in range(N):
        a[i] = lam ** (k - k_s + i) if k + i < N + k_s else 0.0
    a[N] = a[N - 1]
    return a


@given(N=horizons, lam=lams, k_s=st.integers(-50, 50), s=st.integers(0, 15))
def test_alpha_matches_the_paper_formula_exactly(N, lam, k_s, s):
    a = alpha_schedule(k_s + s, k_s, N, lam)
    np.testing.assert_array_equal(a, paper(k_s + s, k_s, N, lam))
    assert a[N] == a[N - 1]  # alpha_k(N) = alpha_k(N-1)
    beta = 1.0 - a
    assert np.all((a >= 0) & (a <= 1)) and np.all((beta >= 0) & (beta <= 1))
    if s >= N:
        assert not a.any()  # the switch completes in N steps


def test_alpha_published_values_for_the_paper_configuration():
    # N = 5, lambda = 0.5: first step of the switch, then one step later
    np.testing.assert_array_equal(alpha_schedule(0, 0, 5, 0.5), [1, 0.5, 0.25, 0.125, 0.0625, 0.0625])
    np.testing.assert_array_equal(alpha_schedule(1, 0, 5, 0.5), [0.5, 0.25, 0.125, 0.0625, 0, 0])
    np.testing.assert_array_equal(alpha_schedule(4, 0, 5, 0.5), [0.0625, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(alpha_schedule(5, 0, 5, 0.5), np.zeros(6))


def test_lambda_zero_is_abrupt():
    # lambda^0 = 1: at k_s only stage 0 keeps the old controller; afterwards nothing does
    np.testing.assert_array_equal(alpha_schedule(0, 0, 5, 0.0), [1, 0, 0, 0, 0, 0])
    for s in range(1, 7):
        assert not alpha_schedule(s, 0, 5, 0.0).any()
    sw = SoftSwitch(3, 5, 0.0)
    assert not sw.update(0, 0)
    assert sw.update(1, 1)  # the switch instant
    assert not sw.update(2, 1)  # over one step later


def test_alpha_refuses_bad_arguments():
    with pytest.raises(ValueError, match="precedes"):
        alpha_schedule(0, 1, 5, 0.5)
    with pytest.raises(ValueError, match="lambda"):
        alpha_schedule(0, 0, 5, 1.5)
    with pytest.raises(ValueError, match="horizon"):
        alpha_schedule(0, 0, 0, 0.5)


@given(N=horizons, lam=lams)
def test_single_switch_weights_are_alpha_and_beta(N, lam):
    sw = SoftSwitch(4, N, lam)
    sw.update(0, 2)
    for k in range(1, N + 3):
        progressing = sw.update(k, 3)
        a = paper(k, 1, N, lam)
        assert progressing == bool(a.any())
        if progressing:
            np.testing.assert_allclose(sw.weights[:, 2], a, atol=1e-15)
            np.testing.assert_allclose(sw.weights[:, 3], 1.0 - a, atol=1e-15)
            assert not sw.weights[:, [0, 1]].any()
    assert sw.n_switches == 0 and sw.active == 3


switch_plans = st.lists(st.integers(0, 4), min_size=1, max_size=25)


@settings(max_examples=60)
@given(N=horizons, lam=lams, plan=switch_plans)
def test_overlapping_switches_fold_convexly_and_finish_n_steps_after_the_last(N, lam, plan):
    """Any sequence of selections: weights stay convex, follow the recursive rule, and the
    blend is over (the last target alone) at most N steps after the last switch."""
    sw = SoftSwitch(5, N, lam)
    W_prev = None
    prev_switches = []
    last_switch = None
    for k, target in enumerate(plan):
        if k and target != plan[k - 1]:
            last_switch = k
        on = sw.update(k, target)
        if on:
            W = sw.weights
            assert np.all(W >= -1e-15)
            np.testing.assert_allclose(W.sum(axis=1), 1.0, atol=1e-12)
            if last_switch == k and W_prev is not None and prev_switches:
                # the new switch starts from the old blend as it would have evolved:
                # at stage 0, alpha'(0) = 1, so stage 0 is exactly that blend
                old = SoftSwitch(5, N, lam)
                for kk in range(k):
                    old.update(kk, plan[kk])
                old_on = old.update(k, plan[k - 1])
                ref0 = old.weights[0] if old_on else np.eye(5)[plan[k - 1]]
                np.testing.assert_allclose(W[0], ref0, atol=1e-12)
            W_prev = W.copy()
        else:
            assert last_switch is None or k - last_switch >= N or not alpha_schedule(
                k, last_switch, N, lam).any()
        prev_switches = list(sw._switches)
    # run on without switching: finished within N steps, last target alone
    k0 = len(plan)
    for k in range(k0, k0 + N + 1):
        sw.update(k, plan[-1])
    assert not sw.update(k0 + N + 1, plan[-1])
    assert sw.active == plan[-1]


def test_switch_back_and_forth_blends_the_two():
    sw = SoftSwitch(2, 5, 0.5)
    sw.update(0, 0)
    sw.update(1, 1)
    assert sw.update(2, 0)  # back again before the first switch ended
    w = sw.weights
    # old blend at k=2 of the switch at 1: alpha(1 step) = [.5,.25,.125,.0625,0,0] on controller 0
    a1 = alpha_schedule(2, 1, 5, 0.5)
    a2 = alpha_schedule(2, 2, 5, 0.5)
    np.testing.assert_allclose(w[:, 0], a2 * a1 + (1 - a2), atol=1e-15)
    np.testing.assert_allclose(w[:, 1], a2 * (1 - a1), atol=1e-15)


def test_weights_mode_with_equal_weights_is_the_new_controller_exactly():
    """The paper's configuration: every controller has the same P, Q, R, so blending the
    weights alone changes nothing: the torque during a switch is the new controller's."""
    bank = make_bank(lam=0.5, mode="weights")
    soft, abrupt = MMPC(bank), MMPC(bank, lam=0.0)
    x = np.array([0.0, 0.1, 0.0, 0.1, -0.1, 0.05])
    seen = 0
    for k in range(60):
        x[0] = -np.pi + 0.1 * k
        a, b = soft.step(x, [0.1, 0.0, 0.0]), abrupt.step(x, [0.1, 0.0, 0.0])
        assert a.controller == b.controller
        np.testing.assert_array_equal(a.u, b.u)
        seen += a.switching
    assert seen > 10


def test_models_mode_lambda_zero_equals_the_new_controller_after_the_switch_instant():
    bank = make_bank(lam=0.0, mode="models")
    ctl, plain = MMPC(bank), MMPC(bank, mode="weights")
    x = np.array([0.0, 0.1, 0.0, 0.1, -0.1, 0.05])
    differs = 0
    for k in range(60):
        x[0] = -np.pi + 0.1 * k
        a, b = ctl.step(x, [0.1, 0.0, 0.0]), plain.step(x, [0.1, 0.0, 0.0])
        if a.switching:  # only the switch instant itself blends (stage 0 keeps the old model)
            differs += not np.allclose(a.u, b.u, atol=1e-12)
        else:
            np.testing.assert_allclose(a.u, b.u, atol=1e-12)
    assert differs > 0
