"""Bounce-class choice with an uncertain seed, position fixes and recovery from divergence (the daemon on the real
ICEX20 record). Constructed cases: arrivals of two classes whose ranges lie a known spacing apart."""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard import Medium, SoundSpeedProfile
from onboard.acoustics.gvel import estimate_group_velocity
from onboard.acoustics.raytrace import Arrivals
from onboard.daemon.navigation import Navigator, NavigatorConfig

OWTT_S = 2.0
SPEED_MPS = 1440.0
SPACING_M = 10.0  # between the two classes' ranges at this OWTT


def _arrivals(seed_m: float) -> Arrivals:
    """Two classes (1 and 2 bounces) seen from a seed: class j's delay at the seed is seed / v_j, with v_1 putting
    its range (v_1 * OWTT) at 2880 m and v_2 at 2880 + SPACING_M."""
    ranges = {1: SPEED_MPS * OWTT_S, 2: SPEED_MPS * OWTT_S + SPACING_M}
    delays = [seed_m * OWTT_S / ranges[j] for j in (1, 2)]
    n = 2
    zeros = np.zeros(n, dtype=np.int64)
    return Arrivals(np.array([seed_m]), np.array([30.0]), zeros, zeros, np.array(delays), np.ones(n),
                    np.zeros(n), np.zeros(n), np.array([1, 1]), np.array([0, 1]), zeros, zeros)


@pytest.fixture(scope="module")
def medium() -> Medium:
    profile = SoundSpeedProfile(np.array([0.0, 100.0, 500.0]), np.array([1440.0, 1441.0, 1446.0]))
    return Medium.from_profile(profile, bottom_depth_m=500.0)


def _nbc(medium, seed_m, seed_sigma_m):
    return estimate_group_velocity(medium, 20.0, 30.0, seed_m, OWTT_S, arrivals=_arrivals(seed_m),
                                   seed_sigma_m=seed_sigma_m)["nbc"]


def test_an_exact_seed_is_the_thesis_nbc(medium):
    truth = SPEED_MPS * OWTT_S
    estimate = _nbc(medium, truth, 0.0)
    assert estimate.bounces == 1 and estimate.range_m == pytest.approx(truth)
    assert estimate.class_probability == 1.0 and estimate.ambiguity_m == 0.0


def test_a_seed_0_6_spacings_off_is_flagged_as_ambiguous_not_hidden(medium):
    """NBC takes the class nearest the seed, here the wrong one; the estimate says how unsure that choice is."""
    truth = SPEED_MPS * OWTT_S
    seed = truth + 0.6 * SPACING_M
    thesis = _nbc(medium, seed, 0.0)
    assert thesis.bounces == 2 and thesis.ambiguity_m == 0.0  # wrong, and silent about it
    unsure = _nbc(medium, seed, seed_sigma_m=SPACING_M)  # the filter knows its seed is that uncertain
    assert unsure.bounces == 2 and 0.5 < unsure.class_probability < 0.6
    assert unsure.ambiguity_m == pytest.approx(SPACING_M * math.sqrt(1 - unsure.class_probability), rel=1e-6)
    sure = _nbc(medium, seed, seed_sigma_m=1.0)  # a confident seed: the choice is clear, nearly no spread
    assert sure.class_probability > 0.99 and sure.ambiguity_m < 1.0


def test_a_seed_on_the_class_boundary_is_an_even_choice(medium):
    truth = SPEED_MPS * OWTT_S
    estimate = _nbc(medium, truth + SPACING_M / 2, seed_sigma_m=3.0)
    assert estimate.class_probability == pytest.approx(0.5, abs=1e-6)
    assert estimate.ambiguity_m == pytest.approx(SPACING_M / math.sqrt(2), rel=1e-6)


# ------------------------------------------------------------------------------------------------- the filter

def test_a_fix_that_agrees_is_fused_and_one_that_does_not_resets():
    nav = Navigator()
    assert nav.update_fix(0.0, 10.0, 20.0, 3.0).outcome == "initialised" and nav.initialised
    fused = nav.update_fix(10.0, 11.0, 19.0, 3.0)
    assert fused.outcome == "fused" and nav.counters.position_fixes == 1
    reset = nav.update_fix(20.0, 500.0, 20.0, 3.0)
    assert reset.outcome == "reset" and nav.counters.position_fix_resets == 2
    assert (nav.x[0], nav.x[1]) == (500.0, 20.0) and nav.estimate().sigma_h_m == pytest.approx(3.0 * math.sqrt(2))
    assert nav.update_fix(21.0, math.nan, 0.0, 3.0).outcome == "refused"


def test_repeated_gating_without_three_beacons_inflates_the_covariance_until_the_filter_recovers():
    """A filter 300 m off that hears one beacon: every range is gated, no least-squares fix is possible (one
    beacon); the covariance is widened until the ranges pass, and the range error comes back down."""
    nav = Navigator(NavigatorConfig(accel_psd_m2ps3=1e-6))
    nav.initialize(0.0, -300.0, 0.0, 2.0, sigma_v_mps=0.01)
    beacon = (2000.0, 0.0)
    for k in range(1, 60):
        nav.update_range(30.0 * k, beacon, 2000.0, 3.0, beacon_id="east")
    assert nav.counters.inflations >= 1 and nav.counters.accepted > 0
    assert abs(nav.estimate().range_to(beacon) - 2000.0) < 5.0
