"""What the modem session tells its user: frozen event records, one class per kind of news.

Every call into `ModemSession` (`feed`, `tick`, `connected`, `disconnected`) returns a list of these. Times named
`*_s` without a qualifier are the session clock the caller passes in (monotonic seconds); times named `*_utc_s` are
POSIX seconds (UTC) read from the modem.
"""

from __future__ import annotations

from dataclasses import dataclass

from codec.bits import Decoded
from codec.nmea import ClockStatus


@dataclass(frozen=True)
class Event:
    """Base class of every session event."""


# --- the link and the start-up handshake -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Connected(Event):
    """The port is open; the handshake starts. `count` is 1 for the first connection, 2 after one reconnect..."""

    count: int


@dataclass(frozen=True)
class Disconnected(Event):
    """The port closed or was lost (`reason`); the link reopens it and the handshake runs again."""

    reason: str


@dataclass(frozen=True)
class Ready(Event):
    """The handshake is done: configuration written and echoed, SRC checked, clock status read."""

    modem_id: int
    revision: str | None  # from the last $CAREV heard (None if the modem has not reported one yet)
    clock_source: str  # NONE, RTC, USER_CMD, GPS ($CATMQ)
    pps_source: str  # NONE, RTC, CAL, EXT, EXT_SYNC
    pps_synced: bool  # the PPS is external (EXT or EXT_SYNC): transmit and arrival times are on true seconds


@dataclass(frozen=True)
class HandshakeFailed(Event):
    """A handshake step failed after its retries; the handshake starts again after a back-off."""

    step: str
    reason: str


@dataclass(frozen=True)
class SrcMismatch(Event):
    """The modem's SRC is not the configured id. The session stops in FAULT (no transmissions) until the modem
    reboots or the port reconnects: transmitting under another node's id would confuse every listener."""

    expected: int
    reported: str


@dataclass(frozen=True)
class ClockReport(Event):
    """$CATMQ / $CATMG: the modem clock and its PPS source."""

    modem_utc_s: float
    clock_source: str
    pps_source: str
    pps_synced: bool


@dataclass(frozen=True)
class ModemRebooted(Event):
    """An unsolicited `$CAREV,...,INIT`: the modem restarted; the session runs the handshake again."""

    revision: str


@dataclass(frozen=True)
class CommandFailed(Event):
    """An internal command (configuration, keep-alive...) got no matching reply within its retries."""

    command: str  # the line without checksum, e.g. "$CCTMQ,0"
    reason: str


@dataclass(frozen=True)
class ModemNotResponding(Event):
    """Several commands in a row failed; the session restarts the handshake."""

    consecutive_failures: int


@dataclass(frozen=True)
class ErrorReport(Event):
    """A `$CAERR` that answers no command of ours (e.g. a data timeout nobody waited for)."""

    module: str
    number: str
    message: str


# --- transmissions ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SendDone(Event):
    """A data cycle went on the air ($CAXST mode 0, or $CATXF if the statistics were lost) and, if an acknowledgement
    was requested, every frame was acknowledged."""

    request_id: int
    dest: int
    rate: int
    num_frames: int
    num_bytes: int
    tx_utc_s: float | None  # $CAXST time of transmit (modem clock); None if the $CAXST was lost
    clock: ClockStatus | None  # $CAXST clock mode
    acked_frames: tuple[int, ...]  # frame numbers acknowledged ($CAACK); () when no ack was requested


@dataclass(frozen=True)
class SendFailed(Event):
    """A data cycle did not complete. `transmitted` says whether it went on the air anyway (e.g. no ack came)."""

    request_id: int
    dest: int
    reason: str
    transmitted: bool
    acked_frames: tuple[int, ...] = ()


# --- receptions ------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RxFrame:
    """One received frame ($CARXD) and what the project codec made of it."""

    number: int  # 1-based frame number
    data: bytes
    messages: tuple[Decoded, ...]  # every message decoded from the frame, in order
    trailing: bytes  # non-zero bytes after the last decodable message (e.g. an authentication tag), else b""
    error: str | None  # why the frame could not be decoded at all (then `messages` is empty)


@dataclass(frozen=True)
class Reception(Event):
    """One received packet: its cycle, its frames and the $CACST statistics.

    `synced` is False when the TOA cannot be trusted for one-way ranging, and `unsynced_reason` says why, because
    the two common causes call for different actions: "no_cacst" (the packet's $CACST never came: lost on the line
    or timed out, so there is no TOA and no clock status at all; `complete` is False), "clock_not_pps" (the $CACST
    came and its clock/TOA mode says the modem is not on an external PPS), "bad_clock_mode" (a mode the configured
    encoding cannot read) or "no_toa" (an MM1 time of day with no modem clock to date it). None when synced."""

    kind: str  # "data", "cycle_init" (rate 0's header packet), "poll", "ack", "ping", "mini", "timeout", "other"
    src: int | None
    dest: int | None
    rate: int | None
    ack_requested: bool
    frames: tuple[RxFrame, ...]
    messages: tuple[Decoded, ...]  # the messages of all frames, in frame order
    num_bad_frames: int  # frames that failed their CRC ($CAMSG,BAD_CRC)
    complete: bool  # closed by its $CACST (False: flushed after a timeout, a new packet or a disconnect)
    mode: int | None  # $CACST mode: 0 good, 1 bad CRC(s), 2 packet timeout
    toa_utc_s: float | None  # time of arrival, POSIX seconds (modem clock)
    cycle_toa_utc_s: float | None  # TOA of the packet that began the cycle: rate 0's cycle-init, else toa_utc_s
    clock: ClockStatus | None  # the TOA / clock mode of the $CACST, decoded
    synced: bool
    unsynced_reason: str | None  # None when synced; else "no_cacst", "clock_not_pps", "bad_clock_mode", "no_toa"
    snr_in_db: float | None
    snr_out_db: float | None
    snr_rss_db: float | None
    spl_db: float | None
    doppler: float | None
    psk_error: int | None
    packet_type: int | None
    detected_s: float  # session clock when the packet was first reported ($CARXP, or its first line)
    cst: object | None  # the typed $CACST view (every statistic), or None


@dataclass(frozen=True)
class UndecodableFrame(Event):
    """A received frame the project codec cannot read. Counted; the reception is still reported."""

    src: int | None
    frame: int
    data: bytes
    reason: str


# --- line problems ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MalformedLine(Event):
    """A line from the modem that is not a valid sentence. `kind`: "checksum", "framing", "field" or "too_long"."""

    line: str
    kind: str
    reason: str


@dataclass(frozen=True)
class UnknownSentence(Event):
    """A well-formed sentence the table does not know."""

    line: str
    address: str


@dataclass(frozen=True)
class RawLine(Event):
    """Every line in ("in") and out ("out"), only when the session was made with `emit_lines=True` (for recorders)."""

    direction: str
    line: str


__all__ = [
    "Event", "Connected", "Disconnected", "Ready", "HandshakeFailed", "SrcMismatch", "ClockReport", "ModemRebooted",
    "CommandFailed", "ModemNotResponding", "ErrorReport", "SendDone", "SendFailed", "RxFrame", "Reception",
    "UndecodableFrame", "MalformedLine", "UnknownSentence", "RawLine",
]
