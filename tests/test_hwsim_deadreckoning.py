"""hwsim's dead-reckoning sensor: its error model, its scenario table, and its lines on a real Unix socket."""

from __future__ import annotations

import json
import math
import random
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

import pytest

import vocli
from hwsim.deadreckoning import DeadReckoningSensor, DeadReckoningSpec, SocketLineSender
from hwsim.errors import ScenarioError
from hwsim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
ICEX20 = ROOT / "firmware_configs" / "scenarios" / "icex20.toml"


def eastward(t_s: float) -> tuple[float, float]:
    return 1.5 * t_s, 0.0


def test_a_sample_is_the_true_velocity_turned_scaled_and_noisy():
    spec = DeadReckoningSpec(noise_mps=0.02, heading_bias_deg=2.0, scale_error=0.01)
    sensor = DeadReckoningSensor(spec, eastward, random.Random(3))
    samples = [sensor.sample(float(t)) for t in range(1, 4001)]
    vx, vy = statistics.fmean(s[0] for s in samples), statistics.fmean(s[1] for s in samples)
    # Counter-clockwise by 2 degrees and 1 % fast: the mean is (1.515 cos 2°, 1.515 sin 2°), within the noise's 0.3 mm/s.
    assert vx == pytest.approx(1.515 * math.cos(math.radians(2)), abs=1.5e-3)
    assert vy == pytest.approx(1.515 * math.sin(math.radians(2)), abs=1.5e-3)
    assert statistics.stdev(s[1] for s in samples) == pytest.approx(0.02, rel=0.1)


def test_a_turn_is_seen_within_one_sample():
    spec = DeadReckoningSpec(noise_mps=0.0, heading_bias_deg=0.0, scale_error=0.0)
    corner = load_scenario(ICEX20)
    vehicle = {n.name: n for n in corner.nodes}["vehicle"]
    sensor = DeadReckoningSensor(spec, vehicle.position, random.Random(0))
    assert sensor.sample(1060.0) == pytest.approx((1.5, 0.0), abs=0.01)  # east along the southern leg
    assert sensor.sample(1075.0) == pytest.approx((0.0, 1.5), abs=0.01)  # north after the corner at 1067 s


def test_the_vehicle_of_the_icex20_scenario_carries_the_documented_sensor():
    vehicle = {n.name: n for n in load_scenario(ICEX20).nodes}["vehicle"]
    assert vehicle.dead_reckoning == DeadReckoningSpec(1.0, 0.02, 0.5, 0.003, 0.05)


@pytest.mark.parametrize("table,problem", [
    ("heading_bias_deg = 'x'", "node[vehicle].dead_reckoning.heading_bias_deg: must be a finite number"),
    ("interval_s = 0", "node[vehicle].dead_reckoning.interval_s: must be > 0"),
    ("drift = 1.0", "unknown key(s) ['drift']"),
])
def test_a_bad_sensor_table_names_the_key(tmp_path, table, problem):
    (tmp_path / "s.toml").write_text(
        f'base = "{ICEX20}"\n[[node]]\nname = "vehicle"\nmodem_id = 1\nrole = "vehicle"\ntx_depth_m = 50.0\n'
        f'rx_depth_m = 50.0\ntrack = [[0, 0, 0], [100, 150, 0]]\n[node.dead_reckoning]\n{table}\n')
    with pytest.raises(ScenarioError, match=problem.replace("[", r"\[").replace("]", r"\]").replace("(", r"\(").replace(")", r"\)")):
        load_scenario(tmp_path / "s.toml")


def test_a_fixed_node_cannot_have_a_velocity_sensor(tmp_path):
    (tmp_path / "s.toml").write_text(
        f'base = "{ICEX20}"\n[[node]]\nname = "north"\nmodem_id = 11\nrole = "beacon"\ntx_depth_m = 20.0\n'
        'rx_depth_m = 20.0\nposition = [0.0, 0.0]\nslot = 1\n[node.dead_reckoning]\ninterval_s = 1.0\n')
    with pytest.raises(ScenarioError, match="a fixed node has no velocity"):
        load_scenario(tmp_path / "s.toml")


def test_the_command_line_refuses_a_node_that_does_not_move(capsys):
    with pytest.raises(SystemExit):
        vocli.main(["hwsim", "--scenario", str(ICEX20), "--dead-reckoning", "camp=/tmp/x.sock"])
    assert "'camp' is not a moving node of the scenario (moving: vehicle)" in capsys.readouterr().err


def _server(path: Path) -> socket.socket:
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    server.bind(str(path))
    server.listen(1)
    server.settimeout(10.0)
    return server


def test_the_sender_waits_for_its_socket_and_reconnects_after_it_went_away(tmp_path):
    path = tmp_path / "nav.sock"
    sender = SocketLineSender(path)
    sender.RETRY_S = 0.0
    assert not sender.send(b'{"a": 1}\n') and sender.dropped == 1  # nobody listens yet: dropped, not blocked
    server = _server(path)
    assert sender.send(b'{"a": 2}\n')
    client, _ = server.accept()
    client.sendall(b"broadcast the sender must read away\n" * 100)
    assert sender.send(b'{"a": 3}\n')
    assert client.recv(100) == b'{"a": 2}\n{"a": 3}\n'
    client.close()
    deadline = time.monotonic() + 5
    while sender.connects < 2 and time.monotonic() < deadline:  # the broken connection is noticed and replaced
        sender.send(b'{"a": 4}\n')
        time.sleep(0.01)
    assert sender.connects == 2
    sender.close()
    server.close()


def test_hwsim_writes_the_vehicle_velocity_to_the_socket(tmp_path):
    path = tmp_path / "nav.sock"
    server = _server(path)
    process = subprocess.Popen([sys.executable, "-m", "vocli", "hwsim", "--scenario", str(ICEX20), "--speed", "20",
                                "--duration", "40", "--run-dir", str(tmp_path / "run"), "--dead-reckoning", f"vehicle={path}"],
                               cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        client, _ = server.accept()
        client.settimeout(10.0)
        data = b""
        while data.count(b"\n") < 20:
            chunk = client.recv(4096)
            assert chunk, "hwsim closed the socket early"
            data += chunk
    finally:
        process.terminate()
        _, err = process.communicate(timeout=20)
        server.close()
    lines = [json.loads(line) for line in data.splitlines()[:20]]
    assert set(lines[0]) == {"t_s", "vx_mps", "vy_mps", "sigma_mps"} and lines[0]["sigma_mps"] == 0.05
    assert all(b["t_s"] - a["t_s"] == pytest.approx(1.0) for a, b in zip(lines, lines[1:]))
    # The box's first leg runs east at 1.5 m/s; 0.5 degrees of misalignment put 1.3 cm/s on the north axis.
    assert statistics.fmean(line["vx_mps"] for line in lines) == pytest.approx(1.5045, abs=0.015)
    assert statistics.fmean(line["vy_mps"] for line in lines) == pytest.approx(0.0131, abs=0.015)
    truth = [json.loads(line) for line in (tmp_path / "run" / "truth.jsonl").read_text().splitlines()]
    vehicle = next(n for n in truth[0]["nodes"] if n["name"] == "vehicle")
    assert vehicle["dead_reckoning"]["heading_bias_deg"] == 0.5
