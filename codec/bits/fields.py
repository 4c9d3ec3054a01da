"""Field codecs, one class per field type, bit-compatible with DCCL 4.2's default codecs (v2, v3, v4).

Each codec knows its worst- and best-case size without a value, encodes one value (or None = not set) in
its required or optional encoding, and decodes one. Bounds are enforced by the `Policy` of the call:
``strict`` (default) raises `OutOfRangeError`; ``clamp`` moves a number onto its nearest bound and truncates
strings; ``dccl`` does what DCCL's non-strict mode does (an out-of-range number is written as all-zero bits, so it
decodes as min or as not set; strings are truncated). Decoding refuses codes outside the schema unless the policy
is ``dccl``, where DCCL's own (unchecked) value is returned, and a code DCCL cannot map to a value (an enum code
that names no value) leaves the field unset, as DCCL does.
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass

from ..errors import CodecError, DecodeError, OutOfRangeError
from .bitio import BitReader, BitWriter, ceil_log2


class Policy(enum.Enum):
    """What a field codec does with a value outside its bounds (see the module docstring): STRICT raises, CLAMP
    moves it onto the nearest bound, DCCL does what DCCL's non-strict mode does."""

    STRICT = "strict"
    CLAMP = "clamp"
    DCCL = "dccl"


