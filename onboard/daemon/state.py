"""The applied environment and where it lives: `EnvironmentState` (which EOF set, weights, base offsets, the replay
mark), its file (`StateStore`: written atomically, HMAC'd with the key, a previous copy kept), the EOF sets on disk
(`load_eof_sets`) and the weights the vehicle accepts (`weight_bounds`). `EnvironmentKeeper` (keeper.py) changes it."""

from __future__ import annotations

import hashlib
import hmac
import json
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType


from ..ocean import VirtualOcean, weights_hash16
from onboard.acoustics.errors import AcousticsError
from onboard.acoustics.vofile import EofSet, is_other_netcdf, read_vo_file
from .errors import DaemonError

__all__ = [
    "ACK_RESULTS",
    "COMMAND_MESSAGES",
    "WEIGHT_RESOLUTION_MPS",
    "OFFSET_RESOLUTION_MPS",
    "SEQUENCE_MODULUS",
    "StateError",
    "StateFileError",
    "StateResumeError",
    "BAD_STATE_POLICIES",
    "EofSetDirectoryError",
    "EnvironmentState",
    "StateStore",
    "weights_hash16",
    "sequence_is_newer",
    "weight_bounds",
    "load_eof_sets",
]

log = logging.getLogger(__name__)

ACK_RESULTS = ("ACCEPTED", "UNKNOWN_SET", "STALE_SEQUENCE", "OUT_OF_BOUNDS", "BAD_AUTHENTICATION", "MALFORMED",
               "UNSUPPORTED", "BUSY")  # the Ack.result enum of codec/messages/environment.toml, in its order
COMMAND_MESSAGES = ("EnvironmentSelect", "EnvironmentUpdate", "EnvironmentBaseOffset")
WEIGHT_RESOLUTION_MPS = 0.001  # EofWeight.weight on the wire; tests check it against the schema
OFFSET_RESOLUTION_MPS = 0.01  # LevelOffset.offset on the wire
SEQUENCE_MODULUS = 256  # the 8-bit `sequence` field
BAD_STATE_POLICIES = ("refuse", "previous", "config")  # what to start from when the saved state fails its check
DEFAULT_KDE_MARGIN = 0.1  # fraction of each EOF's KDE grid width allowed beyond either end (see weight_bounds)


class StateError(DaemonError):
    """Root of the environment-state errors."""


class StateFileError(StateError):
    """A saved state file is unreadable or corrupt; `path` names it and `problem` says why."""

    def __init__(self, path: Path | str, problem: str):
        super().__init__(f"{path}: {problem}")
        self.path = Path(path)
        self.problem = problem


class StateResumeError(StateError):
    """The saved state failed its check and the configuration (``bad_state = "refuse"``) does not allow starting
    from anything else; the message names the file, the problem and the choices."""


class EofSetDirectoryError(StateError):
    """The VO directory is missing, or two of its files hold the same EOF set."""


# ---------------------------------------------------------------------------------------------------- the state

def _quantum(value: float, resolution: float) -> int:
    """The wire code of `value` at `resolution`, rounded half up as the codec does (codec/bits/fields.py)."""
    return int(math.floor(value * (1.0 / resolution) + 0.5))


def _quantise(value: float, resolution: float) -> float:
    return _quantum(value, resolution) / (1.0 / resolution)


def ocean_of(state: EnvironmentState, eof_set: EofSet, bottom_depth_m: float, interpolation: str) -> VirtualOcean:
    """The Virtual Ocean an environment state describes (its set, its base offsets, its weights, over a flat bottom).

    A state always has weights, and they may sit on top of base offsets (an EnvironmentUpdate after an
    EnvironmentBaseOffset keeps the offsets, see `EnvironmentKeeper._apply`). `VirtualOcean.from_eof_set` takes
    weights or a base offset, not both, so the offset base is built first and then weighted (`with_weights` keeps it).
    """
    base = VirtualOcean.from_eof_set(eof_set, None, bottom_depth_m, interpolation,
                                     base_offset=dict(state.base_offsets) or None)
    return base.with_weights(state.weights)


