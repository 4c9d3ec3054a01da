"""VirtualOcean: the profile it defines, its commands, its hashes, and group velocity on cached ray tables."""

import csv
import dataclasses
import hashlib
import inspect
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import onboard
from onboard import (GeometryError, GroupVelocityConfig, Medium, ProfileError, RayTableCache, SoundSpeedProfile,
                     TraceConfig, VirtualOcean, estimate_group_velocity, icex20, read_vo_file, trace_arrivals,
                     weights_hash16)
from topside.replay import icex20_oceans, load_events

CHECK_VALUES = Path(__file__).parent / "checkvalues" / "gvel_icex20.csv"
# The exact rays with first-order beam delays and arrivals merged within 0.05 rad (the settings of the check values in
# tests/checkvalues/gvel_icex20.csv, once called "BELLHOP-compatible"): the table machinery is tested on them.
CHECK_TRACE = TraceConfig(beam_delay_order=1, merge_phase_tolerance_rad=0.05)
CHECK_CONFIG = GroupVelocityConfig(trace=CHECK_TRACE)
EXHAUSTIVE = GroupVelocityConfig(trace=dataclasses.replace(CHECK_TRACE, skip_unreachable_rays=False))


@pytest.fixture(scope="module")
def oceans(data_dir):
    return icex20_oceans(data_dir)


@pytest.fixture(scope="module")
def weighted(oceans):
    return oceans["weighted"]


def test_the_profile_is_the_weighted_eof_sum_and_the_medium_its_spline(data_dir, weighted):
    eof_set = read_vo_file(data_dir / icex20.VO_FILE)
    assert np.array_equal(weighted.level_speeds_mps, eof_set.speeds_at_levels(icex20.FIELD_WEIGHTS))
    medium = Medium.from_profile(eof_set.profile(icex20.FIELD_WEIGHTS), icex20.BOTTOM_DEPTH_M, "spline")
    assert np.array_equal(weighted.medium.depth_m, medium.depth_m) and np.array_equal(weighted.medium.c_mps, medium.c_mps)
    assert weighted.medium is weighted.medium  # derived once
    assert weighted.set_id == eof_set.set_id


def test_a_fixed_profile_is_an_ocean_without_eofs(data_dir, oceans):
    hycom = oceans["hycom"]
    assert hycom.eof_set.num_eofs == 0 and hycom.weights.size == 0
    assert np.array_equal(hycom.level_speeds_mps, hycom.eof_set.baseval_mps)
    with pytest.raises(ProfileError, match="EOF number 1 is outside 1..0"):
        hycom.with_weights({1: 1.0})


def test_weight_updates_replace_all_or_only_the_listed_eofs(weighted):
    partial = weighted.with_weights({2: 3.0, 7: -1.0})
    expected = np.array(icex20.FIELD_WEIGHTS)
    expected[1], expected[6] = 3.0, -1.0
    assert np.array_equal(partial.weights, expected)
    assert np.array_equal(weighted.weights, icex20.FIELD_WEIGHTS)  # the original is untouched
    assert np.array_equal(weighted.with_weights(np.ones(7)).weights, np.ones(7))
    with pytest.raises(ProfileError, match="EOF number 8 is outside 1..7"):
        weighted.with_weights({8: 1.0})
    with pytest.raises(ProfileError, match="expected 7 values"):
        weighted.with_weights([1.0, 2.0])
    with pytest.raises(ProfileError, match="finite"):
        weighted.with_weights({1: float("nan")})


