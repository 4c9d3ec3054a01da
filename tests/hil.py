"""Hardware-in-the-loop helpers: run hwsim in a thread, talk to its ptys through pyserial, run the vehicle daemon's loop."""

from __future__ import annotations

import contextlib
import os
import select
import threading
import time
import tty
from collections.abc import Callable
from pathlib import Path

import serial

from codec.nmea import Checksum, parse_typed
from hwsim.scenario import load_scenario
from hwsim.sim import Simulator

SCENARIOS = Path(__file__).parent / "scenarios"


@contextlib.contextmanager
def running(scenario: str | Path, speed: float = 5.0, faults: dict | None = None, seed: int = 1, start: bool = True, **kwargs):
    """A simulator in a background thread; with start=False the caller connects its clients first, then starts it."""
    path = Path(scenario)
    if not path.is_absolute() and not path.exists():
        path = SCENARIOS / path
    sim = Simulator(load_scenario(path, faults), speed=speed, seed=seed, **kwargs)
    if start:
        sim.start()
    try:
        yield sim
    finally:
        sim.stop()
        sim.close()


class Client:
    """A host on a virtual modem's serial port (a real pyserial Serial on the pty)."""

    def __init__(self, sim: Simulator, node: str):
        self.sim, self.node = sim, node
        self.port = serial.Serial(sim.port_map()[node]["link"], 19200, timeout=0.05)
        self.lines: list[str] = []
        self._partial = b""

    def send(self, text: str) -> None:
        self.port.write(text.encode() + b"\r\n")

    def poll(self) -> None:
        data = self.port.read(4096)
        while self.port.in_waiting:
            data += self.port.read(self.port.in_waiting)
        if data:
            chunks = (self._partial + data).split(b"\r\n")
            self._partial = chunks.pop()
            self.lines.extend(c.decode("latin-1") for c in chunks if c)

    def wait_for(self, prefix: str, timeout_s: float = 10.0, count: int = 1) -> list[str]:
        """Read until `count` lines starting with `prefix` arrived (returns them); fails after `timeout_s` wall seconds."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.poll()
            found = [line for line in self.lines if line.startswith(prefix)]
            if len(found) >= count:
                return found
        raise AssertionError(f"{self.node}: no {count} x {prefix} within {timeout_s} s; got {self.lines[-20:]}")

    def typed(self, prefix: str) -> list:
        return [parse_typed(line, Checksum.REQUIRE) for line in self.lines if line.startswith(prefix)]

    def close(self) -> None:
        self.port.close()


class DaemonThread:
    """The vehicle daemon's loop in a thread (its `run` wants the main thread for signals)."""

    def __init__(self, config):
        from onboard.daemon.app import OnboardDaemon  # here: the hwsim tests that use this module need no daemon

        self.daemon = OnboardDaemon(config)
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        try:
            while not self._stop.is_set():
                self.daemon.step(0.02)
        except BaseException as exc:  # the test fails on it in stop()
            self.error = exc

    def stop(self):
        self._stop.set()
        self.thread.join(5)
        self.daemon.close()
        assert self.error is None, f"the daemon's loop died: {self.error!r}"


class Relay:
    """A serial line cut open between a hwsim modem and its host, as a tap spliced into a cable would be: the host
    opens `url` (a pty of the relay's), the relay talks to the modem's pty through pyserial and copies bytes both
    ways. Each whole line from the modem passes through `edit(line) -> lines` first, so a test can drop a line (a
    lost $CACST) or add the lines of a real modem log that hwsim never writes; the host only ever sees whole lines,
    as from a real modem. Lines from the host pass unchanged."""

    def __init__(self, modem_url: str, edit: Callable[[str], list[str]] | None = None):
        self.modem = serial.Serial(modem_url, 19200, timeout=0)
        self.master, self.slave = os.openpty()  # the relay keeps the slave open: the host may close and reopen it
        tty.setraw(self.slave)
        self.url = os.ttyname(self.slave)
        self.edit = edit or (lambda line: [line])
        self.error: BaseException | None = None
        self._partial = b""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                ready, _, _ = select.select([self.modem.fileno(), self.master], [], [], 0.02)
                if self.master in ready:
                    self.modem.write(os.read(self.master, 4096))
                if self.modem.fileno() in ready:
                    *lines, self._partial = (self._partial + self.modem.read(4096)).split(b"\n")
                    out = [edited for raw in lines for edited in self.edit(raw.rstrip(b"\r").decode("latin-1"))]
                    if out:
                        os.write(self.master, "".join(line + "\r\n" for line in out).encode("latin-1"))
        except BaseException as exc:  # the test fails on it in close()
            self.error = exc

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.modem.close()
        for fd in (self.master, self.slave):
            os.close(fd)
        assert self.error is None, f"the relay died: {self.error!r}"

    def __enter__(self) -> "Relay":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
