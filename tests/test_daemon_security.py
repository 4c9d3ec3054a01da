"""The daemon against a field engineer who breaks things: keys, second instances, bad numbers, full disks, signals.

Each test is one finding of the security-and-faults probe (issue 16): it failed before the fix it names.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

import vocli
from codec.bits import Authenticator, Codec
from codec.messages import load_project_messages
from onboard.modem import Reception
from onboard.daemon import app as app_module
from onboard.daemon.app import OnboardDaemon
from onboard.daemon.config import ConfigError, load_config
from onboard.daemon.instance import InstanceError
from codec.bits import KeyFileError, read_key, write_key
from onboard.daemon.recorder import LogReader

from hil import DaemonThread, running

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "firmware_configs" / "vehicles" / "icex20.toml"
KEY = bytes(range(32))


def vehicle_file(tmp_path: Path, extra: str = "", *, device: str | None = None, key: bool = True, name: str = "v.toml",
                 state: str = "state") -> Path:
    """The sample vehicle over a folder of this test's own; `extra` is TOML laid over it (tables merge)."""
    if key and not (tmp_path / "key").exists():
        (tmp_path / "key").write_text(KEY.hex())
        (tmp_path / "key").chmod(0o600)
    text = f"""base = "{SAMPLE}"
[modem]
device = "{device or tmp_path / 'no-modem'}"
[paths]
state_dir = "{tmp_path / state}"
log_dir = "{tmp_path / 'log'}"
key_file = "{tmp_path / 'key'}"
socket = "{tmp_path / (state + '-nav.sock')}"
status_socket = "{tmp_path / (state + '-status.sock')}"
""" + ("" if key else '[security]\nauthentication = "off"\n') + extra
    path = tmp_path / name
    path.write_text(text)
    return path


# ------------------------------------------------------------------------------------------------- authentication

def test_a_configured_key_that_cannot_be_read_is_fatal_and_names_the_file(tmp_path):
    config = load_config(vehicle_file(tmp_path))
    (tmp_path / "key").unlink()
    with pytest.raises(KeyFileError, match=str(tmp_path / "key")):
        OnboardDaemon(config)


def test_a_key_file_others_can_read_is_refused(tmp_path):
    path = tmp_path / "key"
    path.write_text(KEY.hex())
    path.chmod(0o644)
    with pytest.raises(KeyFileError, match="mode 0644.*chmod 600"):
        read_key(path)
    path.chmod(0o600)
    assert read_key(path) == KEY
    made = write_key(tmp_path / "new.key")
    assert (tmp_path / "new.key").stat().st_mode & 0o777 == 0o600 and read_key(tmp_path / "new.key") == made


def test_no_key_file_without_saying_authentication_off_is_a_config_error(tmp_path):
    bare = tmp_path / "bare.toml"  # the sample, less its key_file: nothing names a key, nothing says "off"
    bare.write_text(SAMPLE.read_text().replace('key_file = "/etc/virtual-ocean/topside.key"', ""))
    with pytest.raises(ConfigError) as info:
        load_config(bare)
    assert info.value.key == "paths.key_file" and 'authentication = "off"' in str(info.value)


def test_authentication_off_warns_at_every_start_and_in_the_health_report(tmp_path, caplog):
    config = load_config(vehicle_file(tmp_path, key=False))
    with caplog.at_level(logging.WARNING, logger="vo.onboard"):
        daemon = OnboardDaemon(config)
    try:
        assert any("AUTHENTICATION IS OFF" in r.getMessage() for r in caplog.records)
        health = daemon.health()
        assert health["authentication"] == "off" and "authentication is off" in health["warnings"]
    finally:
        daemon.close()


