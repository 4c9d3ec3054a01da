"""A message's fields on the wire: the field loop of a message or of a message embedded as a field (oneof
selectors, repeats, the head/body split). `message.py` frames whole messages on top of it; `schema.py` builds the
embedded-message codec from here, so neither imports the other."""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..errors import CodecError, DecodeError, OutOfRangeError
from .bitio import BitReader, BitWriter, ceil_log2
from .fields import Context, FieldCodec, Policy
from .sizes import fields_bits

if TYPE_CHECKING:  # annotations only: schema.py imports this module
    from .schema import MessageSchema

__all__ = ["MessageFieldCodec", "encode_fields", "decode_fields"]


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
