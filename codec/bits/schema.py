"""Message schemas in TOML with DCCL's vocabulary, validated at load (errors name the file and the key path).

A file holds `[[message]]` tables. Message keys: `name`, `id` (0-32767; omit for a message used only as a field
type), `max_bytes`, `codec_version` (4 default; 3 and 2 accepted), `codec_group` ("dccl.presence" for presence
bits on every optional field), `omit_id`, `sequence_field` (the field the replay guard checks). Each message has
`[[message.field]]` tables in wire order with keys: `name`, `type` (int32, int64, uint32, uint64, double, float,
bool, enum, string, bytes, or a message name), `label` (required, optional, repeated), `min`, `max`, `precision`
or `resolution`, `max_length`, `max_repeat`, `min_repeat`, `in_head`, `codec` (dccl.default4, dccl.time,
dccl.static with `static_value`, dccl.presence), `num_days` (time codec), `values` (enum: names with numbers, in
declaration order), `packed_enum`, `oneof` (v4 group name), `omit`, `units`, `description`.
"""

from __future__ import annotations

import math
import re
import struct
import tomllib
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import SchemaError
from .fields import BoolCodec, EnumCodec, FieldCodec, NumericCodec, StaticCodec, StringCodec, TimeCodec, dccl_quantize
from .wire import MessageFieldCodec

INTEGER_TYPES = {"int32": (-(2**31), 2**31 - 1), "int64": (-(2**63), 2**63 - 1), "uint32": (0, 2**32 - 1), "uint64": (0, 2**64 - 1)}
SCALAR_TYPES = set(INTEGER_TYPES) | {"double", "float", "bool", "enum", "string", "bytes"}
LABELS = ("required", "optional", "repeated")
MESSAGE_KEYS = {"name", "id", "max_bytes", "codec_version", "codec_group", "omit_id", "sequence_field", "field", "description"}
FIELD_KEYS = {"name", "type", "label", "min", "max", "precision", "resolution", "max_length", "max_repeat", "min_repeat",
              "in_head", "codec", "static_value", "num_days", "values", "packed_enum", "oneof", "omit", "units", "description"}


class SchemaWarning(UserWarning):
    """A schema is valid but has something DCCL would only log (e.g. a bound off the precision grid)."""


@dataclass
class FieldDef:
    name: str
    type: str
    label: str
    codec: FieldCodec | None  # None for omitted fields
    in_head: bool = False
    oneof: str | None = None
    presence: bool = False
    omit: bool = False
    max_repeat: int = 1
    min_repeat: int = 0
    message: "MessageSchema | None" = None  # for embedded messages
    units: str = ""
    version: int = 4  # codec_version of the message that holds the field
    raw: dict = field(default_factory=dict)


@dataclass
class MessageSchema:
    """One message of a schema file: name, DCCL id, size bound (bytes), codec version and its fields in wire
    order; `omit_id` leaves the id out of the frame, `sequence_field` names the field the replay guard orders by."""

    name: str
    id: int | None
    max_bytes: int | None
    version: int
    fields: list[FieldDef]
    omit_id: bool = False
    sequence_field: str | None = None
    source: str = ""
    oneofs: dict = field(default_factory=dict)  # group -> [member names], declaration order

    @property
    def id_bits(self) -> int:
        if self.omit_id or self.id is None:
            return 0
        return 8 if self.id < 128 else 16


class SchemaSet(dict):
    """Message schemas by name, with a lookup by id."""

    def by_id(self) -> dict[int, MessageSchema]:
        return {m.id: m for m in self.values() if m.id is not None and not m.omit_id}


def load_schema(*paths: str | Path) -> SchemaSet:
    """Load and validate one or more schema files into one set (names and ids must be unique across them)."""
    entries = []
    for path in paths:
        path = Path(path)
        try:
            document = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise SchemaError("no such file", str(path)) from None
        except tomllib.TOMLDecodeError as exc:
            raise SchemaError(f"not valid TOML ({exc})", str(path)) from None
        unknown = set(document) - {"message"}
        if unknown:
            raise SchemaError(f"unknown top-level key(s) {sorted(unknown)}", str(path))
        for index, message in enumerate(document.get("message", [])):
            entries.append((str(path), index, message))
    return build_schema_set(entries)


def loads_schema(text: str, source: str = "<string>") -> SchemaSet:
    """A `SchemaSet` from the text of a TOML schema file; `source` names it in a `SchemaError`."""
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SchemaError(f"not valid TOML ({exc})", source) from None
    return build_schema_set([(source, i, m) for i, m in enumerate(document.get("message", []))])


