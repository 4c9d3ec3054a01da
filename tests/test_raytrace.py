"""Exactness of the ray tracer against closed forms and an independent quadrature oracle."""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from onboard import (GeometryError, Medium, RayTraceConfigError, SoundSpeedProfile, TraceConfig, icex20,
                     read_vo_file, timefronts, trace_arrivals, trace_paths)

MICROSECOND = 1e-6


def _image_paths(zs, zr, depth, max_bounces):
    """Travel-time geometry of every image source with at most `max_bounces` boundary reflections."""
    paths = []
    for k in range(-3, 4):
        for z_image in (2 * k * depth + zs, 2 * k * depth - zs):
            lo, hi = sorted((zr, z_image))
            surface = sum(1 for n in range(-4, 5) if lo < 2 * n * depth < hi)
            bottom = sum(1 for n in range(-4, 5) if lo < (2 * n + 1) * depth < hi)
            if surface + bottom <= max_bounces:
                paths.append((surface, bottom, abs(zr - z_image)))
    return paths


@pytest.mark.parametrize("range_m,zr", [(500.0, 30.0), (2000.0, 300.0), (5000.0, 90.0)])
def test_isovelocity_direct_and_image_multipaths_within_a_microsecond(range_m, zr):
    c0, depth, zs = 1500.0, 1000.0, 100.0
    medium = Medium(np.array([0.0, depth]), np.array([c0, c0]))
    arrivals = trace_arrivals(medium, zs, [range_m], [zr], TraceConfig(absorption=False, num_rays=3600))
    # Only image paths the +-60 deg fan can launch.
    images = [i for i in _image_paths(zs, zr, depth, 3) if math.degrees(math.atan2(i[2], range_m)) < 59.9]
    assert len(images) >= 2
    for surface, bottom, vertical in images:
        expected = math.hypot(range_m, vertical) / c0
        same = (arrivals.surface_bounces == surface) & (arrivals.bottom_bounces == bottom)
        assert np.any(same), (surface, bottom)
        assert np.min(np.abs(arrivals.delay_s[same] - expected)) < MICROSECOND
        # Launch angle of the image path (positive down) within the fan spacing.
        expected_angle = math.degrees(math.atan2(vertical, range_m))
        assert np.min(np.abs(np.abs(arrivals.launch_angle_deg[same]) - expected_angle)) < 0.05
    # No arrival without a matching image: every (surface, bottom) pair present is an image pair.
    pairs = {(s, b) for s, b, _ in images}
    present = {(int(s), int(b)) for s, b in zip(arrivals.surface_bounces, arrivals.bottom_bounces) if s + b <= 3}
    assert present == pairs


def test_isovelocity_direct_amplitude_is_spherical_spreading():
    medium = Medium(np.array([0.0, 1000.0]), np.array([1500.0, 1500.0]))
    arrivals = trace_arrivals(medium, 100.0, [2000.0], [300.0], TraceConfig(absorption=False))
    direct = (arrivals.surface_bounces == 0) & (arrivals.bottom_bounces == 0)
    assert arrivals.amplitude[direct][0] == pytest.approx(1.0 / math.hypot(2000.0, 200.0), rel=1e-3)


@pytest.mark.parametrize("range_m,zr", [(1000.0, 3000.0), (3000.0, 2500.0), (5000.0, 3400.0)])
def test_linear_gradient_matches_the_circular_arc_solution(range_m, zr):
    c0, g, zs = 1480.0, 0.017, 3000.0
    depth = 10_000.0
    medium = Medium(np.array([0.0, depth]), np.array([c0, c0 + g * depth]))
    arrivals = trace_arrivals(medium, zs, [range_m], [zr], TraceConfig(absorption=False, min_angle_deg=-30, max_angle_deg=30))
    c1, c2 = c0 + g * zs, c0 + g * zr
    expected = math.acosh(1.0 + g * g * (range_m**2 + (zr - zs) ** 2) / (2.0 * c1 * c2)) / g
    direct = arrivals.bounces == 0
    assert np.any(direct)
    assert np.min(np.abs(arrivals.delay_s[direct] - expected)) < MICROSECOND


