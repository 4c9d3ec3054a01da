"""What the session's parts share: the rate table, the data-request priorities, and the records of a command in
flight, a queued request and a data cycle (`_session.py`, `_handshake.py`, `_transmit.py`)."""

from __future__ import annotations

import datetime as dt
import enum
from collections.abc import Callable
from dataclasses import dataclass, field

from codec.nmea import ClockStatus, Sentence


UTC = dt.timezone.utc
BROADCAST = 0

# UG p.43 Table 5: rate -> (bytes per frame, frames per packet).
RATES: dict[int, tuple[int, int]] = {0: (32, 1), 1: (64, 3), 2: (64, 3), 3: (256, 2), 4: (256, 2), 5: (256, 8), 6: (32, 6)}

# $CAXST field "mode" (UG p.63 Table 10).
XST_MODES = {0: "ok", 1: "FETs too hot", 2: "external sync timeout", 3: "transmission inhibited", 4: "data timeout"}

_SYNC_PPS = ("EXT", "EXT_SYNC")


class Priority(enum.IntEnum):
    """Queue order of data requests: lower goes first, FIFO within a priority."""

    ACK = 0
    ENVIRONMENT = 1
    STATUS = 2


COUNTERS = (
    "bytes_in", "bytes_out", "lines_in", "lines_out",
    "garbage_bytes", "malformed", "checksum_errors", "framing_errors", "field_errors", "lines_too_long", "truncated_lines",
    "unknown_sentences", "ignored_lines", "quirks",
    "timeouts", "retries", "echo_mismatches", "echoes_inferred", "echoes_lost", "commands_failed", "modem_errors",
    "connects", "reconnects", "disconnects", "handshakes", "handshake_failures", "src_mismatches", "modem_reboots",
    "not_responding",
    "sends_queued", "sends_done", "sends_failed", "sends_requeued", "sends_dropped", "sends_withdrawn",
    "unexpected_data_requests",
    "receptions", "receptions_incomplete", "toa_unsynced", "bad_clock_modes",
    "frames_received", "frames_decoded", "frames_undecodable", "frames_bad_crc", "messages_decoded",
)


@dataclass
class _Command:
    """A command in flight: what was written, how its reply is recognised, what happens next."""

    purpose: str  # reboot, configure, check_src, clock_status, keepalive, cycle, data
    sentence: Sentence
    expect: Callable[[object], bool | None]  # True: the reply; False: the reply's sentence with other content; None: not ours
    on_reply: Callable[[object], None]
    on_fail: Callable[[str], None]
    retries: int
    timeout_s: float
    fail_on_error: bool = False  # a $CAERR ends it at once (nothing to retry: e.g. an unsupported reboot)
    attempts: int = 0
    deadline: float | None = None
    resend_at: float | None = None

    @property
    def text(self) -> str:
        return "$" + ",".join((self.sentence.address,) + self.sentence.fields)


@dataclass(order=True)
class _Request:
    priority: int
    seq: int
    request_id: int = field(compare=False)
    dest: int = field(compare=False)
    frames: tuple[bytes, ...] = field(compare=False)
    rate: int = field(compare=False)
    ack: bool = field(compare=False)


@dataclass
class _Cycle:
    request: _Request
    deadline: float
    served: int = 0  # $CADRQ answered
    transmitted: bool = False  # $CATXP or $CATXF of the data packet seen
    tx_end_seen: bool = False
    tx_utc_s: float | None = None
    clock: ClockStatus | None = None
    acked: set = field(default_factory=set)
    error: str | None = None
    opening_utc_s: float | None = None  # with a TDMA window: the modem time at which the slot it started in opened


def _same_value(a: str, b: str) -> bool:
    try:
        return int(a) == int(b)
    except ValueError:
        return a.strip() == b.strip()
