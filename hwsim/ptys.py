"""Pseudo-terminals for the virtual modems (Python's `pty`, no socat).

Each node gets a pty whose slave device is what a client opens with pyserial; a symlink named after the node
(in the run folder) always points at the current device, also after a fault reopens the pty. The simulator
keeps its own handle on the slave side, so a client may close and reopen the port at will: output written while no
client is attached waits in the pty (and in a bounded queue behind it) and is read by the next client.
"""

from __future__ import annotations

import collections
import errno
import os
import tty
from pathlib import Path

MAX_QUEUED_BYTES = 256 * 1024


class PtyPort:
    def __init__(self, name: str, link_dir: Path):
        self.name = name
        self.link = Path(link_dir) / name
        self.master = self.slave = -1
        self.device = ""
        self.outbox: collections.deque[bytes] = collections.deque()
        self.queued = 0
        self.dropped_bytes = 0
        self.stalled = False
        self.open()

    def open(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.device = os.ttyname(self.slave)
        if self.link.is_symlink() or self.link.exists():
            self.link.unlink()
        self.link.symlink_to(self.device)

    def close(self) -> None:
        for fd in (self.master, self.slave):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.master = self.slave = -1

    def reopen(self) -> None:
        """Close the pty and open a new one (clients see the port vanish and must reopen the link)."""
        self.close()
        self.outbox.clear()
        self.queued = 0
        self.open()

    def remove(self) -> None:
        self.close()
        if self.link.is_symlink():
            self.link.unlink()

    def read(self) -> bytes:
        if self.stalled or self.master < 0:
            return b""
        try:
            return os.read(self.master, 4096)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno == errno.EIO:  # no slave open: cannot happen while we hold one, but be safe
                return b""
            raise

    def write(self, data: bytes) -> None:
        self.outbox.append(data)
        self.queued += len(data)
        while self.queued > MAX_QUEUED_BYTES and self.outbox:
            dropped = self.outbox.popleft()
            self.queued -= len(dropped)
            self.dropped_bytes += len(dropped)
        self.flush()

    def flush(self) -> None:
        while self.outbox and not self.stalled and self.master >= 0:
            chunk = self.outbox[0]
            try:
                written = os.write(self.master, chunk)
            except BlockingIOError:
                return
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EAGAIN):
                    return
                raise
            self.queued -= written
            if written < len(chunk):
                self.outbox[0] = chunk[written:]
                return
            self.outbox.popleft()
