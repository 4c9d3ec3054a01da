"""Ranger: one record per OWTT, on time, off the caller's thread, with flagged fallbacks."""

import itertools
import math
import threading
import time

import numpy as np
import pytest

from onboard import GroupVelocityConfig, SoundSpeedProfile, TraceConfig, VirtualOcean, icex20
from onboard.daemon import FALLBACKS, RangeRequest, RangeRequestError, Ranger, RangingError
from topside.replay import load_events

# An isovelocity ocean with a narrow fan: a receiver 800 m below the source at 500 m gets no arrival.
ISO = VirtualOcean.from_profile(SoundSpeedProfile(np.array([0.0, 1000.0]), np.array([1500.0, 1500.0]), "iso"),
                                1000.0, "linear")
NARROW = GroupVelocityConfig(trace=TraceConfig(min_angle_deg=-1.0, max_angle_deg=1.0, num_rays=50))
_nudge = itertools.count(1)


def fresh(ocean: VirtualOcean) -> VirtualOcean:
    """The ocean with EOF 1 moved by a few mm/s: a profile no ray table exists for yet."""
    return ocean.with_weights({1: float(ocean.weights[0]) + 0.001 * next(_nudge)})


def collect(ranger: Ranger, count: int, timeout_s: float = 120.0) -> list:
    records, give_up = [], time.monotonic() + timeout_s
    while len(records) < count and time.monotonic() < give_up:
        records += ranger.poll()
        time.sleep(0.002)
    assert len(records) == count, f"{len(records)} of {count} records within {timeout_s} s"
    return records


@pytest.fixture(scope="module")
def weighted(data_dir):
    return VirtualOcean.from_file(data_dir / icex20.VO_FILE, icex20.FIELD_WEIGHTS)


@pytest.fixture(scope="module")
def events(data_dir):
    chosen = [e for e in load_events(data_dir) if e.owtt_s <= icex20.MAX_OWTT_S]
    return chosen[3::300]


def request(event, ocean, beacon=10, seed="gps"):
    seed_m = event.gps_range_m if seed == "gps" else seed
    return RangeRequest(beacon, event.tx_depth_m, event.rx_depth_m, event.owtt_s, ocean, seed_m, toa_time_s=1234.5)


@pytest.mark.parametrize("criterion", ["nbc", "mbc"])
def test_within_the_budget_the_record_is_the_virtual_oceans_estimate(weighted, events, criterion):
    with Ranger(budget_s=60.0, criterion=criterion) as ranger:  # generous: may include compiling the kernels
        sequences = [ranger.submit(request(e, weighted, beacon=k)) for k, e in enumerate(events)]
        records = collect(ranger, len(events))
    assert [r.sequence for r in records] == sequences
    for record, event in zip(records, events):
        expected = weighted.group_velocity(event.tx_depth_m, event.rx_depth_m, event.gps_range_m, event.owtt_s)[criterion]
        assert (record.fallback, record.reason, record.criterion) == (None, None, criterion)
        assert record.range_m == expected.range_m and record.group_velocity_mps == expected.group_velocity_mps
        assert record.group_velocity_std_mps == expected.group_velocity_std_mps
        assert record.bounces == expected.bounces and record.seed_range_m == event.gps_range_m
        assert record.profile_hash == weighted.profile_hash and record.toa_time_s == 1234.5
        assert 0.0 < record.latency_s < 60.0
    assert ranger.stats.estimates == len(events) and ranger.pending == 0