def build_schema_set(entries) -> SchemaSet:
    raw_by_name = {}
    for source, index, raw in entries:
        key = f"message[{index}]"
        name = raw.get("name")
        if not isinstance(name, str) or not name.isidentifier():
            raise SchemaError(f"message needs a `name` that is an identifier, got {name!r}", source, key)
        if name in raw_by_name:
            raise SchemaError(f"message name {name!r} defined twice", source, f"message[{name}]")
        if name in SCALAR_TYPES:
            raise SchemaError(f"message name {name!r} shadows a field type", source, f"message[{name}]")
        unknown = set(raw) - MESSAGE_KEYS
        if unknown:
            raise SchemaError(f"unknown key(s) {sorted(unknown)}", source, f"message[{name}]")
        raw_by_name[name] = (source, raw)
    built: dict[str, MessageSchema] = {}
    building: set[str] = set()

    def build(name: str) -> MessageSchema:
        if name in built:
            return built[name]
        source, raw = raw_by_name[name]
        if name in building:
            raise SchemaError("messages may not contain themselves (recursive definition)", source, f"message[{name}]")
        building.add(name)
        built[name] = _build_message(name, source, raw, raw_by_name, build)
        building.discard(name)
        return built[name]

    schemas = SchemaSet()
    ids: dict[int, str] = {}
    for name in raw_by_name:
        schema = build(name)
        schemas[name] = schema
        if schema.id is not None and not schema.omit_id:
            if schema.id in ids:
                raise SchemaError(f"id {schema.id} already used by {ids[schema.id]}", schema.source, f"message[{name}].id")
            ids[schema.id] = name
    from .sizes import message_size

    for schema in schemas.values():
        if schema.max_bytes is not None:
            worst = message_size(schema)[1]
            if worst > schema.max_bytes:
                raise SchemaError(f"worst-case size {worst} bytes exceeds max_bytes {schema.max_bytes}", schema.source,
                                  f"message[{schema.name}].max_bytes")
    return schemas


def _number(raw: dict, key: str, source: str, where: str) -> float:
    value = raw.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SchemaError(f"`{key}` must be a finite number, got {value!r}", source, f"{where}.{key}")
    return value


def _multiple_of(value: float, res: float) -> bool:
    """DCCL's test that a bound lies on the resolution grid: |quantize(v) - v| < 1e-10."""
    return abs(dccl_quantize(float(value), res) - value) < 1e-10


def _resolution(raw: dict, source: str, where: str, low: float | None = None, high: float | None = None) -> float:
    """The field's resolution from `precision` (10^-precision) or `resolution`, checked as DCCL checks it: with
    `resolution` the bounds must lie on its grid; with `precision` an off-grid bound is only warned about."""
    if "precision" in raw and "resolution" in raw:
        raise SchemaError("set `precision` or `resolution`, not both", source, where)
    bounds = {"min": raw.get("min", low), "max": raw.get("max", high)}
    if "resolution" in raw:
        res = _number(raw, "resolution", source, where)
        if res <= 0:
            raise SchemaError("`resolution` must be positive", source, f"{where}.resolution")
        for key, value in bounds.items():
            if isinstance(value, (int, float)) and not _multiple_of(value, res):
                raise SchemaError(f"`{key}` {value} is not a multiple of resolution {res}", source, f"{where}.{key}")
        return float(res)
    precision = raw.get("precision", 0)
    if not isinstance(precision, int) or isinstance(precision, bool):
        raise SchemaError(f"`precision` must be an integer, got {precision!r}", source, f"{where}.precision")
    res = 10.0 ** -precision
    for key, value in bounds.items():
        if isinstance(value, (int, float)) and not isinstance(value, bool) and not _multiple_of(value, res):
            # DCCL only logs this; values near such a bound may quantise past it and be refused.
            warnings.warn(f"{source}:{where}.{key}: {value} is not a multiple of the resolution 10^{-precision} = {res:g}",
                          SchemaWarning, stacklevel=3)
    return res


