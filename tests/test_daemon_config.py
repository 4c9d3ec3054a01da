"""The daemon's configuration file and the OWTT-from-schedule rule."""

import math
from pathlib import Path

import pytest

from onboard.daemon.config import BeaconTiming, ConfigError, ScheduleConfig, TimingRule, load_config
from onboard.daemon.traveltime import TravelTime, TravelTimeRefused, allowed_instants, owtt_from_toa, slot_instant_before

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "firmware_configs" / "vehicles" / "icex20.toml"


def test_sample_config_loads_with_the_icex20_beacons():
    config = load_config(SAMPLE)
    assert config.modem.modem_id == 1
    assert [b.beacon_id for b in config.beacons] == [16, 11, 13, 10, 12]
    assert config.beacon(13).depth_m == 30.0 and config.beacon(13).timing == BeaconTiming.single_slot(2, config.schedule)
    assert config.ranging.budget_s == 1.0 and config.ranging.criterion == "nbc"
    assert (config.environment.vo_dir / config.environment.initial_set).exists()


def _write(tmp_path, text):
    path = tmp_path / "v.toml"
    path.write_text(SAMPLE.read_text().replace('criterion = "nbc"', text))
    return path


@pytest.mark.parametrize("replacement, key", [
    ('criterion = "fastest"', "ranging.criterion"),
    ('criterion = "nbc"\nbudget_s2 = 1', "ranging.budget_s2"),
    ('criterion = "nbc"\n[schedule2]', "schedule2"),
])
def test_bad_values_name_the_key(tmp_path, replacement, key):
    with pytest.raises(ConfigError) as info:
        load_config(_write(tmp_path, replacement))
    assert info.value.key == key
    assert str(tmp_path / "v.toml") in str(info.value)


def test_a_file_may_override_a_base_file(tmp_path):
    path = tmp_path / "demo.toml"
    path.write_text(f'base = "{SAMPLE}"\n[modem]\ndevice = "/dev/pts/9"\n[schedule]\ncycle_s = 42.0\nown_slot = 6\n')
    config = load_config(path)
    assert config.modem.device == "/dev/pts/9" and config.modem.modem_id == 1  # merged with the base's table
    assert (config.schedule.cycle_s, config.schedule.own_slot) == (42.0, 6)
    assert len(config.beacons) == 5
    path.write_text(f'base = "{SAMPLE}"\n[schedule]\nown_slot = 5\n')
    with pytest.raises(ConfigError, match="own_slot"):
        load_config(path)  # slot 5 of 6 s ends at 36 s: beyond the base's 30 s cycle


