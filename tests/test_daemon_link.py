"""The modem driver through real ptys: hwsim's emulated Micro-Modems, pyserial, `SerialLink` and `ModemSession`.

tests/scenarios/daemon.toml: the vehicle (id 1), the camp (id 16, no internal host: the test is its host) and the
north beacon (id 11, a BeaconPing every 10 s on its PPS slot). Runs at 5x or 10x, so each test takes a few seconds.
"""

import os
import select
import time
import tty

from codec.bits import Codec
from codec.messages import load_project_messages
from codec.nmea import Checksum, interpret, parse
from codec.errors import ChecksumError, FieldError, NmeaError
from hil import Client, Relay, running
from onboard.modem import (Connected, Disconnected, MalformedLine, ModemSession, Priority, RawLine, Ready, Reception, SendDone,
                            SendFailed, SerialLink, SessionConfig, UnknownSentence)

SPEED = 5.0
CODEC = Codec(load_project_messages())


class Host:
    """A daemon-side host: a session behind a serial link on a node's pty, with every event kept (wall time, event)."""

    def __init__(self, url: str, modem_id: int, **config):
        self.session = ModemSession(SessionConfig(modem_id=modem_id, **config), emit_lines=True)
        self.link = SerialLink(url, 19200, self.session)
        self.events: list = []

    def run(self, until, timeout_s: float, others=()):
        """Poll until `until(self)` is true; fail after `timeout_s` wall seconds."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for event in self.link.poll(0.05):
                self.events.append((time.monotonic(), event))
            for other in others:
                other.poll()
            if until(self):
                return
        raise AssertionError(f"timed out; last events: {[e for _, e in self.events if not isinstance(e, RawLine)][-10:]}")

    def of(self, kind) -> list:
        return [e for _, e in self.events if isinstance(e, kind)]

    def at(self, kind) -> list[float]:
        return [t for t, e in self.events if isinstance(e, kind)]

    def close(self):
        self.link.close()


def _beacon_pings(host: Host) -> list[Reception]:
    return [r for r in host.of(Reception) if r.messages and r.messages[0].name == "BeaconPing"]


def test_handshake_a_data_cycle_heard_at_the_camp_and_a_beacon_ping_with_its_toa():
    with running("daemon.toml", speed=SPEED) as sim:
        camp = Client(sim, "camp")
        vehicle = Host(sim.port_map()["vehicle"]["link"], 1)
        started = time.monotonic()
        vehicle.run(lambda h: h.of(Ready), timeout_s=5)
        ready = vehicle.of(Ready)[0]
        assert vehicle.at(Ready)[0] - started < 1.0
        assert (ready.modem_id, ready.pps_source, ready.pps_synced) == (1, "EXT", True)

        frame = CODEC.encode("Ack", {"acked_id": 100, "acked_sequence": 9, "result": "STALE_SEQUENCE", "time": sim.now()})
        request = vehicle.link.send(16, [frame], rate=1, ack=True, priority=Priority.ACK)
        vehicle.run(lambda h: h.of(SendDone) or h.of(SendFailed), timeout_s=10, others=[camp])
        done = vehicle.of(SendDone)
        assert [(d.request_id, d.dest, d.acked_frames) for d in done] == [(request, 16, (1,))]
        assert done[0].tx_utc_s is not None and done[0].clock.pps_synced
        heard = camp.wait_for("$CARXD,1,16,1,1,")[0]
        decoded = CODEC.decode(bytes.fromhex(heard.split(",")[5].split("*")[0]), now_s=sim.now())
        assert decoded.name == "Ack" and decoded.values["result"] == "STALE_SEQUENCE"

        vehicle.run(lambda h: _beacon_pings(h), timeout_s=10)
        ping = _beacon_pings(vehicle)[0]
        assert ping.src == 11 and ping.synced and ping.clock.pps_source == "EXT" and ping.complete
        owtt = ping.cycle_toa_utc_s - ping.messages[0].values["time"]  # rate 0: timed from the cycle-init packet
        north, me = sim.nodes["north"].spec, sim.nodes["vehicle"].spec
        expected = sim.channel.propagate(north.position(0), north.tx_depth_m, me.position(0), me.rx_depth_m).delay_s
        assert abs(owtt - expected) < 84e-6 + 5 * 42e-6  # the Micro-Modem 2 timing error (UG p.89)
        counters = vehicle.session.counters
        assert counters["malformed"] == counters["timeouts"] == counters["toa_unsynced"] == 0
        assert counters["sends_done"] == 1 and counters["frames_decoded"] >= 1 and vehicle.session.revision == "3.9.4"
        vehicle.close()
        camp.close()
        assert sim.stats.errors == 0


def test_a_vehicle_without_pps_gets_its_receptions_marked_unsynced_and_counted():
    with running("daemon.toml", speed=SPEED, faults={"lose_pps_at_s": 0.5, "clock_skew_ppm": 100.0, "nodes": ["vehicle"]}) as sim:
        vehicle = Host(sim.port_map()["vehicle"]["link"], 1)
        vehicle.run(lambda h: _beacon_pings(h), timeout_s=10)
        ping = _beacon_pings(vehicle)[0]
        assert not ping.synced and ping.clock.pps_source == "RTC" and ping.toa_utc_s is not None
        assert ping.complete and ping.unsynced_reason == "clock_not_pps"  # its $CACST came and says so
        assert ping.messages[0].values["beacon_id"] == 11  # still decoded: only its time cannot be trusted
        assert vehicle.session.counters["toa_unsynced"] >= 1
        assert not vehicle.of(Ready)[0].pps_synced
        vehicle.close()


# Lines hwsim never writes: the cycle echo with a trailing empty field from a real modem log, and $CARBR log replies
# in the UG p.118 layout logging a sentence the table cannot read (truncated), one it does not know and one whose
# address was cut short.
INJECTED = ["$CACYC,0,1,2,2,1,0,*77", "$CARBR,0,3,2013-08-23T19:14:35Z,15,CACYC,0,1*3D",
            "$CARBR,0,4,2013-08-23T19:14:35Z,15,CAXYZ,1,2*3A", "$CARBR,0,5,2013-08-23T19:14:36Z,15,CAMP,2,1*7E"]


def test_real_log_lines_hwsim_never_writes_are_read_and_the_quirk_counted_in_the_health_report():
    armed: list[list[str]] = []

    def edit(line):  # after the next $CACST once armed, so no packet of hwsim's has the lines in its middle
        return [line] + armed.pop() if armed and line.startswith("$CACST") else [line]
    with running("daemon.toml", speed=SPEED) as sim, Relay(sim.port_map()["vehicle"]["link"], edit) as relay:
        vehicle = Host(relay.url, 1)
        vehicle.run(lambda h: h.of(Ready), timeout_s=5)
        armed.append(INJECTED)
        vehicle.run(lambda h: any(r.kind == "poll" for r in h.of(Reception)), timeout_s=15)
        heard = [e.line for e in vehicle.of(RawLine) if e.direction == "in"]
        assert all(line in heard for line in INJECTED)
        # The echo was read as what it is (a cycle of ours to 2 at rate 2, no $CACST: reported at the next packet).
        poll, = [r for r in vehicle.of(Reception) if r.kind == "poll"]
        assert (poll.src, poll.dest, poll.rate, poll.complete) == (1, 2, 2, False)
        health = vehicle.session.health()
        assert health["quirks"] == 1 and health["quirks_seen"] == {"CACYC trailing_empty_field": 1}
        assert health["malformed"] == health["field_errors"] == health["unknown_sentences"] == 0
        assert vehicle.session.sentence_counts["CARBR"] == 3  # read (and not acted on), none refused
        assert not vehicle.of(MalformedLine)
        vehicle.close()


def test_a_lost_cacst_makes_the_reception_say_no_cacst_not_unsynced():
    lost: list[str] = []
    ready: list[bool] = []

    def edit(line):  # the vehicle's serial line loses every $CACST once the handshake is done
        if ready and line.startswith("$CACST"):
            lost.append(line)
            return []
        return [line]
    with running("daemon.toml", speed=SPEED) as sim, Relay(sim.port_map()["vehicle"]["link"], edit) as relay:
        vehicle = Host(relay.url, 1)
        vehicle.run(lambda h: h.of(Ready), timeout_s=5)
        ready.append(True)
        vehicle.run(lambda h: _beacon_pings(h), timeout_s=15)
        ping = _beacon_pings(vehicle)[0]
        assert lost and ping.messages[0].values["beacon_id"] == 11  # decoded on the modem clock of the handshake
        assert (ping.complete, ping.synced, ping.unsynced_reason, ping.clock, ping.toa_utc_s) == (False, False, "no_cacst", None, None)
        counters = vehicle.session.counters
        assert counters["receptions_incomplete"] >= 1 and counters["toa_unsynced"] == 0  # the PPS was never in doubt
        vehicle.close()


def test_the_pty_closed_and_reopened_reconnects_within_2_s_and_keeps_the_queue():
    with running("daemon.toml", speed=SPEED, faults={"reopen_pty_at_s": [4.0], "nodes": ["vehicle"]}) as sim:
        vehicle = Host(sim.port_map()["vehicle"]["link"], 1)
        queued: list[int] = []

        def until(h):
            if h.of(Disconnected) and not queued:  # the device is gone: a request made now must still go out
                queued.append(h.link.send(16, [b"after the outage"], rate=1))
            return len(h.of(Ready)) == 2 and h.of(SendDone)
        vehicle.run(until, timeout_s=10)
        lost, = vehicle.at(Disconnected)
        back = vehicle.at(Connected)[1]
        assert back - lost < 2.0
        assert vehicle.at(Ready)[1] - lost < 2.0
        assert [d.request_id for d in vehicle.of(SendDone)] == queued
        counters = vehicle.session.counters
        # A session that opens the port before hwsim has booted also hears the boot banner ($CAREV INIT): a reboot.
        reboots = counters["modem_reboots"]
        assert reboots <= 1
        assert (counters["connects"], counters["reconnects"], counters["disconnects"], counters["handshakes"]) == (2, 1, 1, 2 + reboots)
        assert counters["sends_done"] == 1 and counters["sends_failed"] == 0
        assert vehicle.link.counters["losses"] == 1 and vehicle.link.counters["opens"] == 2
        assert "read failed" in vehicle.of(Disconnected)[0].reason
        vehicle.close()


def test_a_garbage_storm_leaves_the_session_alive_and_its_counters_match_the_lines():
    faults = {"garbage_line_interval_s": 0.5, "corrupt_byte_probability": 0.003, "nodes": ["vehicle"]}
    with running("daemon.toml", speed=2 * SPEED, faults=faults) as sim:
        vehicle = Host(sim.port_map()["vehicle"]["link"], 1, cycle_timeout_s=3.0)  # a cycle whose end was garbled fails fast
        vehicle.run(lambda h: h.of(Ready), timeout_s=10)
        attempts = [vehicle.link.send(16, [b"through the storm"], rate=1)]

        def until(h):
            if h.of(SendFailed) and len(attempts) == len(h.of(SendFailed)) and len(attempts) < 4:
                attempts.append(h.link.send(16, [b"through the storm"], rate=1))
            return h.of(SendDone) and len(_beacon_pings(h)) >= 2
        vehicle.run(until, timeout_s=15)
        session = vehicle.session
        assert session.link.value == "ready"
        counters = session.counters
        garbage = [e.line for e in vehicle.of(RawLine) if e.direction == "in" and "CAGAR" in e.line]
        assert len(garbage) >= 10
        # Classify every line the session read, independently of it, and compare with its counters.
        kinds = {"checksum": 0, "framing": 0, "field": 0, "unknown": 0}
        for event in vehicle.of(RawLine):
            if event.direction != "in":
                continue
            try:
                sentence = parse(event.line, Checksum.REQUIRE)
                if interpret(sentence, event.line) is None and sentence.address not in ("CAMSC", "CAMSA", "CAMSR"):
                    kinds["unknown"] += 1
            except ChecksumError:
                kinds["checksum"] += 1
            except FieldError:
                kinds["field"] += 1
            except NmeaError:
                kinds["framing"] += 1
        assert counters["checksum_errors"] == kinds["checksum"] >= len(garbage) - kinds["framing"] - kinds["field"]
        assert (counters["framing_errors"], counters["field_errors"], counters["unknown_sentences"]) == (kinds["framing"], kinds["field"], kinds["unknown"])
        assert counters["malformed"] == len(vehicle.of(MalformedLine)) == sum(
            counters[k] for k in ("checksum_errors", "framing_errors", "field_errors", "lines_too_long", "truncated_lines"))
        assert counters["unknown_sentences"] == len(vehicle.of(UnknownSentence))
        assert counters["lines_in"] == len([e for e in vehicle.of(RawLine) if e.direction == "in"])
        assert counters["garbage_bytes"] > 0
        # A ping whose $CACST the noise destroyed is incomplete and never counts as synced (no TOA to range on).
        pings = _beacon_pings(vehicle)
        assert pings and all(p.synced == p.complete for p in pings)
        vehicle.close()


def _pty_at(path):
    master, slave = os.openpty()
    tty.setraw(slave)
    path.symlink_to(os.ttyname(slave))
    return master, slave


def test_a_device_that_comes_back_later_is_reopened_within_half_a_second(tmp_path):
    path = tmp_path / "modem"
    master, slave = _pty_at(path)
    host = Host(str(path), 1)
    host.run(lambda h: h.of(Connected), timeout_s=2)
    for fd in (master, slave):  # the USB adapter is unplugged: the device and its node vanish
        os.close(fd)
    path.unlink()
    host.run(lambda h: h.of(Disconnected), timeout_s=2)
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        host.events += [(time.monotonic(), e) for e in host.link.poll(0.05)]
    assert len(host.of(Connected)) == 1 and host.link.counters["open_failures"] >= 3 and not host.link.is_open
    master, slave = _pty_at(path)  # plugged in again
    returned = time.monotonic()
    host.run(lambda h: len(h.of(Connected)) == 2, timeout_s=2)
    assert host.at(Connected)[1] - returned < 0.5
    assert select.select([master], [], [], 1.0)[0] and os.read(master, 100) == b"$CCCFG,RXP,1*29\r\n"  # the handshake again
    assert host.session.counters["reconnects"] == 1 and host.session.link.value == "handshake"
    host.close()
    for fd in (master, slave):
        os.close(fd)
