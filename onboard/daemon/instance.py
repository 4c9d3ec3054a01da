"""One daemon per vehicle: an exclusive lock on the state folder, the modem's device and the sockets, taken at start.

Two daemons on one state folder would each apply commands and overwrite the other's state; two on one modem would
steal each other's lines. The state folder's lock is an `flock` on ``daemon.lock`` in it, which also holds the
holder's PID; the kernel drops it when the process dies, however it dies, so a stale lock file never blocks a
restart. The device's lock is the `flock` pyserial takes when it opens a port exclusively: when it is refused, the
holder's PID comes from ``/proc/locks``. A Unix socket path that answers a connection belongs to a live process and
is never taken over or removed.
"""

from __future__ import annotations

import errno
import fcntl
import os
import socket
from pathlib import Path

from .errors import DaemonError

__all__ = ["InstanceError", "StateDirLock", "check_socket_free"]

LOCK_NAME = "daemon.lock"


class InstanceError(DaemonError):
    """Another process holds what this daemon needs; names the resource and, where known, the holder's PID."""

    def __init__(self, resource: str | Path, problem: str, holder_pid: int | None = None):
        who = f" (PID {holder_pid})" if holder_pid is not None else ""
        super().__init__(f"{resource}: {problem}{who}")
        self.resource, self.problem, self.holder_pid = str(resource), problem, holder_pid


class StateDirLock:
    """Holds ``daemon.lock`` in the state folder for the life of the process (or until `release`)."""

    def __init__(self, state_dir: Path | str):
        self.path = Path(state_dir) / LOCK_NAME
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = _pid_in(fd)
            os.close(fd)
            if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
                raise InstanceError(self.path.parent, "another vo onboard uses this state folder", holder) from None
            raise
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd: int | None = fd

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing drops the flock; the file stays, harmless without it
            self._fd = None


def _pid_in(fd: int) -> int | None:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
        return int(text) if text.isdigit() else None
    except OSError:
        return None


def check_socket_free(path: Path | str) -> None:
    """Raise `InstanceError` if a process listens on the Unix socket `path`; a dead socket file is left for the
    caller to replace."""
    path = Path(path)
    if not (path.exists() or path.is_symlink()):
        return
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    probe.settimeout(0.5)
    try:
        probe.connect(str(path))
    except OSError:
        return  # refused or not a socket: nobody answers
    finally:
        probe.close()
    raise InstanceError(path, "another process listens on this socket")