def sequence_is_newer(sequence: int, last: int | None, modulus: int = SEQUENCE_MODULUS) -> bool:
    """RFC 1982 serial arithmetic, as `codec.bits.auth.ReplayGuard`: newer if 1 <= (s - last) mod m < m/2."""
    if last is None:
        return True
    ahead = (int(sequence) - int(last)) % modulus
    return 0 < ahead < modulus // 2


@dataclass(frozen=True)
class EnvironmentState:
    """The environment the vehicle runs. `sequence` is None until a command has been applied (any is then newer).

    `weights` are m/s, one per EOF of the set, quantised to the wire's 0.001 m/s; `base_offsets` maps a 0-based
    depth level of the set to an offset in m/s (0.01 m/s), empty for the file's own baseval. `changed_at_s` is the
    UTC time (s since the epoch) of the change, `changed_by` what made it ("config" or the message name) and
    `command_digest` identifies the applied command so that its retransmission can be re-acknowledged;
    (`command_time_s`, `sequence`) is the replay mark, None until a command has been applied.
    """

    eof_set_id: int
    weights: tuple[float, ...]
    base_offsets: MappingProxyType = field(default_factory=lambda: MappingProxyType({}))
    sequence: int | None = None
    changed_at_s: float = 0.0
    changed_by: str = "config"
    command_digest: str = ""
    command_time_s: float | None = None  # the applied command's own issue time (modem UTC): the replay mark's time

    def __post_init__(self) -> None:
        weights = tuple(_quantise(float(w), WEIGHT_RESOLUTION_MPS) for w in self.weights)
        if not all(math.isfinite(w) for w in weights):
            raise StateError(f"weights must be finite, got {list(self.weights)}")
        offsets = {int(k): _quantise(float(v), OFFSET_RESOLUTION_MPS) for k, v in dict(self.base_offsets).items()}
        if self.sequence is not None and not 0 <= int(self.sequence) < SEQUENCE_MODULUS:
            raise StateError(f"sequence must be in 0..{SEQUENCE_MODULUS - 1}, got {self.sequence}")
        if not 0 <= int(self.eof_set_id) < 2**32:
            raise StateError(f"eof_set_id must be a 32-bit number, got {self.eof_set_id}")
        object.__setattr__(self, "eof_set_id", int(self.eof_set_id))
        object.__setattr__(self, "weights", weights)
        object.__setattr__(self, "base_offsets", MappingProxyType(dict(sorted(offsets.items()))))
        object.__setattr__(self, "sequence", None if self.sequence is None else int(self.sequence))
        if self.command_time_s is not None:
            if not math.isfinite(float(self.command_time_s)):
                raise StateError(f"command_time_s must be finite, got {self.command_time_s}")
            object.__setattr__(self, "command_time_s", float(self.command_time_s))

    @property
    def weights_hash(self) -> int:
        return weights_hash16(self.eof_set_id, self.weights, self.base_offsets)

    def to_json(self) -> dict:
        return {"eof_set_id": self.eof_set_id, "weights": list(self.weights),
                "base_offsets": [[level, offset] for level, offset in self.base_offsets.items()],
                "sequence": self.sequence, "changed_at_s": self.changed_at_s, "changed_by": self.changed_by,
                "command_digest": self.command_digest, "command_time_s": self.command_time_s}

    @classmethod
    def from_json(cls, data: dict) -> "EnvironmentState":
        return cls(eof_set_id=data["eof_set_id"], weights=tuple(data["weights"]),
                   base_offsets={int(level): offset for level, offset in data["base_offsets"]},
                   sequence=data["sequence"], changed_at_s=float(data["changed_at_s"]),
                   changed_by=str(data["changed_by"]), command_digest=str(data["command_digest"]),
                   command_time_s=data.get("command_time_s"))

    def describe(self) -> str:
        seq = "-" if self.sequence is None else str(self.sequence)
        offsets = f", {len(self.base_offsets)} base offsets" if self.base_offsets else ""
        return (f"set 0x{self.eof_set_id:08x} weights [{', '.join(f'{w:.3f}' for w in self.weights)}]{offsets},"
                f" sequence {seq}, hash 0x{self.weights_hash:04x}")


