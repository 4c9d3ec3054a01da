"""The Micro-Modem driver on one modem's serial port: hwsim's by default, a real one with `pytest --modem-port DEVICE`.

Only what one modem alone can show: the handshake (configuration written and echoed, the SRC step learning the id,
the clock read) and a broadcast data cycle that goes on the air ($CATXP, $CAXST). The network tests (receptions,
Acks, beacons) need hwsim's other nodes and stay in test_daemon_link.py and test_daemon_hil.py.
"""

import contextlib
import time

from onboard.modem import Ready, SendDone, SendFailed, SerialLink, ModemSession, SessionConfig

BROADCAST = 0


def _poll(link: SerialLink, events: list, until, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not until():
        events.extend(link.poll(0.05))
    assert until(), f"timed out after {timeout_s:g} s; last events: {events[-8:]}"


@contextlib.contextmanager
def _ready(device: str):
    """A session without a configured id behind a link on `device`, once its handshake is done: (link, events)."""
    session = ModemSession(SessionConfig(modem_id=None))
    link = SerialLink(device, 19200, session)
    events: list = []
    try:
        _poll(link, events, lambda: any(isinstance(e, Ready) for e in events), timeout_s=15.0)
        yield link, events
    finally:
        link.close()


def test_the_handshake_learns_the_modems_id_and_reads_its_clock(modem_port):
    device, sim = modem_port
    with _ready(device) as (link, events):
        session = link.session
    ready = next(e for e in events if isinstance(e, Ready))
    assert 1 <= ready.modem_id <= 127 and session.modem_id == ready.modem_id
    assert ready.clock_source in ("NONE", "RTC", "USER_CMD", "GPS") and session.counters["malformed"] == 0
    if sim is not None:
        assert ready.modem_id == sim.nodes["alpha"].spec.modem_id


def test_a_broadcast_data_cycle_goes_on_the_air_and_reports_its_transmit_time(modem_port):
    device, _ = modem_port
    with _ready(device) as (link, events):
        request = link.send(BROADCAST, [b"virtual ocean"], rate=0)
        _poll(link, events, lambda: any(isinstance(e, (SendDone, SendFailed)) for e in events), timeout_s=30.0)
        session = link.session
    done = [e for e in events if isinstance(e, SendDone)]
    assert [d.request_id for d in done] == [request] and done[0].dest == BROADCAST
    assert done[0].tx_utc_s is not None and session.counters["sends_done"] == 1
