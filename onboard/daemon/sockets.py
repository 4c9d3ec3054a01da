"""Local Unix stream sockets for the autonomy software and for health queries, without blocking the event loop.

`JsonLineServer` broadcasts JSON lines (navigation fixes, ranges) to every connected client and collects the JSON
lines clients send (e.g. `{"depth_m": 51.2}` from the depth sensor). A slow client whose buffer passes
`max_buffer_bytes` is dropped rather than allowed to stall the daemon. A line that is not a JSON object (or a partial
line past `max_line_bytes`) is counted in `bad_lines`, handed to `on_bad_line(reason, line)` if given, and skipped:
the client stays connected. `StatusServer` answers each connection with one JSON health report and closes it
(`vo onboard --status SOCKET` reads it).

The daemon's lines on the navigation socket (app.py `_on_range`), one JSON object each:
- ``{"type": "range", ...}`` for every travel time: request, beacon, t_s (the TOA, modem UTC in POSIX s), tx_utc_s,
  owtt_s, range_m (horizontal), group_velocity_mps, criterion, bounces, fallback and reason (null unless the budget
  or the ray tables failed), latency_s, profile_hash, nav_outcome;
- ``{"type": "nav", ...}`` after every range once the filter has a fix: t_s (that range's TOA), x_m and y_m (east and
  north of the camp), vx_mps, vy_mps, depth_m (the depth in use), sigma_h_m (DRMS, the square root of
  covariance[0][0] + covariance[1][1]), covariance (4 x 4 over [x, y, vx, vy] in m and m/s), outcome, beacon.
Clients may send ``{"depth_m": 51.2}`` (used when ``[navigation] depth_source = "socket"``, 0 m to the bottom depth)
and the vehicle's dead-reckoning velocity ``{"t_s": ..., "vx_mps": 1.49, "vy_mps": 0.02, "sigma_mps": 0.05}`` (m/s
east and north, t_s in modem UTC, default: now; used when ``velocity_source = "socket"``; app.py `_on_velocity`).
"""

from __future__ import annotations

import json
import os
import socket
from collections.abc import Callable
from pathlib import Path

from .errors import DaemonError
from .instance import check_socket_free
from .jsonlog import jsonable

__all__ = ["JsonLineServer", "StatusServer", "StatusReplyError", "query_status"]


def _listen(path: Path) -> tuple[socket.socket, int]:
    """A listening socket at `path` and the inode it was bound to. A socket file nobody answers on (a crashed run's)
    is replaced; one a live process listens on raises `InstanceError` and is left alone."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    check_socket_free(path)
    if path.exists() or path.is_symlink():
        path.unlink()
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.bind(str(path))
    sock.listen(8)
    sock.setblocking(False)
    return sock, os.stat(path).st_ino


def _unlink_if_ours(path: Path, inode: int) -> None:
    """Remove the socket file only if it is still the one we bound: never another process's."""
    try:
        if os.stat(path).st_ino == inode:
            os.unlink(path)
    except OSError:
        pass


