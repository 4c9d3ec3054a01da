"""The topside modem link: the onboard Micro-Modem driver (`onboard.modem`: a sans-I/O `ModemSession` behind a
pyserial `SerialLink`) run in one thread, with what the console needs on top.

The thread owns the port: it polls the link, keeps the link state and the modem clock, and decodes every
received frame with the console's codec (so an authentication tag is checked). The console thread calls
`transmit` and `wait_ack`, which wait on a condition variable with a wall-clock timeout. The driver does the
Micro-Modem's command discipline (echoes, retries, the handshake, reconnects after a lost port); `transmit` adds
one rule of the console: a cycle that failed *before* it went on the air may be retried, one that went on the air is
never repeated.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass
from typing import Callable

from codec.errors import CodecError
from onboard.modem import (ClockReport, CommandFailed, Connected, Disconnected, ErrorReport, HandshakeFailed,
                           ModemError, ModemNotResponding, ModemSession, Priority, Ready, Reception, SendDone,
                           SendFailed, SerialLink, SessionConfig, SrcMismatch)

from .errors import LinkError
from .messages import RATE

BAUD = 19200  # the Micro-Modem's default (UG p.71)
MAX_RECEIVED = 200  # decoded messages kept for `wait_ack`; older ones are dropped


@dataclass(frozen=True)
class Received:
    """One decoded message heard by the topside modem."""

    index: int
    src: int
    name: str
    values: dict
    authenticated: bool
    wall_s: float  # monotonic time it was heard


class ModemLink:
    def __init__(self, url: str, builder, notice: Callable[[str], None] = lambda text: None, modem_id: int | None = None,
                 tx_window=None, on_crash: Callable[[BaseException], object] | None = None):
        self.url = url
        self.on_crash = on_crash  # logs an unexpected error of the driver thread (the console's crash log)
        self.tx_window = tx_window
        self.builder = builder
        self.notice = notice
        self.src = modem_id
        self.state = "closed"
        self.last_error = ""
        self.counters = collections.Counter()
        self.received: collections.deque[Received] = collections.deque(maxlen=MAX_RECEIVED)
        self.statuses: dict[int, Received] = {}  # the last VehicleStatus per sending modem
        self.heard: dict[int, Received] = {}  # the last message of any kind per sending modem
        self.session: ModemSession | None = None
        self.serial: SerialLink | None = None
        self._next_index = 0
        self._clock: tuple[float, float] | None = None  # (modem UTC s, monotonic s) at the last clock report
        self._sends: dict[int, object] = {}  # request id -> SendDone | SendFailed
        self._awaited: tuple[int, int] | None = None  # (message id, sequence) `wait_ack` is waiting for
        self._changed = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # --- opening and closing ----------------------------------------------------------------------------------------

    def open(self, timeout_s: float = 5.0) -> None:
        """Start the driver; returns when the handshake is done, or after `timeout_s` with the state telling why not."""
        try:
            self.session = ModemSession(SessionConfig(modem_id=self.src, tx_window=self.tx_window), codec=self.builder.plain)
        except ModemError as exc:
            raise LinkError(f"topside modem: {exc}") from None
        self.serial = SerialLink(self.url, BAUD, self.session)
        self.state = "opening"
        first = self.serial.poll(0.0)  # the first open, here: a device that cannot be opened is the operator's to fix
        if not self.serial.is_open:
            problem = self.serial.last_error
            self.serial.close()
            raise LinkError(f"cannot open the topside modem port {self.url}: {problem}")
        for event in first:
            self._event(event)
        self._thread = threading.Thread(target=self._run, name="topside-modem", daemon=True)
        self._thread.start()
        self._wait(lambda: self.state == "ready", timeout_s)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self.serial.wake()
            self._thread.join(2.0)
            self.serial.close()
        self.state = "closed"

    # --- the driver thread ------------------------------------------------------------------------------------------

    def _run(self) -> None:
        """The driver loop. An unexpected error here would otherwise end the thread silently and leave a console
        that looks attached but hears nothing: it is logged, the state says FAULT and the operator is told."""
        try:
            while not self._stop.is_set():
                events = self.serial.poll(0.1)
                if events:
                    with self._changed:
                        for event in events:
                            self._event(event)
                        self._changed.notify_all()
        except Exception as exc:  # noqa: BLE001 - reported, not swallowed: the state and a notice say so
            crash = self.on_crash(exc, f"(topside modem driver on {self.url})") if self.on_crash else None
            where = f"; traceback in {crash.log_path}" if getattr(crash, "log_path", None) else ""
            with self._changed:
                self.state = f"FAULT: driver stopped ({type(exc).__name__}: {exc})"
                self._changed.notify_all()
            self.notice(f"topside modem: the driver stopped on an internal error ({type(exc).__name__}: {exc}){where};"
                        f" `port {self.url}` reopens it")

    def _event(self, event) -> None:
        if isinstance(event, Connected):
            self.state = "handshake"
        elif isinstance(event, Ready):
            self.state = "ready"
            self.src = event.modem_id  # learned in the handshake when the console was not told it
        elif isinstance(event, Disconnected):
            self.state = f"lost: {event.reason}"
            self.notice(f"topside modem port lost ({event.reason}); reopening")
        elif isinstance(event, SrcMismatch):
            self.state = f"FAULT: modem SRC {event.reported}, expected {event.expected}"
            self.notice(f"topside modem: {self.state}")
        elif isinstance(event, (HandshakeFailed, CommandFailed, ModemNotResponding)):
            self.counters["driver failures"] += 1
            self.last_error = str(event)
            if isinstance(event, HandshakeFailed):
                self.state = f"handshake failed at {event.step}"
        elif isinstance(event, ErrorReport):
            self.counters["modem errors"] += 1
            self.last_error = f"$CAERR {event.module} {event.number} {event.message}"
        elif isinstance(event, ClockReport):
            self._clock = (event.modem_utc_s, time.monotonic())
        elif isinstance(event, (SendDone, SendFailed)):
            self._sends[event.request_id] = event
        elif isinstance(event, Reception) and event.kind == "data":
            for frame in event.frames:
                if frame.error is None or frame.data:
                    self._frame(event.src, frame.data)

    def _frame(self, src: int | None, data: bytes) -> None:
        try:
            messages, authenticated = self.builder.decode_received(data, now_s=self.now_s())
        except CodecError as exc:
            self.counters["undecodable frames"] += 1
            self.last_error = f"frame from modem {src}: {exc}"
            return
        for decoded in messages:
            item = Received(self._next_index, src, decoded.name, decoded.values, authenticated, time.monotonic())
            self._next_index += 1
            self.received.append(item)
            self.counters[f"rx {decoded.name}"] += 1
            if src is not None:
                self.heard[src] = item
            if decoded.name == "VehicleStatus":
                self.statuses[src] = item
            elif decoded.name == "Ack" and self._awaited != (decoded.values["acked_id"], decoded.values["acked_sequence"]):
                # a late Ack (after a timeout) or one for another console: the operator should still see it
                self.notice(f"Ack heard from modem {src}: message id {decoded.values['acked_id']} sequence"
                            f" {decoded.values['acked_sequence']} {decoded.values['result']} (not awaited)")

    # --- what the console calls -------------------------------------------------------------------------------------

    def now_s(self) -> float:
        """The modem's clock, carried forward on the monotonic clock since its last report; else the system clock.
        Outgoing messages carry it, so the console agrees with the acoustic network rather than with this laptop."""
        if self._clock is None:
            return time.time()
        modem_s, at = self._clock
        return modem_s + (time.monotonic() - at)

    def _wait(self, done: Callable[[], bool], timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        with self._changed:
            while not done():
                left = end - time.monotonic()
                if left <= 0:
                    return False
                self._changed.wait(min(left, 0.1))
        return True

    def status_of(self, vehicle: int) -> Received | None:
        """The last VehicleStatus heard from modem `vehicle`."""
        return self.statuses.get(vehicle)

    def heard_from(self, src: int) -> Received | None:
        """The last message of any kind (VehicleStatus, Ack, ...) decoded from modem `src` since the port opened."""
        return self.heard.get(src)

    def mark(self) -> int:
        """The index the next received message will get (to wait for answers heard after this point)."""
        return self._next_index

    def transmit(self, dest: int, payload: bytes, retries: int = 2, cycle_timeout_s: float = 40.0) -> int:
        """Send one frame in a rate-0 data cycle; returns the number of attempts, or raises `LinkError`.

        A cycle the modem could not start (busy, no echo, a data timeout) is retried up to `retries` times after a
        pause; a cycle that went on the air is never repeated, whatever went wrong after."""
        if not self._wait(lambda: self.state == "ready", 5.0):
            raise LinkError(f"the topside modem is not ready ({self.state}); last error: {self.last_error or 'none'}")
        reasons = []
        for attempt in range(1, retries + 2):
            try:
                request = self.serial.send(dest, [payload], rate=RATE, ack=False, priority=Priority.ENVIRONMENT)
            except ModemError as exc:
                raise LinkError(f"the modem driver refused the frame: {exc}") from None
            try:
                finished = self._wait(lambda: request in self._sends, cycle_timeout_s)
            except KeyboardInterrupt:
                raise LinkError("interrupted: the frame is with the modem driver and may still be transmitted;"
                                " watch for the Ack (`link`, `status`)", maybe_sent=True) from None
            outcome = self._sends.pop(request, None)
            if isinstance(outcome, SendDone):
                self.counters["frames sent"] += 1
                return attempt
            if not finished:
                raise LinkError(f"the modem driver reported nothing within {cycle_timeout_s:g} s; the frame may have"
                                " left: not repeated", maybe_sent=True)
            if outcome.transmitted:
                raise LinkError(f"the packet went on the air but the cycle did not complete ({outcome.reason});"
                                " not repeated", maybe_sent=True)
            reasons.append(outcome.reason)
            if attempt <= retries:
                time.sleep(1.0)  # let a cycle of another host on this modem (the camp's beacon) finish
        raise LinkError(f"the modem did not send the frame in {retries + 1} attempts: " + "; ".join(reasons))

    def wait_ack(self, src: int, acked_id: int, sequence: int, since: int, timeout_s: float,
                 authenticated_only: bool = False) -> Received | None:
        """The first Ack from modem `src` for (message id, sequence) heard since `since`, or None after `timeout_s`.
        With `authenticated_only` (the console has a key), an Ack without a valid tag is no answer: anyone with a
        modem could forge it. It is counted ("unverified Acks ignored") and the wait goes on."""
        found: list[Received] = []
        ignored: set[int] = set()

        def match() -> bool:
            for item in self.received:
                if item.index >= since and item.src == src and item.name == "Ack" \
                        and item.values.get("acked_id") == acked_id and item.values.get("acked_sequence") == sequence:
                    if authenticated_only and not item.authenticated:
                        if item.index not in ignored:
                            ignored.add(item.index)
                            self.counters["unverified Acks ignored"] += 1
                        continue
                    found.append(item)
                    return True
            return False

        self._awaited = (acked_id, sequence)
        try:
            self._wait(match, timeout_s)
        finally:
            self._awaited = None
        return found[0] if found else None

    def describe(self) -> dict:
        ages = {src: round(time.monotonic() - item.wall_s, 1) for src, item in self.statuses.items()}
        driver = self.session.health() if self.session is not None else {}
        counters = dict(self.counters)
        for key in ("sends_queued", "sends_failed", "reconnects", "bad_lines"):
            if driver.get(key):
                counters[key.replace("_", " ")] = driver[key]
        return {"port": self.url, "state": self.state, "modem_id": self.src, "last_error": self.last_error,
                "counters": counters, "driver": {k: driver.get(k) for k in ("link", "tx", "rx", "queued", "revision",
                                                                             "clock_synced")},
                "vehicle_status_age_s": ages}
