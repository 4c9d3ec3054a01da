"""Encoding and decoding whole messages: the id, the head/body split, oneof selectors, repeats, nesting,
optional authentication. `Codec` is the public entry point."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import CodecError, DecodeError, OutOfRangeError
from .bitio import BitReader, BitWriter, ceil_log2
from .auth import bound_times
from .fields import Context, FieldCodec, Policy, TimeCodec
from .schema import MessageSchema, SchemaSet
from .sizes import fields_bits, message_size


class MessageFieldCodec(FieldCodec):
    """An embedded message as a field. Optional ones carry a presence bit from codec_version 3 on."""

    def __init__(self, name: str, schema: MessageSchema, container_version: int):
        self.name, self.schema, self.container_version = name, schema, container_version

    def _presence(self, optional: bool) -> int:
        return 1 if optional and self.container_version >= 3 else 0

    def max_bits(self, optional):
        return self._presence(optional) + fields_bits(self.schema, True)

    def min_bits(self, optional):
        return 1 if self._presence(optional) else fields_bits(self.schema, False)

    def encode(self, writer, value, optional, ctx):
        if self._presence(optional):
            writer.write(0 if value is None else 1, 1)
            if value is None:
                return
        if value is not None and not isinstance(value, dict):
            raise OutOfRangeError(ctx.message, self.name, value, f"a {self.schema.name} table")
        encode_fields(writer, self.schema, value or {}, ctx, fill_empty=value is None)

    def decode(self, reader, optional, ctx):
        if self._presence(optional) and reader.read(1) == 0:
            return None
        values = decode_fields(reader, self.schema, ctx)
        if self.container_version == 2 and _is_empty(values):
            return None  # DCCL v2: an embedded message with no field set decodes as not set
        return values


def _is_empty(values: dict) -> bool:
    return all(v is None or v == [] for v in values.values())


def _write_oneof_selectors(writer: BitWriter, schema: MessageSchema, values: dict, ctx: Context) -> None:
    for group, members in schema.oneofs.items():
        chosen = [m for m in members if values.get(m) is not None]
        if len(chosen) > 1:
            raise CodecError(f"{ctx.message}: oneof {group} has more than one member set: {chosen}")
        writer.write(members.index(chosen[0]) + 1 if chosen else 0, ceil_log2(len(members) + 1))


def encode_fields(writer: BitWriter, schema: MessageSchema, values: dict, ctx: Context, head: bool | None = None,
                  fill_empty: bool = False) -> None:
    """The fields of one message (only the head fields, only the body fields, or all when `head` is None)."""
    unknown = set(values) - {f.name for f in schema.fields}
    if unknown:
        raise CodecError(f"{ctx.message}: unknown field(s) {sorted(unknown)} for message {schema.name}")
    if head is not True:
        _write_oneof_selectors(writer, schema, values, ctx)
    for f in schema.fields:
        if (head is not None and f.in_head != head) or f.codec is None:
            continue
        value = values.get(f.name)
        if f.oneof:
            if value is not None:
                f.codec.encode(writer, value, False, ctx)
        elif f.label == "repeated":
            _encode_repeated(writer, f, value, ctx)
        elif f.label == "required":
            if value is None and not fill_empty:
                raise CodecError(f"{ctx.message}.{f.name}: required field is not set")
            f.codec.encode(writer, value, False, ctx)
        elif f.presence:
            writer.write(0 if value is None else 1, 1)
            if value is not None:
                f.codec.encode(writer, value, False, ctx)
        else:
            f.codec.encode(writer, value, True, ctx)


def _encode_repeated(writer: BitWriter, f, value, ctx: Context) -> None:
    if value is None:
        items = []
    elif isinstance(value, (list, tuple)):
        items = list(value)
    else:
        raise OutOfRangeError(ctx.message, f.name, value, "a list")
    if len(items) > f.max_repeat:
        if ctx.policy is Policy.STRICT:
            raise OutOfRangeError(ctx.message, f.name, len(items), f"max_repeat {f.max_repeat}",
                                  f"{len(items)} elements exceed max_repeat {f.max_repeat}")
        items = items[: f.max_repeat]
    if f.version == 2:
        for i in range(f.max_repeat):
            f.codec.encode(writer, items[i] if i < len(items) else None, True, ctx)
        return
    if len(items) < f.min_repeat:
        if ctx.policy is not Policy.DCCL:
            raise OutOfRangeError(ctx.message, f.name, len(items), f"min_repeat {f.min_repeat}",
                                  f"{len(items)} elements are fewer than min_repeat {f.min_repeat}")
        items = items + [None] * (f.min_repeat - len(items))
    writer.write(len(items) - f.min_repeat, ceil_log2(f.max_repeat - f.min_repeat + 1))
    for index, item in enumerate(items):
        if item is None and ctx.policy is not Policy.DCCL:
            raise OutOfRangeError(ctx.message, f.name, None, "a value for every element",
                                  f"element {index} is None; every element of a repeated field needs a value")
        f.codec.encode(writer, item, False, ctx)


def decode_fields(reader: BitReader, schema: MessageSchema, ctx: Context, head: bool | None = None) -> dict:
    selected: dict[str, str] = {}
    if head is not True:
        for group, members in schema.oneofs.items():
            code = reader.read(ceil_log2(len(members) + 1))
            if code > len(members):
                raise DecodeError(f"{ctx.message}: oneof {group} selector {code} names no member of {members}")
            if code:
                selected[members[code - 1]] = group
    values: dict = {}
    for f in schema.fields:
        if (head is not None and f.in_head != head) or f.codec is None:
            continue
        if f.oneof:
            value = f.codec.decode(reader, False, ctx) if f.name in selected else None
        elif f.label == "repeated":
            value = _decode_repeated(reader, f, ctx)
        elif f.label == "required":
            value = f.codec.decode(reader, False, ctx)
        elif f.presence:
            value = f.codec.decode(reader, False, ctx) if reader.read(1) else None
        else:
            value = f.codec.decode(reader, True, ctx)
        if value is not None:
            values[f.name] = value
    return values


def _decode_repeated(reader: BitReader, f, ctx: Context) -> list:
    """As DCCL: an element that decodes as not set (a v3 empty string, a v2 unset element, an enum code that names
    no value under policy dccl) is dropped from the list. For v2 embedded messages DCCL removes one element from
    the end of the list for each empty one (`RemoveLast`), which we copy so that both sides read the same list."""
    if f.version == 2:
        items = [f.codec.decode(reader, True, ctx) for _ in range(f.max_repeat)]
        if f.message is not None:
            kept = len(items) - sum(item is None for item in items)
            return [{} if item is None else item for item in items[:kept]]
        return [item for item in items if item is not None]
    count = reader.read(ceil_log2(f.max_repeat - f.min_repeat + 1)) + f.min_repeat
    if count > f.max_repeat and ctx.policy is not Policy.DCCL:
        raise DecodeError(f"{ctx.message}.{f.name}: the count says {count} elements, more than max_repeat {f.max_repeat}")
    items = [f.codec.decode(reader, False, ctx) for _ in range(count)]
    return [item for item in items if item is not None]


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
