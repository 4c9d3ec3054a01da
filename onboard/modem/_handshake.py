"""The session's start-up handshake: an optional reboot, the configuration burst, the SRC step (checked against the
configured id, or learned), the clock status. A mixin of `ModemSession` (its state lives there)."""

from __future__ import annotations

from collections import deque

from codec.nmea import Sentence, build

from ._events import ClockReport, CommandFailed, HandshakeFailed, Ready, SrcMismatch
from ._protocol import _SYNC_PPS, _Command, _same_value
from ._transitions import LinkInput


class HandshakeSteps:
    """The handshake half of `ModemSession`: its methods read and write the session's state."""

    def _start_handshake(self, reboot: bool) -> None:
        self._count("handshakes")
        self._handshake_at = None
        steps: list[_Command] = []
        modem_id = self.modem_id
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
        if self.config.modem_id is None:
            if reported is not None and 1 <= reported <= 127:
                self.modem_id = reported  # learned: this is the handshake's SRC step
            else:
                self._handshake_failed("check_src", f"the modem's SRC is not a modem id: {typed.value!r}")
            return
        if reported != self.modem_id:
            self._count("src_mismatches")
            self._steps = None
            self._link_to(LinkInput.SRC_MISMATCH)
            self._emit(SrcMismatch(self.modem_id, typed.value))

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
        self._emit(Ready(self.modem_id, self.revision, clock.clock_source, clock.pps_source, clock.pps_synced))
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
