"""The vehicle daemon, hardware in the loop: `OnboardDaemon` on hwsim's vehicle pty, a topside host on the camp pty.

Both sides are real serial ports (pyserial on ptys); the topside host is the onboard Micro-Modem driver itself
(`ModemSession` + `SerialLink`), which sends signed environment commands and collects the vehicle's Acks.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path


from codec.bits import Authenticator, Codec
from codec.messages import load_project_messages
from onboard.modem import ModemSession, Priority, Reception, SerialLink, SessionConfig, TxWindow
from onboard.daemon.config import load_config

from hil import DaemonThread, Relay, running

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "firmware_configs" / "vehicles" / "icex20.toml"
KEY = bytes(range(32))
SET_ID = 0xF822094B
SPEED = 10.0


def _config(tmp_path: Path, device: str, data_dir: Path, budget_s: float = 1.0):
    """The sample vehicle file, over tests/scenarios/daemon_tdma.toml: one beacon (north, slot 0), the vehicle in slot 4."""
    (tmp_path / "key").write_text(KEY.hex())
    (tmp_path / "key").chmod(0o600)
    text = f"""base = "{SAMPLE}"
[modem]
device = "{device}"
topside_id = 16
[environment]
vo_dir = "{data_dir}"
[ranging]
budget_s = {budget_s}
[schedule]
cycle_s = 20.0
slot_s = 4.0
epoch_s = 0.0
own_slot = 4
[paths]
state_dir = "{tmp_path / 'state'}"
log_dir = "{tmp_path / 'log'}"
key_file = "{tmp_path / 'key'}"
socket = "{tmp_path / 'nav.sock'}"
status_socket = "{tmp_path / 'status.sock'}"
"""
    # One beacon: a [[beacon]] array in this file replaces the base's.
    text += '[[beacon]]\nid = 11\nname = "north"\nposition = [490.0, 1372.0]\ndepth_m = 30.0\nslot = 0\n'
    path = tmp_path / "vehicle.toml"
    path.write_text(text)
    return load_config(path)


class Topside:
    """The operator's modem: signs and sends environment commands, keeps every Ack it hears."""

    def __init__(self, url: str, key: bytes | None = KEY):
        self.signer = Codec(load_project_messages(), authenticator=Authenticator(key) if key else None)
        self.session = ModemSession(SessionConfig(modem_id=16, tx_window=TxWindow(20.0, 4.0, 2)))
        self.link = SerialLink(url, 19200, self.session)
        self.acks: list[dict] = []
        self.heard: list = []

    def poll(self, seconds: float):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            for event in self.link.poll(0.02):
                if isinstance(event, Reception):
                    self.acks += [m.values for m in event.messages if m.name == "Ack"]
                    self.heard.append((event.src, [m.name for m in event.messages], event.kind))

    def send(self, name: str, values: dict, signer: Codec | None = None):
        frame = (signer or self.signer).encode(name, values)
        self.link.send(1, [frame], rate=0, priority=Priority.ENVIRONMENT)

    def wait_ack(self, sequence: int, timeout_s: float = 12.0, context=None) -> dict:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.poll(0.1)
            for ack in self.acks:
                if ack["acked_sequence"] == sequence:
                    return ack
        extra = f"; daemon {context.daemon.counters}, topside {self.session.counters}" if context else ""
        raise AssertionError(f"no Ack for sequence {sequence} within {timeout_s} s; heard {self.acks} {self.heard[-12:]}{extra}")

    def close(self):
        self.link.close()


def _update(sequence: int, weights, now_s: float) -> dict:
    return {"eof_set_id": SET_ID, "sequence": sequence, "time": now_s,
            "weights": [{"index": i + 1, "weight": w} for i, w in enumerate(weights)]}


FIELD = [-6.112, 15.368, -1.441, 2.219, 0.138, -0.322, -1.994]