def test_a_1_ms_budget_still_answers_every_owtt_flagged_as_fallback(weighted, events):
    ocean = fresh(weighted)  # its ray tables take far longer than 1 ms to build
    with Ranger(budget_s=0.001) as ranger:
        sequences = [ranger.submit(request(e, ocean, beacon=k % 3)) for k, e in enumerate(events * 3)]
        assert ranger.next_deadline() is not None
        records = collect(ranger, len(sequences), timeout_s=10.0)
        assert ranger.poll() == [] and ranger.pending == 0 and ranger.next_deadline() is None
    assert [r.sequence for r in records] == sequences
    for record, event in zip(records, events * 3):
        assert record.reason == "budget" and record.fallback in FALLBACKS and record.bounces == -1
        assert record.latency_s == pytest.approx(0.001, abs=1e-9)  # settled at the deadline
        assert record.range_m == pytest.approx(record.group_velocity_mps * event.owtt_s, rel=1e-15)
        assert math.isnan(record.group_velocity_std_mps)
    first = records[0]
    assert first.fallback == "harmonic"
    assert first.group_velocity_mps == ocean.harmonic_mean_speed(events[0].tx_depth_m, events[0].rx_depth_m)
    assert ranger.stats.budget_fallbacks == len(sequences)


def test_a_late_result_is_not_emitted_but_refreshes_the_link(weighted, events):
    ocean, event = fresh(weighted), events[0]
    with Ranger(budget_s=30.0) as ranger:
        ranger.submit(request(event, ocean, beacon=3), budget_s=0.001)
        (late,) = collect(ranger, 1)
        assert (late.fallback, late.reason) == ("harmonic", "budget")
        give_up = time.monotonic() + 60.0
        while ranger.last_velocity(3) is None and time.monotonic() < give_up:
            assert ranger.poll() == []  # the late result itself never comes out
            time.sleep(0.005)
        expected = ocean.group_velocity(event.tx_depth_m, event.rx_depth_m, event.gps_range_m, event.owtt_s)["nbc"]
        assert ranger.last_velocity(3) == expected.group_velocity_mps
        ranger.submit(request(event, ocean, beacon=3), budget_s=1e-6)
        (next_one,) = collect(ranger, 1)
    assert (next_one.fallback, next_one.reason) == ("last_link", "budget")
    assert next_one.group_velocity_mps == expected.group_velocity_mps
    assert ranger.stats.late_results >= 1


def test_no_arrivals_fall_back_to_the_harmonic_mean_then_to_the_links_last_velocity():
    shadow = RangeRequest(7, 100.0, 900.0, 0.6, ISO, 500.0)
    heard = RangeRequest(7, 100.0, 100.0, 500.0 / 1500.0, ISO, 500.0)
    with Ranger(budget_s=30.0, config=NARROW) as ranger:
        ranger.submit(shadow)
        (first,) = collect(ranger, 1)
        ranger.submit(heard)
        (good,) = collect(ranger, 1)
        ranger.submit(shadow)
        (second,) = collect(ranger, 1)
    assert (first.fallback, first.reason, first.bounces) == ("harmonic", "no_arrivals", -1)
    assert first.group_velocity_mps == pytest.approx(1500.0) and first.range_m == pytest.approx(900.0)
    assert good.fallback is None and good.bounces == 0
    assert (second.fallback, second.reason) == ("last_link", "no_arrivals")
    assert second.group_velocity_mps == good.group_velocity_mps
    assert ranger.stats.no_arrival_fallbacks == 2


def test_every_request_gets_exactly_one_record_in_submission_order(weighted, events):
    woken = threading.Event()
    mixed = [RangeRequest(1, 100.0, 900.0, 0.6, ISO, 500.0), *(request(e, weighted, beacon=2) for e in events),
             RangeRequest(1, 100.0, 100.0, 0.34, ISO, 500.0)]
    with Ranger(budget_s=60.0, on_ready=woken.set) as ranger:
        sequences = []
        for k, item in enumerate(mixed * 2):
            sequences.append(ranger.submit(item))
            if k % 3 == 0:
                time.sleep(0.003)  # let some finish while others are still coming in
        records = collect(ranger, len(sequences))
        time.sleep(0.05)
        assert ranger.poll() == []
    assert woken.is_set()
    assert [r.sequence for r in records] == sequences == list(range(1, len(sequences) + 1))
    assert [r.beacon_id for r in records] == [m.beacon_id for m in mixed * 2]
    stats = ranger.stats
    assert stats.estimates + stats.budget_fallbacks + stats.no_arrival_fallbacks + stats.errors == stats.submitted


