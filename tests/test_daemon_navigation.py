"""The position filter on synthetic tracks around the ICEX20 beacons: convergence, gating, resets, consistency."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from onboard.daemon.navigation import Navigator, NavigatorConfig, NavigationError, horizontal_from_slant

SCENARIO = Path(__file__).resolve().parent.parent / "firmware_configs" / "scenarios" / "icex20.toml"
SIGMA_M = 3.0  # range noise, 1 sigma


def icex20_beacons() -> list[tuple[str, np.ndarray]]:
    """The four ice buoys (north, south, east, west) of the ICEX20 scenario, in slot order."""
    nodes = tomllib.loads(SCENARIO.read_text())["node"]
    buoys = sorted((n for n in nodes if n["role"] == "beacon" and n["name"] != "camp"), key=lambda n: n["slot"])
    return [(n["name"], np.array(n["position"], dtype=float)) for n in buoys]


BEACONS = icex20_beacons()


def box_track(t_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The scenario's box at 1.5 m/s: east along y = -800 from x = -800, then north from (800, -800)."""
    leg_s = 1600.0 / 1.5
    if t_s <= leg_s:
        return np.array([-800.0 + 1.5 * t_s, -800.0]), np.array([1.5, 0.0])
    return np.array([800.0, -800.0 + 1.5 * (t_s - leg_s)]), np.array([0.0, 1.5])


