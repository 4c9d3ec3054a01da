"""Optional authentication for acoustic messages: a truncated HMAC-SHA256 tag and a replay guard.

Bit cost: `tag_bits` (32 by default, a whole number of bytes) appended after the message, plus the message's
`sequence_field` (e.g. 16 bits). The tag covers the whole encoded message (id, head and body) and the full value of
each time-of-day field (`dccl.time`): the wire carries only the time of day, so without it a frame recorded at
12:00 one day would carry a valid tag when replayed at 12:00 the next (its time re-expands to the new day). Sender
and receiver both bind the value as the receiver decodes it (`bound_times`). The replay guard
accepts a sequence number only if it is ahead of the last accepted one in serial-number arithmetic (RFC 1982)
over the field's range, so it survives wrap-around; its state is the last number per (message, sender).
"""

from __future__ import annotations

import hashlib
import hmac
import struct

from ..errors import AuthenticationError, CodecError, DecodeError, ReplayError
from .fields import TimeCodec


class ReplayGuard:
    """The last accepted sequence number per key; `check` raises `ReplayError` for a stale one."""

    def __init__(self, state: dict | None = None):
        self.last: dict = dict(state or {})

    def check(self, key, sequence: int, modulus: int) -> None:
        last = self.last.get(key)
        if last is not None:
            ahead = (sequence - last) % modulus
            if ahead == 0 or ahead >= modulus // 2:
                raise ReplayError(f"{key}: sequence {sequence} is not after the last accepted {last}")

    def accept(self, key, sequence: int) -> None:
        self.last[key] = sequence


class Authenticator:
    """HMAC-SHA256 tags on encoded messages, truncated to `tag_bits`: `sign` appends one, `tag_matches` checks
    one. The tag binds the message's bytes and the full decoded times of its `dccl.time` fields (`bound_times`), so a
    recording replayed a day later does not verify; `guard` (a `ReplayGuard`) refuses stale sequence numbers per
    `sender_field`. Keys shorter than 16 bytes are refused."""

    def __init__(self, key: bytes, tag_bits: int = 32, guard: ReplayGuard | None = None, sender_field: str | None = None):
        if len(key) < 16:
            raise CodecError("authentication keys must be at least 16 bytes")
        if tag_bits % 8 or not 8 <= tag_bits <= 256:
            raise CodecError(f"tag_bits must be a multiple of 8 in 8..256, got {tag_bits}")
        self.key = bytes(key)
        self.tag_bytes = tag_bits // 8
        self.guard = guard if guard is not None else ReplayGuard()
        self.sender_field = sender_field

    def _tag(self, message: bytes, times: tuple[float, ...]) -> bytes:
        bound = message + b"".join(struct.pack(">d", t) for t in times)
        return hmac.new(self.key, bound, hashlib.sha256).digest()[: self.tag_bytes]

    def sign(self, message: bytes, times: tuple[float, ...] = ()) -> bytes:
        """`message` followed by its tag; `times` are its decoded time-of-day values (`bound_times`)."""
        return message + self._tag(message, tuple(times))

    def tag_matches(self, data: bytes, size: int, schema, values: dict) -> bool:
        """Whether the tag after the first `size` bytes of `data` is that of the message whose decoded values are
        `values`; False also when the tag is incomplete."""
        end = size + self.tag_bytes
        if len(data) < end:
            return False
        return hmac.compare_digest(self._tag(data[:size], bound_times(schema, values)), data[size:end])

    def verify(self, data: bytes, size: int, schema, values: dict) -> int:
        """Check the tag after `size` message bytes and the sequence number; returns the size with the tag."""
        end = size + self.tag_bytes
        if len(data) < end:
            raise DecodeError(f"truncated frame: {schema.name} has no complete {self.tag_bytes}-byte authentication tag")
        if not hmac.compare_digest(self._tag(data[:size], bound_times(schema, values)), data[size:end]):
            raise AuthenticationError(f"{schema.name}: authentication tag does not match (wrong key or corrupted frame)")
        if schema.sequence_field:
            field = next(f for f in schema.fields if f.name == schema.sequence_field)
            modulus = field.codec.high - field.codec.low + 1
            key = (schema.name, values.get(self.sender_field) if self.sender_field else None)
            sequence = values[schema.sequence_field]
            self.guard.check(key, sequence, modulus)
            self.guard.accept(key, sequence)
        return end


def bound_times(schema, values: dict) -> tuple[float, ...]:
    """The decoded values of the message's top-level time-of-day fields, in schema order (absent ones skipped)."""
    return tuple(float(values[f.name]) for f in schema.fields
                 if isinstance(f.codec, TimeCodec) and values.get(f.name) is not None)