# ---------------------------------------------------------------------------------------------------- the file

_FORMAT = "virtual-ocean environment state"
_FORMAT_VERSION = 1


def _fsync_directory(directory: Path) -> None:
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class StateStore:
    """The state on disk: ``environment.json`` in `directory`, with ``environment.prev.json`` the copy before it.

    `save` is atomic: the new content goes to a temp file that is flushed and fsynced, renamed over the old one,
    and the directory is fsynced, so after a crash the file holds the old state or the new one, never a mix.
    Before that, the current good file is copied (atomically too) to the previous copy.

    Integrity: with a `key` (the one that authenticates commands) each file carries an HMAC-SHA256 of its state, so
    nobody with write access to the disk but without the key can plant a state; without a key, a SHA-256 (which
    catches corruption, not tampering). A file is only good if it carries the kind of check the store expects.
    `load` never falls back on its own: a current file that fails its check raises, and the keeper decides
    (``[environment] bad_state``) whether the previous copy (`load_previous`) or the configuration is used instead.
    """

    FILE_NAME = "environment.json"
    PREVIOUS_NAME = "environment.prev.json"

    def __init__(self, directory: Path | str, key: bytes | None = None):
        self.directory = Path(directory)
        self.path = self.directory / self.FILE_NAME
        self.previous_path = self.directory / self.PREVIOUS_NAME
        self.key = key

    def _check_value(self, body) -> tuple[str, str]:
        """(name, value) of the check this store writes and requires for a state body."""
        canonical = json.dumps(body, sort_keys=True).encode()
        if self.key is not None:
            return "hmac_sha256", hmac.new(self.key, canonical, hashlib.sha256).hexdigest()
        return "sha256", hashlib.sha256(canonical).hexdigest()

    def _encode(self, state: EnvironmentState) -> bytes:
        body = state.to_json()
        name, value = self._check_value(body)
        return (json.dumps({"format": _FORMAT, "version": _FORMAT_VERSION, "state": body, name: value},
                           indent=1) + "\n").encode()

    def _decode(self, path: Path, data: bytes) -> EnvironmentState:
        try:
            document = json.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise StateFileError(path, f"not valid JSON ({exc}); {len(data)} bytes") from None
        if not isinstance(document, dict) or document.get("format") != _FORMAT:
            raise StateFileError(path, f"not a {_FORMAT} file")
        if document.get("version") != _FORMAT_VERSION:
            raise StateFileError(path, f"format version {document.get('version')!r}, this software reads {_FORMAT_VERSION}")
        body = document.get("state")
        name, value = self._check_value(body)
        if name not in document:
            has = "an HMAC (written with a key)" if "hmac_sha256" in document else "only an unkeyed SHA-256"
            want = "the configured key's HMAC" if self.key is not None else "a SHA-256, and no key is configured"
            raise StateFileError(path, f"carries {has}; this daemon requires {want}")
        if not hmac.compare_digest(str(document[name]), value):
            raise StateFileError(path, "HMAC does not match its content (tampered, corrupt, or written with another key)"
                                 if self.key is not None else "checksum does not match its content (corrupt)")
        try:
            return EnvironmentState.from_json(body)
        except (KeyError, TypeError, ValueError, AttributeError, StateError) as exc:
            raise StateFileError(path, f"state content is invalid ({type(exc).__name__}: {exc})") from None

    def _read(self, path: Path) -> EnvironmentState | None:
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            return None
        except OSError as exc:
            raise StateFileError(path, f"cannot be read ({exc})") from None
        return self._decode(path, data)

    def load(self) -> EnvironmentState | None:
        """The saved state; None if nothing was ever saved. Raises `StateFileError` if the current file fails its
        check, or is missing while a previous copy exists (save never removes it: someone did)."""
        state = self._read(self.path)
        if state is None and self.previous_path.exists():
            raise StateFileError(self.path, f"missing, while the previous copy {self.previous_path.name} exists")
        return state

    def load_previous(self) -> EnvironmentState | None:
        """The copy saved before the current one; None if there is none. Raises `StateFileError` if it is bad."""
        return self._read(self.previous_path)

    def _write_atomic(self, path: Path, data: bytes) -> None:
        temp = path.with_name(path.name + ".tmp")
        with open(temp, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temp, path)
        _fsync_directory(self.directory)

    def save(self, state: EnvironmentState) -> None:
        """Write `state` durably (see the class docstring). Raises OSError if the disk refuses."""
        self.directory.mkdir(parents=True, exist_ok=True)
        try:
            current = self.path.read_bytes()
            self._decode(self.path, current)
        except (OSError, StateFileError):
            current = None  # nothing good to keep: leave the previous copy as it is
        if current is not None:
            self._write_atomic(self.previous_path, current)
        self._write_atomic(self.path, self._encode(state))