def test_base_offset_is_linear_between_levels_flat_beyond_and_zeroes_the_weights(weighted):
    depth = weighted.eof_set.depth_m
    offset = weighted.with_base_offset({10: 1.0, 4: -0.5, 20: 2.0})
    assert not offset.weights.any()
    d = offset.level_speeds_mps - weighted.eof_set.baseval_mps
    assert np.allclose(d[: 5], -0.5) and np.allclose(d[20:], 2.0)
    middle = depth[4] + 0.5 * (depth[10] - depth[4])
    assert np.interp(middle, depth, d) == pytest.approx(np.interp(middle, depth[[4, 10]], [-0.5, 1.0]), abs=0.05)
    assert d[7] == pytest.approx(-0.5 + 1.5 * (depth[7] - depth[4]) / (depth[10] - depth[4]))
    assert offset.base_offset == ((4, -0.5), (10, 1.0), (20, 2.0))
    # Weights later sent on top keep the offset; an empty offset restores the file's baseval.
    on_top = offset.with_weights({1: 2.0})
    assert on_top.base_offset == offset.base_offset and on_top.weights[0] == 2.0
    assert offset.with_base_offset({}).profile_hash == weighted.selected().profile_hash
    with pytest.raises(ProfileError, match="level 39 is outside 0..38"):
        weighted.with_base_offset({39: 1.0})


def test_select_gives_the_file_mean_and_an_ocean_cannot_be_changed_in_place(weighted):
    selected = weighted.with_base_offset({3: 1.0}).selected()
    assert not selected.weights.any() and selected.base_offset == ()
    assert np.array_equal(selected.level_speeds_mps, weighted.eof_set.baseval_mps)
    with pytest.raises(ValueError):
        weighted.weights[0] = 0.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        weighted.bottom_depth_m = 100.0


def test_the_profile_hash_follows_the_numbers_of_the_medium(data_dir, weighted):
    again = VirtualOcean.from_file(data_dir / icex20.VO_FILE, list(icex20.FIELD_WEIGHTS))
    assert again.profile_hash == weighted.profile_hash and len(again.profile_hash) == 16
    int(again.profile_hash, 16)
    different = {weighted.with_weights({1: -6.111}).profile_hash, weighted.selected().profile_hash,
                 VirtualOcean.from_eof_set(weighted.eof_set, icex20.FIELD_WEIGHTS, 2600.0).profile_hash,
                 VirtualOcean.from_eof_set(weighted.eof_set, icex20.FIELD_WEIGHTS, interpolation="pchip").profile_hash}
    assert weighted.profile_hash not in different and len(different) == 4


def test_weights_hash16_is_the_documented_formula(weighted):
    payload = b"VO-WH1" + struct.pack(">IB", weighted.set_id, 7) + b"".join(
        struct.pack(">i", q) for q in (-6112, 15368, -1441, 2219, 138, -322, -1994)) + b"\x00"  # no base offsets
    assert weighted.weights_hash16 == int.from_bytes(hashlib.sha256(payload).digest()[:2], "big")
    assert 0 <= weighted.weights_hash16 <= 0xFFFF
    # Quantised at the wire resolution: what topside sent and what the vehicle decoded hash alike.
    assert weighted.with_weights({2: 15.3680002}).weights_hash16 == weighted.weights_hash16
    assert weighted.with_weights({2: 15.369}).weights_hash16 != weighted.weights_hash16
    offset = weighted.with_base_offset({5: 0.25})
    payload = b"VO-WH1" + struct.pack(">IB", weighted.set_id, 7) + struct.pack(">i", 0) * 7 + struct.pack(">BBh", 1, 5, 25)
    assert offset.weights_hash16 == int.from_bytes(hashlib.sha256(payload).digest()[:2], "big")
    assert weights_hash16(weighted.set_id, icex20.FIELD_WEIGHTS) == weighted.weights_hash16


def test_group_velocity_checks_every_argument_before_any_kernel(weighted):
    cases = [({"source_depth_m": 0.0}, "source_depth_m must lie in \\(0, 2680\\) m \\(the water column\\), got 0 m"),
             ({"source_depth_m": 2680.0}, "source_depth_m"), ({"receiver_depth_m": -1.0}, "receiver_depth_m"),
             ({"receiver_depth_m": "deep"}, "receiver_depth_m must be a number \\(in m\\), got 'deep'"),
             ({"seed_range_m": 0.0}, "seed_range_m must be positive, got 0 m"),
             ({"owtt_s": float("nan")}, "owtt_s must be finite")]
    good = {"source_depth_m": 30.0, "receiver_depth_m": 30.0, "seed_range_m": 2000.0, "owtt_s": 1.4}
    for change, message in cases:
        with pytest.raises(GeometryError, match=message):
            weighted.group_velocity(**(good | change))
    with pytest.raises(GeometryError, match="bottom_depth_m"):
        VirtualOcean.from_eof_set(weighted.eof_set, bottom_depth_m=-5.0)
    with pytest.raises(ProfileError, match="interpolation"):
        VirtualOcean.from_eof_set(weighted.eof_set, interpolation="cubic")


