"""The sans-I/O modem session, fed recorded lines: hwsim transcripts (tests/data/*.transcript), the User's Guide
flows of ../shared/docs/micromodem-protocol.md §4, and damaged input. No port, no clock: times are passed in."""

import datetime as dt
import json
import random
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from codec.bits import Authenticator, Codec
from codec.messages import load_project_messages
from codec.nmea import build, encode_line
from onboard.modem import (ClockReport, CommandFailed, SessionConfigError, Connected, Disconnected, ErrorReport, HandshakeFailed, Link,
                            LocalProtocolError, MalformedLine, ModemNotResponding, ModemRebooted, ModemSession, Priority, Ready,
                            Reception, SendDone, SendError, SendFailed, SessionConfig, SrcMismatch, Tx, UndecodableFrame,
                            UnknownSentence)
from onboard.modem import _transitions as T

DATA = Path(__file__).parent / "data"
KEY = b"virtual-ocean-test-key-0123456789"  # as in tests/data/capture_mm2_transcripts.py
UTC = dt.timezone.utc
T0 = dt.datetime(2020, 3, 10, 16, 38, 0, tzinfo=UTC)


@dataclass
class Row:
    t: float
    direction: str
    line: str


def load_transcript(name: str) -> tuple[dict, list[Row]]:
    config, rows = {}, []
    for text in (DATA / name).read_text().splitlines():
        if text.startswith("# config:"):
            config = json.loads(text.split(":", 1)[1])
        elif text and not text.startswith("#"):
            t, direction, line = text.split(" ", 2)
            rows.append(Row(float(t), direction, line))
    return config, rows


def lines_of(data: bytes) -> list[str]:
    return [line for line in data.decode("ascii").split("\r\n") if line]


def replay(session: ModemSession, rows: list[Row], chunk=None, before=None) -> tuple[list, list[str]]:
    """Feed the modem's lines at their times (and tick at the times the session wrote); returns (events, lines written).
    The host's data requests are re-made from the transcript: before each recorded `$CCCYC`, the frames of the
    `$CCTXD`s that follow it are queued with `send`. `chunk(data)` may split each line's bytes into pieces."""
    events = session.connected(rows[0].t)
    written = lines_of(session.data_to_write())
    for index, row in enumerate(rows):
        if before is not None:
            before(row)
        if row.direction == ">" and row.line.startswith("$CCCYC"):
            _queue_recorded(session, row, rows[index + 1:])
        if row.direction == "<raw":  # bytes fed as they are (damage inserted by a test)
            events += session.feed(row.line, row.t)
        elif row.direction == "<":
            data = (row.line + "\r\n").encode("latin-1")
            for piece in (chunk(data) if chunk else [data]):
                events += session.feed(piece, row.t)
        else:
            events += session.tick(row.t)
        written += lines_of(session.data_to_write())
    return events, written


def _queue_recorded(session: ModemSession, cycle: Row, later: list[Row]) -> None:
    _, _, dest, rate, ack, _ = (int(v) for v in cycle.line.split("*")[0].split(",")[1:])
    frames = []
    for row in later:
        if row.direction != ">":
            continue
        if row.line.startswith("$CCCYC"):
            break
        if row.line.startswith("$CCTXD"):
            data = row.line.split("*")[0].split(",")[4]
            if data:
                frames.append(bytes.fromhex(data))
    session.send(dest, frames, rate=rate, ack=bool(ack))


def of(events, kind):
    return [e for e in events if isinstance(e, kind)]


def line(sentence: str, version=None, /, **values) -> bytes:
    """A modem line from the sentence table (checksummed)."""
    return encode_line(build(sentence, version, "xor", **values))


def raw(text: str) -> bytes:
    """A line with its XOR checksum computed here: `raw("$CAMSC,1,1,0")`."""
    body = text[1:]
    check = 0
    for ch in body.encode():
        check ^= ch
    return f"{text}*{check:02X}\r\n".encode()


class Bench:
    """A session with a scripted modem: `reply` feeds lines, `t` advances the session clock."""

    def __init__(self, **config):
        config.setdefault("modem_id", 1)
        self.session = ModemSession(SessionConfig.from_dict(config))
        self.t = 0.0
        self.events: list = []
        self.written: list[str] = []

    def connect(self):
        self.events += self.session.connected(self.t)
        self._collect()
        return self

    def _collect(self):
        self.written += lines_of(self.session.data_to_write())

    def feed(self, *datas: bytes, dt_s: float = 0.01):
        for data in datas:
            self.t += dt_s
            self.events += self.session.feed(data, self.t)
            self._collect()
        return self

    def tick(self, at: float):
        self.t = at
        self.events += self.session.tick(at)
        self._collect()
        return self

    def last(self) -> str:
        """The last line written, without its checksum."""
        return self.written[-1].split("*")[0]

    def bodies(self) -> list[str]:
        return [w.split("*")[0] for w in self.written]

    def ready(self, src: int | None = None, pps: str = "EXT"):
        """Connect and answer the default handshake."""
        self.connect()
        self.feed(line("CACFG", name="RXP", value="1"), line("CACFG", name="REV", value="1"))
        self.feed(line("CACFG", name="SRC", value=str(src or self.session.config.modem_id)))
        self.feed(line("CATMQ", time=T0, clock_source="GPS", pps_source=pps))
        return self


