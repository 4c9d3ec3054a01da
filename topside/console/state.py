"""What the console keeps across restarts: the next outgoing sequence number, in a small JSON file.

The vehicle rejects an environment message whose sequence is not ahead of the last one it applied (serial-number
arithmetic over 8 bits, RFC 1982), so a console restart must not start again at 0. The number is written (temp
file, fsync, rename) before the message that uses it leaves, so a crash can skip a number but never reuse one.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from .errors import SequenceFileError

SEQUENCE_MODULUS = 256  # the messages' 8-bit `sequence` field (codec/messages/environment.toml)


def default_state_dir() -> Path:
    """$VO_STATE_DIR, else $XDG_STATE_HOME/virtual-ocean, else ~/.local/state/virtual-ocean."""
    if os.environ.get("VO_STATE_DIR"):
        return Path(os.environ["VO_STATE_DIR"])
    base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(base) / "virtual-ocean"


def is_ahead(candidate: int, last: int, modulus: int = SEQUENCE_MODULUS) -> bool:
    """True when `candidate` is after `last` in serial-number arithmetic (what the vehicle's guard accepts)."""
    ahead = (candidate - last) % modulus
    return 0 < ahead < modulus // 2


class SequenceStore:
    """The next sequence number for outgoing environment messages (one counter for all three kinds, so it also
    satisfies a vehicle that compares across kinds)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.next_sequence = self._load()

    def _load(self) -> int:
        if not self.path.exists():
            return 1
        try:
            value = json.loads(self.path.read_text())["next_sequence"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise SequenceFileError(f"{self.path}: cannot read the outgoing sequence number ({exc}); fix or delete it"
                                 " (the vehicle's VehicleStatus then tells the console its last sequence)") from None
        if not isinstance(value, int) or not 0 <= value < SEQUENCE_MODULUS:
            raise SequenceFileError(f"{self.path}: next_sequence must be an integer in 0..{SEQUENCE_MODULUS - 1}, got {value!r}")
        return value

    def _save(self) -> None:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=".sequence-")
            with os.fdopen(fd, "w") as handle:
                json.dump({"next_sequence": self.next_sequence}, handle)
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(tmp, self.path)
        except OSError as exc:
            raise SequenceFileError(f"{self.path}: cannot write the outgoing sequence number: {exc}") from None

    def allocate(self) -> int:
        """Take the next number for a message about to be sent; persisted before it is returned."""
        sequence = self.next_sequence
        self.next_sequence = (sequence + 1) % SEQUENCE_MODULUS
        self._save()
        return sequence

    def observe_vehicle(self, last_applied: int) -> bool:
        """The vehicle reported `last_applied`; move ahead of it if needed (e.g. a lost state file). True if moved."""
        if is_ahead(self.next_sequence, last_applied):
            return False
        self.next_sequence = (last_applied + 1) % SEQUENCE_MODULUS
        self._save()
        return True