def _check_values():
    with CHECK_VALUES.open() as handle:
        return list(csv.DictReader(line for line in handle if not line.startswith("#")))


def test_cached_tables_reproduce_the_group_velocity_check_values(data_dir, oceans):
    """20 real events x 3 profiles, against the values of the tracer before ray tables existed."""
    events = {e.event: e for e in load_events(data_dir)}
    rows = _check_values()
    assert len(rows) == 120
    for row in rows:
        e = events[int(row["event"])]
        got = oceans[row["profile"]].group_velocity(e.tx_depth_m, e.rx_depth_m, e.gps_range_m, e.owtt_s,
                                                    CHECK_CONFIG)[row["criterion"]]
        tolerance = float(row["tolerance_mps"])
        where = f"event {row['event']} {row['profile']} {row['criterion']}"
        assert abs(got.group_velocity_mps - float(row["group_velocity_mps"])) <= tolerance, where
        assert abs(got.group_velocity_std_mps - float(row["group_velocity_std_mps"])) <= tolerance, where
        assert (got.bounces, got.arrival_count) == (int(row["bounces"]), int(row["arrival_count"])), where


def test_cached_tables_give_the_answer_of_tracing_every_ray(data_dir, oceans):
    """Both paths on a few dozen real events (both criteria, all fields), to the bit; every ray at every receiver."""
    events = [e for e in load_events(data_dir) if e.owtt_s <= icex20.MAX_OWTT_S]
    for k, event in enumerate(events[7::43]):
        ocean = oceans[("weighted", "baseline", "hycom")[k % 3]]
        args = (event.tx_depth_m, event.rx_depth_m, event.insitu_range_m or event.gps_range_m, event.owtt_s)
        fast = ocean.group_velocity(*args, CHECK_CONFIG)
        slow = estimate_group_velocity(ocean.medium, *args, config=EXHAUSTIVE)
        for criterion in ("mbc", "nbc"):
            a, b = dataclasses.asdict(fast[criterion]), dataclasses.asdict(slow[criterion])
            assert np.array_equal(a.pop("bounce_mean_delay_s"), b.pop("bounce_mean_delay_s"), equal_nan=True)
            assert a == b, (event.event, criterion)


DUCT = SoundSpeedProfile(np.array([0.0, 60.0, 150.0, 400.0, 1200.0, 3000.0]),
                         np.array([1440.0, 1436.0, 1446.0, 1440.0, 1452.0, 1480.0]), "duct")


@pytest.mark.parametrize("source_m, ranges_m, depths_m", [
    (30.0, 2148.0 + np.linspace(-5, 5, 11), 90.0 + np.linspace(-10, 10, 11)),   # near the surface duct
    (90.0, 9000.0 + np.linspace(-5, 5, 6), np.linspace(480.0, 520.0, 5)),        # far, mid water
    (20.0, [50.0, 400.0, 3000.0, 12000.0], [0.0, 5.0, 2500.0, 2680.0]),          # surface and bottom receivers
    (1000.0, np.linspace(100.0, 6000.0, 7), [995.0, 1005.0, 1500.0]),            # a deep source
], ids=["duct", "far-mid-water", "boundaries", "deep-source"])
def test_ray_table_arrivals_equal_those_of_tracing_every_ray(source_m, ranges_m, depths_m):
    """Geometries that take every branch of the ray-skipping bound (turning and reflecting rays, receivers at the
    surface and the bottom, spans across bounces), against every ray traced and evaluated at every receiver."""
    ocean = VirtualOcean.from_profile(DUCT, 2680.0)
    config = dataclasses.replace(CHECK_TRACE, num_rays=1200)
    table = ocean.ray_table(source_m, config).arrivals(ranges_m, depths_m)
    exhaustive = trace_arrivals(ocean.medium, source_m, ranges_m, depths_m,
                                dataclasses.replace(config, skip_unreachable_rays=False))
    assert len(exhaustive) > 0
    for name in (f.name for f in dataclasses.fields(exhaustive)):
        assert np.array_equal(getattr(table, name), getattr(exhaustive, name)), name