# ---------------------------------------------------------------------------------------------------- VO files

def load_eof_sets(directory: Path | str) -> dict[int, EofSet]:
    """Every VO file (``*.nc``) in `directory`, keyed by EOF-set id.

    A file that cannot be read is logged with its error and skipped (the others still serve); two files with
    the same set id are an `EofSetDirectoryError` naming both, because a command could not say which it means.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise EofSetDirectoryError(f"{directory}: VO directory does not exist")
    sets: dict[int, EofSet] = {}
    paths: dict[int, Path] = {}
    for path in sorted(directory.glob("*.nc")):
        try:
            eof_set = read_vo_file(path)
        except AcousticsError as exc:
            if is_other_netcdf(path):
                log.info("%s is not a VO file (none of its variables): ignored", path,
                         extra={"event": "vo_file_ignored", "path": str(path)})
                continue
            log.error("skipping VO file %s: %s", path, exc, extra={"event": "vo_file_skipped", "path": str(path)})
            continue
        set_id = eof_set.set_id
        if set_id in sets:
            raise EofSetDirectoryError(f"{paths[set_id]} and {path} hold the same EOF set 0x{set_id:08x}")
        sets[set_id] = eof_set
        paths[set_id] = path
        log.info("loaded VO file %s: set 0x%08x, %d EOFs on %d levels", path, set_id, eof_set.num_eofs,
                 eof_set.num_depth, extra={"event": "vo_file_loaded", "path": str(path), "eof_set_id": set_id})
    return sets


def weight_bounds(eof_set: EofSet, kde_margin: float = DEFAULT_KDE_MARGIN) -> list[tuple[float, float]]:
    """Allowed (low, high) weight per EOF, m/s: the KDE evaluation grid [x_1, x_m] widened on each side by
    `kde_margin` times its width. The grid already reaches a few kernel bandwidths past the training weights
    (virtual-ocean digest: ksdensity defaults), so the default 0.1 admits weights a little beyond anything the
    set was trained on (ICEX20 EOF 2: -15.2..+20.6 m/s) and refuses the ones that are not an ocean."""
    bounds = []
    for k in range(eof_set.num_eofs):
        low, high = float(eof_set.kde_weight_mps[k, 0]), float(eof_set.kde_weight_mps[k, -1])
        pad = kde_margin * (high - low)
        bounds.append((low - pad, high + pad))
    return bounds


# ---------------------------------------------------------------------------------------------------- decisions
