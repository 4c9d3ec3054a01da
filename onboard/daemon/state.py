"""The applied environment: which EOF set, which weights, which base offsets, and how the vehicle changes them.

Walk (architecture.md, path 2): the session hands an environment command frame to `EnvironmentKeeper.handle`
(or `handle_frame`), which validates it, persists the new state atomically and only then returns a `Decision`
whose `ack_values` the caller encodes as the `Ack`. A rejected command leaves both the state and the file alone.

Validation order (the first failure is the Ack's result):
  1. UNSUPPORTED          the message is not EnvironmentSelect / EnvironmentUpdate / EnvironmentBaseOffset;
  2. BAD_AUTHENTICATION   a key is configured and the frame's HMAC tag is missing or wrong;
  3. MALFORMED            the frame does not decode, disagrees with the given values, or repeats an EOF / level;
  4. UNKNOWN_SET          the EOF-set id names no loaded VO file;
  5. STALE_SEQUENCE       the command's issue time is outside `command_window_s` of the vehicle's clock, or its
                          (time, sequence) is not after the last accepted command's (the replay mark), or it was
                          issued before this daemon started while no replay mark survived (`not_before_s`);
  6. OUT_OF_BOUNDS        an EOF index or level is not in the set, or a weight lies outside the KDE support
                          widened by `kde_margin` (see `weight_bounds`);
  7. BUSY                 the new state could not be written (disk error): nothing changed, the sender may retry;
  8. ACCEPTED             written to disk, then returned.

Replay protection: one mark for the three commands, the (issue time, sequence) of the last accepted one: they all
change the same state, so a command must be newer than the last applied one whatever its type. Newer means a later
issue time, or the same second and a later sequence (RFC 1982 on 8 bits). The time decides because the 8-bit
sequence alone repeats: 128 commands on, an old frame would be "newer" again. The tag binds the full issue time
(codec/bits/auth.py), so an old frame cannot pass as a new one by re-expanding its time of day. The mark is saved
with the state. Until a command is accepted, the mark's time is the daemon's first start (`set_not_before`, saved
too); when no mark survives (the state files lost) the new start stands in for it, so a recording made before it is
refused. A retransmission of exactly the applied command (same
sequence, same content) is re-acknowledged ACCEPTED with `changed=False`, because its first Ack may have been lost
in the water.

Authentication: decode command frames with a Codec *without* an authenticator (`decode_one`: the tag follows
the message), or give the raw frame to `handle_frame`. The keeper checks the tag itself and keeps the sequence,
so a stale command gets its own STALE_SEQUENCE Ack instead of dying in the codec's in-memory replay guard.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import logging
import math
import os
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path
from types import MappingProxyType

from codec.bits import Authenticator, Codec
from codec.errors import CodecError
from codec.messages import load_project_messages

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
    "Decision",
    "EnvironmentKeeper",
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

@dataclass(frozen=True)
class Decision:
    """What the keeper did with one command. `ack_values` are ready for ``Codec.encode("Ack", ...)``."""

    result: str
    state: EnvironmentState
    changed: bool
    reason: str
    ack_values: dict
    message_name: str = ""

    @property
    def accepted(self) -> bool:
        return self.result == "ACCEPTED"


class _Reject(Exception):
    def __init__(self, result: str, reason: str):
        super().__init__(reason)
        self.result = result
        self.reason = reason


def _digest(message_name: str, values: dict) -> str:
    """Identifies a command by its content (the time field excluded: it is time of day, re-expanded on decode)."""
    content = {k: v for k, v in values.items() if k != "time"}
    return hashlib.sha256(json.dumps([message_name, content], sort_keys=True).encode()).hexdigest()[:16]


class EnvironmentKeeper:
    """Validates environment commands, applies them, persists the result before returning the decision.

    `eof_sets` maps set id to EofSet (see `load_eof_sets`); `store` is a `StateStore`; `authenticator` is the
    configured key (None: commands need no tag); `initial` is the state from the configuration, used when the
    store holds nothing (if None and exactly one set is loaded: that set with zero weights).
    """

    def __init__(self, eof_sets: dict[int, EofSet], store: StateStore, authenticator: Authenticator | None = None,
                 kde_margin: float = DEFAULT_KDE_MARGIN, initial: EnvironmentState | None = None,
                 bad_state: str = "refuse", command_window_s: float | None = None):
        if not eof_sets:
            raise StateError("no EOF sets loaded: the keeper has no environment to keep")
        if not (math.isfinite(kde_margin) and kde_margin >= 0):
            raise StateError(f"kde_margin must be a finite fraction >= 0, got {kde_margin}")
        if bad_state not in BAD_STATE_POLICIES:
            raise StateError(f"bad_state must be one of {BAD_STATE_POLICIES}, got {bad_state!r}")
        if command_window_s is not None and not (math.isfinite(command_window_s) and command_window_s > 0):
            raise StateError(f"command_window_s must be a finite number of seconds > 0, got {command_window_s}")
        self.eof_sets = dict(eof_sets)
        self.store = store
        self.authenticator = authenticator
        self.kde_margin = kde_margin
        self.bad_state = bad_state
        self.command_window_s = command_window_s
        self.codec = Codec(load_project_messages())  # no authenticator: the keeper checks tags itself
        self.resume_problem: str = ""  # why the saved state could not be resumed as is (empty if it was)
        self.state_source: str = ""  # which state the keeper started from, and why
        # Commands issued before this instant are refused while no replay mark exists (see the module docstring).
        self.not_before_s: float | None = None
        self.state = self._starting_state(initial)

    # -- start-up

    def _starting_state(self, initial: EnvironmentState | None) -> EnvironmentState:
        if initial is not None:
            self._check_consistent(initial, "initial state")
        elif len(self.eof_sets) == 1:
            (set_id, eof_set), = self.eof_sets.items()
            initial = EnvironmentState(set_id, (0.0,) * eof_set.num_eofs)
        try:
            saved = self.store.load()
            if saved is not None:
                self._check_consistent(saved, f"saved state {self.store.path}")
        except StateError as exc:  # StateFileError included
            return self._after_bad_state(str(exc), initial)
        if saved is not None:
            self.state_source = f"saved state {self.store.path}"
            log.info("resumed environment from %s: %s", self.store.path, saved.describe(),
                     extra={"event": "state_resumed", **saved.to_json()})
            return saved
        if initial is None:
            raise StateError(f"no saved state in {self.store.directory} and no initial state given, with"
                             f" {len(self.eof_sets)} EOF sets loaded: cannot choose one")
        self.state_source = "configuration (no saved state)"
        log.info("starting environment: %s", initial.describe(), extra={"event": "state_initial", **initial.to_json()})
        return initial

    def _after_bad_state(self, problem: str, initial: EnvironmentState | None) -> EnvironmentState:
        """The saved state failed its check: refuse, or take what `bad_state` names, loudly (never silently)."""
        self.resume_problem = problem
        previous = self.store.previous_path
        if self.bad_state == "previous":
            try:
                state = self.store.load_previous()
                if state is not None:
                    self._check_consistent(state, f"previous copy {previous}")
            except StateError as exc:
                raise StateResumeError(f"cannot resume the environment: {problem}; and the previous copy is"
                                       f" unusable too: {exc}") from None
            if state is None:
                raise StateResumeError(f"cannot resume the environment: {problem}; and there is no previous copy"
                                       f" {previous}")
            self.state_source = f"previous copy {previous}, because {problem}"
        elif self.bad_state == "config" and initial is not None:
            state = initial
            self.state_source = f"configuration, because {problem}"
        else:
            raise StateResumeError(
                f"cannot resume the environment: {problem}. Nothing was started from it. Inspect the file; to start"
                f" anyway set [environment] bad_state = \"previous\" (use {previous}, the state before the last"
                " accepted command, whose Ack is then undone) or \"config\" (the configured initial state; commands"
                " issued before this start are then refused)")
        log.error("environment state not resumed: %s; starting from the %s", problem, self.state_source,
                  extra={"event": "state_resume_failed", "problem": problem, "source": self.state_source})
        return state

    def _check_consistent(self, state: EnvironmentState, what: str) -> None:
        """Refuse a state no command could have made: unknown set, wrong weight count, a weight outside the KDE
        support (+ margin), a base offset at no level of the set or outside the wire's bounds."""
        eof_set = self.eof_sets.get(state.eof_set_id)
        if eof_set is None:
            raise StateError(f"{what}: EOF set 0x{state.eof_set_id:08x} is not loaded"
                             f" (loaded: {', '.join(f'0x{i:08x}' for i in sorted(self.eof_sets))})")
        if len(state.weights) != eof_set.num_eofs:
            raise StateError(f"{what}: {len(state.weights)} weights for a set of {eof_set.num_eofs} EOFs")
        for index, (weight, (low, high)) in enumerate(zip(state.weights, weight_bounds(eof_set, self.kde_margin)), 1):
            if not low <= weight <= high:
                raise StateError(f"{what}: EOF {index} weight {weight:.3f} m/s outside {low:.3f}..{high:.3f}"
                                 f" (KDE support + {self.kde_margin:g} of its width)")
        bad = [level for level in state.base_offsets if not 0 <= level < eof_set.num_depth]
        if bad:
            raise StateError(f"{what}: base offset levels {bad} outside the set's {eof_set.num_depth} levels")
        low, high = self._offset_bounds()
        for level, offset in state.base_offsets.items():
            if not low <= offset <= high:
                raise StateError(f"{what}: base offset {offset:.2f} m/s at level {level} outside {low:g}..{high:g} m/s"
                                 " (what an EnvironmentBaseOffset can carry)")

    def _offset_bounds(self) -> tuple[float, float]:
        offset = next(f for f in self.codec.schema("LevelOffset").fields if f.name == "offset")
        return float(offset.codec.low), float(offset.codec.high)

    def set_not_before(self, utc_s: float) -> None:
        """The daemon's start in the modem's clock. While no command has been accepted, it is the replay mark's time
        (commands issued before it are refused), saved with the state so that it holds across restarts too: a
        command issued after the first start still counts after a crash, one recorded before it never does."""
        if not math.isfinite(utc_s) or self.not_before_s is not None:
            return
        self.not_before_s = float(utc_s)
        if self.state.command_time_s is not None or self.state.sequence is not None:
            return  # a mark survived (or a legacy state with a sequence only): it decides
        marked = replace(self.state, command_time_s=float(utc_s))
        try:
            self.store.save(marked)
        except OSError as exc:  # the mark still holds in memory; only a restart before the next save loses it
            log.error("cannot save the replay mark of this start: %s", exc, extra={"event": "state_mark_unsaved"})
        self.state = marked

    # -- commands

    def handle_frame(self, raw_frame: bytes, now_s: float) -> Decision:
        """Decode an environment command frame (with its tag, if any) and `handle` it."""
        raw_frame = bytes(raw_frame)
        try:
            decoded = self.codec.decode_one(raw_frame, now_s=now_s)
        except CodecError as exc:
            acked_id = raw_frame[0] >> 1 if raw_frame and not raw_frame[0] & 1 else 0
            return self._reject(_Reject("MALFORMED", f"frame does not decode: {exc}"), "", acked_id, 0, now_s)
        return self.handle(decoded.name, decoded.values, raw_frame, now_s)

    def handle(self, message_name: str, values: dict, raw_frame: bytes | None, now_s: float) -> Decision:
        """Validate one decoded command, apply it and persist it; see the module docstring for the order."""
        schema = self.codec.schemas.get(message_name)
        acked_id = schema.id if schema is not None and schema.id is not None else 0
        sequence = values.get("sequence", 0) if isinstance(values, dict) else 0
        sequence = sequence if isinstance(sequence, int) and 0 <= sequence < SEQUENCE_MODULUS else 0
        try:
            if message_name not in COMMAND_MESSAGES:
                raise _Reject("UNSUPPORTED", f"{message_name!r} is not an environment command")
            self._check_frame(message_name, values, raw_frame, now_s)
            new_state, reason = self._apply(message_name, values, now_s)
        except _Reject as reject:
            return self._reject(reject, message_name, acked_id, sequence, now_s)
        if new_state is None:  # the applied command again: its Ack was lost, say ACCEPTED once more
            return Decision("ACCEPTED", self.state, False, reason, self._ack(acked_id, sequence, "ACCEPTED", now_s),
                            message_name)
        try:
            self.store.save(new_state)
        except OSError as exc:
            return self._reject(_Reject("BUSY", f"state not written ({exc}); nothing changed, retry"), message_name,
                                acked_id, sequence, now_s)
        old, self.state = self.state, new_state
        log.info("environment changed by %s seq %d: %s (was hash 0x%04x)", message_name, sequence, new_state.describe(),
                 old.weights_hash, extra={"event": "environment_changed", **new_state.to_json(),
                                          "weights_hash": new_state.weights_hash})
        return Decision("ACCEPTED", new_state, True, reason, self._ack(acked_id, sequence, "ACCEPTED", now_s), message_name)

    def _reject(self, reject: _Reject, message_name: str, acked_id: int, sequence: int, now_s: float) -> Decision:
        log.warning("environment command %s seq %d rejected: %s: %s", message_name or "?", sequence, reject.result,
                    reject.reason, extra={"event": "environment_rejected", "result": reject.result})
        return Decision(reject.result, self.state, False, reject.reason,
                        self._ack(acked_id, sequence, reject.result, now_s), message_name)

    @staticmethod
    def _ack(acked_id: int, sequence: int, result: str, now_s: float) -> dict:
        return {"acked_id": acked_id, "acked_sequence": sequence, "result": result, "time": float(now_s)}

    def _check_frame(self, message_name: str, values: dict, raw_frame: bytes | None, now_s: float) -> None:
        if raw_frame is None:
            if self.authenticator is not None:
                raise _Reject("BAD_AUTHENTICATION", "no frame given to check the authentication tag against")
        if not isinstance(values, dict):
            raise _Reject("MALFORMED", f"values must be a dict, got {type(values).__name__}")
        if raw_frame is None:
            return
        raw_frame = bytes(raw_frame)
        try:
            decoded = self.codec.decode_one(raw_frame, now_s=now_s, name=None)
        except CodecError as exc:
            raise _Reject("MALFORMED", f"frame does not decode: {exc}") from None
        if self.authenticator is not None:
            tag_bytes = self.authenticator.tag_bytes
            if len(raw_frame) < decoded.size + tag_bytes:
                raise _Reject("BAD_AUTHENTICATION", f"frame has no complete {tag_bytes}-byte authentication tag")
            if not self.authenticator.tag_matches(raw_frame, decoded.size, self.codec.schema(decoded.name), decoded.values):
                raise _Reject("BAD_AUTHENTICATION", "authentication tag does not match (wrong key, corrupted frame, or"
                                                    " a recording replayed on another day)")
        if decoded.name != message_name or _digest(decoded.name, decoded.values) != _digest(message_name, values):
            raise _Reject("MALFORMED", f"the values given for {message_name} are not those of the frame ({decoded.name})")

    def _apply(self, message_name: str, values: dict, now_s: float) -> tuple[EnvironmentState | None, str]:
        """The state this command makes (None: the applied command repeated), or raise `_Reject`."""
        set_id, sequence = values.get("eof_set_id"), values.get("sequence")
        if not isinstance(set_id, int) or not isinstance(sequence, int):
            raise _Reject("MALFORMED", f"{message_name} needs integer eof_set_id and sequence, got {set_id!r}, {sequence!r}")
        if not 0 <= sequence < SEQUENCE_MODULUS:
            raise _Reject("MALFORMED", f"sequence {sequence} outside 0..{SEQUENCE_MODULUS - 1}")
        list_name, key_name, value_name = (("weights", "index", "weight") if message_name == "EnvironmentUpdate"
                                           else ("offsets", "level", "offset"))
        items = values.get(list_name, [])
        if not (isinstance(items, list) and all(isinstance(item, dict) and isinstance(item.get(key_name), int)
                                                and isinstance(item.get(value_name), (int, float)) for item in items)):
            raise _Reject("MALFORMED", f"{message_name}.{list_name} must be a list of {{{key_name}, {value_name}}}")
        keys = [item[key_name] for item in items]
        if len(set(keys)) != len(keys):
            raise _Reject("MALFORMED", f"{message_name} lists {'EOF' if message_name == 'EnvironmentUpdate' else 'level'}"
                                       f" {sorted(k for k in set(keys) if keys.count(k) > 1)} more than once")
        eof_set = self.eof_sets.get(set_id)
        if eof_set is None:
            raise _Reject("UNKNOWN_SET", f"EOF set 0x{set_id:08x} is not loaded"
                                         f" (loaded: {', '.join(f'0x{i:08x}' for i in sorted(self.eof_sets))})")
        issued_s = values.get("time")
        if isinstance(issued_s, bool) or not isinstance(issued_s, (int, float)) or not math.isfinite(issued_s):
            raise _Reject("MALFORMED", f"{message_name} needs a finite issue time, got {issued_s!r}")
        issued_s = float(issued_s)
        self._check_window(issued_s, now_s)
        digest = _digest(message_name, values)
        if sequence == self.state.sequence and digest == self.state.command_digest:
            return None, f"sequence {sequence} is the applied command; acknowledged again, nothing changed"
        self._check_newer(sequence, issued_s)
        same_set = set_id == self.state.eof_set_id
        weights = list(self.state.weights) if same_set else [0.0] * eof_set.num_eofs
        offsets = dict(self.state.base_offsets) if same_set else {}
        if message_name == "EnvironmentSelect":
            weights, offsets = [0.0] * eof_set.num_eofs, {}
            reason = f"selected set 0x{set_id:08x}, weights zero"
        elif message_name == "EnvironmentUpdate":
            bounds = weight_bounds(eof_set, self.kde_margin)
            for item in items:
                index, weight = item["index"], item["weight"]
                if not 1 <= index <= eof_set.num_eofs:
                    raise _Reject("OUT_OF_BOUNDS", f"EOF {index} does not exist: set 0x{set_id:08x} has {eof_set.num_eofs}")
                low, high = bounds[index - 1]
                if not low <= weight <= high:
                    raise _Reject("OUT_OF_BOUNDS", f"EOF {index} weight {weight:.3f} m/s outside {low:.3f}..{high:.3f}"
                                                   f" (KDE support + {self.kde_margin:g} of its width)")
                weights[index - 1] = weight
            reason = (f"weights of set 0x{set_id:08x} set for EOF {', '.join(str(k) for k in sorted(keys))}"
                      + ("" if same_set else " (set switched; other weights zero)"))
        else:
            for item in items:
                if not 0 <= item["level"] < eof_set.num_depth:
                    raise _Reject("OUT_OF_BOUNDS", f"level {item['level']} does not exist: set 0x{set_id:08x} has"
                                                   f" {eof_set.num_depth} levels (0..{eof_set.num_depth - 1})")
            weights = [0.0] * eof_set.num_eofs
            offsets = {item["level"]: item["offset"] for item in items}
            reason = f"base offsets at {len(offsets)} levels of set 0x{set_id:08x}, weights zero" if offsets else \
                f"base profile of set 0x{set_id:08x} restored, weights zero"
        new_state = EnvironmentState(set_id, tuple(weights), offsets, sequence, float(now_s), message_name, digest,
                                     issued_s)
        return new_state, reason

    def _check_window(self, issued_s: float, now_s: float) -> None:
        if self.command_window_s is not None and abs(issued_s - now_s) > self.command_window_s:
            raise _Reject("STALE_SEQUENCE", f"issued at {_utc_text(issued_s)}, {issued_s - now_s:+.0f} s from the"
                                            f" vehicle's clock (accepted within {self.command_window_s:g} s)")

    def _check_newer(self, sequence: int, issued_s: float) -> None:
        """(issue time, sequence) after the replay mark; with no mark, not before the daemon's start."""
        mark_s, mark_sequence = self.state.command_time_s, self.state.sequence
        if mark_s is not None:
            if issued_s > mark_s or (issued_s == mark_s and sequence_is_newer(sequence, mark_sequence)):
                return
            if mark_sequence is None:
                raise _Reject("STALE_SEQUENCE", f"issued at {_utc_text(issued_s)}, before this daemon started"
                                                f" ({_utc_text(mark_s)}), and no command was accepted since")
            raise _Reject("STALE_SEQUENCE", f"(time {_utc_text(issued_s)}, sequence {sequence}) is not after the last"
                                            f" accepted (time {_utc_text(mark_s)}, sequence {mark_sequence})")
        if self.not_before_s is not None and issued_s < self.not_before_s:
            raise _Reject("STALE_SEQUENCE", f"issued at {_utc_text(issued_s)}, before this daemon started"
                                            f" ({_utc_text(self.not_before_s)}) and no replay mark survived")
        if not sequence_is_newer(sequence, mark_sequence):
            raise _Reject("STALE_SEQUENCE", f"sequence {sequence} is not after the applied {mark_sequence}")


def _utc_text(utc_s: float) -> str:
    return datetime.fromtimestamp(utc_s, timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
