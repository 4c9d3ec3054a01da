"""Property tests: any finite sound speed profile traces, or raises the acoustic core's own error naming the depth.

Issue 18, item 1: real Sea-Bird casts crashed `rank` with a ZeroDivisionError inside the tracer whenever the source
sat on a local sound speed minimum or beside a flat 1 m layer. The profiles drawn here are noisy casts like those:
random gradients, noise, a CTD's resolution (which makes flat layers and repeated values), and on purpose the
cases that broke it: a local minimum at the source, a flat 1 m layer beside it, constant c, repeated depths (with
the same sound speed: merged; with another: refused), a source exactly on a sample. Every entry is exercised: the
ray tables and their arrivals, timefronts and paths, the group velocity (both arrival modes) and the TDA ranking.
A profile with a depth of two sound speeds must raise `ProfileError` naming that depth; any other profile must
trace, with finite results inside the water column. Nothing else may come out (an AcousticsError, let alone a
ZeroDivisionError, would fail the test).

The normal suite runs a few hundred examples (the draws are seeded, `conftest.py`); the 10^4-example runs the issue
asks for are marked `slow` and deselected by default: `pytest -m slow tests/test_raytrace_properties.py`.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from onboard.acoustics import (GroupVelocityConfig, Medium, ProfileError, SoundSpeedProfile, TraceConfig,
                               build_ray_table, estimate_group_velocity, timefronts, trace_paths)
from onboard.acoustics.vofile import read_vo_file
from onboard.fielddata import PACKAGED_DATA_DIR
from topside.tda import Cast, RankConfig, TdaError, preprocess, rank
from topside.tda.ranking import ICEX20_LAUNCH_ANGLES_DEG

# The TDA computes nothing from T and S here, but keep its once-per-run Arctic-water warning out of the output.
pytestmark = pytest.mark.filterwarnings("ignore::onboard.acoustics.soundspeed.SoundSpeedRangeWarning")

SLOW_EXAMPLES = 10_000
QUICK = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


# --------------------------------------------------------------------------------------------- noisy profiles


@st.composite
def noisy_profiles(draw, max_bottom_m: float = 400.0):
    """(depth_m, c_mps, source_depth_m, bottom_depth_m, conflict_depth_m or None): a noisy cast-like profile."""
    bottom = draw(st.sampled_from([12.0, 40.0, 100.0, 250.0, max_bottom_m]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    if draw(st.booleans()):  # a 1 m grid (a binned cast)
        depth = np.arange(0.0, bottom + 1.0)
    else:  # raw samples at uneven spacing, not always from the surface nor to the bottom
        steps = rng.uniform(0.05, 3.0, size=int(2 * bottom / 0.5) + 4)
        depth = np.cumsum(steps) + draw(st.sampled_from([0.0, 0.3, 2.0]))
        depth = depth[depth <= bottom * draw(st.sampled_from([0.5, 1.0, 1.2]))]
        if depth.size < 2:
            depth = np.array([0.0, bottom])
    shape = draw(st.sampled_from(["gradients", "constant", "arctic"]))
    if shape == "constant":
        c = np.full(depth.size, draw(st.floats(1430.0, 1500.0)))
    elif shape == "arctic":  # cold surface duct, the Beaufort Lens' warm maximum, a minimum below it
        c = 1433.0 + 0.2 * depth - 0.004 * depth**2 * (depth < 60) + np.where(depth >= 60, -12.0 + 0.016 * depth, 0)
        c = c + rng.normal(0.0, 0.02, depth.size).cumsum() * 0.1
    else:
        knots = np.sort(rng.uniform(0.0, bottom, size=draw(st.integers(0, 4))))
        gradients = rng.uniform(-0.2, 0.2, size=knots.size + 1)
        c = draw(st.floats(1430.0, 1500.0)) + np.zeros(depth.size)
        edges = np.concatenate(([0.0], knots, [np.inf]))
        for g, lo, hi in zip(gradients, edges[:-1], edges[1:]):
            c += g * np.clip(depth - lo, 0.0, hi - lo)
    noise = draw(st.sampled_from([0.0, 0.005, 0.05, 0.5]))
    c = c + rng.normal(0.0, noise, depth.size)
    resolution = draw(st.sampled_from([None, 0.001, 0.01, 0.1]))  # an instrument's resolution makes flat layers
    if resolution is not None:
        c = np.round(c / resolution) * resolution
    inner = np.flatnonzero((depth > 0.0) & (depth < bottom))
    on_sample = inner.size > 0 and draw(st.booleans())
    if on_sample:
        i = int(inner[draw(st.integers(0, inner.size - 1))])
        source = float(depth[i])
        feature = draw(st.sampled_from(["none", "minimum", "flat above", "flat below", "flat both"]))
        if feature == "minimum" and 0 < i < depth.size - 1:
            c[i] = min(c[i - 1], c[i + 1]) - draw(st.sampled_from([0.0, 1e-9, 1e-3, 0.05, 2.0]))
        if feature in ("flat above", "flat both") and i > 0:
            c[i - 1] = c[i]
        if feature in ("flat below", "flat both") and i < depth.size - 1:
            c[i + 1] = c[i]
    else:
        source = draw(st.floats(0.01, bottom - 0.01))
    conflict = None
    repeats = draw(st.sampled_from(["none", "same", "different"]))
    if repeats != "none" and depth.size > 2:
        i = draw(st.integers(0, depth.size - 1))
        extra = c[i] if repeats == "same" else c[i] + draw(st.sampled_from([1e-3, 0.5, -0.5]))
        depth = np.insert(depth, i + 1, depth[i])
        c = np.insert(c, i + 1, extra)
        if repeats == "different":
            conflict = float(depth[i])
    return depth, c, source, bottom, conflict


def _medium(depth, c, bottom, method):
    return Medium.from_profile(SoundSpeedProfile(depth, c, "noisy cast"), bottom, method=method)


def _refused_as_expected(error: ProfileError, conflict) -> None:
    """The only profiles that may not trace are those with a depth of two sound speeds, named in the error."""
    assert conflict is not None, f"a valid profile was refused: {error}"
    assert f"two sound speeds at {conflict:g} m" in str(error)


def _fans(draw_odd: bool, num: int, half_width_deg: float) -> TraceConfig:
    # An odd symmetric fan has an exactly horizontal ray, the one that found the bugs.
    return TraceConfig(num_rays=num + (1 if draw_odd and num % 2 == 0 else 0), min_angle_deg=-half_width_deg,
                       max_angle_deg=half_width_deg)


# --------------------------------------------------------------------------------------------- the tracer


def check_tracer(case, method, odd, num_rays, half_width_deg):
    depth, c, source, bottom, conflict = case
    try:
        medium = _medium(depth, c, bottom, method)
    except ProfileError as error:
        _refused_as_expected(error, conflict)
        return
    assert conflict is None, "a depth with two sound speeds was accepted"
    c_max = float(np.max(medium.c_mps))
    times = np.array([0.0, 0.01, 0.6, 2.0, 5.0])
    r, z = timefronts(medium, source, ICEX20_LAUNCH_ANGLES_DEG, times)
    assert np.all(np.isfinite(r)) and np.all(np.isfinite(z))
    # No ray outruns the fastest sound speed. The margin is for a ray within ~1e-8 rad of horizontal that is not
    # exactly horizontal in float64 (cos = 1 - 1 ulp): its sound speed is recovered from sin ~ 1e-8, good to
    # c * eps, and its time to ~1e-7 relative (a nanosecond at 15 m); it still moves on its own tiny angle.
    reach = r - times * c_max * (1.0 + 1e-6)
    assert np.all(r >= 0.0) and np.all(reach <= 1e-6), f"a ray outran c_max by {reach.max():g} m ({source=})"
    assert np.all(z >= -1e-9) and np.all(z <= bottom + 1e-9), f"depths {z.min():g}..{z.max():g} m ({source=})"
    start = np.abs(z[:, 0] - source).max()
    assert np.all(r[:, 0] <= 1e-6) and start <= 1e-6, f"a ray starts {start:g} m off the source"
    paths = trace_paths(medium, source, [-20.0, -1e-3, 0.0, 1e-3, 20.0], 300.0, 25.0)
    assert np.all(np.isfinite(paths.depth_m)) and np.all(np.isfinite(paths.travel_time_s))
    assert np.all(np.diff(paths.travel_time_s, axis=1) > 0.0)
    config = _fans(odd, num_rays, half_width_deg)
    table = build_ray_table(medium, source, config)
    arrivals = table.arrivals(np.array([5.0, 150.0, 1000.0, 4000.0]), np.linspace(0.0, bottom, 7))
    # Finite; not always positive: a Gaussian beam carries its delay to a receiver far off the ray by its
    # wavefront slope and curvature (beam_delay_order 2), which a few wide beams at 5 m range can overshoot.
    assert np.all(np.isfinite(arrivals.delay_s))
    assert np.all(np.isfinite(arrivals.amplitude)) and np.all(arrivals.amplitude >= 0.0)


tracer_cases = dict(case=noisy_profiles(), method=st.sampled_from(["linear", "pchip", "spline"]), odd=st.booleans(),
                    num_rays=st.integers(2, 120), half_width_deg=st.sampled_from([1e-6, 0.5, 30.0, 60.0, 89.9]))


@settings(max_examples=200, **QUICK)
@given(**tracer_cases)
def test_ray_tables_timefronts_and_paths_take_any_profile(case, method, odd, num_rays, half_width_deg):
    check_tracer(case, method, odd, num_rays, half_width_deg)


@pytest.mark.slow
@settings(max_examples=SLOW_EXAMPLES, **QUICK)
@given(**tracer_cases)
def test_ray_tables_timefronts_and_paths_take_any_profile_10k(case, method, odd, num_rays, half_width_deg):
    check_tracer(case, method, odd, num_rays, half_width_deg)


# --------------------------------------------------------------------------------------------- group velocity


def check_group_velocity(case, arrivals, receiver_fraction, seed_range_m, num_rays):
    depth, c, source, bottom, conflict = case
    try:
        medium = _medium(depth, c, bottom, "spline")
    except ProfileError as error:
        _refused_as_expected(error, conflict)
        return
    trace = (TraceConfig.bellhop_compatible(num_rays=num_rays) if arrivals == "bellhop"
             else TraceConfig.exact(num_rays=num_rays))
    config = GroupVelocityConfig(grid_ranges=5, grid_depths=5, trace=trace)
    receiver = receiver_fraction * bottom
    owtt = seed_range_m / 1450.0
    estimates = estimate_group_velocity(medium, source, receiver, seed_range_m, owtt, config)
    for name, estimate in estimates.items():
        assert math.isfinite(estimate.group_velocity_mps) and estimate.group_velocity_mps > 0.0, (name, estimate)
        assert math.isfinite(estimate.range_m)


gvel_cases = dict(case=noisy_profiles(), arrivals=st.sampled_from(["exact", "exact", "bellhop"]),
                  receiver_fraction=st.sampled_from([0.0, 0.1, 0.5, 1.0]),
                  seed_range_m=st.sampled_from([20.0, 500.0, 3000.0]), num_rays=st.sampled_from([51, 100, 301]))


@settings(max_examples=100, **QUICK)
@given(**gvel_cases)
def test_group_velocity_takes_any_profile(case, arrivals, receiver_fraction, seed_range_m, num_rays):
    check_group_velocity(case, arrivals, receiver_fraction, seed_range_m, num_rays)


@pytest.mark.slow
@settings(max_examples=SLOW_EXAMPLES, **QUICK)
@given(**gvel_cases)
def test_group_velocity_takes_any_profile_10k(case, arrivals, receiver_fraction, seed_range_m, num_rays):
    check_group_velocity(case, arrivals, receiver_fraction, seed_range_m, num_rays)


# --------------------------------------------------------------------------------------------- the TDA ranking

_EOF_SET = []


def _eof_set():
    if not _EOF_SET:
        _EOF_SET.append(read_vo_file(PACKAGED_DATA_DIR / "eeof_itp_2013.nc"))
    return _EOF_SET[0]


@st.composite
def noisy_casts(draw):
    """A cast as an operator brings it (samples as recorded, 2 m to 60..1100 m) and a source depth for the fan."""
    max_depth = draw(st.sampled_from([60.0, 300.0, 1100.0]))
    depth, c, source, _, _ = draw(noisy_profiles(max_bottom_m=max_depth))
    depth = depth + 2.0  # the TDA discards the top 2 m
    if draw(st.booleans()):  # a cast whose 1 m bins have a local minimum or a flat layer at the source
        source = float(draw(st.sampled_from([10.0, 30.0, 31.0])))
    return depth, c, min(max(source, 1.0), 2600.0)


def check_ranking(cast_samples, mode):
    depth, c, source = cast_samples
    cast = Cast("noisy", None, None, None, depth, c, None, None, "SBE 19plus", "property test")
    try:
        gridded = preprocess(cast, _eof_set().depth_m)
        ranking = rank(gridded, _eof_set(), mode=mode, config=RankConfig(source_depth_m=source))
    except TdaError:
        return  # the TDA's own errors (too few depths, a cast whose rays cannot be traced) are answers
    assert len(ranking.rows) > 0
    for row in ranking.rows:
        assert math.isfinite(row.penalty) and math.isfinite(row.ray_error_m) and math.isfinite(row.ray_spread_m)


tda_cases = dict(cast_samples=noisy_casts(), mode=st.sampled_from(["full", "full", "thesis"]))


@settings(max_examples=25, **QUICK)
@given(**tda_cases)
def test_the_tda_ranking_takes_any_cast(cast_samples, mode):
    check_ranking(cast_samples, mode)


@pytest.mark.slow
@settings(max_examples=SLOW_EXAMPLES, **QUICK)
@given(**tda_cases)
def test_the_tda_ranking_takes_any_cast_10k(cast_samples, mode):
    check_ranking(cast_samples, mode)
