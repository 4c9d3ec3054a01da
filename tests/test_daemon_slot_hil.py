"""The vehicle daemon's transmissions against hwsim's truth file: inside its TDMA slot from the first one on, also
after a port stall delivered the lines of a beacon reception in one late burst; its ray tables built at start."""

from __future__ import annotations

import time
from pathlib import Path

from hwsim.truth import read_truth
from onboard.daemon.app import OnboardDaemon
from onboard.daemon.config import load_config
from onboard.ocean import ray_tables

from hil import DaemonThread, running

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "firmware_configs" / "vehicles" / "icex20.toml"
CYCLE_S, SLOT_S, VEHICLE_SLOT = 20.0, 4.0, 4  # tests/scenarios/daemon_tdma.toml: north in slot 0, the vehicle in 4


def _config(tmp_path: Path, device: str, data_dir: Path, one_beacon: bool = True):
    """The sample vehicle file over daemon_tdma.toml: a VehicleStatus every cycle, in slot 4."""
    text = f"""base = "{SAMPLE}"
[modem]
device = "{device}"
topside_id = 16
[environment]
vo_dir = "{data_dir}"
[schedule]
cycle_s = {CYCLE_S}
slot_s = {SLOT_S}
epoch_s = 0.0
own_slot = {VEHICLE_SLOT}
[navigation]
status_interval_s = {CYCLE_S}
[security]
authentication = "off"
[paths]
state_dir = "{tmp_path / 'state'}"
log_dir = "{tmp_path / 'log'}"
socket = "{tmp_path / 'nav.sock'}"
status_socket = "{tmp_path / 'status.sock'}"
"""
    if one_beacon:  # a [[beacon]] array here replaces the sample's five
        text += '[[beacon]]\nid = 11\nname = "north"\nposition = [490.0, 1372.0]\ndepth_m = 30.0\nslot = 0\n'
    path = tmp_path / "vehicle.toml"
    path.write_text(text)
    return load_config(path)


def test_every_transmission_is_in_slot_the_first_waits_for_toa_anchors_and_a_stall_burst_moves_nothing(tmp_path, data_dir):
    # North pings at 0, 20, 40... s (heard about 1 s later). The vehicle's port stalls over the ping of 60 s: its lines
    # come some 7 s late, all at once, at 68 s, before the vehicle's slots of 76 s and 96 s.
    faults = {"stall": (58.0, 10.0), "nodes": ("vehicle",)}
    truth_path = tmp_path / "truth.jsonl"
    with running("daemon_tdma.toml", speed=10.0, faults=faults, perfect_channel=True, truth_path=truth_path) as sim:
        start_s = sim.clock.start
        daemon = DaemonThread(_config(tmp_path, sim.port_map()["vehicle"]["link"], data_dir))
        try:
            while sim.now() < start_s + 101.0:
                time.sleep(0.1)
            health = daemon.daemon.session.health()
        finally:
            daemon.stop()
    records = read_truth(truth_path)
    sent = [r for r in records if r["type"] == "transmission" and r["node"] == "vehicle"]
    left = {r["id"]: r["t_s"] for r in records if r["type"] == "transmission"}
    heard = sorted(left[r["tx_id"]] + r["travel_time_s"] for r in records
                   if r["type"] == "reception" and r["rx_node"] == "vehicle" and r["fate"] == "detected")
    assert len(sent) >= 4, sent  # two cycles (cycle init + data) at least, one of them after the stall
    for tx in sent:
        phase = (tx["t_s"] - start_s) % CYCLE_S
        assert VEHICLE_SLOT * SLOT_S <= phase and phase + tx["duration_s"] <= (VEHICLE_SLOT + 1) * SLOT_S, tx
    assert any(tx["t_s"] > start_s + 68.0 for tx in sent)
    # Not on the handshake's clock report, nor on one ping's two TOAs (the slot of 36 s): after three TOA anchors.
    assert sent[0]["t_s"] > heard[2]
    assert health["clock_late_anchors"] >= 2 and health["clock_hold"] is None


def test_the_ray_table_of_every_beacon_depth_is_built_at_start(tmp_path, data_dir):
    ray_tables.clear()
    config = _config(tmp_path, str(tmp_path / "no-modem"), data_dir, one_beacon=False)
    daemon = OnboardDaemon(config)
    try:
        assert daemon.ranger.wait_prebuilt(60.0)
        depths = sorted({b.depth_m for b in config.beacons})
        assert depths == [20.0, 30.0, 90.0]
        assert all(ray_tables.holds(daemon.ocean, depth) for depth in depths)
        assert daemon.health()["ranger"]["tables_prebuilt"] == 3
    finally:
        daemon.close()
