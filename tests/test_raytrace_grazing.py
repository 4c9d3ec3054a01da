"""Rays launched horizontally, or nearly so, where the sound speed has a local minimum, a flat layer or no gradient.

These are the profiles that crashed the tracer (issue 18: a ZeroDivisionError in `timefronts`). The answers are
the analytic limits: a horizontal ray at a sound speed minimum is the limit of the ducted rays, which turn in the
layers above and below within O(theta0^2) of the source, so it runs along the source depth at the source's speed;
in a flat layer or constant c a horizontal ray is straight; beside a lower speed it bends towards it.
"""

import math

import numpy as np
import pytest

from onboard import (GroupVelocityConfig, Medium, TraceConfig, build_ray_table, estimate_group_velocity, timefronts,
                     trace_paths)
from onboard.acoustics import _kernels as K

G = 0.05  # s^-1, the gradient on either side of the duct axis
C_AXIS = 1440.0
Z_AXIS = 30.0
# A V-shaped duct: c falls at G to the axis at 30 m and rises at G below it, exactly linear layers.
DUCT = Medium(np.array([0.0, Z_AXIS, 100.0]), np.array([C_AXIS + G * Z_AXIS, C_AXIS, C_AXIS + G * 70.0]))
TIMES = np.array([0.1, 1.0, 5.0])


def test_a_horizontal_ray_on_a_sound_speed_minimum_runs_along_it_at_its_speed():
    ranges, depths = timefronts(DUCT, Z_AXIS, [0.0], TIMES)
    assert np.all(depths == Z_AXIS)
    assert ranges[0] == pytest.approx(C_AXIS * TIMES, rel=1e-12)
    paths = trace_paths(DUCT, Z_AXIS, [0.0], 5000.0, 500.0)
    assert np.all(paths.depth_m == Z_AXIS)
    assert paths.travel_time_s[0] == pytest.approx(paths.range_m[0] / C_AXIS, rel=1e-12)
    assert np.all(paths.surface_bounces == 0) and np.all(paths.bottom_bounces == 0)


@pytest.mark.parametrize("theta_deg", [0.01, 0.1, 1.0])
def test_a_ducted_ray_is_the_circular_arc_of_its_angle(theta_deg):
    # From the axis the ray is an arc of radius R = c_axis / (G cos theta0): it turns R (1 - cos theta0) off the
    # axis, R sin theta0 further on, and crosses the axis again every 2 R sin theta0.
    theta = math.radians(theta_deg)
    radius = C_AXIS / (G * math.cos(theta))
    half_cycle_m = 2.0 * radius * math.sin(theta)
    ranges = np.array([0.5, 1.0, 1.5, 2.0, 7.0]) * half_cycle_m
    paths = trace_paths(DUCT, Z_AXIS, [theta_deg], ranges[-1], half_cycle_m / 4.0)
    z = np.interp(ranges, paths.range_m[0], paths.depth_m[0])
    excursion = radius * (1.0 - math.cos(theta))
    expected = Z_AXIS + excursion * np.array([1.0, 0.0, -1.0, 0.0, 0.0])
    assert z == pytest.approx(expected, abs=1e-9 + 1e-6 * excursion)


def test_near_horizontal_ducted_rays_tend_to_the_horizontal_one():
    ranges, depths = timefronts(DUCT, Z_AXIS, [-0.1, -0.01, -0.001, 0.0, 0.001, 0.01, 0.1], [5.0])
    offsets = np.abs(depths[:, 0] - Z_AXIS)
    lags = np.abs(ranges[:, 0] - C_AXIS * 5.0)
    for a, b in ((0, 1), (1, 2), (6, 5), (5, 4)):  # closer to horizontal: closer to the axis and to c_axis t
        assert offsets[b] < offsets[a] and lags[b] < lags[a]
    assert offsets[2] < 1e-6 and lags[2] < 1e-6


def test_launches_within_the_grazing_angle_are_the_horizontal_ray():
    inside = math.degrees(0.5 * K.GRAZING_ANGLE_RAD)
    outside = math.degrees(2.0 * K.GRAZING_ANGLE_RAD)
    ranges, depths = timefronts(DUCT, Z_AXIS, [0.0, inside, -inside, outside], TIMES)
    assert np.array_equal(depths[1], depths[0]) and np.array_equal(depths[2], depths[0])
    assert np.array_equal(ranges[1], ranges[0]) and np.array_equal(ranges[2], ranges[0])
    # Just outside it the ray is ducted, a few nanometres off the axis (its turning offset c theta^2 / 2G).
    assert 0.0 < np.max(np.abs(depths[3] - Z_AXIS)) <= C_AXIS * (2.0 * K.GRAZING_ANGLE_RAD) ** 2 / (2 * G) * 1.01


@pytest.mark.parametrize("name,depth,speed", [
    ("flat layer above", [0.0, 29.0, 30.0, 100.0], [1441.0, 1440.0, 1440.0, 1443.0]),
    ("flat layer below", [0.0, 30.0, 31.0, 100.0], [1441.0, 1440.0, 1440.0, 1443.0]),
    ("flat both sides", [0.0, 29.0, 30.0, 31.0, 100.0], [1441.0, 1440.0, 1440.0, 1440.0, 1443.0]),
    ("constant c", [0.0, 100.0], [1440.0, 1440.0]),
])
def test_a_horizontal_ray_in_a_flat_layer_goes_straight(name, depth, speed):
    medium = Medium(np.array(depth), np.array(speed))
    ranges, depths = timefronts(medium, 30.0, [0.0], TIMES)
    assert np.all(depths == 30.0), name
    assert ranges[0] == pytest.approx(1440.0 * TIMES, rel=1e-12), name


def test_a_horizontal_ray_beside_a_flat_layer_bends_towards_the_lower_speed():
    # Flat above the source, slower below: the ray leaves downwards, as the rays launched just below horizontal do.
    medium = Medium(np.array([0.0, 29.0, 30.0, 100.0]), np.array([1441.0, 1440.0, 1440.0, 1436.5]))
    _, depths = timefronts(medium, 30.0, [0.0, 0.01], [1.0])
    assert depths[0, 0] > 31.0 and depths[1, 0] == pytest.approx(depths[0, 0], abs=0.5)


def test_the_horizontal_ray_carries_no_beam_and_the_duct_still_has_arrivals():
    config = TraceConfig(num_rays=301, min_angle_deg=-5.0, max_angle_deg=5.0)  # an odd fan: its middle ray is 0
    table = build_ray_table(DUCT, Z_AXIS, config)
    assert table.rays[150, K.RAY_ROWS] == 0  # a caustic: its ray tube has no width
    arrivals = table.arrivals(np.array([1000.0, 3000.0]), np.array([Z_AXIS - 1.0, Z_AXIS, Z_AXIS + 1.0]))
    assert len(arrivals) > 0 and np.all(np.isfinite(arrivals.delay_s)) and np.all(arrivals.amplitude > 0.0)
    estimate = estimate_group_velocity(DUCT, Z_AXIS, Z_AXIS, 3000.0, 3000.0 / C_AXIS,
                                       GroupVelocityConfig(grid_ranges=5, grid_depths=5, trace=config))
    # Near the axis speed; a little above it is right: ducted rays that swing wider travel in faster water and
    # gain range, which is why the steep rays of a SOFAR channel arrive first.
    for name, e in estimate.items():
        assert not e.fallback and abs(e.group_velocity_mps / C_AXIS - 1.0) < 1e-3, name