def test_acks_and_vehicle_status_are_signed(tmp_path, data_dir):
    """Through real ptys: the camp's modem hears the vehicle's Ack and VehicleStatus, and the key verifies both."""
    from onboard.modem import ModemSession, Priority, SerialLink, SessionConfig, TxWindow

    extra = ('[schedule]\ncycle_s = 20.0\nslot_s = 4.0\nepoch_s = 0.0\nown_slot = 4\n'
             '[navigation]\nstatus_interval_s = 20.0\n')
    with running("daemon_tdma.toml", speed=10.0, perfect_channel=True) as sim:
        config = load_config(vehicle_file(tmp_path, extra, device=sim.port_map()["vehicle"]["link"]))
        daemon = DaemonThread(config)
        session = ModemSession(SessionConfig(modem_id=16, tx_window=TxWindow(20.0, 4.0, 2)))
        link = SerialLink(sim.port_map()["camp"]["link"], 19200, session)
        verifier = Codec(load_project_messages(), Authenticator(KEY))
        signer = Codec(load_project_messages(), Authenticator(KEY))
        verified: dict[str, dict] = {}
        try:
            sent = False
            start = time.monotonic()
            deadline = start + 40.0
            while time.monotonic() < deadline and len(verified) < 2:
                for event in link.poll(0.05):
                    if isinstance(event, Reception) and event.src == 1:
                        for frame in event.frames:
                            decoded = verifier.decode_one(frame.data, now_s=sim.now())  # raises on a bad tag
                            verified[decoded.name] = decoded.values
                if not sent and time.monotonic() > start + 1.0:  # after both handshakes
                    values = {"eof_set_id": 0xF822094B, "sequence": 1, "time": sim.now()}
                    link.send(1, [signer.encode("EnvironmentSelect", values)], rate=0, priority=Priority.ENVIRONMENT)
                    sent = True
            assert set(verified) >= {"Ack", "VehicleStatus"}, (verified, daemon.daemon.counters)
            assert verified["Ack"]["result"] == "ACCEPTED"
        finally:
            link.close()
            daemon.stop()


# ------------------------------------------------------------------------------------------------- one instance

def test_a_second_daemon_on_the_same_state_folder_exits_naming_the_holder(tmp_path):
    config = load_config(vehicle_file(tmp_path))
    first = OnboardDaemon(config)
    try:
        with pytest.raises(InstanceError, match=f"another vo onboard uses this state folder \\(PID {os.getpid()}\\)"):
            OnboardDaemon(config)
        # The first one's sockets are still there and still answer.
        assert config.paths.status_socket.exists() and config.paths.socket.exists()
    finally:
        first.close()
    OnboardDaemon(config).close()  # the lock went with the first daemon


def test_a_second_daemon_on_the_same_modem_exits_naming_the_holder(tmp_path):
    with running("daemon_tdma.toml", speed=10.0, perfect_channel=True) as sim:
        device = sim.port_map()["vehicle"]["link"]
        first = OnboardDaemon(load_config(vehicle_file(tmp_path, device=device)))
        try:
            other = load_config(vehicle_file(tmp_path, device=device, name="other.toml", state="other"))
            with pytest.raises(InstanceError, match=f"held by another process \\(PID {os.getpid()}\\)"):
                OnboardDaemon(other)
        finally:
            first.close()


def test_a_socket_another_process_listens_on_is_neither_taken_nor_removed(tmp_path):
    config = load_config(vehicle_file(tmp_path))
    config.paths.status_socket.parent.mkdir(parents=True, exist_ok=True)
    holder = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    holder.bind(str(config.paths.status_socket))
    holder.listen(1)
    try:
        with pytest.raises(InstanceError, match="another process listens on this socket"):
            OnboardDaemon(config)
        assert config.paths.status_socket.exists()
    finally:
        holder.close()
    # A dead socket file (a crashed run's) is replaced.
    OnboardDaemon(config).close()
    assert not config.paths.status_socket.exists()


# ------------------------------------------------------------------------------------------------- config

@pytest.mark.parametrize("extra, key", [
    ("[schedule]\nepoch_s = nan\n", "schedule.epoch_s"),
    ("[navigation]\ndepth_m = inf\n", "navigation.depth_m"),
    ("[navigation]\ndepth_m = 3000.0\n", "navigation.depth_m"),  # below the 2680 m bottom
    ("[ranging]\nrange_sigma_m = -inf\n", "ranging.range_sigma_m"),
    ("[navigation]\ninitial_position = [0.0, nan]\n", "navigation.initial_position"),
    ("[environment]\ninitial_weights = [0.0, inf, 0, 0, 0, 0, 0]\n", "environment.initial_weights"),
    ("[security]\ncommand_window_s = 86400.0\n", "security.command_window_s"),
    ("[environment]\nbad_state = \"ignore\"\n", "environment.bad_state"),
])
def test_every_number_is_finite_and_physical(tmp_path, extra, key):
    with pytest.raises(ConfigError) as info:
        load_config(vehicle_file(tmp_path, extra))
    assert info.value.key == key


