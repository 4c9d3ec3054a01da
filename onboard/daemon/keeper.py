"""How the vehicle changes its environment (which EOF set, weights, base offsets): the keeper of the state.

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
import json
import logging
import math
from dataclasses import dataclass, replace
from datetime import datetime, timezone

from codec.bits import Authenticator, Codec
from codec.errors import CodecError
from codec.messages import load_project_messages

from ..acoustics import EofSet
from .state import (BAD_STATE_POLICIES, COMMAND_MESSAGES, DEFAULT_KDE_MARGIN, SEQUENCE_MODULUS, EnvironmentState,
                    StateError, StateResumeError, StateStore, sequence_is_newer, weight_bounds)

__all__ = ["Decision", "EnvironmentKeeper"]

log = logging.getLogger("onboard.daemon.state")  # the name its records had before the keeper left state.py: log filters use it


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