def test_an_update_is_applied_persisted_and_acked_and_every_rejection_says_why(tmp_path, data_dir):
    with running("daemon_tdma.toml", speed=SPEED, perfect_channel=True) as sim:
        config = _config(tmp_path, sim.port_map()["vehicle"]["link"], data_dir)
        daemon = DaemonThread(config)
        topside = Topside(sim.port_map()["camp"]["link"])
        try:
            topside.poll(1.0)  # handshakes
            old_profile = daemon.daemon.health()["profile_hash"]
            issued_s = sim.now()
            topside.send("EnvironmentUpdate", _update(1, FIELD, issued_s))
            ack = topside.wait_ack(1)
            assert ack["result"] == "ACCEPTED"
            health = daemon.daemon.health()  # what `vo onboard --status` reports
            assert health["profile_hash"] != old_profile  # the vehicle ranges on the new sound speed
            assert health["environment"]["sequence"] == 1 and health["environment"]["weights"] == FIELD
            saved = (tmp_path / "state").glob("*.json")
            assert any('"sequence": 1' in p.read_text() or '"sequence":1' in p.read_text() for p in saved)

            rejections = {
                2: ("BAD_AUTHENTICATION", Codec(load_project_messages(), authenticator=Authenticator(b"k" * 32)),
                    _update(2, [0.0] * 7, sim.now())),
                # (time, sequence) not after the accepted update's: issued a minute before it
                1: ("STALE_SEQUENCE", None, _update(1, [1.0] * 7, issued_s - 60.0)),
                3: ("OUT_OF_BOUNDS", None, _update(3, [30.0] + [0.0] * 6, sim.now())),
            }
            for sequence, (expected, signer, values) in rejections.items():
                topside.acks.clear()
                topside.send("EnvironmentUpdate", values, signer)
                assert topside.wait_ack(sequence, context=daemon)["result"] == expected
            topside.acks.clear()
            topside.send("EnvironmentSelect", {"eof_set_id": 12345, "sequence": 4, "time": sim.now()})
            assert topside.wait_ack(4)["result"] == "UNKNOWN_SET"
            after = daemon.daemon.health()
            assert after["environment"] == health["environment"]  # nothing rejected changed anything
            assert after["profile_hash"] == health["profile_hash"] and after["daemon"]["commands_rejected"] == 4
        finally:
            topside.close()
            daemon.stop()


def test_the_state_survives_a_restart(tmp_path, data_dir):
    with running("daemon_tdma.toml", speed=SPEED, perfect_channel=True) as sim:
        config = _config(tmp_path, sim.port_map()["vehicle"]["link"], data_dir)
        daemon = DaemonThread(config)
        topside = Topside(sim.port_map()["camp"]["link"])
        try:
            topside.poll(1.0)
            topside.send("EnvironmentUpdate", _update(7, FIELD, sim.now()))
            assert topside.wait_ack(7)["result"] == "ACCEPTED"
        finally:
            daemon.stop()
        again = DaemonThread(config)  # a new process would read the same folder
        try:
            assert again.daemon.keeper.state.sequence == 7
            assert again.daemon.ocean.profile_hash == daemon.daemon.ocean.profile_hash
        finally:
            topside.close()
            again.stop()


def test_garbage_and_corrupted_frames_leave_the_daemon_alive_and_ranging(tmp_path, data_dir):
    faults = {"garbage_line_interval_s": 1.0, "corrupt_byte_probability": 0.002, "frame_corruption_probability": 0.3}
    with running("daemon_tdma.toml", speed=SPEED, faults=faults, perfect_channel=True) as sim:
        daemon = DaemonThread(_config(tmp_path, sim.port_map()["vehicle"]["link"], data_dir))
        try:
            end = time.monotonic() + 40.0  # up to 400 simulated s: 20 north pings, some lost to the corruption
            while time.monotonic() < end and daemon.daemon.counters.ranges_out < 3:
                time.sleep(0.1)
        finally:
            daemon.stop()
        session, counters = daemon.daemon.session.counters, daemon.daemon.counters.as_dict()
        assert session["malformed"] > 0 and session["frames_bad_crc"] + session["frames_undecodable"] > 0  # it was hit
        assert counters["ranges_out"] >= 3  # and ranging went on through it
        # exactly one range per travel time it could time, none lost, and no handler ever failed
        assert counters["ranges_out"] == counters["beacon_pings"] - counters["owtt_unsynced"] - counters["owtt_refused"]
        assert counters["handler_errors"] == 0


