"""Encoding and decoding whole messages: the id, the head/body split, oneof selectors, repeats, nesting,
optional authentication. `Codec` is the public entry point."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import CodecError, DecodeError
from .bitio import BitReader, BitWriter
from .auth import bound_times
from .fields import Context, Policy, TimeCodec
from .schema import MessageSchema, SchemaSet
from .wire import decode_fields, encode_fields
from .sizes import fields_bits, message_size


@dataclass(frozen=True)
class Decoded:
    """A decoded message: its name, its values (unset fields absent) and how many bytes it took."""

    name: str
    values: dict
    size: int


def _policy(policy) -> Policy:
    if isinstance(policy, Policy):
        return policy
    try:
        return Policy(policy)
    except ValueError:
        raise CodecError(f"policy must be one of {[p.value for p in Policy]}, got {policy!r}") from None


def _clock(now_s) -> float:
    if isinstance(now_s, bool) or not isinstance(now_s, (int, float)) or not math.isfinite(now_s):
        raise CodecError(f"now_s must be a finite number of seconds since the epoch, got {now_s!r}")
    return float(now_s)


class Codec:
    """Encode and decode the messages of a schema set; optionally authenticate them (see `auth.py`)."""

    def __init__(self, schemas: SchemaSet, authenticator=None):
        self.schemas = schemas
        self.by_id = schemas.by_id()
        self.authenticator = authenticator
        if authenticator is not None:
            for schema in schemas.values():
                if schema.id is not None and schema.max_bytes is not None:
                    worst = message_size(schema)[1] + authenticator.tag_bytes
                    if worst > schema.max_bytes:
                        raise CodecError(f"{schema.name}: worst case {worst} bytes with the {authenticator.tag_bytes}-byte"
                                         f" authentication tag exceeds max_bytes {schema.max_bytes}")

    def schema(self, name: str) -> MessageSchema:
        try:
            return self.schemas[name]
        except KeyError:
            raise CodecError(f"no message named {name!r}; known: {sorted(self.schemas)}") from None

    def size(self, name: str) -> tuple[int, int]:
        """(min, max) bytes on the wire, including any authentication tag."""
        low, high = message_size(self.schema(name))
        extra = self.authenticator.tag_bytes if self.authenticator else 0
        return low + extra, high + extra

    def encode(self, name: str, values: dict, policy="strict") -> bytes:
        schema = self.schema(name)
        if schema.id is None:
            raise CodecError(f"{name} has no id: it can only be embedded in another message")
        ctx = Context(_policy(policy), name)
        head = BitWriter()
        if not schema.omit_id:
            head.write(2 * schema.id if schema.id < 128 else 2 * schema.id + 1, schema.id_bits)
        encode_fields(head, schema, values, ctx, head=True)
        body = BitWriter()
        encode_fields(body, schema, values, ctx, head=False)
        frame = head.to_bytes() + body.to_bytes()
        if self.authenticator is not None:
            frame = self.authenticator.sign(frame, self._decoded_times(schema, frame, values))
        return frame

    def _decoded_times(self, schema: MessageSchema, frame: bytes, values: dict) -> tuple[float, ...]:
        """The time-of-day values of `frame` as a receiver will decode them (the tag binds those, see auth.py),
        resolved against the message's own time, which any receiver's clock is within half a period of."""
        codecs = [f.codec for f in schema.fields if isinstance(f.codec, TimeCodec) and values.get(f.name) is not None]
        if not codecs:
            return ()
        reference_s = float(values[next(f.name for f in schema.fields if f.codec is codecs[0])]) / codecs[0].conversion
        _, decoded, _ = self._decode_unverified(frame, "strict", reference_s, schema.name)
        return bound_times(schema, decoded)

    def _schema_for(self, data: bytes, name: str | None) -> MessageSchema:
        if name is not None:
            return self.schema(name)
        if not data:
            raise DecodeError("empty frame")
        if data[0] & 1:
            if len(data) < 2:
                raise DecodeError("truncated frame: a two-byte id needs two bytes")
            message_id = ((data[0] | data[1] << 8) >> 1)
        else:
            message_id = data[0] >> 1
        schema = self.by_id.get(message_id)
        if schema is None:
            raise DecodeError(f"unknown message id {message_id} (known: {sorted(self.by_id)})")
        return schema

    def decode_one(self, data: bytes, policy="strict", *, now_s: float, name: str | None = None) -> Decoded:
        """The first message in `data` and its size in bytes; what follows is not looked at.

        `now_s` is the receiver's clock (s since the epoch) that time-of-day fields are resolved against; the
        codec never reads a clock itself, so decoding is reproducible and the caller decides which clock counts."""
        schema, ordered, size = self._decode_unverified(bytes(data), policy, now_s, name)
        if self.authenticator is not None:
            size = self.authenticator.verify(bytes(data), size, schema, ordered)
        return Decoded(schema.name, ordered, size)

    def _decode_unverified(self, data: bytes, policy, now_s: float, name: str | None) -> tuple[MessageSchema, dict, int]:
        """(schema, values in schema order, size in bytes without any tag) of the first message in `data`."""
        schema = self._schema_for(data, name)
        ctx = Context(_policy(policy), schema.name, _clock(now_s))
        head_bits = schema.id_bits + fields_bits(schema, True, head=True)
        head_bytes = (head_bits + 7) // 8
        if len(data) < head_bytes:
            raise DecodeError(f"truncated frame: {schema.name} needs {head_bytes} head bytes, got {len(data)}")
        head = BitReader(data[:head_bytes])
        head.read(schema.id_bits)
        values = decode_fields(head, schema, ctx, head=True)
        body = BitReader(data[head_bytes:])
        values.update(decode_fields(body, schema, ctx, head=False))
        ordered = {f.name: values[f.name] for f in schema.fields if f.name in values}
        return schema, ordered, head_bytes + (body.position + 7) // 8

    def decode(self, data: bytes, policy="strict", *, now_s: float, name: str | None = None) -> Decoded:
        """One message; trailing zero bytes (modem frame padding) are ignored, anything else after it is an error.
        `now_s`: the reference clock for time-of-day fields (see `decode_one`)."""
        decoded = self.decode_one(data, policy, now_s=now_s, name=name)
        rest = bytes(data)[decoded.size:]
        if any(rest):
            raise DecodeError(f"{len(rest)} non-zero bytes follow the {decoded.name} message (use decode_all for concatenations)")
        return decoded

    def decode_all(self, data: bytes, policy="strict", *, now_s: float) -> list[Decoded]:
        """Every message of a concatenated frame, stopping at trailing zero padding."""
        data = bytes(data)
        messages = []
        while data and any(data):
            decoded = self.decode_one(data, policy, now_s=now_s)
            messages.append(decoded)
            data = data[decoded.size:]
        return messages