HHMMSS = dt.time(16, 38, 1)


def cycle_lines(src, dest, rate, ack, frames, xst_mode=0, date=T0.date(), packet_type=3):
    """What the modem prints for a cycle once all data is given: $CATXP, $CATXF, $CAXST."""
    n = len(frames)
    return [line("CATXP", num_bytes=sum(map(len, frames))), line("CATXF", num_bytes=sum(map(len, frames))),
            line("CAXST", 6, date=date, time=dt.time(16, 38, 2, 5), clock_mode=15, mode=xst_mode, probe_length=200, bandwidth=5000,
                 carrier=25000, rate=rate, src=src, dest=dest, ack=int(ack), num_frames_expected=n, num_frames_sent=n,
                 packet_type=packet_type, num_bytes=sum(map(len, frames)))]


def cst(src, dest, rate=0, mode=0, clock_mode=15, toa=T0 + dt.timedelta(seconds=11, microseconds=7142), version=6, bad=0, frames=1):
    values = dict(mode=mode, clock_mode=clock_mode, mfd_peak=3270, mfd_power=32, mfd_ratio=431, spl=98, shf_agn=250,
                  shf_ainpshift=0, shf_ainshift=0, shf_mfdshift=0, shf_p2bshift=0, rate=rate, src=src, dest=dest,
                  psk_error=3 if bad else 0, packet_type=1, num_frames=frames, num_bad_frames=bad, snr_rss=32, snr_in=32.7,
                  snr_out=35.7, snr_symbols=34.7, mse=-32.7, dqf=255, doppler=0.0, noise_stddev=76, carrier=25000, bandwidth=5000)
    if version == 0:
        values["toa"] = toa.time().replace(microsecond=toa.microsecond // 100 * 100)
        return line("CACST", 0, **values)
    values["toa"] = toa
    return line("CACST", version, **values)


# --- transcripts captured from hwsim ----------------------------------------------------------------------------------


def test_the_vehicle_transcript_replays_to_the_same_writes_and_events():
    config, rows = load_transcript("mm2_vehicle.transcript")
    session = ModemSession(SessionConfig.from_dict(config))
    events, written = replay(session, rows)
    assert written == [r.line for r in rows if r.direction == ">"]
    ready = of(events, Ready)[0]
    assert (ready.modem_id, ready.clock_source, ready.pps_source, ready.pps_synced) == (1, "RTC", "EXT", True)
    done = of(events, SendDone)
    assert [(d.request_id, d.dest, d.rate, d.acked_frames) for d in done] == [(1, 16, 1, (1,))]
    assert done[0].tx_utc_s == pytest.approx(T0.timestamp() + 1.115317) and done[0].clock.pps_synced
    receptions = of(events, Reception)
    assert [r.kind for r in receptions] == ["ack", "data", "data", "data"]
    update = receptions[1]
    assert update.src == 16 and update.messages[0].name == "EnvironmentUpdate" and len(update.frames[0].trailing) == 4
    verified = Codec(load_project_messages(), Authenticator(KEY)).decode(update.frames[0].data, now_s=update.toa_utc_s)
    assert verified.values["sequence"] == 8
    for beacon in receptions[2:]:
        ping = beacon.messages[0]
        assert ping.name == "BeaconPing" and beacon.src == ping.values["beacon_id"] == 11 and beacon.synced
        assert beacon.clock.pps_source == "EXT" and beacon.snr_in_db == 32.7
        owtt = beacon.toa_utc_s - ping.values["time"]
        assert 1.0 < owtt < 1.01  # 1457 m at about 1446 m/s, plus the modem's ~84 us timing error
    counters = session.counters
    assert counters["malformed"] == counters["unknown_sentences"] == counters["timeouts"] == counters["retries"] == 0
    assert (counters["receptions"], counters["frames_decoded"], counters["messages_decoded"], counters["toa_unsynced"]) == (4, 3, 3, 0)
    assert counters["lines_in"] == sum(r.direction == "<" for r in rows) and counters["lines_out"] == len(written)
    assert session.revision == "3.9.4" and session.link is Link.READY and session.tx is Tx.IDLE


def test_the_camp_transcript_gives_the_vehicles_ack_message_and_the_acknowledged_update():
    config, rows = load_transcript("mm2_camp.transcript")
    session = ModemSession(SessionConfig.from_dict(config))
    events, written = replay(session, rows)
    assert written == [r.line for r in rows if r.direction == ">"]
    ack = of(events, Reception)[0]
    assert ack.src == 1 and ack.rate == 1 and ack.messages[0].name == "Ack"
    assert ack.messages[0].values["result"] == "ACCEPTED" and ack.messages[0].values["acked_sequence"] == 7
    assert [d.acked_frames for d in of(events, SendDone)] == [(1,)]
    assert session.counters["receptions"] == 3 and session.counters["receptions_incomplete"] == 0  # the last packet is still open


def test_feeding_one_byte_at_a_time_changes_nothing():
    config, rows = load_transcript("mm2_vehicle.transcript")
    whole = ModemSession(SessionConfig.from_dict(config))
    events_whole, written_whole = replay(whole, rows)
    bytewise = ModemSession(SessionConfig.from_dict(config))
    events_bytes, written_bytes = replay(bytewise, rows, chunk=lambda data: [data[i:i + 1] for i in range(len(data))])
    assert written_bytes == written_whole
    assert [type(e) for e in events_bytes] == [type(e) for e in events_whole]
    assert bytewise.counters == whole.counters


def test_garbage_truncated_and_bad_lines_between_recorded_lines_are_counted_and_change_nothing_else():
    config, rows = load_transcript("mm2_vehicle.transcript")
    clean = ModemSession(SessionConfig.from_dict(config))
    events_clean, written_clean = replay(clean, rows)
    rng = random.Random(7)
    damage = [
        (b"\x00\xff\x13\x7f junk", None),  # binary noise before a '$': discarded by the framer
        (b"$CACFG,SRC,1*00\r\n", "checksum"),
        (b"$CACST,6,0,2020\r\n", "checksum"),  # truncated: the checksum never came
        (b"$CARXD,11,0,0", "truncated"),  # cut off by the next line's '$'
        (raw("$CATXF,abc"), "field"),
        (raw("$CA1"), "framing"),
        (b"$CACFG," + b"9" * 9000 + b"\r\n", "too_long"),
        (raw("$CAXYZ,1,2"), "unknown"),
    ]
    damaged_rows, inserted = [], []
    for row in rows:
        if row.direction == "<" and rng.random() < 0.5:
            data, kind = damage[len(inserted) % len(damage)]
            damaged_rows.append(Row(row.t, "<raw", data))
            inserted.append(kind)
        damaged_rows.append(row)
    session = ModemSession(SessionConfig.from_dict(config))
    events, written = replay(session, damaged_rows)
    assert written == written_clean
    assert len(inserted) >= 8
    malformed = of(events, MalformedLine)
    expected = [k for k in inserted if k not in (None, "unknown")]
    assert sorted(m.kind for m in malformed) == sorted(expected)
    assert len(of(events, UnknownSentence)) == inserted.count("unknown")
    counters = session.counters
    assert counters["malformed"] == len(expected) and counters["unknown_sentences"] == inserted.count("unknown")
    assert counters["garbage_bytes"] == inserted.count(None) * len(damage[0][0])
    for name in ("checksum_errors", "truncated_lines", "field_errors", "framing_errors", "lines_too_long"):
        kind = {"checksum_errors": "checksum", "truncated_lines": "truncated", "field_errors": "field", "framing_errors": "framing",
                "lines_too_long": "too_long"}[name]
        assert counters[name] == inserted.count(kind), name
    same = lambda evs: [type(e).__name__ for e in evs if not isinstance(e, (MalformedLine, UnknownSentence))]  # noqa: E731
    assert same(events) == same(events_clean)
    assert [r.messages for r in of(events, Reception)] == [r.messages for r in of(events_clean, Reception)]


# --- commands: echoes, timeouts, retries ------------------------------------------------------------------------------


def test_a_reply_that_never_comes_is_retried_then_the_handshake_fails_and_starts_again():
    bench = Bench().connect()
    bench.feed(line("CACFG", name="RXP", value="1"), line("CACFG", name="REV", value="1"), line("CACFG", name="SRC", value="1"))
    assert bench.last() == "$CCTMQ,0"
    sent_at = bench.t
    bench.tick(sent_at + 1.99)
    assert bench.bodies().count("$CCTMQ,0") == 1
    bench.tick(sent_at + 2.0)
    assert bench.bodies().count("$CCTMQ,0") == 2
    assert bench.session.counters["timeouts"] == 1 and bench.session.counters["retries"] == 1
    bench.feed(line("CATMQ", time=T0, clock_source="GPS", pps_source="EXT"))
    assert of(bench.events, Ready) and bench.session.link is Link.READY

    silent = Bench().connect()
    for k in range(1, 5):
        silent.tick(2.0 * k)
    assert silent.bodies() == ["$CCCFG,RXP,1"] * 4  # the first attempt and three retries
    failed = of(silent.events, HandshakeFailed)
    assert [(f.step, "no reply" in f.reason) for f in failed] == [("configure RXP", True)]
    assert silent.session.counters["timeouts"] == 4 and silent.session.counters["retries"] == 3
    assert silent.session.next_deadline() == pytest.approx(8.0 + 5.0)
    silent.tick(13.0)
    assert silent.written[-1] == "$CCCFG,RXP,1*29" and silent.session.counters["handshakes"] == 2


def test_an_echo_mismatch_is_counted_and_the_command_rewritten():
    bench = Bench().connect()
    bench.feed(line("CACFG", name="RXP", value="0"))  # the modem echoes another value
    assert bench.bodies() == ["$CCCFG,RXP,1", "$CCCFG,RXP,1"]
    assert bench.session.counters["echo_mismatches"] == 1 and bench.session.counters["retries"] == 1
    bench.feed(line("CACFG", name="TAT", value="50"))  # another parameter: not a reply to this command
    assert len(bench.written) == 2
    bench.feed(line("CACFG", name="RXP", value="01"))  # the same value, zero-padded
    assert bench.last() == "$CCCFG,REV,1"


def test_a_modem_error_to_a_command_is_retried_after_a_back_off():
    bench = Bench(retry_backoff_s=0.5).connect()
    bench.feed(line("CAERR", time=HHMMSS, module="CFG", number="1", message="Unknown parameter RXP"))
    assert bench.bodies() == ["$CCCFG,RXP,1"] and bench.session.counters["modem_errors"] == 1
    bench.tick(bench.t + 0.5)
    assert bench.bodies() == ["$CCCFG,RXP,1"] * 2
    for _ in range(3):
        bench.feed(line("CAERR", time=HHMMSS, module="CFG", number="1", message="Unknown parameter RXP"))
        bench.tick(bench.t + 0.5)
    failed = of(bench.events, HandshakeFailed)
    assert failed and "CFG 1 Unknown parameter RXP" in failed[0].reason


def test_the_src_check_refuses_another_modems_id_and_transmits_nothing():
    bench = Bench(modem_id=3).connect()
    bench.feed(line("CACFG", name="RXP", value="1"), line("CACFG", name="REV", value="1"), line("CACFG", name="SRC", value="7"))
    assert of(bench.events, SrcMismatch) == [SrcMismatch(3, "7")]
    assert bench.session.link is Link.FAULT and bench.last() == "$CCCFQ,SRC"
    bench.session.send(5, [b"x"], rate=0)
    bench.tick(bench.t + 30.0)
    assert bench.last() == "$CCCFQ,SRC" and bench.session.queued == 1
    bench.feed(line("CAREV", time=HHMMSS, ident="INIT", revision="3.9.4"))  # someone fixed it and rebooted the modem
    assert bench.session.link is Link.HANDSHAKE and bench.last() == "$CCCFG,RXP,1"


def test_without_a_configured_id_the_src_step_learns_it_and_the_cycles_use_it():
    bench = Bench(modem_id=None).connect()
    bench.feed(line("CACFG", name="RXP", value="1"), line("CACFG", name="REV", value="1"), line("CACFG", name="SRC", value="7"))
    bench.feed(line("CATMQ", time=T0, clock_source="GPS", pps_source="EXT"))
    ready = of(bench.events, Ready)
    assert [r.modem_id for r in ready] == [7] and bench.session.link is Link.READY and not of(bench.events, SrcMismatch)
    with pytest.raises(SendError, match="another modem id"):
        bench.session.send(7, [b"x"], rate=0)  # its own id, as learned
    bench.session.send(5, [b"x"], rate=0)
    bench.tick(bench.t + 0.1)
    assert bench.last().startswith("$CCCYC,0,7,5,0,")

    nonsense = Bench(modem_id=None).connect()
    nonsense.feed(line("CACFG", name="RXP", value="1"), line("CACFG", name="REV", value="1"), raw("$CACFG,SRC,0"))
    failed = of(nonsense.events, HandshakeFailed)
    assert failed and failed[0].step == "check_src" and "'0'" in failed[0].reason and not of(nonsense.events, Ready)
    with pytest.raises(SessionConfigError, match="reboot_on_start"):
        SessionConfig(modem_id=None, reboot_on_start=True)


def test_the_optional_reboot_is_skipped_by_a_modem_that_refuses_it_and_used_by_one_that_reboots():
    refusing = Bench(reboot_on_start=True).connect()
    assert refusing.bodies() == ["$CCMSC,1,1,0"]
    refusing.feed(line("CAERR", time=HHMMSS, module="NMEA", number="12", message="Unknown command"))
    assert refusing.last() == "$CCCFG,RXP,1" and not of(refusing.events, HandshakeFailed)

    rebooting = Bench(reboot_on_start=True).connect()
    rebooting.feed(raw("$CAMSC,1,1,0"))
    assert rebooting.bodies() == ["$CCMSC,1,1,0"]
    rebooting.feed(line("CAREV", time=HHMMSS, ident="INIT", revision="2.0.27087"), line("CAREV", time=HHMMSS, ident="AUV", revision="2.0.27087"))
    assert rebooting.bodies() == ["$CCMSC,1,1,0", "$CCCFG,RXP,1"]
    assert rebooting.session.revision == "2.0.27087" and not of(rebooting.events, ModemRebooted)


def test_a_modem_that_reboots_by_itself_gets_the_handshake_again():
    bench = Bench().ready()
    request = bench.session.send(2, [b"abc"], rate=1)
    bench.tick(bench.t)
    assert bench.last().startswith("$CCCYC,0,1,2,1,0,1")
    bench.feed(line("CAREV", time=HHMMSS, ident="INIT", revision="3.9.4"))
    assert of(bench.events, ModemRebooted) and bench.last() == "$CCCFG,RXP,1"
    assert bench.session.queued == 1 and bench.session.counters["sends_requeued"] == 1
    bench.feed(line("CACFG", name="RXP", value="1"), line("CACFG", name="REV", value="1"), line("CACFG", name="SRC", value="1"),
               line("CATMQ", time=T0, clock_source="GPS", pps_source="EXT"))
    assert bench.last() == "$CCCYC,0,1,2,1,0,1"
    assert request == 1


def test_keepalives_that_go_unanswered_make_the_modem_not_responding_and_restart_the_handshake():
    bench = Bench(keepalive_s=10.0).ready()
    start = bench.t
    assert bench.session.next_deadline() == pytest.approx(start + 10.0)
    t = start + 10.0
    for _ in range(3):
        bench.tick(t)
        assert bench.last() == "$CCTMQ,0"
        for _ in range(4):
            t += 2.0
            bench.tick(t)
        t += 10.0
    assert len(of(bench.events, CommandFailed)) == 3
    assert of(bench.events, ModemNotResponding) == [ModemNotResponding(3)]
    assert bench.session.link is Link.HANDSHAKE and bench.last() == "$CCCFG,RXP,1"


# --- data cycles (UG flows A and B) ----------------------------------------------------------------------------------


def test_ug_flow_a_rate_0_with_ack_and_the_fsk_cycle_init_packet():
    bench = Bench().ready()
    rid = bench.session.send(2, [b"\x01" * 32], rate=0, ack=True, priority=Priority.ACK)
    bench.tick(bench.t)
    assert bench.last() == "$CCCYC,0,1,2,0,1,1"
    bench.feed(line("CACYC", cmd=0, src=1, dest=2, rate=0, ack=1, num_frames=1))
    bench.feed(*cycle_lines(1, 2, 0, True, [b""], packet_type=2))  # the cycle-init mini-packet
    assert bench.session.tx is Tx.SERVING_DATA and not of(bench.events, SendDone)
    bench.feed(line("CADRQ", time=HHMMSS, src=1, dest=2, ack=1, num_bytes=32, frame=1))
    assert bench.last() == "$CCTXD,1,2,1," + "01" * 32
    bench.feed(line("CATXD", src=1, dest=2, ack=1, num_bytes=32), *cycle_lines(1, 2, 0, True, [b"\x01" * 32], packet_type=1))
    assert bench.session.tx is Tx.AWAITING_ACK and not of(bench.events, SendDone)
    bench.feed(line("CARXP", type=0), line("CAACK", src=2, dest=1, frame=1, ack=1), cst(2, 1))
    done = of(bench.events, SendDone)
    assert [(d.request_id, d.acked_frames, d.num_bytes) for d in done] == [(rid, (1,), 32)]
    assert done[0].tx_utc_s == pytest.approx(T0.timestamp() + 2.000005) and done[0].clock.pps_source == "EXT"
    assert of(bench.events, Reception)[-1].kind == "ack"


def test_ug_flow_b_psk_rate_2_answers_the_extra_data_request_with_an_empty_frame():
    bench = Bench().ready()
    frames = [bytes([i]) * 64 for i in (1, 2)]
    bench.session.send(2, frames, rate=2)
    bench.tick(bench.t)
    bench.feed(line("CACYC", cmd=0, src=1, dest=2, rate=2, ack=0, num_frames=3))  # the modem asks for its maximum
    for number in (1, 2, 3):
        bench.feed(line("CADRQ", time=HHMMSS, src=1, dest=2, ack=0, num_bytes=64, frame=number))
        size = 64 if number < 3 else 0
        bench.feed(line("CATXD", src=1, dest=2, ack=0, num_bytes=size))
    assert bench.bodies()[-3:] == [f"$CCTXD,1,2,0,{'01' * 64}", f"$CCTXD,1,2,0,{'02' * 64}", "$CCTXD,1,2,0,"]
    bench.feed(*cycle_lines(1, 2, 2, False, frames))
    assert [(d.num_frames, d.acked_frames) for d in of(bench.events, SendDone)] == [(2, ())]
    assert bench.session.counters["echo_mismatches"] == 0 and bench.session.tx is Tx.IDLE


def test_a_lost_cycle_echo_is_inferred_from_the_data_request():
    bench = Bench().ready()
    bench.session.send(2, [b"hi"], rate=1)
    bench.tick(bench.t)
    bench.feed(b"$CACYC,0,1,2,1,0,1*FF\r\n")  # the echo, corrupted
    bench.feed(line("CADRQ", time=HHMMSS, src=1, dest=2, ack=0, num_bytes=64, frame=1))
    assert bench.last() == "$CCTXD,1,2,0,6869" and bench.session.counters["echoes_inferred"] == 1
    bench.tick(bench.t + 5.0)  # no retry of the $CCCYC: the modem is already in the cycle
    assert sum(w.startswith("$CCCYC") for w in bench.written) == 1


@pytest.mark.parametrize("ending,reason,transmitted", [
    ([line("CAERR", time=HHMMSS, module="DATA_TIMEOUT", number="1", message="Data timeout")], "data timeout at frame 1", False),
    (cycle_lines(1, 2, 1, False, [b"hi"], xst_mode=3), "transmission inhibited", False),
    ([line("CATXP", num_bytes=2)], "cycle not completed", True),
])
def test_a_cycle_that_does_not_complete_fails_with_its_reason(ending, reason, transmitted):
    bench = Bench(cycle_timeout_s=20.0).ready()
    rid = bench.session.send(2, [b"hi"], rate=1)
    bench.tick(bench.t)
    bench.feed(line("CACYC", cmd=0, src=1, dest=2, rate=1, ack=0, num_frames=1),
               line("CADRQ", time=HHMMSS, src=1, dest=2, ack=0, num_bytes=64, frame=1), *ending)
    bench.tick(bench.t + 25.0)
    failed = of(bench.events, SendFailed)
    assert len(failed) == 1 and failed[0].request_id == rid and reason in failed[0].reason and failed[0].transmitted is transmitted
    assert bench.session.tx is Tx.IDLE


def test_an_acknowledgement_that_never_comes_fails_the_request_as_transmitted():
    bench = Bench(ack_timeout_s=15.0).ready()
    bench.session.send(2, [b"a", b"b"], rate=1, ack=True)
    bench.tick(bench.t)
    bench.feed(line("CACYC", cmd=0, src=1, dest=2, rate=1, ack=1, num_frames=2))
    for number in (1, 2):
        bench.feed(line("CADRQ", time=HHMMSS, src=1, dest=2, ack=1, num_bytes=64, frame=number), line("CATXD", src=1, dest=2, ack=1, num_bytes=1))
    bench.feed(*cycle_lines(1, 2, 1, True, [b"a", b"b"]), line("CAACK", src=2, dest=1, frame=2, ack=1))
    bench.tick(bench.t + 15.0)
    failed = of(bench.events, SendFailed)
    assert [(f.transmitted, f.acked_frames) for f in failed] == [(True, (2,))] and "not acknowledged" in failed[0].reason


def test_a_busy_modem_refusing_the_cycle_is_retried_then_the_request_fails():
    bench = Bench(retries=1, retry_backoff_s=1.0).ready()
    bench.session.send(2, [b"x"], rate=1)
    bench.tick(bench.t)
    busy = line("CAERR", time=HHMMSS, module="CYC", number="1", message="Modem busy")
    bench.feed(busy).tick(bench.t + 1.0)
    assert sum(w.startswith("$CCCYC") for w in bench.written) == 2
    bench.feed(busy)
    assert "Modem busy" in of(bench.events, SendFailed)[0].reason


def test_requests_go_out_acks_first_then_environment_then_status():
    bench = Bench().connect()
    status = bench.session.send(2, [b"s"], rate=1, priority=Priority.STATUS)
    env = bench.session.send(2, [b"e"], rate=1, priority=Priority.ENVIRONMENT)
    ack = bench.session.send(2, [b"a"], rate=1, priority=Priority.ACK)
    bench.feed(line("CACFG", name="RXP", value="1"), line("CACFG", name="REV", value="1"), line("CACFG", name="SRC", value="1"),
               line("CATMQ", time=T0, clock_source="GPS", pps_source="EXT"))
    order = []
    for payload in ("61", "65", "73"):
        bench.feed(line("CACYC", cmd=0, src=1, dest=2, rate=1, ack=0, num_frames=1),
                   line("CADRQ", time=HHMMSS, src=1, dest=2, ack=0, num_bytes=64, frame=1))
        assert bench.last() == f"$CCTXD,1,2,0,{payload}"
        bench.feed(line("CATXD", src=1, dest=2, ack=0, num_bytes=1), *cycle_lines(1, 2, 1, False, [b"x"]))
        order.append(of(bench.events, SendDone)[-1].request_id)
    assert order == [ack, env, status]


def test_a_full_queue_drops_the_lowest_priority_newest_request():
    bench = Bench(max_queued_sends=2).connect()
    first = bench.session.send(2, [b"1"], rate=1, priority=Priority.STATUS)
    second = bench.session.send(2, [b"2"], rate=1, priority=Priority.STATUS)
    urgent = bench.session.send(2, [b"3"], rate=1, priority=Priority.ACK)
    events = bench.session.tick(bench.t)
    assert [(e.request_id, e.reason) for e in of(events, SendFailed)] == [(second, "queue full")]
    assert bench.session.queued == 2 and bench.session.counters["sends_dropped"] == 1 and first < urgent


def test_a_request_being_prepared_survives_a_disconnect_and_goes_out_after_the_next_handshake():
    bench = Bench().ready()
    rid = bench.session.send(2, [b"keep"], rate=1)
    bench.tick(bench.t)
    bench.feed(line("CACYC", cmd=0, src=1, dest=2, rate=1, ack=0, num_frames=1))
    bench.events += bench.session.disconnected(bench.t, "read failed")
    assert of(bench.events, Disconnected)[0].reason == "read failed" and bench.session.queued == 1
    bench.t += 1.0
    bench.ready()
    assert of(bench.events, Connected)[-1].count == 2 and bench.session.counters["reconnects"] == 1
    assert bench.last() == "$CCCYC,0,1,2,1,0,1"
    bench.feed(line("CACYC", cmd=0, src=1, dest=2, rate=1, ack=0, num_frames=1),
               line("CADRQ", time=HHMMSS, src=1, dest=2, ack=0, num_bytes=64, frame=1), line("CATXD", src=1, dest=2, ack=0, num_bytes=4),
               *cycle_lines(1, 2, 1, False, [b"keep"]))
    assert [d.request_id for d in of(bench.events, SendDone)] == [rid]


def test_send_refuses_what_no_modem_can_carry():
    session = ModemSession(SessionConfig(modem_id=1))
    for kwargs, match in [(dict(dest=2, frames=[b"x" * 33], rate=0), "1..32 bytes"), (dict(dest=2, frames=[b"x"] * 2, rate=0), "1..1 frames"),
                          (dict(dest=2, frames=[b"x"], rate=7), "rate"), (dict(dest=1, frames=[b"x"], rate=0), "dest"),
                          (dict(dest=0, frames=[b"x"], rate=0, ack=True), "broadcast"), (dict(dest=2, frames=[b""], rate=1), "1..64 bytes")]:
        with pytest.raises(SendError, match=match):
            session.send(**kwargs)


# --- receptions (UG flow C) ------------------------------------------------------------------------------------------


def test_ug_flow_c_a_reception_with_a_bad_frame_and_an_undecodable_frame():
    bench = Bench().ready()
    codec = Codec(load_project_messages())
    ping = codec.encode("BeaconPing", {"beacon_id": 11, "x": 490.0, "y": 1372.0, "depth": 30.0, "time": T0.timestamp() + 10.0})
    bench.feed(line("CARXP", type=1), line("CACYC", cmd=0, src=11, dest=0, rate=1, ack=0, num_frames=3),
               line("CARXD", src=11, dest=0, ack=0, frame=1, data=ping), line("CAMSG", type="BAD_CRC", number=3),
               line("CARXD", src=11, dest=0, ack=0, frame=3, data=b"\xfe\xff\x00\x01"))
    assert not of(bench.events, Reception)
    bench.feed(cst(11, 0, rate=1, mode=1, bad=1, frames=3))
    rx = of(bench.events, Reception)[0]
    assert (rx.kind, rx.src, rx.dest, rx.rate, rx.num_bad_frames, rx.complete, rx.mode) == ("data", 11, 0, 1, 1, True, 1)
    assert [f.number for f in rx.frames] == [1, 3] and rx.frames[1].error and rx.frames[0].messages[0].values["time"] == T0.timestamp() + 10.0
    assert rx.synced and rx.toa_utc_s == pytest.approx(T0.timestamp() + 11.007142)
    bad = of(bench.events, UndecodableFrame)
    assert [(b.src, b.frame, b.data) for b in bad] == [(11, 3, b"\xfe\xff\x00\x01")]
    assert bench.session.counters["frames_undecodable"] == 1 and bench.session.counters["frames_bad_crc"] == 1


@pytest.mark.parametrize("encoding,clock_mode,reason", [
    ("bitfield", 15, None),  # GPS clock, EXT PPS
    ("bitfield", 19, None),  # GPS clock, EXT_SYNC
    ("bitfield", 6, "clock_not_pps"),  # USER_CMD clock, RTC PPS (the 2025 SPUR capture)
    ("bitfield", 3, "clock_not_pps"),  # read as a bit field: GPS clock, no PPS
    ("enum", 3, None),  # the 2014 UG capture: PPS-synced, clock good
    ("enum", 1, "clock_not_pps"),
    ("bitfield", 31, "bad_clock_mode"),  # not a valid bit field: unsynced, counted
])
def test_a_toa_is_synced_only_when_its_clock_mode_says_pps(encoding, clock_mode, reason):
    bench = Bench(clock_mode_encoding=encoding).ready()
    bench.feed(line("CARXP", type=0), line("CACYC", cmd=0, src=11, dest=0, rate=0, ack=0, num_frames=1), cst(11, 0, clock_mode=clock_mode))
    rx = of(bench.events, Reception)[0]
    assert (rx.synced, rx.unsynced_reason) == (reason is None, reason)
    assert bench.session.counters["toa_unsynced"] == (0 if reason is None else 1)
    assert bench.session.counters["bad_clock_modes"] == (1 if clock_mode == 31 else 0)


def test_an_mm1_cacst_gives_its_time_of_day_on_the_modems_date():
    bench = Bench(clock_mode_encoding="enum").ready()
    late = dt.datetime(2020, 3, 10, 23, 59, 59, 500000, tzinfo=UTC)
    bench.feed(line("CATMQ", time=dt.datetime(2020, 3, 11, 0, 0, 1, tzinfo=UTC), clock_source="GPS", pps_source="EXT"))
    bench.feed(line("CARXP", type=0), cst(11, 0, clock_mode=3, toa=late, version=0))
    rx = of(bench.events, Reception)[0]
    assert rx.toa_utc_s == pytest.approx(late.timestamp()) and rx.synced  # the day before the clock's: nearest


def test_packet_timeouts_polls_pings_and_lost_stats_are_reported():
    bench = Bench(rx_timeout_s=15.0).ready()
    bench.feed(line("CAMSG", type="PACKET_TIMEOUT", number=3), cst(11, 0, mode=2, frames=0))
    bench.feed(line("CARXP", type=0), line("CACYC", cmd=0, src=1, dest=4, rate=0, ack=0, num_frames=1))  # a poll of us
    bench.feed(line("CADRQ", time=HHMMSS, src=1, dest=4, ack=0, num_bytes=32, frame=1))
    assert bench.last() == "$CCTXD,1,4,0," and bench.session.counters["unexpected_data_requests"] == 1
    bench.feed(cst(4, 1))
    bench.feed(line("CARXP", type=0), line("CAMPA", src=2, dest=1))
    bench.feed(line("CARXP", type=0))  # the ping's $CACST was lost
    bench.tick(bench.t + 15.0)
    kinds = [(r.kind, r.complete) for r in of(bench.events, Reception)]
    assert kinds == [("timeout", True), ("poll", True), ("ping", False), ("other", False)]
    assert bench.session.counters["receptions_incomplete"] == 2
    # Without its $CACST a packet says so: not the clock's fault, and not counted as an unsynced TOA.
    assert [r.unsynced_reason for r in of(bench.events, Reception)] == [None, None, "no_cacst", "no_cacst"]
    assert bench.session.counters["toa_unsynced"] == 0


def test_a_line_storm_cannot_grow_the_frames_of_one_packet():
    bench = Bench().ready()
    bench.feed(line("CARXP", type=1), *[line("CARXD", src=11, dest=0, ack=0, frame=n, data=b"\x01") for n in range(1, 200)])
    bench.feed(cst(11, 0))
    assert len(of(bench.events, Reception)[0].frames) == 16


# --- the machines and the configuration ------------------------------------------------------------------------------


@pytest.mark.parametrize("table,states,inputs", [
    (T.LINK_TRANSITIONS, T.Link, T.LinkInput), (T.TX_TRANSITIONS, T.Tx, T.TxInput), (T.RX_TRANSITIONS, T.Rx, T.RxInput),
])
def test_every_state_is_entered_and_left_and_every_input_is_used(table, states, inputs):
    assert {s for s, _ in table} == set(states) and set(table.values()) == set(states)
    assert {i for _, i in table} == set(inputs)
    missing = next((s, i) for s in states for i in inputs if (s, i) not in table)
    with pytest.raises(LocalProtocolError, match=f"from {missing[0].name} on {missing[1].name}"):
        T.step(table, *missing, "test")


def test_config_errors_name_the_setting():
    with pytest.raises(SessionConfigError, match="modem_id"):
        SessionConfig(modem_id=0)
    with pytest.raises(SessionConfigError, match="nvram.RXP"):
        SessionConfig.from_dict({"modem_id": 1, "nvram": {"RXP": "1,2"}})
    with pytest.raises(SessionConfigError, match="keepalive"):
        SessionConfig.from_dict({"modem_id": 1, "keepalive": 3})
    config = SessionConfig.from_dict({"modem_id": 1, "nvram": {"SRC": 1, "TAT": 50}, "command_timeout_s": 3})
    assert config.nvram == (("SRC", "1"), ("TAT", "50")) and config.command_timeout_s == 3.0
    with pytest.raises(LocalProtocolError):
        Bench().connect().session.connected(1.0)


_, _RECORDED = load_transcript("mm2_vehicle.transcript")
_MODEM_LINES = [(r.line + "\r\n").encode() for r in _RECORDED if r.direction == "<"]


@given(st.lists(st.one_of(st.sampled_from(_MODEM_LINES), st.binary(max_size=40),
                          st.sampled_from(_MODEM_LINES).map(lambda b: b[: len(b) // 2])), max_size=60),
       st.integers(min_value=1, max_value=50))
def test_no_input_can_raise_out_of_feed_and_every_problem_is_an_event(pieces, chunk):
    session = ModemSession(SessionConfig(modem_id=1, keepalive_s=1.0))
    events = session.connected(0.0)
    stream = b"".join(pieces)
    t = 0.0
    for i in range(0, len(stream), chunk):
        t += 0.3
        events += session.feed(stream[i:i + chunk], t)
        session.data_to_write()
    events += session.tick(t + 100.0)
    counters = session.counters
    assert counters["malformed"] == len(of(events, MalformedLine))
    assert counters["unknown_sentences"] == len(of(events, UnknownSentence))
    assert counters["receptions"] == len(of(events, Reception))
    assert counters["frames_undecodable"] == len(of(events, UndecodableFrame))
    assert counters["sends_failed"] == len(of(events, SendFailed)) and counters["sends_done"] == len(of(events, SendDone))
    assert all(isinstance(e, (ClockReport, Ready, Connected, CommandFailed, HandshakeFailed, ErrorReport, ModemRebooted, ModemNotResponding,
                              MalformedLine, UnknownSentence, Reception, UndecodableFrame, SrcMismatch, SendFailed, SendDone)) for e in events)