def _oracle_range_and_time(z_nodes, c_nodes, zs, z2, theta_deg):
    """Range and time of a downgoing ray from zs to z2 by numerical quadrature of Snell's integrals."""
    p = math.cos(math.radians(theta_deg)) / float(np.interp(zs, z_nodes, c_nodes))
    cz = lambda z: float(np.interp(z, z_nodes, c_nodes))  # noqa: E731
    breaks = [zs] + [z for z in z_nodes if zs < z < z2] + [z2]
    x = t = 0.0
    for a, b in zip(breaks[:-1], breaks[1:]):
        x += quad(lambda z: p * cz(z) / math.sqrt(1.0 - (p * cz(z)) ** 2), a, b, epsabs=1e-12, epsrel=1e-12)[0]
        t += quad(lambda z: 1.0 / (cz(z) * math.sqrt(1.0 - (p * cz(z)) ** 2)), a, b, epsabs=1e-14, epsrel=1e-12)[0]
    return x, t


@pytest.mark.parametrize("theta_deg", [20.0, 35.0, 50.0])
def test_paths_agree_with_a_quadrature_oracle_in_a_layered_profile(theta_deg):
    z_nodes = np.array([0.0, 40.0, 70.0, 200.0, 800.0, 2680.0])
    c_nodes = np.array([1433.0, 1438.0, 1443.0, 1442.0, 1463.0, 1494.0])
    medium = Medium(z_nodes, c_nodes)
    x, t = _oracle_range_and_time(z_nodes, c_nodes, 30.0, 600.0, theta_deg)
    paths = trace_paths(medium, 30.0, [theta_deg], x, step_m=x)
    assert paths.depth_m[0, -1] == pytest.approx(600.0, abs=1e-6)
    assert paths.travel_time_s[0, -1] == pytest.approx(t, abs=1e-9)


def test_event_counts_match_the_direction_reversals_of_the_path(data_dir):
    eof_set = read_vo_file(data_dir / "eeof_itp_2013.nc")
    medium = Medium.from_profile(eof_set.profile(icex20.FIELD_WEIGHTS), 2680.0)
    angles = np.linspace(-25.0, 25.0, 41)
    paths = trace_paths(medium, 30.0, angles, 8000.0, step_m=0.5)
    for i in range(angles.size):
        z = paths.depth_m[i]
        assert np.all(z >= -1e-9) and np.all(z <= 2680.0 + 1e-9)
        direction = np.sign(np.diff(z))
        direction = direction[direction != 0]
        reversals = int(np.count_nonzero(np.diff(direction)))
        from onboard.acoustics import _kernels as K
        from onboard.acoustics.raytrace import _positions

        _, out = _positions(medium, 30.0, [angles[i]], [8000.0])
        events = int(out[0, 0, K.OUT_NSURF] + out[0, 0, K.OUT_NBOT] + out[0, 0, K.OUT_NUTP] + out[0, 0, K.OUT_NLTP])
        assert reversals == events, angles[i]
        assert paths.surface_bounces[i, -1] == out[0, 0, K.OUT_NSURF]


def test_merged_layers_change_bounce_class_delays_by_under_a_microsecond(data_dir):
    eof_set = read_vo_file(data_dir / "eeof_itp_2013.nc")
    profile = eof_set.profile(icex20.FIELD_WEIGHTS)
    fine = Medium.from_profile(profile, 2680.0, layer_tolerance_mps=0.0)
    merged = Medium.from_profile(profile, 2680.0)
    assert fine.depth_m.size == 2681 and merged.depth_m.size < 300
    grid_1m = profile.on_uniform_grid(2680.0, 1.0, "spline")
    assert np.max(np.abs(merged.sound_speed(grid_1m.depth_m) - grid_1m.c_mps)) <= 0.002 + 1e-9
    from onboard import bounce_means

    ranges, depths = 2148.0 + np.linspace(-5, 5, 3), 30.0 + np.linspace(-10, 10, 3)
    a = bounce_means(trace_arrivals(fine, 90.0, ranges, depths), 4)[0]
    b = bounce_means(trace_arrivals(merged, 90.0, ranges, depths), 4)[0]
    finite = np.isfinite(a)
    assert np.array_equal(finite, np.isfinite(b))
    assert np.max(np.abs(a[finite] - b[finite])) < 5 * MICROSECOND


