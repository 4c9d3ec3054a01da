"""hwsim at high speed factors: a host's answer deadline has a wall-clock floor, and a replay's clock waits at its
start gate for every client it expects, so a late client misses nothing."""

import csv
import json
import time
from pathlib import Path

import pytest

from hil import Client, running
from hwsim.errors import ScenarioError
from hwsim.scenario import load_scenario
from hwsim.sim import Simulator

ROOT = Path(__file__).resolve().parents[1]
ICEX20 = ROOT / "firmware_configs" / "scenarios" / "icex20.toml"


def _answer_late(sim, wall_delay_s: float) -> Client:
    """A host that answers its modem's data request `wall_delay_s` of wall time after it came."""
    alpha = Client(sim, "alpha")
    alpha.send("$CCCYC,0,1,2,0,0,1")
    alpha.wait_for("$CADRQ", timeout_s=10)
    time.sleep(wall_delay_s)
    alpha.send("$CCTXD,1,2,0,48656c6c6f")
    end = time.monotonic() + 3.0
    while time.monotonic() < end and not any(line.startswith(("$CATXD", "$CAERR")) for line in alpha.lines):
        alpha.poll()
    return alpha


def test_at_x400_a_host_20_ms_late_still_makes_the_data_request_deadline():
    # DTO = 2 simulated s is 5 ms at x400: the floor gives the host 0.5 wall s.
    with running("pair.toml", speed=400.0, perfect_channel=True) as sim:
        alpha = _answer_late(sim, 0.02)
    assert any(line.startswith("$CATXD") for line in alpha.lines), alpha.lines[-10:]
    assert not any("DATA_TIMEOUT" in line for line in alpha.lines)


def test_without_the_floor_the_same_host_misses_it():
    with running("pair.toml", speed=400.0, perfect_channel=True, host_floor_wall_s=0.0) as sim:
        alpha = _answer_late(sim, 0.02)
    assert any("DATA_TIMEOUT" in line for line in alpha.lines), alpha.lines[-10:]


def test_the_floor_leaves_the_firmware_timing_alone_at_x1():
    sim = Simulator(load_scenario(ROOT / "tests" / "scenarios" / "pair.toml"), speed=1.0)
    try:
        env = sim.nodes["alpha"].modem.env
        assert env.host_deadline(2.0) - max(sim.now(), sim.clock.now()) == pytest.approx(2.0, abs=0.01)
    finally:
        sim.close()


def _slice(data_dir: Path, path: Path, rx: str, count: int) -> int:
    """The first `count` receptions at `rx` of the field record, as a replay file; returns how many."""
    with open(data_dir / "modem_events.csv", newline="") as handle:
        reader = csv.DictReader(handle)
        rows = [row for row in reader if row["rx_node"] == rx][:count]
        fields = reader.fieldnames
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fields)
        writer.writeheader()
        writer.writerows(rows)
    return len(rows)


def test_the_replay_clock_waits_until_the_expected_client_has_opened_its_port(tmp_path, data_dir):
    replay = tmp_path / "north.csv"
    count = _slice(data_dir, replay, "North", 6)
    with running(ICEX20, speed=5000.0, replay_csv=replay, start=False, start_gate=("north",), replay_lead_s=0.0) as sim:
        sim.map_path = tmp_path / "ports.json"
        sim.start()
        time.sleep(1.0)  # 5000 simulated seconds if the clock ran: every event would be gone
        document = json.loads(sim.map_path.read_text())
        assert document["wall_start_s"] is None and document["waiting_for"] == ["north"]
        assert sim.stats.replayed == 0
        north = Client(sim, "north")  # the late client
        north.wait_for("$CARXD", count=count, timeout_s=20)
        document = json.loads(sim.map_path.read_text())
        assert document["wall_start_s"] is not None and document["waiting_for"] == []
    assert sim.stats.replayed == count


def test_a_start_gate_names_nodes_of_the_scenario():
    with pytest.raises(ScenarioError, match="no node nort "):
        Simulator(load_scenario(ICEX20), start_gate=("nort",))
