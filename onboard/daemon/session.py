"""A sans-I/O WHOI Micro-Modem session: bytes and time in, bytes to write and events out. No port, no clock.

    session = ModemSession(SessionConfig(modem_id=1))
    events = session.connected(now_s)          # the port opened: the handshake starts
    events += session.feed(data, now_s)        # bytes read from the port
    events += session.tick(now_s)              # timeouts and retries (call it by next_deadline())
    port.write(session.data_to_write())
    request_id = session.send(dest, [frame], rate=1, ack=True, priority=Priority.ACK)

`now_s` is any monotonic clock in seconds (the link passes `time.monotonic()`); the session never reads one. UTC
comes only from the modem: the $CACST time of arrival, the $CAXST time of transmit and the $CATMQ clock. The
machines (link, transmit, receive) are the tables of `transitions.py`; this module does what each transition means.

Discipline (Goby's MMDriver): one command in flight, completed by its echo or reply; a reply of the right sentence
with other content is an echo mismatch; no reply within `command_timeout_s` or a `$CAERR` is retried up to `retries`
times. Data requests wait in a priority queue (acks first, then environment traffic, then status) and run one cycle
at a time. Nothing the modem sends can raise out of `feed()`: a bad line is an event and a counter. A line read
despite a known firmware quirk (one trailing empty field past its layout, `$CACYC,0,1,2,2,1,0,*77`) is handled as
usual and counted in `quirks`, by sentence and kind in `health()["quirks_seen"]`, so a status report shows which
firmware writes what.
"""

from __future__ import annotations

import datetime as dt
import enum
import heapq
import itertools
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from codec.bits import Codec
from codec.errors import ChecksumError, FieldError, NmeaError
from codec.messages import load_project_messages
from codec.nmea import Checksum, ClockStatus, LineFramer, Sentence, build, encode_line, interpret, parse

from .errors import LocalProtocolError, SendError
from .events import (ClockReport, CommandFailed, Connected, Disconnected, ErrorReport, Event, HandshakeFailed, MalformedLine,
                     ModemNotResponding, ModemRebooted, Reception, RawLine, Ready, SendDone, SendFailed, SrcMismatch, UnknownSentence)
from .receive import PacketAssembler, clock_status
from .modemclock import ModemClock
from .session_config import SessionConfig
from .transitions import LINK_TRANSITIONS, TX_TRANSITIONS, Link, LinkInput, Rx, Tx, TxInput, step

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