def test_initial_weights_outside_the_kde_support_are_refused_at_start(tmp_path):
    config = load_config(vehicle_file(tmp_path, "[environment]\ninitial_weights = [0.0, 90.0, 0, 0, 0, 0, 0]\n"))
    with pytest.raises(ConfigError) as info:
        OnboardDaemon(config)
    assert info.value.key == "environment.initial_weights" and "EOF 2 weight 90 m/s is outside" in str(info.value)


# ------------------------------------------------------------------------------------------------- start-up, process

def test_a_log_disk_that_refuses_at_start_degrades_to_not_recording_loudly(tmp_path, caplog, monkeypatch):
    (tmp_path / "log").write_text("a file where the log folder should be")  # mkdir fails, as on a full disk
    monkeypatch.setattr(app_module, "RECORDER_RETRY_S", 0.0)
    config = load_config(vehicle_file(tmp_path))
    with caplog.at_level(logging.ERROR, logger="vo.onboard"):
        daemon = OnboardDaemon(config)
    try:
        assert any("NOT RECORDING" in r.getMessage() for r in caplog.records)
        health = daemon.health()
        assert health["recording"] is False and any(w.startswith("not recording") for w in health["warnings"])
        (tmp_path / "log").unlink()
        daemon.step(0.0)
        assert daemon.health()["recording"] is True and daemon.recorder.path.parent == tmp_path / "log"
    finally:
        daemon.close()


def test_a_missing_device_is_reported_once_then_periodically(tmp_path, caplog, monkeypatch):
    monkeypatch.setattr(app_module, "DEVICE_REPORT_S", 3600.0)
    daemon = OnboardDaemon(load_config(vehicle_file(tmp_path)))
    try:
        with caplog.at_level(logging.WARNING, logger="vo.onboard"):
            deadline = time.monotonic() + 10.0
            while daemon.link.counters["open_failures"] < 5 and time.monotonic() < deadline:
                daemon.step(0.05)  # the link retries every 0.25 s
        reports = [r for r in caplog.records if getattr(r, "event", "") == "device_unavailable"]
        assert daemon.link.counters["open_failures"] >= 5 and len(reports) == 1
        assert "no-modem" in daemon.health()["device_problem"]
    finally:
        daemon.close()


def test_sighup_stops_cleanly_with_a_stop_record_and_no_stale_sockets(tmp_path):
    config_path = vehicle_file(tmp_path)
    proc = subprocess.Popen([sys.executable, "-m", "vocli", "onboard", "--config", str(config_path)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    status = tmp_path / "state-status.sock"
    try:
        deadline = time.monotonic() + 60.0
        while not status.exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.1)
        assert status.exists(), proc.stderr.read() if proc.poll() is not None else "no status socket"
        proc.send_signal(signal.SIGHUP)
        assert proc.wait(30.0) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert not status.exists() and not (tmp_path / "state-nav.sock").exists()
    [log_file] = (tmp_path / "log").glob("*.volog")
    events = [r.data.get("what") for r in LogReader(log_file).records(["event"])]
    assert events[0] == "start" and events[-1] == "stop"


def test_status_query_of_something_that_is_no_daemon_is_one_line(tmp_path, capsys):
    path = tmp_path / "other.sock"
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    server.bind(str(path))
    server.listen(1)

    def answer():
        client, _ = server.accept()
        client.sendall(b"hello, I am not a daemon\n")
        client.close()

    import threading

    thread = threading.Thread(target=answer, daemon=True)
    thread.start()
    try:
        assert vocli.main(["onboard", "--status", str(path)]) == 2
    finally:
        thread.join(2.0)
        server.close()
    err = capsys.readouterr().err
    assert "not a health report" in err and len(err.strip().splitlines()) == 1


def test_log_replay_of_a_corrupt_log_fails(tmp_path, capsys):
    OnboardDaemon(load_config(vehicle_file(tmp_path))).close()  # a real daemon log: start and stop records
    [path] = (tmp_path / "log").glob("*.volog")
    path.write_bytes(path.read_bytes() + b"\xc1\xc1\xc1")  # 0xc1: never used by msgpack
    assert vocli.main(["log", "replay", str(path), "--json"]) == 1
    captured = capsys.readouterr()
    assert "corrupt" in captured.err and json.loads(captured.out)["log_tail"] == "corrupt"
