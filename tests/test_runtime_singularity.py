"""A status for steps near the Euler singularity (issue 20, item 6): Status.NEAR_SINGULARITY
when the measured pitch lies within 5 deg of +-90 deg.

Truth: the 1/cos(pitch) entries of H(eta) (eq. 2) written here with numpy: near the
singularity exactly where |1/cos(pitch)| exceeds 1/cos(85 deg) = 11.47.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bankc.errors import Status
from bankc.quadrotor import SINGULARITY_MARGIN
from bankc.runtime import MMPC

from helpers.banks import make_bank

LIMIT = 1.0 / math.cos(math.radians(85.0))


def _status(pitch_deg: float, thrust=None) -> Status:
    ctl = MMPC(make_bank(mixer=True))
    x = np.array([0.1, math.radians(pitch_deg), 0.2, 0.3, -0.2, 0.1])
    return ctl.step(x, np.zeros(3), thrust).status


def test_the_margin_is_the_documented_5_deg():
    assert SINGULARITY_MARGIN == pytest.approx(math.radians(5.0), abs=1e-15)


@pytest.mark.parametrize("pitch_deg", [87.0, -87.0, 89.9, 90.0, 93.0, -94.0, 87.0 + 360.0, -267.0])
def test_near_90_deg_the_step_says_so(pitch_deg):
    assert abs(1.0 / math.cos(math.radians(pitch_deg))) > LIMIT  # the truth of the case
    assert _status(pitch_deg) is Status.NEAR_SINGULARITY


@pytest.mark.parametrize("pitch_deg", [84.0, -84.0, 96.0, 0.0, 30.0, 177.0, -180.0])
def test_away_from_it_the_step_does_not(pitch_deg):
    assert abs(1.0 / math.cos(math.radians(pitch_deg))) < LIMIT
    assert _status(pitch_deg) in (Status.OK, Status.OUTSIDE_ENVELOPE)


def test_any_pitch_agrees_with_h_of_eta():
    """400 pitches over [-200, 200] deg, none within 0.01 deg of the margin's edge."""
    rng = np.random.default_rng(1)
    ctl = MMPC(make_bank(mixer=True))
    tried = near = 0
    for p in rng.uniform(-200.0, 200.0, 400):
        edge = abs(abs(((p + 180.0) % 360.0) - 180.0) - 90.0)  # deg from +-90
        if abs(edge - 5.0) < 0.01:
            continue
        ctl.reset()
        x = np.array([0.0, math.radians(p), 0.0, 0.0, 0.0, 0.0])
        res = ctl.step(x, np.zeros(3))
        want = abs(1.0 / math.cos(math.radians(p))) > LIMIT
        assert (res.status is Status.NEAR_SINGULARITY) == want, (p, res.status)
        tried += 1
        near += want
    assert tried > 390 and near > 10


def test_it_hides_thrust_and_envelope_statuses_and_counts_as_solved():
    bank = make_bank(mixer=True)
    assert _status(88.0, thrust=10.0 * bank.hover_thrust) is Status.NEAR_SINGULARITY
    assert _status(60.0, thrust=10.0 * bank.hover_thrust) is Status.THRUST_OUT_OF_RANGE
    assert Status.NEAR_SINGULARITY.ok
