"""The modem clock estimate and the TDMA transmit window shared by the daemon and the topside console."""


import datetime as dt
import random

import pytest

from onboard.modem import ModemClock, Priority, SessionConfigError, TxWindow

from test_daemon_session import T0, Bench, cst, line

READY_S = 0.04  # Bench.ready() ends at this session time, where the handshake's clock report put T0


def hear(bench: Bench, *times_s: float, late_s: float = 0.0) -> None:
    """Receptions (camp, id 16) that began at these session times, on a modem whose UTC is T0 + t - READY_S; with
    `late_s` their lines reach the host that much later (a stall)."""
    for t in times_s:
        toa = T0 + dt.timedelta(seconds=t - READY_S)
        bench.t = t + late_s
        bench.feed(line("CARXP", type=0), cst(16, 0, toa=toa), dt_s=0.0)


def test_the_clock_fit_follows_a_modem_running_twenty_times_faster():
    clock = ModemClock()
    for k in range(5):
        clock.anchor(1000.0 + 20.0 * 0.3 * k, 0.3 * k, fine=True)
    assert clock.rate == pytest.approx(20.0)
    assert clock.utc(2.0) == pytest.approx(1040.0)
    assert clock.session_time(1040.0) == pytest.approx(2.0)


def test_fine_anchors_win_over_second_resolution_clock_reports():
    clock = ModemClock()
    clock.anchor(500.0, 0.0, fine=False)
    clock.anchor(500.7, 0.2, fine=True)
    assert clock.utc(0.2) == pytest.approx(500.7)
    assert clock.rate == 1.0  # one fine anchor: nominal rate


def test_the_window_opens_at_the_start_of_its_slot_each_cycle():
    window = TxWindow(cycle_s=42.0, slot_s=6.0, slot=6)
    assert window.next_open(42.0 * 10 + 36.5) == 42.0 * 10 + 36.5  # open for the first second of the slot
    assert window.next_open(42.0 * 10 + 37.5) == 42.0 * 11 + 36.0
    assert window.next_open(42.0 * 10 + 1.0) == 42.0 * 10 + 36.0
    with pytest.raises(SessionConfigError, match="slot"):
        TxWindow(cycle_s=30.0, slot_s=6.0, slot=5)


def test_a_send_waits_for_the_window_and_the_deadline_says_when():
    bench = Bench(tx_window=TxWindow(cycle_s=42.0, slot_s=6.0, slot=6), keepalive_s=0).ready()
    phase = T0.timestamp() % 42.0  # 18 s into the cycle: slot 6 opens 18 s later
    assert phase == pytest.approx(18.0)
    hear(bench, 1.0, 1.5, 7.0, 7.5, 13.0)  # beacons: TOA anchors for a clock the window can trust
    written = len(bench.written)
    bench.session.send(2, [b"a"], rate=1, priority=Priority.ACK)
    bench.tick(bench.t + 4.0)
    assert not any(w.startswith("$CCCYC") for w in bench.written[written:])
    margin = bench.session.modem_clock.uncertainty_s(18.0 + READY_S)
    assert 0 < margin < 0.05
    assert bench.session.next_deadline() == pytest.approx(18.0 + READY_S + margin, abs=0.005)
    bench.tick(18.1)
    assert any(w.startswith("$CCCYC") for w in bench.written[written:])


def test_without_a_window_a_send_starts_at_once():
    bench = Bench().ready()
    bench.session.send(2, [b"a"], rate=1, priority=Priority.ACK)
    bench.tick(bench.t + 0.01)
    assert bench.written[-1].startswith("$CCCYC")


# --- the clock under bursts, and the transmit guard ---------------------------------------------------------------


def _beacon_anchors(rng: random.Random, rate: float, times_s, jitter_s: float = 0.002):
    """(modem UTC, session time) of receptions read promptly (a few ms of jitter) on a modem `rate` x the host."""
    return [(1.6e9 + rate * t, t + rng.uniform(0.0, jitter_s)) for t in times_s]


@pytest.mark.parametrize("rate", [1.0, 10.0])
def test_a_burst_of_late_lines_after_a_stall_does_not_move_the_clock(rate):
    rng = random.Random(7)
    clock = ModemClock()
    for utc, at in _beacon_anchors(rng, rate, [0.6 * k for k in range(20)]):
        clock.anchor(utc, at, fine=True)
    # The port stalls from 12.0 to 16.0 s: the lines of the receptions that began meanwhile all come in at 16.0 s.
    for k in range(20, 27):
        clock.anchor(1.6e9 + rate * 0.6 * k, 16.0, fine=True)
    truth = 1.6e9 + rate * 16.5
    assert clock.utc(16.5) == pytest.approx(truth, abs=0.01 * rate)  # a least-squares fit is off by ~0.6 s x rate
    assert clock.rate == pytest.approx(rate, rel=1e-3)
    assert clock.fitted().late == 7 and clock.late_anchors == 7
    assert clock.hold_reason(16.5) is None
    # Prompt lines after the stall are used again.
    for utc, at in _beacon_anchors(rng, rate, [16.2, 16.8]):
        clock.anchor(utc, at, fine=True)
    assert clock.fitted().late == 7 and clock.fitted().used == 22