def schedule(duration_s: float):
    """(t, beacon) in the scenario's TDMA: 30 s cycle, slot 0 the camp (not used here), buoys in slots 1-4."""
    for cycle in range(int(duration_s // 30)):
        for slot, (name, xy) in enumerate(BEACONS, start=1):
            yield cycle * 30.0 + slot * 6.0, name, xy


def test_converges_on_a_moving_vehicle_and_follows_a_turn():
    rng = np.random.default_rng(11)
    nav = Navigator()
    errors, inside = [], []
    for t, name, xy in schedule(1800.0):
        truth, velocity = box_track(t)
        nav.update_range(t, xy, float(np.linalg.norm(truth - xy) + rng.normal(0, SIGMA_M)), SIGMA_M, beacon_id=name)
        if nav.initialised:
            e = nav.estimate(t)
            error = math.hypot(e.x_m - truth[0], e.y_m - truth[1])
            errors.append((t, error, math.hypot(e.vx_mps - velocity[0], e.vy_mps - velocity[1])))
            inside.append(error <= 3 * e.sigma_h_m)
    assert nav.counters.fixes >= 1 and errors[0][0] <= 24.0  # a fix as soon as three buoys were heard
    straight = [e for t, e, _ in errors if 300 <= t <= 1060]
    # 3 m ranges, one every 6 s, give sigma_h ~ 5.5 m: a p95 error near 10 m (the demo's goal) is what to expect.
    assert np.median(straight) < 6.0 and np.percentile(straight, 95) < 12.0, np.percentile(straight, 95)
    assert np.median([v for t, _, v in errors if 300 <= t <= 1060]) < 0.2
    turning = [e for t, e, _ in errors if 1067 <= t <= 1067 + 400]
    assert max(turning) < 30.0, max(turning)
    after_turn = [e for t, e, _ in errors if t >= 1067 + 400]
    assert np.percentile(after_turn, 95) < 12.0, np.percentile(after_turn, 95)
    assert np.mean(inside) > 0.95
    assert nav.counters.accepted > 0.95 * (nav.counters.accepted + nav.counters.gated)


def converged_navigator(seed: int = 5) -> tuple[Navigator, float]:
    rng = np.random.default_rng(seed)
    nav = Navigator()
    t = 0.0
    for t, name, xy in schedule(600.0):
        truth, _ = box_track(t)
        nav.update_range(t, xy, float(np.linalg.norm(truth - xy) + rng.normal(0, SIGMA_M)), SIGMA_M, beacon_id=name)
    return nav, t


def test_a_1500_m_outlier_is_gated_and_changes_nothing():
    nav, t = converged_navigator()
    t += 6.0
    name, xy = BEACONS[0]
    truth, _ = box_track(t)
    before = nav.estimate(t)
    gated_before = nav.counters.gated
    accepted = nav.update_range(t, xy, float(np.linalg.norm(truth - xy)) + 1500.0, SIGMA_M, beacon_id=name)
    assert accepted is False
    assert nav.counters.gated == gated_before + 1 and nav.last_update.outcome == "gated"
    assert nav.last_update.nis > 1e4
    after = nav.estimate(t)
    assert (after.x_m, after.y_m, after.vx_mps, after.vy_mps) == (before.x_m, before.y_m, before.vx_mps, before.vy_mps)
    np.testing.assert_array_equal(after.covariance, before.covariance)
    # The next honest range is fused again.
    t += 6.0
    name, xy = BEACONS[1]
    truth, _ = box_track(t)
    assert nav.update_range(t, xy, float(np.linalg.norm(truth - xy)), SIGMA_M, beacon_id=name)


def test_single_beacon_updates_keep_the_covariance_honest():
    """NEES over a Monte Carlo of 50 runs: a truth drawn from the filter's own model, one beacon per update."""
    config = NavigatorConfig()
    runs, steps, dt = 50, 120, 6.0
    q = config.accel_psd_m2ps3
    F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
    Q = q * np.array([[dt**3 / 3, 0, dt**2 / 2, 0], [0, dt**3 / 3, 0, dt**2 / 2], [dt**2 / 2, 0, dt, 0],
                      [0, dt**2 / 2, 0, dt]])
    P0 = np.diag([10.0**2, 10.0**2, 0.5**2, 0.5**2])
    rng = np.random.default_rng(2024)
    nees = np.zeros((runs, steps))
    for run in range(runs):
        truth = np.array([-300.0, 200.0, 1.2, -0.6])
        start = truth + rng.multivariate_normal(np.zeros(4), P0)
        nav = Navigator(config)
        nav.initialize(0.0, *start[:2], sigma_m=10.0, vx_mps=start[2], vy_mps=start[3], sigma_v_mps=0.5)
        for k in range(steps):
            truth = F @ truth + rng.multivariate_normal(np.zeros(4), Q)
            t = (k + 1) * dt
            name, xy = BEACONS[k % 4]
            measured = float(np.linalg.norm(truth[:2] - xy) + rng.normal(0, SIGMA_M))
            nav.update_range(t, xy, measured, SIGMA_M, beacon_id=name)
            e = nav.estimate(t)
            error = truth - np.array([e.x_m, e.y_m, e.vx_mps, e.vy_mps])
            nees[run, k] = error @ np.linalg.solve(e.covariance, error)
    average = nees.mean(axis=0)  # ANEES per time: runs * ANEES ~ chi2(4 * runs) if consistent
    low, high = chi2.ppf([0.025, 0.975], 4 * runs) / runs
    inside = np.mean((average >= low) & (average <= high))
    assert inside > 0.85, (inside, average.min(), average.max())
    assert 3.5 < nees.mean() < 4.5, nees.mean()


def test_a_diverged_filter_is_reset_by_least_squares():
    rng = np.random.default_rng(7)
    nav = Navigator()
    truth0, _ = box_track(0.0)
    nav.initialize(0.0, truth0[0] + 400.0, truth0[1] - 300.0, sigma_m=2.0, sigma_v_mps=0.1)  # confidently wrong
    final = None
    for t, name, xy in schedule(600.0):
        truth, _ = box_track(t)
        nav.update_range(t, xy, float(np.linalg.norm(truth - xy) + rng.normal(0, SIGMA_M)), SIGMA_M, beacon_id=name)
        final = (nav.estimate(t), truth)
    assert nav.counters.resets == 1 and nav.counters.gated >= 2
    e, truth = final
    assert math.hypot(e.x_m - truth[0], e.y_m - truth[1]) < 10.0


def test_an_outlier_among_the_first_ranges_is_left_out_of_the_fix():
    nav = Navigator()
    t0 = 0.0
    for i, (name, xy) in enumerate(BEACONS):
        t = t0 + 6.0 * (i + 1)
        truth, _ = box_track(t)
        blunder = 300.0 if name == "south" else 0.0
        nav.update_range(t, xy, float(np.linalg.norm(truth - xy)) + blunder, 1.0, beacon_id=name)
    assert nav.initialised and nav.counters.fixes == 1
    e = nav.estimate(24.0)
    truth, _ = box_track(24.0)
    assert math.hypot(e.x_m - truth[0], e.y_m - truth[1]) < 40.0  # motion over 24 s at an unknown velocity


def test_ranges_before_initialisation_wait_and_estimate_says_why():
    nav = Navigator()
    name, xy = BEACONS[0]
    assert nav.update_range(6.0, xy, 2000.0, SIGMA_M, beacon_id=name) is False
    assert nav.last_update.outcome == "waiting" and nav.counters.waiting == 1
    with pytest.raises(NavigationError, match="not initialised"):
        nav.estimate(6.0)


def test_invalid_and_stale_ranges_are_counted_not_fused():
    nav, t = converged_navigator()
    name, xy = BEACONS[2]
    before = nav.estimate()
    assert not nav.update_range(t, xy, float("nan"), SIGMA_M, beacon_id=name)
    assert not nav.update_range(t, xy, 1000.0, 0.0, beacon_id=name)
    assert not nav.update_range(t - 10.0, xy, 1000.0, SIGMA_M, beacon_id=name)
    assert nav.counters.invalid == 2 and nav.counters.stale == 1
    assert nav.estimate().x_m == before.x_m


def test_estimate_is_pure_and_propagates():
    nav, t = converged_navigator()
    e0 = nav.estimate(t)
    e1 = nav.estimate(t + 60.0)
    assert nav.t_s == t
    assert e1.x_m == pytest.approx(e0.x_m + 60.0 * e0.vx_mps)
    assert e1.sigma_h_m > e0.sigma_h_m
    assert e0.range_to(BEACONS[0][1]) == pytest.approx(math.hypot(e0.x_m - 490.0, e0.y_m - 1372.0))


def test_horizontal_from_slant():
    assert horizontal_from_slant(500.0, 50.0, 90.0) == pytest.approx(math.sqrt(500.0**2 - 40.0**2))
    assert horizontal_from_slant(30.0, 50.0, 90.0) == 0.0


def test_config_is_validated():
    with pytest.raises(NavigationError, match="gate_chi2"):
        NavigatorConfig(gate_chi2=0.0)
    with pytest.raises(NavigationError, match="min_fix_beacons"):
        NavigatorConfig(min_fix_beacons=2)


def _turn_errors(velocity_sigma_mps: float | None, heading_bias_deg: float = 0.5, seed: int = 5) -> np.ndarray:
    """Position errors through the box's turn (t = 900-1300 s), ranging one buoy every 6 s with 3 m noise, with or
    without a biased 1 Hz velocity sensor; every range arrives 4 s after its time (the data packet comes later)."""
    rng = np.random.default_rng(seed)
    nav = Navigator()
    rotation = math.radians(heading_bias_deg)
    c, s = math.cos(rotation), math.sin(rotation)
    pending, t_velocity, errors = [], 0.0, []
    for t, name, xy in schedule(1500.0):
        truth, _ = box_track(t)
        pending.append((t, name, xy, float(np.linalg.norm(truth - xy) + rng.normal(0, SIGMA_M))))
        while velocity_sigma_mps is not None and t_velocity + 1.0 <= t:
            t_velocity += 1.0
            _, (vx, vy) = box_track(t_velocity)
            nav.update_velocity(t_velocity, c * vx - s * vy + rng.normal(0, 0.02), s * vx + c * vy + rng.normal(0, 0.02),
                                velocity_sigma_mps)
        while pending and pending[0][0] <= t - 4.0:
            t_range, key, beacon, range_m = pending.pop(0)
            nav.update_range(t_range, beacon, range_m, SIGMA_M, beacon_id=key)
            if nav.initialised and 900.0 <= t_range <= 1300.0:
                e = nav.estimate(t_range)
                errors.append(math.hypot(e.x_m - box_track(t_range)[0][0], e.y_m - box_track(t_range)[0][1]))
    return np.array(errors)


def test_dead_reckoning_takes_the_turn_out_of_the_prediction():
    ranges_only = _turn_errors(None)
    with_velocity = _turn_errors(0.05)
    assert len(with_velocity) > 40
    assert np.percentile(with_velocity, 95) < 0.6 * np.percentile(ranges_only, 95)
    assert np.percentile(with_velocity, 95) < 4.0


def test_velocity_samples_are_averaged_before_they_are_fused():
    nav = Navigator(NavigatorConfig(accel_psd_m2ps3=1e-6, velocity_interval_s=10.0, velocity_hold_s=0.001))
    nav.initialize(0.0, 0.0, 0.0, 5.0)
    for t in range(1, 31):
        assert nav.update_velocity(float(t), 1.5, 0.0, 0.05)
    # Samples 1-10, 11-20 and 21-30 are three averages: the last is still being gathered (21 + 10 s not reached).
    assert nav.counters.velocities == 2
    # Each average counts with the sensor's 5 cm/s (two of them: 3.5 cm/s); 29 samples fused one by one would claim 1 cm/s.
    assert nav.t_s == pytest.approx(15.5) and math.sqrt(nav.P[2, 2]) == pytest.approx(0.05 / math.sqrt(2), rel=0.02)
    nav.update_range(30.0, (1000.0, 0.0), 955.0, 3.0)
    assert nav.counters.velocities == 3  # the range closes the open average first: it precedes the range in time
    assert nav.estimate().vx_mps == pytest.approx(1.5, abs=0.05)


@pytest.mark.parametrize("bad", [(5.0, math.nan, 0.0, 0.05), (5.0, 1.0, 0.0, 0.0), (5.0, 1.0, 0.0, -1.0),
                                 (5.0, True, 0.0, 0.05), (math.inf, 1.0, 0.0, 0.05)])
def test_a_bad_velocity_is_refused_and_counted(bad):
    nav = Navigator()
    nav.initialize(0.0, 0.0, 0.0, 5.0)
    assert not nav.update_velocity(*bad)
    assert nav.counters.velocities_refused == 1 and nav.last_velocity is None


def test_a_velocity_older_than_the_previous_or_the_filter_is_refused():
    nav = Navigator()
    nav.initialize(100.0, 0.0, 0.0, 5.0)
    assert not nav.update_velocity(99.0, 1.0, 0.0, 0.05)  # before the filter time
    assert nav.update_velocity(101.0, 1.0, 0.0, 0.05)
    assert not nav.update_velocity(100.5, 1.0, 0.0, 0.05)  # out of order
    assert nav.counters.velocities_refused == 2


def test_the_first_fix_takes_its_velocity_from_dead_reckoning():
    nav = Navigator()
    nav.update_velocity(10.0, 1.2, -0.4, 0.05)
    for name, xy in BEACONS[:3]:
        nav.update_range(10.0, xy, float(np.linalg.norm(np.array([100.0, 50.0]) - xy)), SIGMA_M, beacon_id=name)
    e = nav.estimate()
    assert nav.initialised and (e.vx_mps, e.vy_mps) == (1.2, -0.4)
    assert math.sqrt(e.covariance[2, 2]) == pytest.approx(0.05)