def _build_field(message: str, source: str, raw: dict, version: int, group_presence: bool, raw_by_name, build) -> FieldDef:
    fname = raw.get("name")
    where = f"message[{message}].field[{fname}]"
    if not isinstance(fname, str) or not fname.isidentifier():
        raise SchemaError(f"field needs a `name` that is an identifier, got {fname!r}", source, f"message[{message}].field")
    unknown = set(raw) - FIELD_KEYS
    if unknown:
        raise SchemaError(f"unknown key(s) {sorted(unknown)}", source, where)
    ftype = raw.get("type")
    if ftype not in SCALAR_TYPES and ftype not in raw_by_name:
        raise SchemaError(f"unknown type {ftype!r} (a scalar type or a message defined in the schema)", source, f"{where}.type")
    oneof = raw.get("oneof")
    label = raw.get("label", "optional" if oneof else None)
    if label not in LABELS:
        raise SchemaError(f"`label` must be one of {LABELS}, got {label!r}", source, f"{where}.label")
    codec_name = raw.get("codec", f"dccl.default{version}")
    if not any(name == codec_name for name, _ in FIELD_CODECS):
        raise SchemaError(f"unknown codec {codec_name!r}; supported: {codec_names()}", source, f"{where}.codec")
    if oneof is not None:
        if version < 4:
            raise SchemaError("`oneof` needs codec_version 4", source, f"{where}.oneof")
        if label != "optional":
            raise SchemaError("oneof members are optional, never required or repeated", source, f"{where}.label")
    max_repeat, min_repeat = 1, 0
    if label == "repeated":
        max_repeat = raw.get("max_repeat")
        if not isinstance(max_repeat, int) or max_repeat < 1:
            raise SchemaError(f"repeated fields need `max_repeat` >= 1, got {max_repeat!r}", source, f"{where}.max_repeat")
        min_repeat = raw.get("min_repeat", 0)
        if not isinstance(min_repeat, int) or not 0 <= min_repeat <= max_repeat:
            raise SchemaError(f"`min_repeat` must be in 0..max_repeat, got {min_repeat!r}", source, f"{where}.min_repeat")
    if codec_name == "dccl.presence" and version < 3:
        raise SchemaError("dccl.presence needs codec_version 3 or 4", source, f"{where}.codec")
    builder = FIELD_CODECS.get((codec_name, version))
    if builder is None:
        served = sorted(v for name, v in FIELD_CODECS if name == codec_name)
        raise SchemaError(f"codec {codec_name!r} serves codec_version {served}, not {version}", source, f"{where}.codec")
    codec = None if raw.get("omit", False) else builder(FieldRequest(fname, ftype, raw, source, where, version, build))
    sub = codec.schema if isinstance(codec, MessageFieldCodec) else None
    presence = label == "optional" and oneof is None and (codec_name == "dccl.presence" or group_presence) and version >= 3
    return FieldDef(fname, ftype, label, codec, bool(raw.get("in_head", False)), oneof, presence, bool(raw.get("omit", False)),
                    max_repeat, min_repeat, sub, raw.get("units", ""), version, raw)


_SPACE = " \t\n\v\f\r"
_INTEGER_TEXT = re.compile(r"[+-]?\d+")
_REAL_TEXT = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")


def _static_value(ftype: str, value, source: str, where: str):
    """The value DCCL's static codec decodes: it reads `static_value` with `std::istringstream >> value`, so a
    string takes the first whitespace-delimited token and a number the leading number; nothing readable is an
    error at load (as DCCL's validate), and text that reading drops is warned about."""
    key = f"{where}.static_value"
    if ftype not in INTEGER_TYPES and ftype not in ("double", "float", "string", "bytes"):
        raise SchemaError(f"DCCL's static codec has no {ftype} version (it takes strings, bytes and numbers)", source, key)
    if isinstance(value, bool) or not isinstance(value, (str, int, float)):
        raise SchemaError(f"static_value must be text or a number, got {value!r}", source, key)
    text = value if isinstance(value, str) else repr(value)
    rest = text.lstrip(_SPACE)
    if ftype in ("string", "bytes"):
        token = rest.split(maxsplit=1)[0] if rest.strip(_SPACE) else ""
        if not token:
            raise SchemaError(f"static_value {text!r} holds no token to read", source, key)
        parsed = token if ftype == "string" else token.encode("utf-8")
        read = token
    else:
        match = (_INTEGER_TEXT if ftype in INTEGER_TYPES else _REAL_TEXT).match(rest)
        if match is None or (ftype not in INTEGER_TYPES and rest[match.end():match.end() + 1] in ("e", "E")):
            raise SchemaError(f"static_value {text!r} does not start with a {ftype}", source, key)
        read = match.group(0)
        if ftype in INTEGER_TYPES:
            parsed = int(read)
            low, high = INTEGER_TYPES[ftype]
            if not low <= parsed <= high:
                raise SchemaError(f"static_value {text!r} does not fit {ftype}", source, key)
        else:
            parsed = float(read)
            if ftype == "float":
                parsed = struct.unpack("<f", struct.pack("<f", parsed))[0]
    if rest.rstrip(_SPACE) != read:
        warnings.warn(f"{source}:{key}: {text!r} decodes as {parsed!r} (DCCL reads only the leading "
                      f"{'token' if ftype in ('string', 'bytes') else 'number'})", SchemaWarning, stacklevel=3)
    return parsed


