"""A sans-I/O WHOI Micro-Modem session: bytes and time in, bytes to write and events out. No port, no clock.

    session = ModemSession(SessionConfig(modem_id=1))
    events = session.connected(now_s)          # the port opened: the handshake starts
    events += session.feed(data, now_s)        # bytes read from the port
    events += session.tick(now_s)              # timeouts and retries (call it by next_deadline())
    port.write(session.data_to_write())
    request_id = session.send(dest, [frame], rate=1, ack=True, priority=Priority.ACK)

`now_s` is any monotonic clock in seconds (the link passes `time.monotonic()`); the session never reads one. UTC
comes only from the modem: the $CACST time of arrival, the $CAXST time of transmit and the $CATMQ clock. The
machines (link, transmit, receive) are the tables of `_transitions.py`; this module, with its handshake
(`_handshake.py`) and transmit (`_transmit.py`) halves, does what each transition means.

Discipline (Goby's MMDriver): one command in flight, completed by its echo or reply; a reply of the right sentence
with other content is an echo mismatch; no reply within `command_timeout_s` or a `$CAERR` is retried up to `retries`
times. Data requests wait in a priority queue (acks first, then environment traffic, then status) and run one cycle
at a time. Nothing the modem sends can raise out of `feed()`: a bad line is an event and a counter. A line read
despite a known firmware quirk (one trailing empty field past its layout, `$CACYC,0,1,2,2,1,0,*77`) is handled as
usual and counted in `quirks`, by sentence and kind in `health()["quirks_seen"]`, so a status report shows which
firmware writes what.
"""

from __future__ import annotations

import heapq
import itertools
from collections import Counter, deque
from collections.abc import Sequence

from codec.bits import Codec
from codec.errors import ChecksumError, FieldError, NmeaError
from codec.messages import load_project_messages
from codec.nmea import Checksum, LineFramer, Sentence, encode_line, interpret, parse

from .errors import LocalProtocolError, SendError
from ._events import (ClockReport, Connected, Disconnected, Event, MalformedLine,
                     ModemNotResponding, Reception, RawLine, UnknownSentence)
from ._receive import PacketAssembler
from ._clock import ModemClock
from ._config import SessionConfig
from ._protocol import BROADCAST, COUNTERS, Priority, RATES, _Command, _Cycle, _Request
from ._transitions import LINK_TRANSITIONS, TX_TRANSITIONS, Link, LinkInput, Rx, Tx, TxInput, step
from ._handshake import HandshakeSteps
from ._transmit import TransmitSteps


class ModemSession(HandshakeSteps, TransmitSteps):
    """One Micro-Modem on one serial line. Not thread-safe: call it from one thread (see `link.SerialLink`)."""

    def __init__(self, config: SessionConfig, codec: Codec | None = None, emit_lines: bool = False):
        self.config = config
        self.modem_id: int | None = config.modem_id  # None until the handshake's SRC step learns it (see SessionConfig)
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
        if not isinstance(dest, int) or not 0 <= dest <= 127 or dest == self.modem_id:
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
        getattr(self, handler)(typed)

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

    # --- receiving (the assembler does the work) --------------------------------------------------------------------

    def _on_detect(self, _typed) -> None:
        self._rx.detect(self._now)

    def _on_cycle(self, cyc) -> None:
        if self._ours(cyc.src, cyc.dest) and self.tx is not Tx.IDLE:
            self._count("ignored_lines")  # a second echo of our own cycle (a poller sees two, per Goby)
            return
        self._rx.cycle(cyc, "poll" if cyc.src == self.modem_id else "data", self._now)

    def _on_frame(self, rxd) -> None:
        self._rx.frame(rxd, self._now)

    def _on_message(self, msg) -> None:
        if not self._rx.message(msg, self._now):
            self._count("ignored_lines")

    def _on_ping(self, typed) -> None:
        self._rx.content(self._now, "mini" if typed.sentence_name in ("CAMUA", "CAMUR") else "ping")

    def _on_stats(self, cst) -> None:
        self._rx.stats(cst, self._now)

    _HANDLERS: dict[str, str] = {  # sentence -> the method that handles it (here or in a mixin)
        "CAREV": "_on_revision", "CAERR": "_on_error", "CATMQ": "_on_clock", "CATMG": "_on_clock",
        "CADRQ": "_on_data_request", "CATXP": "_on_tx_start", "CATXF": "_on_tx_end", "CAXST": "_on_tx_stats", "CAACK": "_on_ack",
        "CARXP": "_on_detect", "CACYC": "_on_cycle", "CARXD": "_on_frame", "CAMSG": "_on_message", "CACST": "_on_stats",
        "CAMPA": "_on_ping", "CAMPR": "_on_ping", "CAMUA": "_on_ping", "CAMUR": "_on_ping",
    }


__all__ = ["ModemSession", "Priority", "RATES", "COUNTERS", "BROADCAST"]