def test_a_pty_closed_and_reopened_is_reconnected_within_two_seconds(tmp_path, data_dir):
    faults = {"reopen_pty_at_s": (20.0,)}
    with running("daemon_tdma.toml", speed=SPEED, faults=faults, perfect_channel=True) as sim:
        daemon = DaemonThread(_config(tmp_path, sim.port_map()["vehicle"]["link"], data_dir))
        try:
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline and daemon.daemon.link.counters["losses"] == 0:
                time.sleep(0.02)
            lost_at = time.monotonic()
            assert daemon.daemon.link.counters["losses"] == 1
            while time.monotonic() < lost_at + 5.0 and not daemon.daemon.link.is_open:
                time.sleep(0.02)
            assert daemon.daemon.link.is_open and time.monotonic() - lost_at < 2.0
            state_before = daemon.daemon.keeper.state
            ranges = daemon.daemon.counters.ranges_out
            deadline = time.monotonic() + 6.0
            while time.monotonic() < deadline and daemon.daemon.counters.ranges_out == ranges:
                time.sleep(0.05)
            assert daemon.daemon.counters.ranges_out > ranges  # ranging resumed after the reconnect
            assert daemon.daemon.keeper.state == state_before
        finally:
            daemon.stop()


def test_a_one_millisecond_budget_still_answers_every_travel_time_flagged_as_fallback(tmp_path, data_dir):
    with running("daemon_tdma.toml", speed=SPEED, perfect_channel=True) as sim:
        daemon = DaemonThread(_config(tmp_path, sim.port_map()["vehicle"]["link"], data_dir, budget_s=0.001))
        try:
            end = time.monotonic() + 20.0  # up to 10 pings; 4 are plenty
            while time.monotonic() < end and daemon.daemon.counters.ranges_out < 4:
                time.sleep(0.05)
        finally:
            daemon.stop()
        counters = daemon.daemon.counters.as_dict()
        pings = counters["beacon_pings"] - counters["owtt_unsynced"] - counters["owtt_refused"]
        assert counters["ranges_out"] >= 4 and counters["ranges_out"] == pings
        assert counters["fallbacks"] >= counters["ranges_out"] - 1  # at most one estimate beat 1 ms


def test_a_ping_whose_cacst_was_lost_is_refused_as_no_cacst_not_as_unsynced(tmp_path, data_dir, caplog):
    lost: list[str] = []

    def edit(line):  # the vehicle's serial line loses the $CACST of every packet
        if line.startswith("$CACST"):
            lost.append(line)
            return []
        return [line]
    caplog.set_level(logging.WARNING, logger="vo.onboard")
    with running("daemon_tdma.toml", speed=SPEED, perfect_channel=True) as sim, \
            Relay(sim.port_map()["vehicle"]["link"], edit) as relay:
        daemon = DaemonThread(_config(tmp_path, relay.url, data_dir))
        try:
            end = time.monotonic() + 20.0  # up to 10 pings of the north beacon; 2 are plenty
            while time.monotonic() < end and daemon.daemon.refusals.get("no_cacst", 0) < 2:
                time.sleep(0.05)
            health = daemon.daemon.health()
        finally:
            daemon.stop()
    counters = health["daemon"]
    assert lost and counters["beacon_pings"] >= 2
    # Every ping was refused for its missing $CACST, none as "not PPS-synchronised": the modem's PPS was fine.
    assert health["owtt_refusals"] == {"no_cacst": counters["beacon_pings"]} == {"no_cacst": counters["owtt_refused"]}
    assert counters["owtt_unsynced"] == counters["ranges_out"] == 0
    assert health["session"]["toa_unsynced"] == 0 and health["session"]["receptions_incomplete"] >= 2
    warnings = [r.getMessage() for r in caplog.records if getattr(r, "event", None) in ("owtt_refused", "owtt_unsynced")]
    assert warnings and all("$CACST never came" in w for w in warnings)
