"""A moving node's dead-reckoning sensor (a DVL-aided INS), inside the simulator.

On a vehicle the autonomy software hands the navigation daemon its own velocity over the daemon's navigation
socket; here the simulator plays that part. Every `interval_s` of simulation time it measures the node's true
horizontal velocity (the derivative of its scenario track, over the sample interval, so a turn is seen as a real
vehicle turns: within seconds) with the errors such a sensor has, and writes one JSON line
``{"t_s", "vx_mps", "vy_mps", "sigma_mps"}`` to a Unix stream socket: x east, y north, POSIX seconds of simulation
time, `sigma_mps` the 1-sigma per axis the sensor claims.

Errors (`DeadReckoningSpec`): a fixed heading misalignment (the measured velocity is the true one turned by
`heading_bias_deg`, positive counter-clockwise in the x-east / y-north plane), a scale factor error
(`scale_error`, 0.003 = reads 0.3 % fast), and white noise per axis (`noise_mps`). Bias and scale do not average
out; that is what `sigma_mps` must cover.

The sensor never stalls the simulation: it connects when it can (retrying every `RETRY_S` of wall time) and drops
a sample it cannot write at once, counting it.
"""

from __future__ import annotations

import json
import math
import random
import socket
import time
from dataclasses import dataclass
from pathlib import Path

__all__ = ["DeadReckoningSpec", "DeadReckoningSensor", "SocketLineSender"]


@dataclass(frozen=True)
class DeadReckoningSpec:
    interval_s: float = 1.0  # simulated seconds between samples
    noise_mps: float = 0.02  # white noise per axis and sample, 1-sigma
    heading_bias_deg: float = 0.5  # fixed misalignment, counter-clockwise
    scale_error: float = 0.003  # fractional scale factor error
    sigma_mps: float = 0.05  # the 1-sigma per axis the sensor reports


class DeadReckoningSensor:
    """Samples of one node's velocity as the sensor reports them; `position(t)` is the track (s after start -> m)."""

    def __init__(self, spec: DeadReckoningSpec, position, rng: random.Random):
        self.spec, self.position, self.rng = spec, position, rng
        angle = math.radians(spec.heading_bias_deg)
        self._cos, self._sin = math.cos(angle), math.sin(angle)

    def true_velocity(self, elapsed_s: float) -> tuple[float, float]:
        """Mean velocity (m/s) over the sample interval ending at `elapsed_s`."""
        h = self.spec.interval_s
        x0, y0 = self.position(elapsed_s - h)
        x1, y1 = self.position(elapsed_s)
        return (x1 - x0) / h, (y1 - y0) / h

    def sample(self, elapsed_s: float) -> tuple[float, float]:
        vx, vy = self.true_velocity(elapsed_s)
        k = 1.0 + self.spec.scale_error
        mx = k * (self._cos * vx - self._sin * vy) + self.rng.gauss(0.0, self.spec.noise_mps)
        my = k * (self._sin * vx + self._cos * vy) + self.rng.gauss(0.0, self.spec.noise_mps)
        return mx, my

    def line(self, t_utc_s: float, elapsed_s: float) -> bytes:
        vx, vy = self.sample(elapsed_s)
        return (json.dumps({"t_s": round(t_utc_s, 3), "vx_mps": round(vx, 4), "vy_mps": round(vy, 4),
                            "sigma_mps": self.spec.sigma_mps}) + "\n").encode()


class SocketLineSender:
    """Writes lines to a Unix stream socket that may not exist yet or may go away; never blocks."""

    RETRY_S = 1.0

    def __init__(self, path: str | Path):
        self.path = str(path)
        self.sock: socket.socket | None = None
        self.next_attempt = 0.0
        self.sent = self.dropped = self.connects = 0

    def send(self, line: bytes) -> bool:
        if self.sock is None and not self._connect():
            self.dropped += 1
            return False
        self._discard_incoming()
        try:
            written = self.sock.send(line)
        except (BlockingIOError, InterruptedError):
            self.dropped += 1
            return False
        except OSError:
            self.close()
            self.dropped += 1
            return False
        if written != len(line):  # a torn line would corrupt the next: start afresh
            self.close()
            self.dropped += 1
            return False
        self.sent += 1
        return True

    def _discard_incoming(self) -> None:
        """The daemon broadcasts its fixes to every client: read them away so that it never sees us as slow."""
        try:
            while self.sock.recv(65536):
                pass
        except OSError:  # nothing more to read (EAGAIN), or the peer went away: send() finds out
            pass

    def _connect(self) -> bool:
        now = time.monotonic()
        if now < self.next_attempt:
            return False
        self.next_attempt = now + self.RETRY_S
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.setblocking(False)
        try:
            sock.connect(self.path)
        except OSError:
            sock.close()
            return False
        self.sock = sock
        self.connects += 1
        return True

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None
