"""Field codecs, one class per field type, bit-compatible with DCCL's default codecs (v2, v3, v4).

Each codec knows its worst- and best-case size without a value, encodes one value (or None = not set) in
its required or optional encoding, and decodes one. Bounds are enforced by the `Policy` of the call:
``strict`` (default) raises `OutOfRangeError`; ``clamp`` moves a number onto its nearest bound and truncates
strings; ``dccl`` does what DCCL's non-strict mode does (an out-of-range number is written as all-zero bits, so it
decodes as min or as not set; strings are truncated). Decoding refuses codes outside the schema unless the policy
is ``dccl``, where DCCL's own (unchecked) value is returned.
"""

from __future__ import annotations

import enum
import math
import struct
import time
from dataclasses import dataclass

from ..errors import DecodeError, OutOfRangeError
from .bitio import BitReader, BitWriter, ceil_log2


class Policy(enum.Enum):
    STRICT = "strict"
    CLAMP = "clamp"
    DCCL = "dccl"


@dataclass
class Context:
    """Per-call state: the policy, the message being coded (for error messages), the reference time (s)."""

    policy: Policy
    message: str
    now_s: float | None = None


class FieldCodec:
    """Contract: `max_bits(optional)`, `min_bits(optional)`, `encode(w, value, optional, ctx)`, `decode(r, optional, ctx)`."""

    name: str

    def max_bits(self, optional: bool) -> int:
        raise NotImplementedError

    def min_bits(self, optional: bool) -> int:
        return self.max_bits(optional)

    def encode(self, writer: BitWriter, value, optional: bool, ctx: Context) -> None:
        raise NotImplementedError

    def decode(self, reader: BitReader, optional: bool, ctx: Context):
        raise NotImplementedError


def _read_code(reader: BitReader, bits: int, optional: bool) -> int | None:
    """The value code of a field; optional encodings reserve code 0 for "not set"."""
    code = reader.read(bits)
    if not optional:
        return code
    return None if code == 0 else code - 1


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


