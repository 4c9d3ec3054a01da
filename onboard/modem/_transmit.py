"""The session's transmit side: one data cycle at a time ($CCCYC, the $CADRQ/$CCTXD exchange, $CAXST, the Acks),
the TDMA window's timing, and the modem's reports that end or fail a cycle. A mixin of `ModemSession`."""

from __future__ import annotations

import datetime as dt
import heapq

from codec.nmea import build

from ._events import (ErrorReport, ModemRebooted, SendDone, SendFailed)
from ._receive import clock_status
from ._protocol import UTC, XST_MODES, _Cycle, _Request
from ._transitions import Link, LinkInput, Tx, TxInput


class TransmitSteps:
    """The transmit half of `ModemSession`: its methods read and write the session's state."""

    def _start_send(self) -> None:
        request = heapq.heappop(self._queue)
        self._cycle = _Cycle(request, self._now + self.config.cycle_timeout_s)
        if self.config.tx_window is not None:
            self._cycle.opening_utc_s = self.config.tx_window.opening(self._utc_now())
        self._tx_to(TxInput.START)
        sentence = build("CCCYC", None, "xor", cmd=0, src=self.modem_id, dest=request.dest, rate=request.rate,
                         ack=int(request.ack), num_frames=len(request.frames))
        self._issue(self._command("cycle", sentence, self._cycle_echo_of(request), self._cycle_echo, self._cycle_refused))

    def _cycle_echo_of(self, request: _Request):
        own = self.modem_id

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
        return self._cycle is not None and src == self.modem_id and dest == self._cycle.request.dest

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
        sentence = build("CCTXD", None, "xor", src=self.modem_id, dest=cycle.request.dest, ack=int(cycle.request.ack),
                         data=data or None)
        expected = len(data)

        def expect(typed):
            if typed.sentence_name != "CATXD" or typed.src != self.modem_id:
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
        self._write(build("CCTXD", None, "xor", src=self.modem_id, dest=drq.dest, ack=drq.ack, data=None))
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
        if cycle is None or ack.dest != self.modem_id or ack.src != cycle.request.dest or self.tx not in (Tx.ON_AIR, Tx.AWAITING_ACK):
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
