"""The WHOI Micro-Modem driver: one door for the vehicle daemon and the topside console alike.

A sans-I/O session (`ModemSession`: bytes and a time in, events and bytes to write out; its machines are the tables of
`_transitions.py`, its receive side `_receive.py`, its view of the modem's clock `_clock.py`) behind a thin serial
loop (`SerialLink`, the only code in the project that opens a port). `SessionConfig` says what the session asks of its
modem. Remote trouble (noise, a silent modem) never raises: it becomes an event and a counter; `ModemError` and its
kin are raised only for a bad configuration or a caller's mistake.

    from onboard.modem import ModemSession, SerialLink, SessionConfig, Priority, Reception
"""

from ._clock import ClockFit, ModemClock
from ._config import SessionConfig, TxWindow
from ._events import (ClockReport, CommandFailed, Connected, Disconnected, ErrorReport, Event, HandshakeFailed,
                      MalformedLine, ModemNotResponding, ModemRebooted, RawLine, Ready, Reception, RxFrame, SendDone,
                      SendFailed, SrcMismatch, UndecodableFrame, UnknownSentence)
from ._link import MAX_PENDING_WRITE_BYTES, SerialLink, flock_holder
from ._session import BROADCAST, COUNTERS, RATES, ModemSession, Priority
from ._transitions import Link, Rx, Tx
from .errors import LocalProtocolError, ModemError, SendError, SessionConfigError

__all__ = [
    "ModemSession", "SessionConfig", "TxWindow", "Priority", "RATES", "COUNTERS", "BROADCAST", "Link", "Tx", "Rx",
    "SerialLink", "MAX_PENDING_WRITE_BYTES", "flock_holder", "ModemClock", "ClockFit",
    "ModemError", "SessionConfigError", "SendError", "LocalProtocolError",
    "Event", "Connected", "Disconnected", "Ready", "HandshakeFailed", "SrcMismatch", "ClockReport", "ModemRebooted",
    "CommandFailed", "ModemNotResponding", "ErrorReport", "SendDone", "SendFailed", "Reception", "RxFrame",
    "UndecodableFrame", "MalformedLine", "UnknownSentence", "RawLine",
]
