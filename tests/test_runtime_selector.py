"""Selection: nearest operating point (brute force as truth), periodic roll, hysteresis, envelope."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from bankc.errors import BankFormatError
from bankc.runtime import MMPC, Bank, Status, hover_controller
from bankc.runtime.selector import Selector, wrap_angle

from helpers.banks import bank_values, make_bank

angles = st.floats(-math.pi, math.pi)
pitches = st.floats(-1.5, 1.5)


def brute(bank, roll, pitch):
    ops = bank.operating_points
    dr = ops[:, 0] - roll
    if bank.roll_periodic:
        dr = np.angle(np.exp(1j * dr))
    d = np.hypot(dr, ops[:, 1] - pitch)
    return int(np.argmin(d)), np.sort(d)


BANKS = {
    "periodic": make_bank(n_roll=6, n_pitch=3),
    "bounded": make_bank(n_roll=5, n_pitch=4, periodic=False, roll_group=1),
    "roll-only": make_bank(n_roll=8, n_pitch=1),
}


@pytest.mark.parametrize("name", sorted(BANKS))
@given(roll=angles, pitch=pitches)
def test_nearest_operating_point_matches_brute_force(name, roll, pitch):
    bank = BANKS[name]
    m, d = brute(bank, roll, pitch)
    if d.size > 1 and d[1] - d[0] < 1e-9:
        return  # a tie: either point is nearest
    sel = Selector(bank)
    assert sel.fast
    got, c, _ = sel.select(roll, pitch)
    assert got == m and c == bank.assignment[m]


@given(roll=angles, pitch=pitches)
def test_list_envelope_matches_brute_force(roll, pitch):
    grid = BANKS["periodic"]
    vals = bank_values(n_roll=6, n_pitch=3)
    vals["/envelope@kind"] = "list"
    vals["/envelope/roll_values"] = np.empty(0)
    vals["/envelope/pitch_values"] = np.empty(0)
    bank = Bank.from_values(vals)
    m, d = brute(grid, roll, pitch)
    if d[1] - d[0] < 1e-9:
        return
    got, c, _ = Selector(bank).select(roll, pitch)
    assert got == m and c == bank.assignment[m]


def test_periodic_roll_wraps_across_pi():
    bank = BANKS["periodic"]  # roll values -120, -60, 0, 60, 120, 180 deg
    sel = Selector(bank)
    at_pi = sel.nearest(math.pi, 0.0)[0]
    assert sel.nearest(-math.pi + 1e-3, 0.0)[0] == at_pi
    assert sel.nearest(math.radians(-155.0), 0.0)[0] == at_pi  # closer to 180 than to -120
    assert sel.nearest(math.radians(-145.0), 0.0)[0] != at_pi


def test_non_uniform_axis_uses_bisection_and_stays_correct():
    vals = bank_values(n_roll=5, n_pitch=3, periodic=False, roll_group=1,
                       roll_deg=[-60.0, -40.0, 0.0, 10.0, 60.0])
    bank = Bank.from_values(vals)
    sel = Selector(bank)
    assert not sel.fast
    rng = np.random.default_rng(0)
    for r, p in rng.uniform(-1.5, 1.5, (300, 2)):
        assert sel.select(r, p)[0] == brute(bank, r, p)[0]


def test_hysteresis_holds_the_cell_until_the_margin_is_crossed():
    # roll values -120, -60, 0, 60, ...; controllers pair them: (-120, -60), (0, 60), ...
    # so the border between controllers sits at -30 deg
    bank = BANKS["periodic"]
    h = math.radians(2.0)
    sel, plain = Selector(bank, h), Selector(bank)
    home = sel.select(0.0, 0.0)[1]
    other = plain.select(math.radians(-60.0), 0.0)[1]
    assert other != home
    for deg in (-29.0, -30.5, -31.9):  # past the border by less than h: held
        assert sel.select(math.radians(deg), 0.0)[1] == home
        assert plain.select(math.radians(deg), 0.0)[1] == (home if deg > -30 else other)
    assert sel.select(math.radians(-32.1), 0.0)[1] == other  # beyond the margin: switches
    # and the same margin holds on the way back
    assert sel.select(math.radians(-28.1), 0.0)[1] == other
    assert sel.select(math.radians(-27.9), 0.0)[1] == home


def test_hysteresis_stops_chatter_on_a_border_in_the_controller():
    bank = make_bank(hysteresis=math.radians(1.0))
    chatter, calm = MMPC(bank, hysteresis=0.0), MMPC(bank)
    x = np.zeros(6)
    switches = {0: 0, 1: 0}
    last = {0: None, 1: None}
    for k in range(40):
        x[0] = math.radians(-30.0 + 0.3 * (-1) ** k)  # +-0.3 deg around a controller border
        for i, ctl in enumerate((chatter, calm)):
            c = ctl.step(x, [0.0, 0.0, 0.0]).controller
            switches[i] += last[i] is not None and c != last[i]
            last[i] = c
    assert switches[0] == 39 and switches[1] == 0


def test_envelope_flags():
    bank = BANKS["periodic"]  # pitch -50, 0, 50 deg: envelope to +-75 deg; roll wraps
    sel = Selector(bank)
    assert sel.nearest(3.0, math.radians(74.0))[1]
    assert not sel.nearest(0.0, math.radians(76.0))[1]
    assert not sel.nearest(0.0, math.radians(-89.9))[1]
    bounded = Selector(BANKS["bounded"])  # roll -60..60 in 30 deg steps: envelope to +-75 deg
    assert bounded.nearest(math.radians(74.0), 0.0)[1]
    assert not bounded.nearest(math.radians(76.0), 0.0)[1]
    one = Selector(BANKS["roll-only"])  # a single pitch value does not bound pitch, only +-90
    assert one.nearest(0.0, math.radians(80.0))[1]
    assert not one.nearest(0.0, math.radians(90.0))[1]


def test_outside_the_envelope_uses_the_nearest_controller_and_says_so():
    bank = BANKS["periodic"]
    ctl = MMPC(bank)
    # 80 deg: past the envelope's 75, short of the 5 deg around 90 that NEAR_SINGULARITY claims
    res = ctl.step([0.0, math.radians(80.0), 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    m, _ = brute(bank, 0.0, math.radians(80.0))
    assert res.status is Status.OUTSIDE_ENVELOPE and not res.in_envelope
    assert res.grid_point == m and res.controller == bank.assignment[m]
    assert np.all(np.isfinite(res.u)) and np.all(np.abs(res.u) <= bank.u_max)


def test_state_roll_is_wrapped_before_selection():
    bank = BANKS["bounded"]
    ctl, ref = MMPC(bank), MMPC(bank)
    a = ctl.step([2 * math.pi + 0.3, 0.1, 0.0, 0.0, 0.0, 0.0], [0.3, 0.1, 0.0])
    b = ref.step([0.3, 0.1, 0.0, 0.0, 0.0, 0.0], [0.3, 0.1, 0.0])
    assert a.grid_point == b.grid_point
    np.testing.assert_allclose(a.u, b.u, atol=1e-12)


def test_hover_controller_is_the_one_nearest_level():
    bank = BANKS["periodic"]  # has a (0, 0) operating point
    m, _ = brute(bank, 0.0, 0.0)
    assert hover_controller(bank) == bank.assignment[m]


def test_wrap_angle_range():
    for a in (-math.pi, math.pi, 3 * math.pi, -3 * math.pi, 0.0, 1e3):
        w = wrap_angle(a)
        assert -math.pi < w <= math.pi
        assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
    assert wrap_angle(-math.pi) == math.pi


def test_grid_that_does_not_match_its_points_is_refused():
    vals = bank_values()
    ops = vals["/envelope/operating_points"].copy()
    ops[3, 0] += 0.01
    vals["/envelope/operating_points"] = ops
    with pytest.raises(BankFormatError, match="not the roll-major nodes") as err:
        MMPC(Bank.from_values(vals))
    assert err.value.key == "/envelope/operating_points"