def test_without_a_seed_the_fallback_speed_times_the_owtt_seeds_the_estimate(weighted, events):
    event = events[1]
    with Ranger(budget_s=60.0) as ranger:
        ranger.submit(request(event, weighted, seed=None))
        (record,) = collect(ranger, 1)
    seed = weighted.harmonic_mean_speed(event.tx_depth_m, event.rx_depth_m) * event.owtt_s
    assert record.seed_range_m == seed and record.fallback is None
    expected = weighted.group_velocity(event.tx_depth_m, event.rx_depth_m, seed, event.owtt_s)["nbc"]
    assert record.range_m == expected.range_m


def test_bad_requests_and_settings_raise_typed_errors_naming_the_field():
    good = {"beacon_id": 1, "source_depth_m": 30.0, "receiver_depth_m": 30.0, "owtt_s": 1.0, "ocean": ISO}
    for change, message in [({"source_depth_m": 0.0}, "source_depth_m must lie in \\(0, 1000\\) m"),
                            ({"receiver_depth_m": 1001.0}, "receiver_depth_m must lie in \\[0, 1000\\] m"),
                            ({"owtt_s": -1.0}, "owtt_s must be positive"), ({"owtt_s": math.inf}, "owtt_s must be a finite"),
                            ({"seed_range_m": 0.0}, "seed_range_m must be positive or None"),
                            ({"beacon_id": -2}, "beacon_id"), ({"beacon_id": 1.5}, "beacon_id"),
                            ({"ocean": "baseline"}, "ocean must be a VirtualOcean")]:
        with pytest.raises(RangeRequestError, match=message):
            RangeRequest(**(good | change))
    assert RangeRequest(np.int64(3), np.float32(30.0), 30, 1.0, ISO).beacon_id == 3  # numpy scalars, as decoded
    with pytest.raises(RangingError, match="budget_s"):
        Ranger(budget_s=0.0)
    with pytest.raises(RangingError, match="criterion"):
        Ranger(criterion="fastest")
    ranger = Ranger(max_pending=1)
    ranger.submit(RangeRequest(**good), budget_s=30.0)
    with pytest.raises(RangingError, match="max_pending 1"):
        ranger.submit(RangeRequest(**good))
    ranger.close()
    with pytest.raises(RangingError, match="closed"):
        ranger.submit(RangeRequest(**good))
    (settled,) = collect(ranger, 1, timeout_s=5.0)  # what was pending still settles
    assert settled.sequence == 1


# --- tables before they are needed, and the worker's priority --------------------------------------------------------


def test_a_prebuild_builds_every_depth_in_the_background_and_a_request_meanwhile_is_answered(weighted):
    from onboard.ocean import ray_tables

    ocean = fresh(weighted)
    depths = (20.0, 30.0, 90.0)
    with Ranger(budget_s=60.0) as ranger:
        ranger.prebuild(ocean, [30.0, 90.0, 20.0, 30.0])  # duplicates build once
        sequence = ranger.submit(RangeRequest(11, 30.0, 50.0, 1.0, ocean, 1400.0))  # while the tables are built
        assert ranger.wait_prebuilt(60.0)
        record = collect(ranger, 1)[0]
        assert all(ray_tables.holds(ocean, depth) for depth in depths)
        assert (ranger.stats.tables_prebuilt, ranger.stats.prebuild_errors) == (3, 0)
        assert record.sequence == sequence and record.reason is None
        ranger.prebuild(ocean, [5000.0])  # below the bottom: counted, not fatal
        assert ranger.wait_prebuilt(10.0) and ranger.stats.prebuild_errors == 1


def test_the_worker_reports_the_priority_it_got():
    with Ranger() as ranger:
        ranger.submit(RangeRequest(1, 100.0, 100.0, 0.5, ISO, 700.0))
        collect(ranger, 1)
        assert ranger.stats.priority.startswith(("SCHED_RR", "nice", "normal"))
    with Ranger(raise_priority=False) as ranger:
        ranger.submit(RangeRequest(1, 100.0, 100.0, 0.5, ISO, 700.0))
        collect(ranger, 1)
        assert ranger.stats.priority == "normal (not asked)"
