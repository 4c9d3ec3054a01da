"""The thin serial loop around a `ModemSession`: open, read, feed, write, and reopen when the device vanishes.

This is the only module that touches a port. Use it from one thread:

    link = SerialLink("/dev/ttyUSB0", 19200, ModemSession(SessionConfig(modem_id=1)))
    while running:
        for event in link.poll(0.1):      # blocks at most 0.1 s; returns the session's events
            handle(event)
    link.close()

`send()` and `wake()` may be called from other threads (e.g. a ranging worker queueing an Ack): they take the
link's lock and wake a `poll()` that is waiting, so the request starts at once. The device is a pyserial URL (a tty,
a hwsim pty link, `loop://`, `spy://`...). When it vanishes (USB unplugged, pty closed: pyserial raises
`SerialException` or `OSError`), the link tells the session `disconnected`, keeps polling, and tries to open the
device again every `reopen_interval_s`; on success the session runs its handshake again. Queued requests and the
session's counters survive. Times fed to the session come from `clock` (monotonic by default; tests may inject one).
"""

from __future__ import annotations

import os
import select
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import serial

from ._events import Event
from ._session import ModemSession, Priority

MAX_PENDING_WRITE_BYTES = 64 * 1024  # what a stalled port may hold back before the oldest bytes are dropped