class JsonLineServer:
    def __init__(self, path: Path, max_buffer_bytes: int = 1 << 20, max_line_bytes: int = 4096,
                 on_bad_line: Callable[[str, bytes], None] | None = None):
        self.path = Path(path)
        self.sock, self._inode = _listen(self.path)
        self.max_buffer_bytes, self.max_line_bytes = max_buffer_bytes, max_line_bytes
        self.on_bad_line = on_bad_line
        self.clients: dict[socket.socket, dict] = {}
        self.dropped_clients = 0  # too slow to read: dropped by us
        self.closed_clients = 0  # went away (closed the connection, or it failed)
        self.bad_lines = 0

    def stats(self) -> dict:
        """Counters for the health report."""
        return {"clients": len(self.clients), "closed_clients": self.closed_clients,
                "dropped_clients": self.dropped_clients, "bad_lines": self.bad_lines}

    def _bad_line(self, reason: str, line: bytes) -> None:
        self.bad_lines += 1
        if self.on_bad_line is not None:
            self.on_bad_line(reason, line)

    def fileno(self) -> int:
        return self.sock.fileno()

    def readers(self) -> list:
        """Objects the event loop should select on for reading (the listener and every client)."""
        return [self.sock, *self.clients]

    def writers(self) -> list:
        return [c for c, s in self.clients.items() if s["out"]]

    def on_readable(self, sock) -> list[dict]:
        """Accept or read; returns the JSON objects clients sent (malformed lines are counted and skipped)."""
        if sock is self.sock:
            try:
                client, _ = self.sock.accept()
            except OSError:
                return []
            client.setblocking(False)
            self.clients[client] = {"in": b"", "out": b""}
            return []
        state = self.clients.get(sock)
        if state is None:
            return []
        try:
            data = sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError:
            data = b""
        if not data:
            self._drop(sock)
            return []
        state["in"] += data
        messages = []
        *lines, state["in"] = state["in"].split(b"\n")
        if len(state["in"]) > self.max_line_bytes:
            self._bad_line(f"line longer than {self.max_line_bytes} bytes", state["in"])
            state["in"] = b""
        for line in lines:
            if not line.strip():
                continue
            if len(line) > self.max_line_bytes:  # a whole line in one read is held to the same limit as a partial one
                self._bad_line(f"line longer than {self.max_line_bytes} bytes", line)
                continue
            try:
                obj = json.loads(line)
            except (ValueError, UnicodeDecodeError, RecursionError) as exc:
                # RecursionError: a line of a thousand "[" is short, and json gives up nesting it
                self._bad_line(f"not JSON ({type(exc).__name__}: {exc})", line)
                continue
            if isinstance(obj, dict):
                messages.append(obj)
            else:
                self._bad_line(f"a JSON {type(obj).__name__}, not an object", line)
        return messages

    def on_writable(self, sock) -> None:
        state = self.clients.get(sock)
        if state is None or not state["out"]:
            return
        try:
            sent = sock.send(state["out"])
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop(sock)
            return
        state["out"] = state["out"][sent:]

    def broadcast(self, record: dict) -> None:
        line = (json.dumps(jsonable(record), separators=(",", ":")) + "\n").encode()
        for sock, state in list(self.clients.items()):
            if len(state["out"]) + len(line) > self.max_buffer_bytes:
                self._drop(sock, slow=True)
                continue
            state["out"] += line
            self.on_writable(sock)

    def _drop(self, sock, slow: bool = False) -> None:
        if self.clients.pop(sock, None) is not None:
            if slow:
                self.dropped_clients += 1
            else:
                self.closed_clients += 1
        try:
            sock.close()
        except OSError:
            pass

    def close(self) -> None:
        for sock in list(self.clients):
            self._drop(sock)
        self.sock.close()
        _unlink_if_ours(self.path, self._inode)


class StatusServer:
    """Each connection gets `report()` as one JSON line, then the socket is closed."""

    def __init__(self, path: Path, report):
        self.path, self.report = Path(path), report
        self.sock, self._inode = _listen(self.path)

    def fileno(self) -> int:
        return self.sock.fileno()

    def on_readable(self) -> None:
        try:
            client, _ = self.sock.accept()
        except OSError:
            return
        try:
            client.settimeout(0.5)
            client.sendall((json.dumps(jsonable(self.report()), separators=(",", ":")) + "\n").encode())
        except OSError:
            pass
        finally:
            client.close()

    def close(self) -> None:
        self.sock.close()
        _unlink_if_ours(self.path, self._inode)


class StatusReplyError(DaemonError, ValueError):
    """What came back on a status socket is no health report (another program listens there, or it was cut)."""


def query_status(path: Path, timeout_s: float = 2.0) -> dict:
    """Read one health report from a daemon's status socket; `StatusReplyError` if the answer is no JSON object."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.settimeout(timeout_s)
        sock.connect(str(path))
        data = b""
        while not data.endswith(b"\n"):
            chunk = sock.recv(65536)
            if not chunk:
                break
            data += chunk
    try:
        report = json.loads(data)
    except (ValueError, UnicodeDecodeError) as exc:
        raise StatusReplyError(f"{path}: the answer is not a health report ({len(data)} bytes, not JSON: {exc})") from None
    if not isinstance(report, dict):
        raise StatusReplyError(f"{path}: the answer is a JSON {type(report).__name__}, not a health report")
    return report
