"""The navigation socket, hardware in the loop: the daemon on hwsim's vehicle pty, an autonomy client on its socket.

tests/scenarios/daemon_nav.toml: the vehicle fixed at (0, 0) m, 50 m deep, and three beacons (north, east, west) on
an 8 s cycle, so the daemon has a least-squares fix within a cycle and an EKF estimate after every range. The client
is a plain Unix stream socket speaking JSON lines, as the autonomy software would (onboard/daemon/sockets.py).
"""

from __future__ import annotations

import json
import logging
import math
import socket
import time
from pathlib import Path

import numpy as np

from onboard.daemon.config import load_config
from onboard.daemon.logreplay import replay_log
from onboard.daemon.sockets import query_status

from hil import DaemonThread, running

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "firmware_configs" / "vehicles" / "icex20.toml"
SPEED = 10.0
FIELD = [-6.112, 15.368, -1.441, 2.219, 0.138, -0.322, -1.994]  # the scenario's truth ocean
BEACONS = {11: ("north", (490.0, 1372.0), 0), 10: ("east", (1416.1, -530.7), 1), 12: ("west", (-1354.2, 938.2), 2)}
CONFIG_DEPTH_M = 50.0
# The fields of a "nav" line (app.py `_on_range`), documented in onboard/daemon/sockets.py.
NAV_FIELDS = {"type", "t_s", "x_m", "y_m", "vx_mps", "vy_mps", "depth_m", "sigma_h_m", "covariance", "outcome", "beacon"}


def _config(tmp_path: Path, device: str, data_dir: Path, navigation: str = ""):
    """The sample vehicle file with the scenario's three beacons, its schedule (own slot 3) and depth from the socket."""
    text = f"""base = "{SAMPLE}"
[modem]
device = "{device}"
[environment]
vo_dir = "{data_dir}"
initial_weights = {FIELD}
[schedule]
cycle_s = 8.0
slot_s = 2.0
epoch_s = 0.0
own_slot = 3
[navigation]
depth_source = "socket"
depth_m = {CONFIG_DEPTH_M}
{navigation}
[security]
authentication = "off"
[paths]
state_dir = "{tmp_path / 'state'}"
log_dir = "{tmp_path / 'log'}"
socket = "{tmp_path / 'nav.sock'}"
status_socket = "{tmp_path / 'status.sock'}"
"""
    for beacon_id, (name, (x_m, y_m), slot) in BEACONS.items():
        text += f'[[beacon]]\nid = {beacon_id}\nname = "{name}"\nposition = [{x_m}, {y_m}]\ndepth_m = 30.0\nslot = {slot}\n'
    path = tmp_path / "vehicle.toml"
    path.write_text(text)
    return load_config(path)


