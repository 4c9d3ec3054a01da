"""The shared authentication key file (of `auth.py`), read the same way by the vehicle daemon and the topside console.

The file holds the raw key bytes, or the key as hex text (what `secrets.token_hex(32)` writes); surrounding
whitespace is ignored. A key shorter than 16 bytes is refused: a truncated HMAC is only as strong as its key. So is
a file that its group or other users may read or write (it must be mode 0600 or 0400, as ssh insists for its keys):
anyone who can read it can sign commands, anyone who can write it can swap it. `write_key` makes such a file.
"""

from __future__ import annotations

import os
import secrets
import stat
from pathlib import Path

from ..errors import WireError

__all__ = ["KeyFileError", "read_key", "write_key", "MIN_KEY_BYTES"]

MIN_KEY_BYTES = 16


class KeyFileError(WireError):
    """The key file is missing, unreadable or too short; names the file."""

    def __init__(self, path, problem: str):
        super().__init__(f"{path}: {problem}")
        self.path, self.problem = str(path), problem


def read_key(path: str | Path) -> bytes:
    """The key in the file at `path` (raw bytes, or hex text): `KeyFileError` naming the file if it cannot be
    read, is readable or writable by group or others, or is shorter than `MIN_KEY_BYTES`."""
    try:
        with open(path, "rb") as handle:
            mode = os.fstat(handle.fileno()).st_mode
            raw = handle.read()
    except OSError as exc:
        raise KeyFileError(path, f"cannot read the key file ({exc.strerror})") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise KeyFileError(path, f"the key file is open to other users (mode {stat.S_IMODE(mode):04o}): chmod 600 {path}")
    text = raw.strip()
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = text
    if len(key) < MIN_KEY_BYTES:
        raise KeyFileError(path, f"an authentication key needs at least {MIN_KEY_BYTES} bytes, this one has {len(key)}")
    return key


def write_key(path: str | Path, key_bytes: int = 32) -> bytes:
    """A new random key as hex text in a new file only its owner can read (mode 0600); returns the key."""
    key = secrets.token_bytes(key_bytes)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as handle:
        handle.write(key.hex() + "\n")
    return key
