"""The field schedule (firmware_configs/vehicles/icex20_field.toml) against the real ICEX20 record: every reception
with OWTT <= 4 s gives its travel time, and the OWTT the daemon would compute is the recorded one."""

import collections
import datetime as dt
from pathlib import Path

import pytest

from onboard.daemon.config import load_config
from onboard.daemon.traveltime import TravelTime, TravelTimeRefused, owtt_from_toa
from onboard.fielddata import read_modem_events

ROOT = Path(__file__).resolve().parents[1]
FIELD = ROOT / "firmware_configs" / "vehicles" / "icex20_field.toml"
STOCK = ROOT / "firmware_configs" / "vehicles" / "icex20.toml"
MAX_OWTT_S = 4.0


def _toa(event) -> float:
    return dt.datetime.fromisoformat(event.utc_time.replace("Z", "+00:00")).timestamp()


def _ping_time(event) -> float:
    """What the beacon wrote into its BeaconPing: the PPS edge it left on (as `vo hwsim --replay` stamps it)."""
    return float(round(_toa(event) - event.owtt_s))


def _timed(config, events, with_ping: bool):
    by_name = {b.name: b for b in config.beacons}
    for event in events:
        beacon = by_name[event.tx_node.lower()]
        ping = _ping_time(event) if with_ping else None
        yield event, owtt_from_toa(_toa(event), beacon.timing, config.schedule, ping, MAX_OWTT_S)


@pytest.fixture(scope="module")
def events(data_dir):
    events = read_modem_events(data_dir / "modem_events.csv")
    assert len(events) == 1305
    return events


def test_every_field_reception_up_to_4_s_gives_the_recorded_owtt(events):
    config = load_config(FIELD)
    refused = collections.Counter()
    for event, got in _timed(config, events, with_ping=True):
        if event.owtt_s <= MAX_OWTT_S:
            assert isinstance(got, TravelTime), (event.event, got)
            assert got.owtt_s == pytest.approx(event.owtt_s, abs=1.5e-3)  # utc_time is cut to 1 ms
            assert got.transmit_time_s == _ping_time(event)
        else:
            assert isinstance(got, TravelTimeRefused)
            refused[got.reason] += 1
    assert refused == {"owtt_out_of_range": 11}  # the 11 bottom bounces above 4 s


def test_without_ping_times_only_souths_two_phases_are_ambiguous(events):
    """A lost ping time leaves the TOA and the geometry: one phase per cycle is unambiguous within 4 s, South's two
    phases a second apart are not (both OWTTs are physical), and the refusal says so."""
    config = load_config(FIELD)
    reasons = collections.Counter()
    for event, got in _timed(config, events, with_ping=False):
        if isinstance(got, TravelTime):
            assert got.owtt_s == pytest.approx(event.owtt_s, abs=1.5e-3)
        else:
            reasons[(got.reason, event.tx_node)] += 1
    south_short = sum(e.tx_node == "South" and e.owtt_s <= 3.0 for e in events)
    assert reasons[("ambiguous_slot", "South")] == south_short
    assert sum(n for (reason, _), n in reasons.items() if reason == "owtt_out_of_range") == 11


def test_the_stock_schedule_refuses_the_field_record_as_slot_mismatches(events):
    config = load_config(STOCK)
    reasons = collections.Counter(got.reason for _, got in _timed(config, events, with_ping=True)
                                  if isinstance(got, TravelTimeRefused))
    assert reasons == {"slot_mismatch": 1305}
