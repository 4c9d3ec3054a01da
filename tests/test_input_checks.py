"""Every public entry of the acoustic core refuses bad input with a typed error that names the argument.

Bad input must never reach a numba kernel: there it would trace nonsense, return NaN or raise a bare arithmetic
error. Each case below is one check; the error type and the argument's name in the message are both asserted.
"""

import math
import subprocess
import sys

import numpy as np
import pytest

from onboard import (GeometryError, GroupVelocityConfig, Medium, ProfileError, RayTraceConfigError,
                     SoundSpeedProfile, TraceConfig, build_ray_table, estimate_group_velocity, harmonic_mean_speed,
                     icex20, receiver_grid, timefronts, trace_arrivals, trace_paths)

ISO = Medium(np.array([0.0, 1000.0]), np.array([1500.0, 1500.0]))
FEW_RAYS = TraceConfig(num_rays=20)
NAN, INF = float("nan"), float("inf")


@pytest.mark.parametrize("depth,speed,error,name", [
    ([0.0, 500.0, 400.0], [1500.0, 1501.0, 1502.0], ProfileError, "increase strictly"),  # decreasing depths
    ([0.0, 500.0, 500.0], [1500.0, 1501.0, 1502.0], ProfileError,  # a repeated depth with two sound speeds
     r"increase strictly, got 500 m then 500 m at nodes 1 and 2 \(1501 and 1502 m/s\)"),
    ([0.0, 0.0], [1500.0, 1500.0], ProfileError, "at least 2 distinct depths"),
    ([0.0, NAN], [1500.0, 1500.0], ProfileError, "Medium depth_m must be finite"),
    ([0.0, INF], [1500.0, 1500.0], ProfileError, "Medium depth_m must be finite"),
    ([0.0, 100.0], [1500.0, INF], ProfileError, r"Medium c_mps must be finite, got inf at 100 m \(node 1\)"),
    ([0.0, 100.0], [1500.0, 0.0], ProfileError, "Medium c_mps must be > 0"),
    ([0.0, 100.0], [-1500.0, 1500.0], ProfileError, "Medium c_mps must be > 0"),
    ([10.0, 100.0], [1500.0, 1500.0], ProfileError, "must start at the surface"),
    ([-5.0, 100.0], [1500.0, 1500.0], ProfileError, "Medium depth_m must be >= 0"),
    ([0.0], [1500.0], ProfileError, "at least 2"),
    ([0.0, 100.0], [1500.0, 1500.0, 1500.0], ProfileError, "same length"),
])
def test_medium_refuses_bad_nodes(depth, speed, error, name):
    with pytest.raises(error, match=name):
        Medium(np.array(depth), np.array(speed))


@pytest.mark.parametrize("kwargs,name", [
    ({"bottom_depth_m": NAN}, "bottom_depth_m"),
    ({"bottom_depth_m": -1.0}, "bottom_depth_m"),
    ({"bottom_depth_m": 100.0, "grid_step_m": 0.0}, "grid_step_m"),
    ({"bottom_depth_m": 100.0, "layer_tolerance_mps": -0.1}, "layer_tolerance_mps"),
    ({"bottom_depth_m": 100.0, "grid_step_m": 1e-5}, "grid_step_m 1e-05 m to bottom_depth_m 100 m is 1e[+]07 samples"),
    ({"bottom_depth_m": 1e300}, "bottom_depth_m 1e[+]300 m"),
])
def test_medium_from_profile_refuses_bad_settings(kwargs, name):
    profile = SoundSpeedProfile(np.array([0.0, 10.0]), np.array([1500.0, 1500.0]))
    with pytest.raises(GeometryError, match=name):
        Medium.from_profile(profile, **kwargs)


def test_a_medium_merges_a_node_repeated_with_its_sound_speed():
    medium = Medium(np.array([0.0, 500.0, 500.0, 1000.0]), np.array([1500.0, 1501.0, 1501.0, 1502.0]))
    assert medium.depth_m.tolist() == [0.0, 500.0, 1000.0] and medium.c_mps.tolist() == [1500.0, 1501.0, 1502.0]


def test_medium_from_profile_refuses_an_unknown_interpolant():
    profile = SoundSpeedProfile(np.array([0.0, 10.0]), np.array([1500.0, 1500.0]))
    with pytest.raises(ProfileError, match="method must be one of"):
        Medium.from_profile(profile, 100.0, method="cubic")


@pytest.mark.parametrize("source,name", [
    (NAN, "source_depth_m must be finite"),
    (INF, "source_depth_m must be finite"),
    (0.0, r"source_depth_m must lie in \(0, 1000\)"),
    (1000.0, r"source_depth_m must lie in \(0, 1000\)"),
    (1200.0, r"source_depth_m must lie in \(0, 1000\)"),
    ("deep", "source_depth_m must be a number"),
])
@pytest.mark.parametrize("entry", ["trace_arrivals", "build_ray_table"])
def test_the_source_depth_is_checked(entry, source, name):
    with pytest.raises(GeometryError, match=name):
        if entry == "trace_arrivals":
            trace_arrivals(ISO, source, [100.0], [10.0], FEW_RAYS)
        else:
            build_ray_table(ISO, source, FEW_RAYS)