class ModemSession:
    """One Micro-Modem on one serial line. Not thread-safe: call it from one thread (see `link.SerialLink`)."""

    def __init__(self, config: SessionConfig, codec: Codec | None = None, emit_lines: bool = False):
        self.config = config
        self.codec = codec if codec is not None else Codec(load_project_messages())
        self.emit_lines = emit_lines
        self.link = Link.DISCONNECTED
        self.tx = Tx.IDLE
        self.revision: str | None = None
        self.clock: ClockReport | None = None
        self.sentence_counts: Counter = Counter()  # lines in, by address
        self.quirk_counts: Counter = Counter()  # "CACYC trailing_empty_field" -> lines read despite it (bounded: table × quirks)
        self._counters: Counter = Counter({name: 0 for name in COUNTERS})
        self._framer = LineFramer()
        self._framer_seen = (0, 0, 0)  # garbage bytes, dropped lines, restarted lines already counted
        self._out = bytearray()
        self._events: list[Event] = []
        self._now = 0.0
        self._inflight: _Command | None = None
        self._steps: deque[_Command] | None = None
        self._handshake_at: float | None = None
        self._keepalive_at: float | None = None
        self._consecutive_failures = 0
        self._queue: list[_Request] = []
        self._seq = itertools.count()
        self._ids = itertools.count(1)
        self._cycle: _Cycle | None = None
        self.modem_clock = ModemClock()  # modem UTC against the session clock, from TOAs and clock reports
        self._rx = PacketAssembler(self.codec, config.clock_mode_encoding, config.rx_timeout_s, self._counters, self._emit,
                                   self._utc_now)

    # --- the public surface ------------------------------------------------------------------------------------------

    def connected(self, now_s: float) -> list[Event]:
        """The port is open: start the handshake."""
        if self.link is not Link.DISCONNECTED:
            raise LocalProtocolError(f"connected() while {self.link.name}")
        self._now = now_s
        self._count("connects")
        if self._counters["connects"] > 1:
            self._count("reconnects")
        self._reset_framer()
        self._out.clear()
        self._link_to(LinkInput.CONNECTED)
        self._emit(Connected(self._counters["connects"]))
        self._start_handshake(reboot=self.config.reboot_on_start)
        self._pump()
        return self._drain()

    def disconnected(self, now_s: float, reason: str = "") -> list[Event]:
        """The port is gone. Queued requests stay queued; the one being prepared goes back to the queue."""
        if self.link is Link.DISCONNECTED:
            return self._drain()
        self._now = now_s
        self._count("disconnects")
        self._abort("disconnected")
        self._out.clear()
        self._reset_framer()
        self._link_to(LinkInput.DISCONNECTED)
        self._emit(Disconnected(reason or "port closed"))
        return self._drain()

    def feed(self, data: bytes, now_s: float) -> list[Event]:
        """Bytes read from the port. Never raises on what the modem sends."""
        self._now = now_s
        self._count("bytes_in", len(data))
        lines = self._framer.feed(data)
        self._account_framer()
        for line in lines:
            self._on_line(line)
        self._expire()
        self._pump()
        return self._drain()

    def tick(self, now_s: float) -> list[Event]:
        """Let time pass: timeouts, retries, keep-alives, queued requests."""
        self._now = now_s
        self._expire()
        self._pump()
        return self._drain()

    def data_to_write(self) -> bytes:
        """The bytes to write to the port now (and forget)."""
        data = bytes(self._out)
        self._out.clear()
        self._count("bytes_out", len(data))
        return data

    def next_deadline(self) -> float | None:
        """When `tick` should next be called (session clock), or None if only new bytes can change anything."""
        times = [self._handshake_at, self._rx.deadline, self._cycle.deadline if self._cycle else None]
        if self._inflight is not None:
            times += [self._inflight.deadline, self._inflight.resend_at]
        elif self._can_start_send() or (self.link is Link.HANDSHAKE and self._steps):
            return self._now
        elif self._keepalive_allowed():
            times.append(self._keepalive_at)
        if self._inflight is None and self._queue and self.link is Link.READY and self.tx is Tx.IDLE:
            times.append(self._window_opens_at())  # a send waiting for our slot
        times = [t for t in times if t is not None]
        return min(times) if times else None

    def send(self, dest: int, frames: Sequence[bytes], rate: int, ack: bool = False, priority: Priority = Priority.STATUS) -> int:
        """Queue one data cycle of `frames` to `dest` at `rate`; returns the request id that its `SendDone` or
        `SendFailed` will carry. It starts on the next `tick`/`feed`. Raises `SendError` if no modem could carry it.
        When the queue is full, the lowest-priority newest request is dropped: its `SendFailed` ("queue full") comes
        with the events of the next call."""
        frames = tuple(bytes(f) for f in frames)
        if rate not in RATES:
            raise SendError(f"rate must be one of {sorted(RATES)}, got {rate!r}")
        frame_bytes, max_frames = RATES[rate]
        if not 1 <= len(frames) <= max_frames:
            raise SendError(f"rate {rate} carries 1..{max_frames} frames, got {len(frames)}")
        for number, frame in enumerate(frames, start=1):
            if not 1 <= len(frame) <= frame_bytes:
                raise SendError(f"frame {number}: rate {rate} frames carry 1..{frame_bytes} bytes, got {len(frame)}")
        if not isinstance(dest, int) or not 0 <= dest <= 127 or dest == self.config.modem_id:
            raise SendError(f"dest must be 0 (broadcast) or another modem id 1..127, got {dest!r}")
        if ack and dest == BROADCAST:
            raise SendError("a broadcast cannot be acknowledged")
        request = _Request(int(Priority(priority)), next(self._seq), next(self._ids), dest, frames, rate, bool(ack))
        self._count("sends_queued")
        heapq.heappush(self._queue, request)
        if len(self._queue) > self.config.max_queued_sends:
            dropped = max(self._queue)  # the lowest priority, newest
            self._queue.remove(dropped)
            heapq.heapify(self._queue)
            self._count("sends_dropped")
            self._fail_request(dropped, "queue full", transmitted=False)
        return request.request_id

    @property
    def rx(self) -> Rx:
        return self._rx.state

    @property
    def queued(self) -> int:
        return len(self._queue)

    @property
    def counters(self) -> dict[str, int]:
        return dict(self._counters)

    def health(self) -> dict:
        """Counters plus the machines' states, for a status report."""
        return {"link": self.link.value, "tx": self.tx.name, "rx": self.rx.name, "queued": len(self._queue),
                "revision": self.revision, "clock_synced": bool(self.clock and self.clock.pps_synced), **self._counters,
                "quirks_seen": dict(self.quirk_counts), **self.modem_clock.health(self._now)}

    # --- plumbing ----------------------------------------------------------------------------------------------------

    def _emit(self, event: Event) -> None:
        if isinstance(event, Reception) and event.toa_utc_s is not None:
            self.modem_clock.anchor(event.toa_utc_s, event.detected_s, fine=True)
        self._events.append(event)

    def _drain(self) -> list[Event]:
        events, self._events = self._events, []
        return events

    def _count(self, name: str, n: int = 1) -> None:
        self._counters[name] += n

    def _link_to(self, event: LinkInput) -> None:
        self.link = step(LINK_TRANSITIONS, self.link, event, "link")

    def _tx_to(self, event: TxInput) -> None:
        self.tx = step(TX_TRANSITIONS, self.tx, event, "transmit")

    def _reset_framer(self) -> None:
        self._framer = LineFramer()
        self._framer_seen = (0, 0, 0)

    def _account_framer(self) -> None:
        framer = self._framer
        garbage, dropped, restarted = framer.garbage_bytes, framer.dropped_lines, framer.restarted_lines
        seen = self._framer_seen
        self._count("garbage_bytes", garbage - seen[0])
        self._framer_seen = (garbage, dropped, restarted)
        for error in framer.pop_errors():
            self._malformed("too_long", "lines_too_long", error.line if isinstance(error.line, str) else error.line.decode("latin-1"),
                            error.reason)
        for _ in range(restarted - seen[2]):
            self._malformed("truncated", "truncated_lines", "", "a new '$' began before the line ended")

    def _malformed(self, kind: str, counter: str, line: str, reason: str) -> None:
        self._count("malformed")
        self._count(counter)
        self._emit(MalformedLine(line, kind, reason))

    def _write(self, sentence: Sentence) -> None:
        line = encode_line(sentence)
        self._out += line
        self._count("lines_out")
        if self.emit_lines:
            self._emit(RawLine("out", line.decode("ascii").rstrip("\r\n")))

    def _utc_now(self) -> float | None:
        """The modem's UTC now (see `ModemClock`), or None before the modem has told the time."""
        return self.modem_clock.utc(self._now)

    def utc_now(self, now_s: float) -> float | None:
        """The modem's UTC at session time `now_s` (POSIX s), or None before the modem has told the time."""
        return self.modem_clock.utc(now_s)

    # --- lines from the modem ----------------------------------------------------------------------------------------

    def _on_line(self, line: str) -> None:
        self._count("lines_in")
        if self.emit_lines:
            self._emit(RawLine("in", line))
        try:
            sentence = parse(line, Checksum.REQUIRE)
        except ChecksumError as exc:
            self._malformed("checksum", "checksum_errors", line, exc.reason)
            return
        except NmeaError as exc:
            self._malformed("framing", "framing_errors", line, exc.reason)
            return
        self.sentence_counts[sentence.address] += 1
        try:
            typed = interpret(sentence, line)
        except FieldError as exc:
            self._malformed("field", "field_errors", line, exc.reason)
            return
        if typed is None:
            if sentence.address in ("CAMSC", "CAMSA", "CAMSR"):  # reboot/sleep acknowledgements (not in the table)
                self._count("ignored_lines")
                return
            self._count("unknown_sentences")
            self._emit(UnknownSentence(line, sentence.address))
            return
        for quirk in typed.quirks:
            self._count("quirks")
            self.quirk_counts[f"{sentence.address} {quirk}"] += 1
        if self._match_inflight(typed, line):
            return
        handler = self._HANDLERS.get(sentence.address)
        if handler is None:
            self._count("ignored_lines")
            return
        handler(self, typed)

    def _match_inflight(self, typed, line: str) -> bool:
        command = self._inflight
        if command is None or command.deadline is None:
            return False
        verdict = command.expect(typed)
        if verdict is None:
            return False
        if verdict is False:
            self._count("echo_mismatches")
            self._retry(command, f"echo mismatch: {command.text} answered by {line}", delay_s=0.0)
            return True
        self._inflight = None
        self._consecutive_failures = 0
        command.on_reply(typed)
        return True

    # --- commands: one in flight -------------------------------------------------------------------------------------

    def _issue(self, command: _Command) -> None:
        self._inflight = command
        command.attempts += 1
        command.resend_at = None
        command.deadline = self._now + command.timeout_s
        self._write(command.sentence)

    def _retry(self, command: _Command, reason: str, delay_s: float, counts_as_silence: bool = False) -> None:
        if command.attempts <= command.retries:
            self._count("retries")
            command.deadline = None
            command.resend_at = self._now + delay_s
            if delay_s == 0.0:
                self._issue(command)
            return
        self._inflight = None
        self._count("commands_failed")
        command.on_fail(reason)
        if counts_as_silence and command.purpose != "data" and self.link is Link.READY:
            self._consecutive_failures += 1
            if self._consecutive_failures >= self.config.max_consecutive_failures:
                self._not_responding()

    def _command(self, purpose: str, sentence: Sentence, expect, on_reply, on_fail, *, retries: int | None = None,
                 timeout_s: float | None = None, fail_on_error: bool = False) -> _Command:
        return _Command(purpose, sentence, expect, on_reply, on_fail, self.config.retries if retries is None else retries,
                        timeout_s or self.config.command_timeout_s, fail_on_error)

    def _expire(self) -> None:
        now = self._now
        command = self._inflight
        if command is not None:
            if command.resend_at is not None and now >= command.resend_at:
                self._issue(command)
            elif command.deadline is not None and now >= command.deadline:
                self._count("timeouts")
                self._retry(command, f"no reply to {command.text} within {command.timeout_s:g} s", 0.0, counts_as_silence=True)
        if self._handshake_at is not None and now >= self._handshake_at and self.link is Link.HANDSHAKE:
            self._start_handshake(reboot=False)
        if self._cycle is not None and now >= self._cycle.deadline:
            self._cycle_timeout()
        self._rx.expire(now)

    def _pump(self) -> None:
        """Start the next command if none is in flight."""
        if self._inflight is None and self.link is Link.HANDSHAKE and self._steps is not None:
            if self._steps:
                self._issue(self._steps.popleft())
                return
            self._handshake_done()
        if self._inflight is not None:
            return
        if self._can_start_send():
            self._start_send()
        elif self._keepalive_allowed() and self._keepalive_at is not None and self._now >= self._keepalive_at:
            self._issue(self._clock_query("keepalive"))

    def _keepalive_allowed(self) -> bool:
        return self.link is Link.READY and self.config.keepalive_s > 0 and self.tx in (Tx.IDLE, Tx.AWAITING_ACK)

    def _can_start_send(self) -> bool:
        return (self.link is Link.READY and self.tx is Tx.IDLE and bool(self._queue) and self._inflight is None
                and self._window_opens_at() == self._now)

    def _window_opens_at(self) -> float | None:
        """Session-clock time at which our transmit window next opens (now if open). None: hold, the clock cannot
        place a transmission inside the slot (`ModemClock.hold_reason`: too few TOA anchors, too old, too uncertain
        for what is left of the window); new anchors, with the lines that bring them, lift the hold."""
        window = self.config.tx_window
        if window is None:
            return self._now
        if self.modem_clock.hold_reason(self._now) is not None:
            return None
        utc = self._utc_now()
        margin = self.modem_clock.uncertainty_s(self._now)
        if 2.0 * margin >= window.open_s:
            return None
        opens = window.next_open(utc, margin)
        return self._now if opens == utc else self.modem_clock.session_time(opens)

    def _not_responding(self) -> None:
        self._count("not_responding")
        self._emit(ModemNotResponding(self._consecutive_failures))
        self._consecutive_failures = 0
        self._abort("modem not responding")
        self._link_to(LinkInput.NOT_RESPONDING)
        self._start_handshake(reboot=False)

    def _abort(self, reason: str) -> None:
        """Drop what is in flight; a data request not yet on the air goes back to the queue."""
        self._inflight = None
        self._steps = None
        self._handshake_at = None
        self._keepalive_at = None
        cycle = self._cycle
        if cycle is not None:
            self._cycle = None
            self._tx_to(TxInput.ABORT)
            if cycle.transmitted:
                self._fail_request(cycle.request, reason, transmitted=True, acked=cycle.acked)
            else:
                self._count("sends_requeued")
                heapq.heappush(self._queue, cycle.request)
        self._rx.abort()

    # --- the handshake -----------------------------------------------------------------------------------------------

    def _start_handshake(self, reboot: bool) -> None:
        self._count("handshakes")
        self._handshake_at = None
        steps: list[_Command] = []
        modem_id = self.config.modem_id
        if reboot:
            sentence = Sentence("CC", "MSC", (str(modem_id), str(modem_id), "0"))
            # The modem answers $CAMSC (ignored) and reboots: its $CAREV completes the step. A modem that refuses
            # ($CAERR) or stays silent is not rebooted; the handshake goes on without it.
            steps.append(self._command("reboot", sentence, lambda t: True if t.sentence_name == "CAREV" else None,
                                       self._rebooted, self._step_done, retries=0, timeout_s=self.config.reboot_timeout_s,
                                       fail_on_error=True))
        for name, value in self.config.nvram:
            steps.append(self._command("configure", build("CCCFG", None, "xor", name=name, value=value), self._cfg_echo(name, value),
                                       self._step_done, lambda reason, n=name: self._handshake_failed(f"configure {n}", reason)))
        steps.append(self._command("check_src", build("CCCFQ", None, "xor", name="SRC"),
                                   lambda t: True if t.sentence_name == "CACFG" and t.name == "SRC" else None, self._check_src,
                                   lambda reason: self._handshake_failed("check_src", reason)))
        steps.append(self._clock_query("clock_status"))
        self._steps = deque(steps)

    @staticmethod
    def _cfg_echo(name: str, value: str):
        def expect(typed):
            if typed.sentence_name != "CACFG" or typed.name != name:
                return None
            return _same_value(typed.value, value)
        return expect

    def _clock_query(self, purpose: str) -> _Command:
        if purpose == "clock_status":
            fail = lambda reason: self._handshake_failed("clock_status", reason)  # noqa: E731
        else:
            fail = lambda reason: self._command_failed("$CCTMQ,0", reason)  # noqa: E731
        return self._command(purpose, build("CCTMQ", None, "xor", reserved=0),
                             lambda t: True if t.sentence_name == "CATMQ" else None,
                             lambda t: self._clock_reply(t, purpose), fail)

    def _step_done(self, _typed=None) -> None:
        pass  # the next step is issued by _pump

    def _rebooted(self, rev) -> None:
        self.revision = rev.revision

    def _check_src(self, typed) -> None:
        try:
            reported = int(typed.value)
        except ValueError:
            reported = None
        if reported != self.config.modem_id:
            self._count("src_mismatches")
            self._steps = None
            self._link_to(LinkInput.SRC_MISMATCH)
            self._emit(SrcMismatch(self.config.modem_id, typed.value))

    def _clock_reply(self, typed, purpose: str) -> None:
        changed = self._clock_update(typed)
        if purpose == "keepalive":
            self._keepalive_at = self._now + self.config.keepalive_s
            if changed:
                self._emit(self.clock)

    def _clock_update(self, typed) -> bool:
        report = ClockReport(typed.time.timestamp(), typed.clock_source, typed.pps_source, typed.pps_source in _SYNC_PPS)
        self.modem_clock.anchor(report.modem_utc_s, self._now, fine=False)
        previous, self.clock = self.clock, report
        return previous is None or (previous.clock_source, previous.pps_source) != (report.clock_source, report.pps_source)

    def _handshake_done(self) -> None:
        self._steps = None
        self._link_to(LinkInput.HANDSHAKE_DONE)
        clock = self.clock
        self._emit(clock)
        self._emit(Ready(self.config.modem_id, self.revision, clock.clock_source, clock.pps_source, clock.pps_synced))
        self._keepalive_at = self._now + self.config.keepalive_s

    def _handshake_failed(self, step_name: str, reason: str) -> None:
        self._count("handshake_failures")
        self._steps = None
        self._link_to(LinkInput.STEP_FAILED)
        self._handshake_at = self._now + self.config.handshake_retry_s
        self._emit(HandshakeFailed(step_name, reason))

    def _command_failed(self, text: str, reason: str) -> None:
        self._emit(CommandFailed(text, reason))
        if self._keepalive_allowed():
            self._keepalive_at = self._now + self.config.keepalive_s

    # --- transmitting ------------------------------------------------------------------------------------------------

    def _start_send(self) -> None:
        request = heapq.heappop(self._queue)
        self._cycle = _Cycle(request, self._now + self.config.cycle_timeout_s)
        if self.config.tx_window is not None:
            self._cycle.opening_utc_s = self.config.tx_window.opening(self._utc_now())
        self._tx_to(TxInput.START)
        sentence = build("CCCYC", None, "xor", cmd=0, src=self.config.modem_id, dest=request.dest, rate=request.rate,
                         ack=int(request.ack), num_frames=len(request.frames))
        self._issue(self._command("cycle", sentence, self._cycle_echo_of(request), self._cycle_echo, self._cycle_refused))

    def _cycle_echo_of(self, request: _Request):
        own = self.config.modem_id

        def expect(typed):
            if typed.sentence_name != "CACYC" or typed.src != own:
                return None
            return typed.dest == request.dest and typed.rate == request.rate
        return expect

    def _cycle_echo(self, _typed) -> None:
        if self.tx is Tx.CYCLE_SENT:
            self._tx_to(TxInput.CYCLE_ECHO)

    def _cycle_refused(self, reason: str) -> None:
        cycle, self._cycle = self._cycle, None
        self._tx_to(TxInput.MODEM_ERROR)
        self._fail_request(cycle.request, reason, transmitted=False)

    def _finish_cycle(self, event: TxInput, *, failed: str | None = None) -> None:
        cycle, self._cycle = self._cycle, None
        self._tx_to(event)
        if self._inflight is not None and self._inflight.purpose in ("cycle", "data"):
            self._inflight = None  # its echo no longer matters
        request = cycle.request
        if failed is not None:
            self._fail_request(request, failed, transmitted=cycle.transmitted, acked=cycle.acked)
            return
        self._count("sends_done")
        self._emit(SendDone(request.request_id, request.dest, request.rate, len(request.frames), sum(map(len, request.frames)),
                            cycle.tx_utc_s, cycle.clock, tuple(sorted(cycle.acked))))

    def _fail_request(self, request: _Request, reason: str, transmitted: bool, acked=()) -> None:
        self._count("sends_failed")
        self._emit(SendFailed(request.request_id, request.dest, reason, transmitted, tuple(sorted(acked))))

    def _cycle_timeout(self) -> None:
        cycle = self._cycle
        if self.tx is Tx.AWAITING_ACK:
            self._finish_cycle(TxInput.TIMEOUT, failed=f"not acknowledged within {self.config.ack_timeout_s:g} s")
        elif self.tx is Tx.ON_AIR and cycle.tx_end_seen:
            self._finish_cycle(TxInput.TIMEOUT)  # on the air ($CATXF) but its $CAXST was lost
        else:
            self._finish_cycle(TxInput.TIMEOUT, failed=f"cycle not completed within {self.config.cycle_timeout_s:g} s ({self.tx.value})")

    def _ours(self, src: int, dest: int) -> bool:
        return self._cycle is not None and src == self.config.modem_id and dest == self._cycle.request.dest

    def _on_data_request(self, drq) -> None:
        if not self._ours(drq.src, drq.dest) or self.tx not in (Tx.CYCLE_SENT, Tx.SERVING_DATA):
            # A poll from a remote, or a request we no longer serve: answer "no data" so the modem does not wait.
            self._count("unexpected_data_requests")
            self._write(build("CCTXD", None, "xor", src=drq.src, dest=drq.dest, ack=drq.ack, data=None))
            return
        if self.tx is Tx.CYCLE_SENT:
            self._count("echoes_inferred")
            self._inflight = None
        if self._data_too_late():
            self._withdraw_cycle(drq)
            return
        self._tx_to(TxInput.DATA_REQUEST)
        cycle = self._cycle
        cycle.served += 1
        frames = cycle.request.frames
        data = frames[drq.frame - 1] if 1 <= drq.frame <= len(frames) else b""
        if len(data) > drq.num_bytes:
            cycle.error = f"frame {drq.frame} has {len(data)} bytes; the modem asked for at most {drq.num_bytes}"
            data = b""
        sentence = build("CCTXD", None, "xor", src=self.config.modem_id, dest=cycle.request.dest, ack=int(cycle.request.ack),
                         data=data or None)
        expected = len(data)

        def expect(typed):
            if typed.sentence_name != "CATXD" or typed.src != self.config.modem_id:
                return None
            return typed.num_bytes == expected
        if self._inflight is not None:
            self._count("echoes_lost")  # the previous $CCTXD's $CATXD never came; the modem moved on
        # A $CCTXD is never resent: a second copy would be taken as the next frame's data.
        self._issue(self._command("data", sentence, expect, self._step_done, self._step_done, retries=0))

    def _data_too_late(self) -> bool:
        """Whether data given now might leave after our slot's `data_by_s` (by the clock, with its uncertainty): the
        request came late (a stall, a starved host) or the clock can no longer tell."""
        window, cycle = self.config.tx_window, self._cycle
        if window is None or cycle.opening_utc_s is None or cycle.served > 0:
            return False
        if self.modem_clock.hold_reason(self._now) is not None:
            return True
        latest = self._utc_now() + self.modem_clock.uncertainty_s(self._now)
        return latest > window.data_deadline(cycle.opening_utc_s)

    def _withdraw_cycle(self, drq) -> None:
        """Answer the data request with no data (the modem sends nothing more) and put the request back in the queue,
        for the next slot: a cycle init already sent was inside the slot; a data packet now would not be."""
        self._write(build("CCTXD", None, "xor", src=self.config.modem_id, dest=drq.dest, ack=drq.ack, data=None))
        cycle, self._cycle = self._cycle, None
        self._tx_to(TxInput.WITHDRAWN)
        if self._inflight is not None and self._inflight.purpose in ("cycle", "data"):
            self._inflight = None
        self._count("sends_withdrawn")
        self._count("sends_requeued")
        heapq.heappush(self._queue, cycle.request)

    def _cycle_init(self) -> bool:
        """FSK (rate 0) sends a cycle-init mini-packet before asking for data (UG flow A): its $CATXP, $CATXF and
        $CAXST come before the first $CADRQ and say nothing about the data packet."""
        if self._cycle is not None and self.tx is Tx.SERVING_DATA and self._cycle.served == 0:
            self._tx_to(TxInput.CYCLE_INIT)
            return True
        return False

    def _on_tx_start(self, _typed) -> None:
        if self._cycle_init():
            return
        if self._cycle is not None and self.tx is Tx.SERVING_DATA:
            self._cycle.transmitted = True
            self._tx_to(TxInput.TX_START)
        else:
            self._count("ignored_lines")  # an automatic transmission: an ack, a ping reply

    def _on_tx_end(self, _typed) -> None:
        if self._cycle_init():
            return
        if self._cycle is not None and self.tx in (Tx.SERVING_DATA, Tx.ON_AIR):
            self._cycle.transmitted = self._cycle.tx_end_seen = True
            self._tx_to(TxInput.TX_END)
        else:
            self._count("ignored_lines")

    def _on_tx_stats(self, xst) -> None:
        if not self._ours(xst.src, xst.dest) or self.tx not in (Tx.SERVING_DATA, Tx.ON_AIR):
            self._count("ignored_lines")
            return
        if self._cycle_init():
            return
        cycle = self._cycle
        cycle.tx_utc_s = dt.datetime.combine(xst.date, xst.time, tzinfo=UTC).timestamp()
        cycle.clock = clock_status(xst.clock_mode, self.config.clock_mode_encoding, self._counters)
        if xst.mode != 0:
            cycle.transmitted = False  # the modem says so, whatever $CATXP/$CATXF suggested
            self._finish_cycle(TxInput.NOT_SENT, failed=f"not transmitted: {XST_MODES.get(xst.mode, f'mode {xst.mode}')}")
        elif cycle.error is not None:
            self._finish_cycle(TxInput.SENT, failed=cycle.error)
        elif cycle.request.ack:
            cycle.transmitted = True
            cycle.deadline = self._now + self.config.ack_timeout_s
            self._tx_to(TxInput.SENT_AWAIT_ACK)
            if self._inflight is not None and self._inflight.purpose == "data":
                self._inflight = None
        else:
            cycle.transmitted = True
            self._finish_cycle(TxInput.SENT)

    def _on_ack(self, ack) -> None:
        self._rx.content(self._now, "ack")
        cycle = self._cycle
        if cycle is None or ack.dest != self.config.modem_id or ack.src != cycle.request.dest or self.tx not in (Tx.ON_AIR, Tx.AWAITING_ACK):
            return
        cycle.acked.add(ack.frame)
        if self.tx is Tx.AWAITING_ACK:
            if set(range(1, len(cycle.request.frames) + 1)) <= cycle.acked:
                self._finish_cycle(TxInput.ALL_ACKED)
            else:
                self._tx_to(TxInput.ACK)

    def _on_error(self, err) -> None:
        if err.module == "DATA_TIMEOUT":
            if self._cycle is not None and self.tx in (Tx.CYCLE_SENT, Tx.SERVING_DATA):
                self._finish_cycle(TxInput.DATA_TIMEOUT, failed=f"modem data timeout at frame {err.number}")
            else:
                self._emit(ErrorReport(err.module, err.number, err.message or ""))
            return
        self._count("modem_errors")
        command = self._inflight
        if command is None or command.deadline is None:
            self._emit(ErrorReport(err.module, err.number, err.message or ""))
            return
        reason = f"{command.text}: modem error {err.module} {err.number} {err.message or ''}".strip()
        if command.fail_on_error:
            command.attempts = command.retries + 1
        self._retry(command, reason, self.config.retry_backoff_s)

    def _on_revision(self, rev) -> None:
        self.revision = rev.revision
        if rev.ident != "INIT" or self.link is Link.DISCONNECTED:
            return
        self._count("modem_reboots")
        self._emit(ModemRebooted(rev.revision))
        if self.link in (Link.READY, Link.HANDSHAKE, Link.FAULT):
            self._abort("modem rebooted")
            self._link_to(LinkInput.MODEM_REBOOTED)
            self._start_handshake(reboot=False)

    def _on_clock(self, typed) -> None:
        if self._clock_update(typed):
            self._emit(self.clock)

    # --- receiving (the assembler does the work) --------------------------------------------------------------------

    def _on_detect(self, _typed) -> None:
        self._rx.detect(self._now)

    def _on_cycle(self, cyc) -> None:
        if self._ours(cyc.src, cyc.dest) and self.tx is not Tx.IDLE:
            self._count("ignored_lines")  # a second echo of our own cycle (a poller sees two, per Goby)
            return
        self._rx.cycle(cyc, "poll" if cyc.src == self.config.modem_id else "data", self._now)

    def _on_frame(self, rxd) -> None:
        self._rx.frame(rxd, self._now)

    def _on_message(self, msg) -> None:
        if not self._rx.message(msg, self._now):
            self._count("ignored_lines")

    def _on_ping(self, typed) -> None:
        self._rx.content(self._now, "mini" if typed.sentence_name in ("CAMUA", "CAMUR") else "ping")

    def _on_stats(self, cst) -> None:
        self._rx.stats(cst, self._now)

    _HANDLERS: dict[str, Callable] = {
        "CAREV": _on_revision, "CAERR": _on_error, "CATMQ": _on_clock, "CATMG": _on_clock,
        "CADRQ": _on_data_request, "CATXP": _on_tx_start, "CATXF": _on_tx_end, "CAXST": _on_tx_stats, "CAACK": _on_ack,
        "CARXP": _on_detect, "CACYC": _on_cycle, "CARXD": _on_frame, "CAMSG": _on_message, "CACST": _on_stats,
        "CAMPA": _on_ping, "CAMPR": _on_ping, "CAMUA": _on_ping, "CAMUR": _on_ping,
    }


__all__ = ["ModemSession", "Priority", "RATES", "COUNTERS", "BROADCAST"]