class NavClient:
    """The autonomy software's end of the navigation socket: JSON lines in, JSON lines out."""

    def __init__(self, path: Path):
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.connect(str(path))
        self.sock.settimeout(0.1)
        self._partial = b""
        self.records: list[dict] = []

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def until(self, predicate, timeout_s: float = 15.0) -> dict:
        """Read lines until one satisfies `predicate` (returned); every line read is kept in `records`."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            try:
                data = self.sock.recv(65536)
            except socket.timeout:
                continue
            assert data, "the daemon closed the navigation socket"
            *lines, self._partial = (self._partial + data).split(b"\n")
            for line in lines:
                record = json.loads(line)  # every line the daemon writes is one JSON object
                self.records.append(record)
                if predicate(record):
                    return record
        raise AssertionError(f"no matching line within {timeout_s} s; last lines {self.records[-4:]}")

    def close(self) -> None:
        self.sock.close()


def _is_nav(record: dict) -> bool:
    return record["type"] == "nav"


def test_the_navigation_socket_streams_estimates_takes_depth_and_velocity_and_survives_bad_lines(tmp_path, data_dir, caplog):
    caplog.set_level(logging.WARNING, logger="vo.onboard")
    with running("daemon_nav.toml", speed=SPEED, perfect_channel=True) as sim:
        config = _config(tmp_path, sim.port_map()["vehicle"]["link"], data_dir)
        daemon = DaemonThread(config)
        client = NavClient(config.paths.socket)
        try:
            nav = client.until(_is_nav)
            # An estimate: position (m), velocity (m/s), the 4x4 covariance of [x, y, vx, vy], the TOA time (UTC s).
            assert set(nav) == NAV_FIELDS
            assert abs(nav["t_s"] - sim.now()) < 2.0 * SPEED  # mission time, not wall time; at most a cycle old
            assert math.hypot(nav["x_m"], nav["y_m"]) < 10.0  # the vehicle is at (0, 0)
            covariance = np.array(nav["covariance"])
            assert covariance.shape == (4, 4) and np.allclose(covariance, covariance.T)
            assert np.all(np.linalg.eigvalsh(covariance) > 0)
            assert nav["sigma_h_m"] == math.sqrt(covariance[0, 0] + covariance[1, 1])
            assert nav["beacon"] in BEACONS and nav["depth_m"] == CONFIG_DEPTH_M
            ranges = [r for r in client.records if r["type"] == "range"]
            assert ranges and all(r["beacon"] in BEACONS and r["fallback"] is None for r in ranges)
            for r in ranges:  # horizontal ranges to a vehicle at the origin
                assert abs(r["range_m"] - math.hypot(*BEACONS[r["beacon"]][1])) < 10.0

            # The depth sensor's line becomes the depth of the next estimates.
            client.send(b'{"depth_m": 42.5}\n')
            assert client.until(lambda r: _is_nav(r) and r["depth_m"] != CONFIG_DEPTH_M)["depth_m"] == 42.5

            # Lines that are no JSON object, and depths that are no depth: each refused, logged and counted.
            bad_lines = [b"not json", b"[1, 2]", b'{"depth_m": 4', b"[" * 1500]  # the last: too deep for json
            bad_depths = [b'{"depth_m": true}', b'{"depth_m": 1' + b"0" * 400 + b"}", b'{"depth_m": -3}']
            client.send(b"\n".join(bad_lines + bad_depths) + b'\n{"depth_m": 41.0}\n')
            assert client.until(lambda r: _is_nav(r) and r["depth_m"] != 42.5)["depth_m"] == 41.0  # same connection

            # Dead-reckoning velocities (the vehicle is moored: 0 m/s): taken as now, or with the sender's time (2 s
            # ahead, inside the allowed skew, so that it is newer than the first whatever the clocks' jitter).
            now = sim.now()
            good = [{"vx_mps": 0.0, "vy_mps": 0.0}, {"t_s": now + 2.0, "vx_mps": 0.01, "vy_mps": -0.02, "sigma_mps": 0.05}]
            bad_velocities = [{"vx_mps": "fast", "vy_mps": 0.0}, {"t_s": now - 3600.0, "vx_mps": 0.0, "vy_mps": 0.0},
                              {"vx_mps": 0.0, "vy_mps": 0.0, "sigma_mps": 0}, {"vx_mps": 1, "vy_mps": None},
                              {"vx_mps": 10**400, "vy_mps": 0.0}]
            client.send(b"".join(json.dumps(v).encode() + b"\n" for v in good + bad_velocities))
            deadline = time.monotonic() + 5.0
            while query_status(config.paths.status_socket)["daemon"]["velocities_refused"] < len(bad_velocities):
                assert time.monotonic() < deadline, "the velocity lines were not all handled"
                time.sleep(0.05)

            second = NavClient(config.paths.socket)  # and the socket still takes new clients
            try:
                assert second.until(_is_nav)["depth_m"] == 41.0
            finally:
                second.close()
            health = query_status(config.paths.status_socket)
            assert health["depth_m"] == 41.0
            assert health["nav_socket"]["bad_lines"] == len(bad_lines)
            deadline = time.monotonic() + 5.0  # the second client's close reaches the daemon's loop in its own time
            while query_status(config.paths.status_socket)["nav_socket"]["closed_clients"] < 1:
                assert time.monotonic() < deadline, "the second client's close was never seen"
                time.sleep(0.05)
            sockets = query_status(config.paths.status_socket)["nav_socket"]
            assert (sockets["clients"], sockets["closed_clients"], sockets["dropped_clients"]) == (1, 1, 0)
            assert health["daemon"]["socket_bad_depths"] == len(bad_depths)
            assert health["daemon"]["socket_messages"] == 1 + len(bad_depths) + 1 + len(good) + len(bad_velocities)
            assert health["daemon"]["velocities_in"] == len(good)
            assert health["daemon"]["velocities_refused"] == len(bad_velocities)
            assert health["daemon"]["handler_errors"] == 0
            events = [getattr(record, "event", "") for record in caplog.records]
            assert events.count("socket_bad_line") == len(bad_lines) and events.count("bad_depth") == len(bad_depths)
            assert events.count("bad_velocity") == len(bad_velocities)
            assert daemon.thread.is_alive()
        finally:
            client.close()
            daemon.stop()


def test_a_configured_start_position_initialises_the_filter_before_any_fix(tmp_path, data_dir, caplog):
    caplog.set_level(logging.INFO, logger="vo.onboard")
    with running("daemon_nav.toml", speed=SPEED, perfect_channel=True) as sim:
        config = _config(tmp_path, sim.port_map()["vehicle"]["link"], data_dir,
                         "initial_position = [4.0, -3.0]\ninitial_sigma_m = 5.0")
        daemon = DaemonThread(config)
        client = NavClient(config.paths.socket)
        try:
            first = client.until(_is_nav)
            # The first range is fused into the started filter: no least-squares fix was needed.
            assert first["outcome"] == "accepted" and math.hypot(first["x_m"], first["y_m"]) < 10.0
            health = query_status(config.paths.status_socket)
            assert health["navigation_counters"]["fixes"] == 0 and health["daemon"]["nav_unused"] == 0
        finally:
            client.close()
            daemon.stop()
    started = [r for r in caplog.records if getattr(r, "event", "") == "nav_initialised"]
    assert len(started) == 1 and (started[0].x_m, started[0].y_m, started[0].sigma_m) == (4.0, -3.0, 5.0)
    # The start is in the log: a replay starts there too and navigates to the same positions.
    replay = replay_log(next(config.paths.log_dir.glob("*.volog")))
    assert replay.navs_compared == len(replay.navs) >= 1 and replay.max_position_difference_m < 1e-9