RECEIVER_CASES = [
    ([NAN], [10.0], "ranges_m .* must be finite"),
    ([-5.0], [10.0], r"ranges_m .* must be > 0"),
    ([0.0], [10.0], r"ranges_m .* must be > 0"),
    ([2.0e6], [10.0], r"ranges_m .* must be <= 1e\+06"),  # beyond the tables
    ([], [10.0], "ranges_m .* non-empty"),
    ([100.0], [INF], "depths_m .* must be finite"),
    ([100.0], [1500.0], r"depths_m .* must be <= 1000"),
    ([100.0], [-1.0], r"depths_m .* must be >= 0"),
]


@pytest.mark.parametrize("ranges,depths,name", RECEIVER_CASES)
def test_trace_arrivals_checks_the_receivers(ranges, depths, name):
    with pytest.raises(GeometryError, match=name):
        trace_arrivals(ISO, 100.0, ranges, depths, FEW_RAYS)


@pytest.mark.parametrize("ranges,depths,name", RECEIVER_CASES)
def test_a_ray_table_checks_the_receivers(ranges, depths, name):
    table = build_ray_table(ISO, 100.0, FEW_RAYS)
    with pytest.raises(GeometryError, match=name):
        table.arrivals(ranges, depths)


@pytest.mark.parametrize("config,name", [
    (TraceConfig(num_rays=1), "num_rays must be at least 2"),
    (TraceConfig(num_rays=2.5), "num_rays must be an integer"),
    (TraceConfig(min_angle_deg=NAN), "min_angle_deg must be finite"),
    (TraceConfig(max_angle_deg=95.0), "max_angle_deg <= 89.9"),
    (TraceConfig(frequency_hz=INF), "frequency_hz must be finite"),
    (TraceConfig(frequency_hz=0.0), "frequency_hz must be positive"),
    (TraceConfig(bottom_sound_speed_mps=-1.0), "bottom_sound_speed_mps must be positive"),
    (TraceConfig(bottom_attenuation_db_per_wavelength=NAN), "bottom_attenuation_db_per_wavelength must be finite"),
    (TraceConfig(beam_window_sigmas=0.0), "beam_window_sigmas must be positive"),
    (TraceConfig(min_beam_width_m=NAN), "min_beam_width_m must be finite"),
    (TraceConfig(beam_delay_order=3), "beam_delay_order must be 0, 1 or 2"),
    (TraceConfig(merge_phase_tolerance_rad=NAN), "merge_phase_tolerance_rad must not be negative"),
    ("fast", "config must be a TraceConfig"),
])
def test_tracer_settings_are_checked(config, name):
    with pytest.raises(RayTraceConfigError, match=name):
        trace_arrivals(ISO, 100.0, [100.0], [10.0], config)


@pytest.mark.parametrize("angles,times,name", [
    ([95.0], [0.5], r"angles_deg must be < 90"),  # once a bare ZeroDivisionError from inside a kernel
    ([-90.0], [0.5], r"angles_deg must be > -90"),
    ([NAN], [0.5], "angles_deg must be finite"),
    ([10.0], [NAN], "times_s must be finite"),  # once range NaN at depth 0
    ([10.0], [-1.0], "times_s must be >= 0"),
    ([10.0], [1.0e4], "times_s must be <= 666.667"),  # a ray would leave the 1000 km the tables cover
])
def test_timefronts_check_angles_and_times(angles, times, name):
    with pytest.raises(GeometryError, match=name):
        timefronts(ISO, 100.0, angles, times)


@pytest.mark.parametrize("angles,max_range,step,name", [
    ([90.0], 500.0, 5.0, "angles_deg must be < 90"),
    ([10.0], NAN, 5.0, "max_range_m must be finite"),
    ([10.0], 2.0e6, 5.0, r"max_range_m must be <= 1e\+06"),
    ([10.0], 500.0, 0.0, "step_m must be positive"),
])
def test_trace_paths_checks_its_arguments(angles, max_range, step, name):
    with pytest.raises(GeometryError, match=name):
        trace_paths(ISO, 100.0, angles, max_range, step)


@pytest.mark.parametrize("source,receiver,seed,owtt,name", [
    (NAN, 100.0, 1000.0, 0.7, "source_depth_m must be finite"),
    (1000.0, 100.0, 1000.0, 0.7, "source_depth_m must lie in"),
    (100.0, NAN, 1000.0, 0.7, "receiver_depth_m must be finite"),
    (100.0, 1001.0, 1000.0, 0.7, "receiver_depth_m must lie in"),
    (100.0, 100.0, -3.0, 0.7, "seed_range_m .*seed range.* must be positive"),
    (100.0, 100.0, INF, 0.7, "seed_range_m .* must be finite"),
    (100.0, 100.0, 2.0e6, 0.7, r"seed_range_m .* must be <= 1e\+06"),
    (100.0, 100.0, 1000.0, NAN, "owtt_s .*one-way travel time.* must be finite"),
    (100.0, 100.0, 1000.0, 0.0, "owtt_s .* must be positive"),
])
def test_the_group_velocity_checks_the_geometry(source, receiver, seed, owtt, name):
    with pytest.raises(GeometryError, match=name):
        estimate_group_velocity(ISO, source, receiver, seed, owtt, GroupVelocityConfig(trace=FEW_RAYS))


