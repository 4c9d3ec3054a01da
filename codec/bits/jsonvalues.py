"""Message values to and from JSON: bytes fields travel as hex strings, everything else as itself."""

from __future__ import annotations

from ..errors import CodecError
from .schema import MessageSchema


def from_json(schema: MessageSchema, values: dict) -> dict:
    if not isinstance(values, dict):
        raise CodecError(f"{schema.name}: values must be a JSON object, got {type(values).__name__}")
    out = {}
    for f in schema.fields:
        if f.name not in values:
            continue
        value = values[f.name]
        out[f.name] = [_one(f, v) for v in value] if f.label == "repeated" and isinstance(value, list) else _one(f, value)
    out.update({k: v for k, v in values.items() if k not in out})  # unknown keys: let the codec name them
    return out


def _one(f, value):
    if f.type == "bytes" and isinstance(value, str):
        try:
            return bytes.fromhex(value)
        except ValueError:
            raise CodecError(f"{f.name}: bytes must be given as hex, got {value!r}") from None
    if f.message is not None and isinstance(value, dict):
        return from_json(f.message, value)
    return value


def to_json(values):
    if isinstance(values, dict):
        return {k: to_json(v) for k, v in values.items()}
    if isinstance(values, list):
        return [to_json(v) for v in values]
    if isinstance(values, bytes):
        return values.hex()
    return values