@dataclass
class Context:
    """Per-call state: the policy, the message being coded (for error messages), the reference clock (s since the
    epoch; needed only to decode time-of-day fields, and given by the caller: the codec never reads a clock)."""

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
    """x rounded to IEEE single precision (what a C++ `float` holds)."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def _cmod(a: int, b: int) -> int:
    """C++'s integer remainder: it takes the sign of the dividend (Python's % takes the sign of the divisor)."""
    r = abs(a) % abs(b)
    return -r if a < 0 else r


def dccl_quantize(x: float, interval: float) -> float:
    """`dccl::quantize` for doubles: round half up (toward +inf) to a multiple of `interval`, in double arithmetic."""
    if interval >= 1:
        return math.floor(x / interval + 0.5) * interval
    inverse = 1.0 / interval
    return math.floor(x * inverse + 0.5) / inverse


def dccl_quantize_int(value: int, interval: float) -> int:
    """`dccl::quantize` for integers: unchanged for a fractional interval; otherwise the C++ remainder path, which
    rounds positives half up and truncates negatives toward zero (-17 at interval 10 gives -10)."""
    if interval - int(interval) >= _EPSILON:
        return value
    step = int(interval)
    remainder = _cmod(value, step)
    value -= remainder
    if remainder >= interval / 2:
        value += step
    return value


def dccl_round_int(value: int, digits: int) -> int:
    """`dccl::round` for integers to `digits` decimal places (negative: tens, hundreds...), C++ remainder rules."""
    if digits >= 0:
        return value
    scaling = int(10.0 ** -digits)
    remainder = _cmod(value, scaling)
    value -= remainder
    if remainder >= scaling // 2:
        value += scaling
    return value


_EPSILON = 2.0 ** -52  # std::numeric_limits<double>::epsilon()


class NumericCodec(FieldCodec):
    """Integers and reals on [min, max] with a resolution, with the arithmetic of DCCL's numeric codec for the
    field's C++ wire type: `double`, `float` (every intermediate rounded to single precision) or an integer type
    (int32/int64/uint32/uint64, where a fractional resolution scales: [0, 10] at precision 1 sends u = 10 v).
    The code is u = q(x) - q(min) in units of the resolution, +1 if optional (0 = not set)."""

    def __init__(self, name: str, low: float, high: float, resolution: float, integer: bool, single: bool = False):
        self.name, self.low, self.high, self.integer, self.single = name, low, high, integer, single
        self.resolution = float(resolution)
        self.kind = "int" if integer else "float" if single else "double"
        span = (float(high) - float(low)) / self.resolution  # in doubles, as DCCL sizes it
        self._required_bits = ceil_log2(math.ceil(span + 1.0))
        self._optional_bits = ceil_log2(math.ceil((span + 1.0) + 1.0))
        self.qmin = self._quantize_min()
        self.max_code = self._max_code()

    def max_bits(self, optional: bool) -> int:
        return self._optional_bits if optional else self._required_bits

    # --- the three arithmetics, one method each way -------------------------------------------------------------

    def quantize(self, x):
        """The value DCCL compares against the bounds (in the field's wire type)."""
        if self.kind == "int":
            return dccl_quantize_int(int(x), self.resolution)
        if self.kind == "float":
            return _f32(dccl_quantize(_f32(x), self.resolution))
        return dccl_quantize(x, self.resolution)

    def _quantize_min(self):
        if self.kind == "int":
            return dccl_quantize_int(math.trunc(self.low), self.resolution)  # static_cast<WireType>(min())
        return self.quantize(self.low)

    def _code(self, q) -> int:
        """The unsigned code of an in-range quantised value (before the optional +1)."""
        res = self.resolution
        if self.kind == "int":
            offset = q - self.qmin
            return math.trunc(offset / res) if res >= 1 else math.trunc(offset * (1.0 / res))
        if self.kind == "float":
            offset = _f32(q - self.qmin)
            scaled = _f32(offset / res) if res >= 1 else _f32(offset * (1.0 / res))
            return int(_f32(math.floor(scaled + 0.5)))
        offset = q - self.qmin
        scaled = offset / res if res >= 1 else offset * (1.0 / res)
        return int(math.floor(scaled + 0.5))

    def value_of(self, code: int):
        """The decoded value of an unsigned code (after removing the optional +1)."""
        res = self.resolution
        if self.kind == "int":
            wire = math.trunc(code * res) if res >= 1 else math.trunc(code / (1.0 / res))
            return dccl_quantize_int(wire + self.qmin, res)
        if self.kind == "float":
            wire = _f32(float(code))
            wire = _f32(wire * res) if res >= 1 else _f32(wire / (1.0 / res))
            return self.quantize(_f32(wire + self.qmin))
        v = code * res if res >= 1 else code / (1.0 / res)
        return dccl_quantize(v + self.qmin, res)

    def _in_range(self, q) -> bool:
        return not (q < self.low or q > self.high)

    def _max_code(self) -> int:
        """The largest code an encoder sends for an in-range value. The bound itself may quantise past max (a bound
        off the resolution grid, or 0.05f > 0.05 in single precision), so step down to the last code whose value is
        within the bounds."""
        code = self._code(self.quantize(self.high))
        while code > 0 and self.value_of(code) > self.high:
            code -= 1
        return max(code, 0)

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
        q = self.quantize(value)
        if self._in_range(q):
            code = min(self._code(q), self.max_code)
        elif ctx.policy is Policy.STRICT:
            raise OutOfRangeError(ctx.message, self.name, value, self._bound())
        elif ctx.policy is Policy.DCCL:
            writer.write(0, bits)  # DCCL's non-strict mode: all-zero bits (min if required, unset if optional)
            return
        else:
            code = self.max_code if q > self.high else 0
        writer.write(code + 1 if optional else code, bits)

    def decode(self, reader, optional, ctx):
        code = _read_code(reader, self.max_bits(optional), optional)
        if code is None:
            return None
        if code > self.max_code and ctx.policy is not Policy.DCCL:
            raise DecodeError(f"{ctx.message}.{self.name}: wire code {code} decodes to {self.value_of(code)!r},"
                              f" outside {self._bound()}")
        return self.value_of(code)


class TimeCodec(NumericCodec):
    """DCCL's time codec: the time of day (modulo `num_days` days) as a number of seconds on [0, 86400 num_days].

    A `double` field holds seconds, an (u)int64 field microseconds. The resolution is 1 s unless `precision` is
    given, counted in the field's own unit (int64 with precision -1: 10 us). Decoding restores the full time from
    the reference clock `ctx.now_s` (seconds since the epoch, truncated to whole seconds as DCCL's clock is),
    choosing the period that holds `now` unless the time is more than half a period away from it; exactly half a
    period stays in now's period. Sender and receiver clocks must agree to within half a period (12 h)."""

    def __init__(self, name: str, integer: bool, precision: int | None = None, num_days: int = 1,
                 resolution: float | None = None):
        self.time_integer = integer
        self.conversion = 1_000_000 if integer else 1
        self.period_s = 86400.0 * num_days
        # DCCL: precision() is 0 when unset, else the field's precision plus log10 of its unit conversion.
        self.time_precision = 0.0 if precision is None else precision + math.log10(self.conversion)
        if precision is not None:
            res = 10.0 ** -self.time_precision
        else:
            res = 1.0 if resolution is None else float(resolution)
        super().__init__(name, 0, self.period_s, res, integer=False)
        # Decoded times are rounded to this many decimals of the field's unit (DCCL's post_decode).
        self.round_digits = int(self.time_precision - math.log10(self.conversion))

    def encode(self, writer, value, optional, ctx):
        if value is not None:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise OutOfRangeError(ctx.message, self.name, value, "a time (s or us since the epoch)")
            if isinstance(value, float) and not math.isfinite(value):
                raise OutOfRangeError(ctx.message, self.name, value, "a finite time")
            if self.time_integer and isinstance(value, float) and value != int(value):
                raise OutOfRangeError(ctx.message, self.name, value, "an integer number of microseconds")
            seconds = float(value) / self.conversion
            value = math.fmod(seconds, self.period_s)  # C fmod: a time before the epoch is negative, out of range
        super().encode(writer, value, optional, ctx)

    def decode(self, reader, optional, ctx):
        encoded = super().decode(reader, optional, ctx)
        if encoded is None:
            return None
        if ctx.now_s is None:
            raise CodecError(f"{ctx.message}.{self.name}: a time-of-day field needs the reference clock now_s")
        now = math.trunc(ctx.now_s)
        period = int(self.period_s)
        day_start = now - _cmod(now, period)
        today = now - day_start
        if encoded - today > period // 2:
            day_start -= period
        elif today - encoded > period // 2:
            day_start += period
        if self.time_integer:
            return dccl_round_int(math.trunc(self.conversion * (day_start + encoded)), self.round_digits)
        scaling = 10.0 ** self.round_digits
        return math.floor((day_start + encoded) * scaling + 0.5) / scaling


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
        if code > 2 and ctx.policy is not Policy.DCCL:
            raise DecodeError(f"{ctx.message}.{self.name}: bool wire code {code} is not 0, 1 or 2")
        return code >= 2  # DCCL returns bool(code - 1): the unused code 3 reads as true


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
        raw = reader.read(self.max_bits(optional))
        if optional and raw == 0:
            return None
        code = raw - 1 if optional else raw
        if self.packed:
            if code < len(self.names):
                return self.names[code]
            meaning = f"enum index {code}"
        else:
            if code + self.low in self.by_number:
                return self.by_number[code + self.low]
            meaning = f"enum number {code + self.low}"
        if ctx.policy is Policy.DCCL:
            return None  # DCCL: a code that names no value leaves the field unset
        raise DecodeError(f"{ctx.message}.{self.name}: wire code {raw} ({meaning}) names no value of {self.values}")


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
    """`dccl.static`: zero bits; the encoder ignores the value and the decoder always yields the schema's
    `static_value`, read as DCCL reads it (see `schema._static_value`)."""

    def __init__(self, name: str, value):
        self.name, self.value = name, value

    def max_bits(self, optional):
        return 0

    def encode(self, writer, value, optional, ctx):
        return None

    def decode(self, reader, optional, ctx):
        return self.value