def _time(fname: str, ftype: str, raw: dict, source: str, where: str) -> TimeCodec:
    if ftype not in ("double", "int64", "uint64"):
        raise SchemaError("dccl.time needs type double (s) or (u)int64 (us)", source, f"{where}.type")
    for key in ("min", "max"):
        if key in raw:  # DCCL's time codec ignores them too
            warnings.warn(f"{source}:{where}.{key} is ignored: dccl.time's bounds are 0 and 86400 num_days s",
                          SchemaWarning, stacklevel=3)
    num_days = raw.get("num_days", 1)
    if not isinstance(num_days, int) or isinstance(num_days, bool) or num_days < 1:
        raise SchemaError(f"`num_days` must be a positive integer, got {num_days!r}", source, f"{where}.num_days")
    if "precision" in raw and "resolution" in raw:
        raise SchemaError("set `precision` or `resolution`, not both", source, where)
    precision = raw.get("precision")
    if precision is not None and (not isinstance(precision, int) or isinstance(precision, bool)):
        raise SchemaError(f"`precision` must be an integer, got {precision!r}", source, f"{where}.precision")
    resolution = None
    if "resolution" in raw:
        # In seconds whatever the field's unit (DCCL's resolution() is not converted); bounds must lie on its grid.
        own = {k: v for k, v in raw.items() if k not in ("min", "max")}
        resolution = _resolution(own, source, where, 0, 86400 * num_days)
    codec = TimeCodec(fname, ftype != "double", precision, num_days, resolution)
    if math.log2(codec.period_s) - math.log2(codec.resolution) > 53:
        raise SchemaError("a day over the time resolution needs more than 53 bits", source, where)
    return codec


def _numeric(fname: str, ftype: str, raw: dict, source: str, where: str) -> NumericCodec:
    low, high = _number(raw, "min", source, where), _number(raw, "max", source, where)
    if not low < high:
        raise SchemaError(f"`min` {low} must be below `max` {high}", source, where)
    integer = ftype in INTEGER_TYPES
    if integer:
        type_low, type_high = INTEGER_TYPES[ftype]
        if low != int(low) or high != int(high):
            raise SchemaError(f"{ftype} bounds must be whole numbers, got {low}..{high}", source, where)
        if low < type_low or high > type_high:
            raise SchemaError(f"bounds {low}..{high} exceed the {ftype} range", source, where)
        low, high = int(low), int(high)
    res = _resolution(raw, source, where)
    if math.log2(high - low) - math.log2(res) > 53:
        raise SchemaError("range over resolution needs more than 53 bits (a double's significand)", source, where)
    return NumericCodec(fname, low, high, res, integer, single=ftype == "float")


def _enum(fname: str, raw: dict, source: str, where: str, version: int) -> EnumCodec:
    values = raw.get("values")
    if not isinstance(values, dict) or not values:
        raise SchemaError("enum fields need `values`, a table of names and numbers", source, f"{where}.values")
    for label, number in values.items():
        if not isinstance(number, int) or isinstance(number, bool):
            raise SchemaError(f"enum value {label!r} needs an integer number, got {number!r}", source, f"{where}.values.{label}")
    if len(set(values.values())) != len(values):
        raise SchemaError("enum numbers must be unique", source, f"{where}.values")
    # DCCL's v2 enum codec always packs (packed_enum arrived with v3).
    return EnumCodec(fname, values, bool(raw.get("packed_enum", True)) or version == 2)