def test_the_clock_is_not_trusted_on_clock_reports_few_anchors_or_old_ones():
    clock = ModemClock(max_age_s=60.0)
    clock.anchor(1000.0, 0.0, fine=False)
    assert "second" in clock.hold_reason(0.5)
    clock.anchor(1000.6, 0.6, fine=True)
    clock.anchor(1001.1, 1.1, fine=True)
    assert "2 TOA anchor(s)" in clock.hold_reason(1.2)
    clock.anchor(1007.1, 7.1, fine=True)
    assert clock.hold_reason(8.0) is None
    assert "old" in clock.hold_reason(7.1 + 61.0)


def test_a_window_shrinks_by_the_clock_uncertainty_at_both_ends():
    window = TxWindow(cycle_s=42.0, slot_s=6.0, slot=6, open_s=1.0)
    assert window.next_open(36.05, margin_s=0.1) == 36.1  # too close to the opening: wait for opening + margin
    assert window.next_open(36.5, margin_s=0.1) == 36.5
    assert window.next_open(36.95, margin_s=0.1) == 42.0 + 36.1  # too close to the end
    assert window.opening(40.0) == 36.0 and window.data_deadline(36.0) == 38.0
    with pytest.raises(SessionConfigError, match="data_by_s"):
        TxWindow(cycle_s=42.0, slot_s=6.0, slot=6, data_by_s=7.0)


def test_the_first_transmission_waits_for_a_clock_of_toa_anchors():
    bench = Bench(tx_window=TxWindow(cycle_s=42.0, slot_s=6.0, slot=6), keepalive_s=0).ready()
    bench.session.send(2, [b"a"], rate=1, priority=Priority.ACK)
    bench.tick(18.5)  # inside the window, by the handshake's clock report alone
    assert not any(w.startswith("$CCCYC") for w in bench.written)
    assert "TOA" in bench.session.health()["clock_hold"] and bench.session.next_deadline() is None
    hear(bench, 20.0, 20.5, 26.0, 26.5, 32.0)
    bench.tick(42.0 + 18.1)
    cycles = [w for w in bench.written if w.startswith("$CCCYC")]
    assert len(cycles) == 1 and bench.session.health()["clock_hold"] is None


def _serve_cycle_init(bench: Bench, dest: int = 2) -> None:
    bench.feed(line("CACYC", cmd=0, src=1, dest=dest, rate=0, ack=0, num_frames=1))
    bench.feed(line("CATXP", num_bytes=0), line("CATXF", num_bytes=0))


def test_a_data_request_too_late_for_the_slot_gets_no_data_and_the_send_waits_for_the_next_slot():
    bench = Bench(tx_window=TxWindow(cycle_s=42.0, slot_s=6.0, slot=6), keepalive_s=0).ready()
    hear(bench, 1.0, 1.5, 7.0, 7.5, 13.0)
    request = bench.session.send(2, [b"status"], rate=0, priority=Priority.STATUS)
    bench.tick(18.1)
    assert bench.last().startswith("$CCCYC")
    _serve_cycle_init(bench)
    # The host was starved: the modem's $CADRQ (asked for 0.5 s into the slot) is read 2.5 s into it.
    bench.t = 18.04 + 2.5
    bench.feed(line("CADRQ", time=dt.time(16, 38, 40), src=1, dest=2, ack=0, num_bytes=32, frame=1), dt_s=0.0)
    assert bench.last() == "$CCTXD,1,2,0,"  # no data: the modem sends nothing more
    counters = bench.session.counters
    assert counters["sends_withdrawn"] == 1 and counters["sends_failed"] == 0 and bench.session.queued == 1
    hear(bench, 43.0, 49.0, 55.0)
    bench.tick(42.0 + 18.1)
    assert bench.last().startswith("$CCCYC")  # the next slot
    _serve_cycle_init(bench)
    bench.feed(line("CADRQ", time=dt.time(16, 39, 22), src=1, dest=2, ack=0, num_bytes=32, frame=1))
    assert bench.last().startswith("$CCTXD,1,2,0,") and bench.last() != "$CCTXD,1,2,0,"
    assert request  # the same request, served in the next slot