class NumericCodec(FieldCodec):
    """Integers and reals on [min, max] with a resolution: u = round(x / res) - round(min / res), +1 if optional."""

    def __init__(self, name: str, low: float, high: float, resolution: float, integer: bool, single: bool = False):
        self.name, self.low, self.high, self.integer, self.single = name, low, high, integer, single
        self.resolution = int(round(resolution)) if integer and resolution > 1 else resolution
        self.qmin = self.quantize(low)
        span = (high - low) / resolution  # in doubles, as DCCL sizes it
        self._required_bits = ceil_log2(math.ceil(span + 1))
        self._optional_bits = ceil_log2(math.ceil(span + 2))
        self.max_code = self._code(self.quantize(high))

    def max_bits(self, optional: bool) -> int:
        return self._optional_bits if optional else self._required_bits

    def quantize(self, x):
        res = self.resolution
        if self.integer:
            if res > 1:
                # DCCL's integer path: C++ remainder truncates toward zero, so negatives round toward zero.
                remainder = int(math.fmod(x, res))
                q = int(x) - remainder
                return q + res if remainder >= res / 2 else q
            return int(x)
        if res < 1:
            inverse = 1.0 / res
            return math.floor(x * inverse + 0.5) / inverse
        return math.floor(x / res + 0.5) * res

    def _code(self, q) -> int:
        offset = q - self.qmin
        if self.integer:
            return int(offset // self.resolution) if self.resolution > 1 else int(offset)
        scaled = offset * (1.0 / self.resolution) if self.resolution < 1 else offset / self.resolution
        return int(math.floor(scaled + 0.5))

    def _bound(self) -> str:
        return f"[{self.low:g}, {self.high:g}]"

    def encode(self, writer, value, optional, ctx):
        bits = self.max_bits(optional)
        if value is None:
            writer.write(0, bits)
            return
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise OutOfRangeError(ctx.message, self.name, value, "a number")
        if isinstance(value, float) and not math.isfinite(value):
            raise OutOfRangeError(ctx.message, self.name, value, self._bound())
        if self.integer and isinstance(value, float):
            if value != int(value):
                raise OutOfRangeError(ctx.message, self.name, value, "an integer")
            value = int(value)
        if self.single:
            value = _f32(value)
        q = self.quantize(value)
        if not (self.low <= q <= self.high):
            if ctx.policy is Policy.STRICT:
                raise OutOfRangeError(ctx.message, self.name, value, self._bound())
            if ctx.policy is Policy.DCCL:
                writer.write(0, bits)
                return
            q = self.quantize(min(max(value, self.low), self.high))
            q = min(max(q, self.qmin), self.quantize(self.high))
        code = self._code(q)
        writer.write(code + 1 if optional else code, bits)

    def value_of(self, code: int):
        res = self.resolution
        if self.integer:
            return int(code * res + self.qmin) if res > 1 else int(code + self.qmin)
        v = code * res if res >= 1 else code / (1.0 / res)
        return self.quantize(v + self.qmin)

    def decode(self, reader, optional, ctx):
        code = _read_code(reader, self.max_bits(optional), optional)
        if code is None:
            return None
        if code > self.max_code and ctx.policy is not Policy.DCCL:
            raise DecodeError(f"{ctx.message}.{self.name}: decoded value {self.value_of(code)!r} is outside {self._bound()}")
        return self.value_of(code)


class TimeCodec(NumericCodec):
    """DCCL's time codec: time of day (modulo num_days), seconds for reals, microseconds for integers.

    Decoding restores the full time from the reference clock (`ctx.now_s`, seconds since the epoch), choosing the
    period within +-half of it, so sender and receiver clocks must agree to within 12 h (one day)."""

    def __init__(self, name: str, integer: bool, resolution: float, num_days: int = 1):
        self.period = 86400 * num_days * (1_000_000 if integer else 1)
        super().__init__(name, 0, self.period, resolution, integer)

    def encode(self, writer, value, optional, ctx):
        if value is not None:
            value = value % self.period if self.integer else math.fmod(value, self.period)
        super().encode(writer, value, optional, ctx)

    def decode(self, reader, optional, ctx):
        value = super().decode(reader, optional, ctx)
        if value is None:
            return None
        now = ctx.now_s if ctx.now_s is not None else time.time()
        now_units = now * 1_000_000 if self.integer else now
        turns = round((now_units - value) / self.period)
        full = value + turns * self.period
        return int(full) if self.integer else float(full)


class BoolCodec(FieldCodec):
    def __init__(self, name: str):
        self.name = name

    def max_bits(self, optional):
        return 2 if optional else 1

    def encode(self, writer, value, optional, ctx):
        if value is None:
            writer.write(0, self.max_bits(optional))
            return
        if not isinstance(value, bool):
            raise OutOfRangeError(ctx.message, self.name, value, "true or false")
        writer.write(int(value) + (1 if optional else 0), self.max_bits(optional))

    def decode(self, reader, optional, ctx):
        code = reader.read(self.max_bits(optional))
        if not optional:
            return bool(code)
        if code == 0:
            return None
        if code > 2:
            if ctx.policy is not Policy.DCCL:
                raise DecodeError(f"{ctx.message}.{self.name}: bool code {code} is not 0, 1 or 2")
        return code == 2


class EnumCodec(FieldCodec):
    """Packed: the declaration index. Unpacked (`packed_enum = false`): the number minus the smallest number."""

    def __init__(self, name: str, values: dict[str, int], packed: bool = True):
        self.name, self.values, self.packed = name, dict(values), packed
        self.names = list(values)
        self.by_number = {number: label for label, number in values.items()}
        numbers = list(values.values())
        self.low, self.high = min(numbers), max(numbers)
        count = len(values) if packed else self.high - self.low + 1
        self._required_bits = ceil_log2(count)
        self._optional_bits = ceil_log2(count + 1)

    def max_bits(self, optional):
        return self._optional_bits if optional else self._required_bits

    def encode(self, writer, value, optional, ctx):
        if value is None:
            writer.write(0, self.max_bits(optional))
            return
        if isinstance(value, int) and not isinstance(value, bool) and value in self.by_number:
            value = self.by_number[value]
        if value not in self.values:
            raise OutOfRangeError(ctx.message, self.name, value, f"the enum values {self.names}")
        code = self.names.index(value) if self.packed else self.values[value] - self.low
        writer.write(code + (1 if optional else 0), self.max_bits(optional))

    def decode(self, reader, optional, ctx):
        code = _read_code(reader, self.max_bits(optional), optional)
        if code is None:
            return None
        if self.packed:
            if code < len(self.names):
                return self.names[code]
        elif code + self.low in self.by_number:
            return self.by_number[code + self.low]
        raise DecodeError(f"{ctx.message}.{self.name}: enum code {code} names no value of {self.names}")


class StringCodec(FieldCodec):
    """Strings (text) and bytes, in the layout of the message's codec version:

    v2 string: 8-bit length + bytes (empty = not set); v3 string: cl2(max+1)-bit length + bytes (empty = not set);
    v2/v3 bytes: exactly max_length bytes, zero padded, with a presence bit if optional;
    v4 string and bytes (`dccl.var_bytes`): [presence bit if optional] cl2(max+1)-bit length + bytes."""

    def __init__(self, name: str, max_length: int, version: int, text: bool):
        self.name, self.max_length, self.version, self.text = name, max_length, version, text
        if version >= 4:
            self.layout = "var"
        elif text:
            self.layout = "len8" if version == 2 else "len"
        else:
            self.layout = "fixed"
        self.length_bits = 8 if self.layout == "len8" else ceil_log2(max_length + 1)

    def max_bits(self, optional):
        presence = 1 if optional and self.layout in ("var", "fixed") else 0
        if self.layout == "fixed":
            return presence + 8 * self.max_length
        return presence + self.length_bits + 8 * self.max_length

    def min_bits(self, optional):
        if self.layout == "fixed":
            return 1 if optional else 8 * self.max_length
        if self.layout == "var" and optional:
            return 1
        return self.length_bits

    def _as_bytes(self, value, ctx) -> bytes:
        if self.text:
            if not isinstance(value, str):
                raise OutOfRangeError(ctx.message, self.name, value, "a string")
            data = value.encode("utf-8")
        else:
            if not isinstance(value, (bytes, bytearray)):
                raise OutOfRangeError(ctx.message, self.name, value, "bytes")
            data = bytes(value)
        if len(data) > self.max_length:
            if ctx.policy is Policy.STRICT:
                raise OutOfRangeError(ctx.message, self.name, value, f"max_length {self.max_length} bytes")
            data = data[: self.max_length]
        return data

    def encode(self, writer, value, optional, ctx):
        data = None if value is None else self._as_bytes(value, ctx)
        if self.layout == "fixed":
            if optional:
                writer.write(0 if data is None else 1, 1)
                if data is None:
                    return
            writer.write_bytes((data or b"").ljust(self.max_length, b"\0"))
            return
        if self.layout == "var" and optional:
            writer.write(0 if data is None else 1, 1)
            if data is None:
                return
        data = data or b""
        writer.write(len(data), self.length_bits)
        writer.write_bytes(data)

    def decode(self, reader, optional, ctx):
        if self.layout == "fixed":
            if optional and reader.read(1) == 0:
                return None
            data = reader.read_bytes(self.max_length)
            return self._value(data, ctx)
        if self.layout == "var" and optional and reader.read(1) == 0:
            return None
        length = reader.read(self.length_bits)
        if length > self.max_length and ctx.policy is not Policy.DCCL:
            raise DecodeError(f"{ctx.message}.{self.name}: length {length} exceeds max_length {self.max_length}")
        data = reader.read_bytes(length)
        if self.layout in ("len", "len8") and length == 0:
            return None  # DCCL v2/v3: an empty string is indistinguishable from not set
        return self._value(data, ctx)

    def _value(self, data: bytes, ctx):
        if not self.text:
            return data
        try:
            return data.decode("utf-8")
        except UnicodeDecodeError:
            raise DecodeError(f"{ctx.message}.{self.name}: string is not valid UTF-8: {data!r}") from None


class StaticCodec(FieldCodec):
    """`dccl.static`: zero bits; decodes to the schema's static value."""

    def __init__(self, name: str, value):
        self.name, self.value = name, value

    def max_bits(self, optional):
        return 0

    def encode(self, writer, value, optional, ctx):
        return None

    def decode(self, reader, optional, ctx):
        return self.value