@pytest.mark.parametrize("config,name", [
    (GroupVelocityConfig(grid_width_m=NAN), "grid_width_m .* must be finite"),
    (GroupVelocityConfig(grid_height_m=-1.0), "grid_height_m .* must not be negative"),
    (GroupVelocityConfig(grid_ranges=0), "grid_ranges .* must be at least 1"),
    (GroupVelocityConfig(max_bounces=-1), "max_bounces must be at least 0"),
    (GroupVelocityConfig(trace=None), "trace must be a TraceConfig"),
])
def test_group_velocity_settings_are_checked(config, name):
    with pytest.raises(RayTraceConfigError, match=name):
        estimate_group_velocity(ISO, 100.0, 100.0, 1000.0, 0.7, config)


def test_the_receiver_grid_checks_its_centre():
    with pytest.raises(GeometryError, match="seed_range_m .* must be finite"):
        receiver_grid(NAN, 30.0, GroupVelocityConfig(), icex20.BOTTOM_DEPTH_M)
    with pytest.raises(GeometryError, match="receiver_depth_m must lie in"):
        receiver_grid(1000.0, 3000.0, GroupVelocityConfig(), icex20.BOTTOM_DEPTH_M)


def test_the_harmonic_mean_checks_its_depths():
    with pytest.raises(ProfileError, match="z2_m must be finite"):
        harmonic_mean_speed(np.array([0.0, 100.0]), np.array([1500.0, 1510.0]), 10.0, NAN)
    with pytest.raises(ProfileError, match="not strictly increasing"):
        harmonic_mean_speed(np.array([0.0, 100.0, 50.0]), np.array([1500.0, 1510.0, 1505.0]), 10.0, 20.0)


def test_good_input_still_traces():
    # The checks refuse only what is wrong: a grid on the water's edges (surface, bottom) is fine.
    arrivals = trace_arrivals(ISO, 100.0, [500.0, 1.0e6], [0.0, 1000.0], FEW_RAYS)
    assert len(arrivals) > 0 and np.all(np.isfinite(arrivals.delay_s))
    ranges, depths = timefronts(ISO, 100.0, [10.0], [0.0, 0.5])
    assert ranges[0, 0] == pytest.approx(0.0, abs=1e-6)
    assert ranges[0, 1] == pytest.approx(750.0 * math.cos(math.radians(10.0)), abs=1e-3)


def _vo(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vocli", *args], capture_output=True, text=True)


def test_vo_prints_a_project_error_as_one_line_with_status_2(data_dir):
    vo_file = str(data_dir / icex20.VO_FILE)
    completed = _vo("gvel", "--vo", vo_file, "--source-depth", "30", "--receiver-depth", "nan",
                    "--seed-range", "3139.7", "--owtt", "2.19598", "--rays", "50")
    assert completed.returncode == 2
    assert completed.stderr.splitlines() == ["vo gvel: error: receiver_depth_m must be finite, got nan m"]
    assert completed.stdout == ""
    missing = _vo("gvel", "--vo", "no-such-file.nc", "--source-depth", "30", "--receiver-depth", "30",
                  "--seed-range", "3139.7", "--owtt", "2.19598")
    assert missing.returncode == 2 and len(missing.stderr.splitlines()) == 1
    assert "no-such-file.nc" in missing.stderr and "Traceback" not in missing.stderr


@pytest.mark.parametrize("form", ["separate", "joined"])
def test_vo_gvel_takes_weights_that_start_with_a_minus_sign(data_dir, form):
    weights = ",".join(f"{w:g}" for w in icex20.FIELD_WEIGHTS)
    assert weights.startswith("-")
    option = ["--weights", weights] if form == "separate" else [f"--weights={weights}"]
    completed = _vo("gvel", "--vo", str(data_dir / icex20.VO_FILE), *option, "--source-depth", "30",
                    "--receiver-depth", "30", "--seed-range", "3139.7", "--owtt", "2.19598", "--rays", "200")
    assert completed.returncode == 0, completed.stderr
    assert "nbc: v = " in completed.stdout


def test_vo_gvel_names_a_weight_that_is_not_a_number(data_dir):
    completed = _vo("gvel", "--vo", str(data_dir / icex20.VO_FILE), "--weights", "-1,x", "--source-depth", "30",
                    "--receiver-depth", "30", "--seed-range", "3139.7", "--owtt", "2.19598")
    assert completed.returncode == 2 and "not a number: 'x'" in completed.stderr