def test_rays_of_equal_ray_parameter_share_their_rows_and_each_has_the_rows_it_would_have_alone():
    """A symmetric fan's mirrored rays have the same ray parameter, so the same half-cycle: the table keeps it
    once (about 60 % of the memory). Every ray's block must be exactly what tabulating that ray alone gives."""
    from onboard.acoustics import _kernels as K

    ocean = VirtualOcean.from_profile(DUCT, 2680.0)
    table = ocean.ray_table(30.0, dataclasses.replace(CHECK_TRACE, num_rays=1200))
    offsets, counts = table.rays[:, K.RAY_OFFSET].astype(int), table.rays[:, K.RAY_ROWS].astype(int)
    assert table.rows.shape[0] < 0.75 * counts.sum()
    assert len(set(offsets[counts > 0])) < np.count_nonzero(counts)
    source_index = int(np.searchsorted(table.node_depth_m, 30.0))
    for k in np.flatnonzero(counts):
        alone, scratch = np.empty((counts[k], K.NUM_COLS)), np.zeros((1, K.NUM_RAY))
        rows, _, _ = K.build_half_cycle(table.node_depth_m, table.node_c_mps, source_index, table.rays[k, K.RAY_P],
                                        alone, scratch, 0)
        assert rows == counts[k] and np.array_equal(table.rows[offsets[k]:offsets[k] + rows], alone), k


def test_ray_tables_are_shared_by_equal_profiles_and_bounded():
    cache = RayTableCache(max_bytes=1)  # room for the newest table only
    ocean = VirtualOcean.from_profile(DUCT, 2680.0)
    config = TraceConfig(num_rays=100)
    first = cache.get(ocean, 30.0, config)
    assert cache.get(VirtualOcean.from_profile(DUCT, 2680.0), 30.0, config) is first  # same profile hash
    cache.get(ocean, 90.0, config)
    assert len(cache) == 1 and cache.builds == 2 and cache.hits == 1
    assert cache.get(ocean, 30.0, config) is not first  # evicted, built again
    big = RayTableCache()
    assert big.get(ocean, 30.0, config) is not big.get(ocean, 30.0, TraceConfig(num_rays=101))
    assert ocean.ray_table(30.0, config) is ocean.ray_table(30.0, config)  # the process-wide cache


def test_a_switch_of_ocean_can_drop_the_old_profiles_tables():
    cache = RayTableCache()
    config = TraceConfig(num_rays=100)
    old, new = VirtualOcean.from_profile(DUCT, 2680.0), VirtualOcean.from_profile(DUCT, 2000.0)
    for depth in (20.0, 30.0):
        cache.get(old, depth, config)
    kept = cache.get(new, 30.0, config)
    assert len(cache) == 3 and cache.discard_other_profiles(new.profile_hash) == 2
    assert len(cache) == 1 and cache.get(new, 30.0, config) is kept and cache.builds == 3


def test_every_kernel_is_cached_and_releases_the_gil():
    from numba.core.registry import CPUDispatcher

    from onboard.acoustics import _kernels

    kernels = [f for _, f in inspect.getmembers(_kernels) if isinstance(f, CPUDispatcher)]
    assert len(kernels) > 20
    for kernel in kernels:
        assert kernel.targetoptions.get("nogil"), kernel.__name__
        assert type(kernel._cache).__name__ == "FunctionCache", kernel.__name__  # cache=True


def test_the_packages_export_their_api_and_load_it_lazily():
    for package in (onboard, onboard.acoustics):
        for name in package.__all__:
            assert getattr(package, name) is not None, name
    code = "import sys, onboard, onboard.acoustics; from onboard import AcousticsError, icex20; print('numba' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() == "False"