class SerialLink:
    """The thin serial loop around a `ModemSession`: opens the port (and reopens a lost one every
    `reopen_interval_s`), feeds what it reads to the session, writes what the session wants written, and calls its
    `tick` on time. `poll` returns the session's events; `wake` interrupts a poll from another thread."""

    def __init__(self, url: str, baudrate: int, session: ModemSession, clock: Callable[[], float] = time.monotonic,
                 reopen_interval_s: float = 0.25, read_size: int = 4096, exclusive: bool = True):
        self.url, self.baudrate, self.session, self.clock = url, baudrate, session, clock
        self.reopen_interval_s = reopen_interval_s
        self.exclusive = exclusive  # flock the tty: a second reader on a modem port would silently steal its lines
        self._closed = False
        self.read_size = read_size
        self.counters: Counter = Counter({"opens": 0, "open_failures": 0, "losses": 0, "write_bytes_dropped": 0})
        self.last_error = ""
        self.device_busy = False  # the last open failed because another process holds the port
        self.busy_holder: int | None = None  # that process's PID, where the kernel's lock table tells
        self._port: serial.SerialBase | None = None
        self._next_open = clock()
        self._pending = bytearray()
        self._lock = threading.RLock()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)

    @property
    def is_open(self) -> bool:
        return self._port is not None

    def fileno(self) -> int | None:
        """The port's descriptor while open (it changes after a reconnect), for callers that select themselves."""
        return _fileno(self._port)

    def poll(self, timeout_s: float = 0.1) -> list[Event]:
        """Wait up to `timeout_s` for bytes, a session deadline or `wake()`, then run the session once."""
        events: list[Event] = []
        if self._closed:
            return events
        with self._lock:
            now = self.clock()
            if self._port is None and now >= self._next_open:
                events += self._open(now)
            wait = self._wait_s(now, timeout_s)
            port_fd = _fileno(self._port)
        readable = self._select(port_fd, wait)
        with self._lock:
            try:
                os.read(self._wake_r, 512)
            except BlockingIOError:
                pass
            data = b""
            if self._port is not None and (readable or port_fd is None):
                try:
                    data = self._port.read(self.read_size)
                except (serial.SerialException, OSError) as exc:
                    events += self._lost(f"read failed: {exc}")
            now = self.clock()
            if data:
                events += self.session.feed(data, now)
            events += self.session.tick(now)
            events += self._write(self.session.data_to_write())
        return events

    def send(self, dest: int, frames, rate: int, ack: bool = False, priority: Priority = Priority.STATUS) -> int:
        """`ModemSession.send`, safe from any thread; wakes the polling thread so the request starts at once."""
        with self._lock:
            request_id = self.session.send(dest, frames, rate, ack, priority)
        self.wake()
        return request_id

    def wake(self) -> None:
        if self._closed:
            return
        try:
            os.write(self._wake_w, b"x")
        except BlockingIOError:
            pass  # already awake

    def close(self) -> list[Event]:
        """Close the port (the session hears `disconnected`) and the wake-up pipe; `poll` returns nothing after."""
        if self._closed:
            return []
        with self._lock:
            self._closed = True
            events = self._close("closed by the host") if self._port is not None else []
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass
        return events

    # --- inside the lock ---------------------------------------------------------------------------------------------

    def _wait_s(self, now: float, timeout_s: float) -> float:
        deadline = self.session.next_deadline()
        if self._port is None:
            deadline = self._next_open if deadline is None else min(deadline, self._next_open)
        return max(0.0, min(timeout_s, deadline - now)) if deadline is not None else max(0.0, timeout_s)

    def _select(self, port_fd: int | None, wait_s: float) -> bool:
        fds = [self._wake_r] + ([port_fd] if port_fd is not None else [])
        if self._port is not None and port_fd is None:
            wait_s = min(wait_s, 0.01)  # a URL port without a descriptor (loop://) is read by polling
        try:
            ready, _, _ = select.select(fds, [], [], wait_s)
        except (OSError, ValueError):  # the descriptor went bad under us: the read below finds out
            return True
        return port_fd in ready

    def _open(self, now: float) -> list[Event]:
        try:
            port = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=0, write_timeout=0, do_not_open=True,
                                         exclusive=self.exclusive if "://" not in self.url else None)
            port.rts = False  # the MM2 garbles its serial output while RTS is asserted (Goby drives it low)
            port.open()
        except (serial.SerialException, OSError, ValueError) as exc:
            self.counters["open_failures"] += 1
            self.last_error = f"open {self.url}: {exc}"
            # pyserial's words when another process holds the port's flock (exclusive=True)
            self.busy_holder = flock_holder(self.url) if "exclusively lock" in str(exc) else None
            self.device_busy = "exclusively lock" in str(exc)
            self._next_open = now + self.reopen_interval_s
            return []
        self._port = port
        self.device_busy, self.busy_holder = False, None
        self._pending.clear()
        self.counters["opens"] += 1
        return self.session.connected(now)

    def _lost(self, reason: str) -> list[Event]:
        self.counters["losses"] += 1
        self.last_error = reason
        return self._close(reason)

    def _close(self, reason: str) -> list[Event]:
        port, self._port = self._port, None
        try:
            port.close()
        except (serial.SerialException, OSError):
            pass
        self._pending.clear()
        self._next_open = self.clock() + self.reopen_interval_s
        return self.session.disconnected(self.clock(), reason)

    def _write(self, data: bytes) -> list[Event]:
        if self._port is None:
            return []
        self._pending += data
        if len(self._pending) > MAX_PENDING_WRITE_BYTES:
            excess = len(self._pending) - MAX_PENDING_WRITE_BYTES
            del self._pending[:excess]
            self.counters["write_bytes_dropped"] += excess
        if not self._pending:
            return []
        fd = _fileno(self._port)
        try:
            # os.write on the non-blocking descriptor: pyserial's own write spins when the port cannot take more.
            written = os.write(fd, self._pending) if fd is not None else self._port.write(bytes(self._pending))
        except BlockingIOError:
            return []
        except (serial.SerialException, OSError) as exc:
            return self._lost(f"write failed: {exc}")
        del self._pending[:written or 0]
        return []


def _fileno(port) -> int | None:
    if port is None:
        return None
    try:
        return port.fileno()
    except (AttributeError, NotImplementedError, serial.SerialException, OSError):
        return None


__all__ = ["SerialLink", "MAX_PENDING_WRITE_BYTES", "flock_holder"]


def flock_holder(path: str | Path, locks_file: str = "/proc/locks") -> int | None:
    """The PID holding an flock on `path` (a device), from the kernel's lock table; None if unknown."""
    try:
        st = os.stat(path)
        table = Path(locks_file).read_text()
    except OSError:
        return None
    wanted = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    for line in table.splitlines():
        fields = line.split()
        # "1: FLOCK  ADVISORY  WRITE 12345 00:05:123 0 EOF" (a blocked waiter has "->" after the number)
        fields = [f for f in fields if f != "->"]
        if len(fields) >= 6 and fields[1] == "FLOCK" and fields[5] == wanted and fields[4].isdigit():
            return int(fields[4])
    return None