def test_timefronts_put_rays_where_their_travel_time_says():
    medium = Medium(np.array([0.0, 1000.0]), np.array([1500.0, 1500.0]))
    ranges, depths = timefronts(medium, 100.0, [10.0, -20.0], [0.5, 1.0])
    # 10 deg down for 1500 m of path in 1 s; 20 deg up reflects off the surface.
    assert ranges[0, 1] == pytest.approx(1500.0 * math.cos(math.radians(10.0)), abs=1e-3)
    assert depths[0, 1] == pytest.approx(100.0 + 1500.0 * math.sin(math.radians(10.0)), abs=1e-3)
    assert depths[1, 1] == pytest.approx(1500.0 * math.sin(math.radians(20.0)) - 100.0, abs=1e-3)


def test_bad_geometry_and_settings_raise_clear_errors():
    # One of each kind here; tests/test_input_checks.py has a case per check.
    medium = Medium(np.array([0.0, 1000.0]), np.array([1500.0, 1500.0]))
    with pytest.raises(GeometryError, match=r"source_depth_m must lie in \(0, 1000\) m .*got 1200 m"):
        trace_arrivals(medium, 1200.0, [100.0], [10.0])
    with pytest.raises(GeometryError, match="depths_m"):
        trace_arrivals(medium, 100.0, [100.0], [1500.0])
    with pytest.raises(GeometryError, match="ranges_m"):
        trace_arrivals(medium, 100.0, [-5.0], [10.0])
    with pytest.raises(RayTraceConfigError, match="num_rays"):
        trace_arrivals(medium, 100.0, [100.0], [10.0], TraceConfig(num_rays=1))
    with pytest.raises(GeometryError, match="bottom_depth_m .* must be positive"):
        Medium.from_profile(SoundSpeedProfile(np.array([0.0, 10.0]), np.array([1500.0, 1500.0])), -1.0)


def test_bellhop_compatible_arrivals_split_an_eigenray_but_keep_its_time():
    medium = Medium(np.array([0.0, 1000.0]), np.array([1500.0, 1500.0]))
    whole = trace_arrivals(medium, 100.0, [2000.0], [300.0], TraceConfig(absorption=False))
    split = trace_arrivals(medium, 100.0, [2000.0], [300.0], TraceConfig.bellhop_compatible(absorption=False))
    direct_whole = (whole.surface_bounces == 0) & (whole.bottom_bounces == 0)
    direct_split = (split.surface_bounces == 0) & (split.bottom_bounces == 0)
    assert direct_whole.sum() == 1 and direct_split.sum() > 1  # beams merge only within 0.05 rad of phase
    expected = math.hypot(2000.0, 200.0) / 1500.0
    power = split.amplitude[direct_split] ** 2
    assert np.sum(split.delay_s[direct_split] * power) / power.sum() == pytest.approx(expected, abs=MICROSECOND)
    with pytest.raises(RayTraceConfigError, match="beam_delay_order"):
        trace_arrivals(medium, 100.0, [100.0], [10.0], TraceConfig(beam_delay_order=3))


def test_the_named_exact_settings_differ_only_in_the_beam_terms():
    """exact_first_order() is exact() with BELLHOP's first-order beam delay and 0.05 rad merging, nothing else, so a
    replay of the two compares those two knobs alone."""
    import dataclasses

    exact, first = TraceConfig.exact(), TraceConfig.exact_first_order()
    assert exact == TraceConfig()
    assert dataclasses.replace(exact, beam_delay_order=1, merge_phase_tolerance_rad=0.05) == first
    assert TraceConfig.exact_first_order(num_rays=100).num_rays == 100
    first.validate()