def test_missing_file_and_bad_toml_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "absent.toml")
    (tmp_path / "bad.toml").write_text("[modem\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(tmp_path / "bad.toml")


SCHEDULE = ScheduleConfig(cycle_s=30.0, slot_s=6.0, epoch_s=0.0)
T0 = 1583858280.0  # 2020-03-10T16:38:00Z, a multiple of 30 s


def test_slot_instants_follow_the_cycle():
    assert slot_instant_before(T0 + 7.9, 1, SCHEDULE) == T0 + 6.0
    assert slot_instant_before(T0 + 5.9, 1, SCHEDULE) == T0 - 24.0


def test_owtt_from_the_slot_and_from_the_ping_time():
    got = owtt_from_toa(T0 + 6.0 + 1.234567, 1, SCHEDULE)
    assert got.transmit_time_s == T0 + 6.0 and got.owtt_s == pytest.approx(1.234567, abs=5e-7)  # POSIX seconds in float64: 0.24 us steps
    # A ping stamped with its slot instant (1 ms resolution) picks the same slot.
    got = owtt_from_toa(T0 + 6.0 + 1.234567, 1, SCHEDULE, ping_time_s=T0 + 6.0004)
    assert got.transmit_time_s == T0 + 6.0


def test_refusals_say_why():
    late = owtt_from_toa(T0 + 6.0 + 4.5, 1, SCHEDULE)
    assert isinstance(late, TravelTimeRefused) and late.reason == "owtt_out_of_range"
    off_slot = owtt_from_toa(T0 + 9.0, 1, SCHEDULE, ping_time_s=T0 + 7.5)
    assert isinstance(off_slot, TravelTimeRefused) and off_slot.reason == "slot_mismatch"
    unknown = owtt_from_toa(T0 + 9.0, None, SCHEDULE)
    assert isinstance(unknown, TravelTimeRefused) and unknown.reason == "no_slot"
    assert owtt_from_toa(T0 + 9.0, None, SCHEDULE, ping_time_s=T0 + 8.0).owtt_s == pytest.approx(1.0)


def _beacon_file(tmp_path, beacon_lines: str, schedule: str = "") -> Path:
    """The sample with one beacon table of our own (arrays of tables replace the base's)."""
    path = tmp_path / "b.toml"
    path.write_text(f'base = "{SAMPLE}"\n[schedule]\ncycle_s = 30.0\n{schedule}\n'
                    f'[[beacon]]\nid = 12\nname = "west"\nposition = [-1354.2, 938.2]\ndepth_m = 90.0\n{beacon_lines}\n')
    return path


def test_a_beacon_may_have_phases_any_pps_edge_or_a_timing_per_time_range(tmp_path):
    west = load_config(_beacon_file(tmp_path, "phases_s = [16.0, 1.0]")).beacon(12)
    assert west.timing.rules == (TimingRule(-float("inf"), (1.0, 16.0)),)
    assert load_config(_beacon_file(tmp_path, 'slot = "pps"')).beacon(12).timing == BeaconTiming.any_pps_edge()
    text = 'slots = [{phases_s = [1.0]}, {from = 2020-03-11T03:00:00Z, phases_s = [16.0]}, {from = "2020-03-12T00:00:00Z", slot = 2}]'
    config = load_config(_beacon_file(tmp_path, text))
    rules = config.beacon(12).timing.rules
    assert [r.phases_s for r in rules] == [(1.0,), (16.0,), (12.0,)]
    assert rules[1].from_s == 1583895600.0 and rules[2].from_s == 1583971200.0
    # Around the change: 1 s into the cycle before it, 16 s after it.
    change = rules[1].from_s
    assert allowed_instants(config.beacon(12).timing, change - 40, change + 20, config.schedule) == [
        change - 29.0, change + 16.0]


@pytest.mark.parametrize("lines, schedule, key, problem", [
    ("slot = 1\nphases_s = [1.0]", "", "beacon[0].phases_s", "exactly one of"),
    ("", "", "beacon[0].slot", "is required"),
    ('slot = "any"', "", "beacon[0].slot", "pps"),
    ("slot = 5", "", "beacon[0].slot", "beyond the 30 s cycle"),
    ("phases_s = [30.0]", "", "beacon[0].phases_s", "[0, 30)"),
    ("phases_s = [1.0, 1.0]", "", "beacon[0].phases_s", "distinct"),
    ("phases_s = []", "", "beacon[0].phases_s", "distinct"),
    ("slots = [{slot = 1}, {phases_s = [2.0]}]", "", "beacon[0].slots[1].from", "every entry but the first"),
    ('slots = [{from = 2020-03-11T03:00:00Z, slot = 1}, {from = 2020-03-10T03:00:00Z, slot = 2}]', "",
     "beacon[0].slots[1].from", "after the previous"),
    ('slots = [{from = 2020-03-11T03:00:00, slot = 1}]', "", "beacon[0].slots[0].from", "UTC offset"),
    ('slots = [{from = "yesterday", slot = 1}]', "", "beacon[0].slots[0].from", "UTC date-time"),
    ('slots = [{slot = 1, phases_s = [2.0]}]', "", "beacon[0].slots[0].slot", "exactly one of"),
    ('slots = [{slot = 1, at = 3}]', "", "beacon[0].slots[0].at", "unknown key"),
    ("slots = []", "", "beacon[0].slots", "non-empty"),
    ("slot = 1", "ping_tolerance_s = 0.6", "schedule.ping_tolerance_s", "(0, 0.5]"),
    ("slot = 1", "vehicle_area_m = [10.0, 0.0, -10.0, 5.0]", "schedule.vehicle_area_m", "x_min < x_max"),
    ("slot = 1", "vehicle_area_m = [0.0, 0.0, 5.0]", "schedule.vehicle_area_m", "x_min_m"),
])
def test_bad_beacon_timings_name_the_key(tmp_path, lines, schedule, key, problem):
    with pytest.raises(ConfigError) as info:
        load_config(_beacon_file(tmp_path, lines, schedule))
    assert info.value.key == key and problem in info.value.problem


def test_a_lost_ping_time_is_timed_by_the_toa_unless_two_instants_are_physical():
    two = BeaconTiming((TimingRule(-float("inf"), (1.0, 2.0)),))
    got = owtt_from_toa(T0 + 1.0 + 1.5, two, SCHEDULE, ping_time_s=T0 + 2.0)
    assert isinstance(got, TravelTime) and got.owtt_s == pytest.approx(0.5)
    ambiguous = owtt_from_toa(T0 + 1.0 + 1.5, two, SCHEDULE)
    assert isinstance(ambiguous, TravelTimeRefused) and ambiguous.reason == "ambiguous_slot"
    assert owtt_from_toa(T0 + 2.5, BeaconTiming.any_pps_edge(), SCHEDULE).reason == "ambiguous_slot"
    # 1.5 s: only the 1 s edge gives an OWTT of at least the geometry's 1 s minimum (the 2 s edge gives 0.5 s).
    far = BeaconTiming(two.rules, min_owtt_s=1.0)
    got = owtt_from_toa(T0 + 2.5, far, SCHEDULE)
    assert isinstance(got, TravelTime) and got.transmit_time_s == T0 + 1.0
    too_soon = owtt_from_toa(T0 + 2.5, far, SCHEDULE, ping_time_s=T0 + 2.0)
    assert too_soon.reason == "owtt_out_of_range" and "geometry" in too_soon.detail


def test_the_vehicle_area_bounds_the_owtt_from_below(tmp_path):
    # The beacon is 1600 m east of the area's edge: no OWTT below 1 s at 1600 m/s.
    config = load_config(_beacon_file(tmp_path, "slot = 0", "vehicle_area_m = [-3000.0, -500.0, -2954.2, 500.0]"))
    timing = config.beacon(12).timing
    assert timing.min_owtt_s == pytest.approx(math.hypot(1600.0, 438.2) / 1600.0)
    assert owtt_from_toa(T0 + 0.9, timing, config.schedule, ping_time_s=T0).reason == "owtt_out_of_range"
    assert isinstance(owtt_from_toa(T0 + 1.1, timing, config.schedule, ping_time_s=T0), TravelTime)


def test_before_a_beacons_first_timing_there_is_no_slot():
    later = BeaconTiming((TimingRule(T0, (1.0,)),))
    assert owtt_from_toa(T0 - 28.0, later, SCHEDULE, ping_time_s=T0 - 29.0).reason == "no_slot"
    assert owtt_from_toa(T0 - 28.0, later, SCHEDULE).reason == "owtt_out_of_range"
    assert owtt_from_toa(T0 + 2.0, later, SCHEDULE).owtt_s == pytest.approx(1.0)