def _build_message(name: str, source: str, raw: dict, raw_by_name, build) -> MessageSchema:
    where = f"message[{name}]"
    version = raw.get("codec_version", 4)
    if version not in (2, 3, 4):
        raise SchemaError(f"codec_version must be 4 (default), 3 or 2, got {version!r}", source, f"{where}.codec_version")
    message_id = raw.get("id")
    if message_id is not None and (not isinstance(message_id, int) or not 0 <= message_id <= 32767):
        raise SchemaError(f"id must be an integer 0..32767, got {message_id!r}", source, f"{where}.id")
    max_bytes = raw.get("max_bytes")
    if max_bytes is not None and (not isinstance(max_bytes, int) or max_bytes < 1):
        raise SchemaError(f"max_bytes must be a positive integer, got {max_bytes!r}", source, f"{where}.max_bytes")
    group = raw.get("codec_group")
    if group not in (None, "dccl.presence", "dccl.default4", "dccl.default3", "dccl.default2"):
        raise SchemaError(f"unsupported codec_group {group!r}", source, f"{where}.codec_group")
    raw_fields = raw.get("field", [])
    if not isinstance(raw_fields, list):
        raise SchemaError("`field` must be an array of tables ([[message.field]])", source, f"{where}.field")
    fields = [_build_field(name, source, f, version, group == "dccl.presence", raw_by_name, build) for f in raw_fields]
    names = [f.name for f in fields]
    duplicates = {n for n in names if names.count(n) > 1}
    if duplicates:
        raise SchemaError(f"duplicate field name(s) {sorted(duplicates)}", source, where)
    oneofs: dict[str, list[str]] = {}
    for f in fields:
        if f.oneof:
            oneofs.setdefault(f.oneof, []).append(f.name)
        if f.in_head:
            if f.codec is None or f.label == "repeated" or f.oneof or f.codec.min_bits(f.label == "optional") != f.codec.max_bits(f.label == "optional"):
                raise SchemaError("in_head fields must have a fixed size (not repeated, not variable-length, not oneof)",
                                  source, f"{where}.field[{f.name}].in_head")
    sequence_field = raw.get("sequence_field")
    if sequence_field is not None:
        target = next((f for f in fields if f.name == sequence_field), None)
        if target is None or target.label != "required" or not isinstance(target.codec, NumericCodec) or not target.codec.integer:
            raise SchemaError("sequence_field must name a required integer field", source, f"{where}.sequence_field")
    return MessageSchema(name, message_id, max_bytes, version, fields, bool(raw.get("omit_id", False)), sequence_field, source, oneofs)


# -- the field-codec registry -------------------------------------------------------------------------------------
# As DCCL has it: a field's `codec` names a field codec, registered for the codec versions it serves; the builder gets
# the field (FieldRequest) and returns its FieldCodec. "dccl.defaultN" and "dccl.presence" pick the default codec of
# the field's type; "dccl.presence" only changes how optional fields are marked (codec_version 3 and 4).


@dataclass(frozen=True)
class FieldRequest:
    """A field for a builder: its name, type and table, where it is in the schema (for errors), the message's
    codec_version, and `build(name)`, the schema of an embedded message."""

    name: str
    ftype: str
    raw: dict
    source: str
    where: str
    version: int
    build: Callable[[str], MessageSchema]


FIELD_CODECS: dict[tuple[str, int], Callable[[FieldRequest], FieldCodec]] = {}


def register_field_codec(name: str, builder: Callable[[FieldRequest], FieldCodec], versions=(2, 3, 4)) -> None:
    """Make `codec = "<name>"` available to fields of messages with these codec versions."""
    for version in versions:
        FIELD_CODECS[(name, version)] = builder


def codec_names() -> list[str]:
    """The registered field codecs' names, in registration order."""
    return list(dict.fromkeys(name for name, _ in FIELD_CODECS))


def _default_codec(f: FieldRequest) -> FieldCodec:
    """DCCL's default codec of the field's type."""
    if f.ftype in INTEGER_TYPES or f.ftype in ("double", "float"):
        return _numeric(f.name, f.ftype, f.raw, f.source, f.where)
    if f.ftype == "bool":
        return BoolCodec(f.name)
    if f.ftype == "enum":
        return _enum(f.name, f.raw, f.source, f.where, f.version)
    if f.ftype in ("string", "bytes"):
        max_length = f.raw.get("max_length")
        if not isinstance(max_length, int) or max_length < 1:
            raise SchemaError(f"{f.ftype} fields need `max_length` >= 1, got {max_length!r}", f.source, f"{f.where}.max_length")
        if f.version == 2 and f.ftype == "string" and max_length > 255:
            raise SchemaError("codec_version 2 strings are limited to 255 bytes", f.source, f"{f.where}.max_length")
        return StringCodec(f.name, max_length, f.version, f.ftype == "string")
    return MessageFieldCodec(f.name, f.build(f.ftype), f.version)  # an embedded message


def _static_codec(f: FieldRequest) -> StaticCodec:
    if "static_value" not in f.raw:
        raise SchemaError("dccl.static needs `static_value`", f.source, f"{f.where}.static_value")
    return StaticCodec(f.name, _static_value(f.ftype, f.raw["static_value"], f.source, f.where))


for _version in (2, 3, 4):
    register_field_codec(f"dccl.default{_version}", _default_codec)
register_field_codec("dccl.time", lambda f: _time(f.name, f.ftype, f.raw, f.source, f.where))
register_field_codec("dccl.static", _static_codec)
register_field_codec("dccl.presence", _default_codec, versions=(3, 4))
