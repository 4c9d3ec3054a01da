"""Sentence field types: the text a modem writes, to and from Python values.

Number syntax is what the firmware prints and nothing more: integers are `-?digits` (leading zeros allowed,
`0129`, `-01`), reals `-?digits[.digits]`; no `+`, no `_`, no exponent, no `0x`, no `inf`/`nan`. Hex data is
pairs of hex digits with no spaces. Times keep their sub-second digits to the microsecond; digits beyond that
that are not zero are an error, never cut silently, in `hhmmss`, `timestamp` and `iso8601` fields alike.
Text fields (str, rest, sentence) drop surrounding spaces; the other types accept none: the User's Guide prints
`$CAMFD,6441,32,0440, 0138*41`, but its checksum shows the modem wrote no space there.
"""

from __future__ import annotations

import base64
import binascii
import datetime as dt
import decimal
import re
from dataclasses import dataclass

from .views import NestedSentence

UTC = dt.timezone.utc
TYPES = {"int", "float", "str", "hex", "hexint", "hhmmss", "date", "timestamp", "iso8601", "clock_mode", "rest",
         "sentence", "fdp_frames", "int_list"}
# Types that take the rest of the sentence (commas included); only the last field of a layout may have one.
TAIL_TYPES = {"rest", "sentence"}
TEXT_TYPES = {"str", "rest", "sentence"}

_INT = re.compile(r"-?\d+")
_REAL = re.compile(r"-?(?:\d+\.?\d*|\.\d+)")
_HEX = re.compile(r"(?:[0-9A-Fa-f]{2})*")
_HEXINT = re.compile(r"[0-9A-Fa-f]+")
_HHMMSS = re.compile(r"(\d{2})(\d{2})(\d{2})(?:\.(\d+))?")
_DATE = re.compile(r"(\d{4})(\d{2})(\d{2})")
_TIMESTAMP = re.compile(r"(\d{4})(\d{2})(\d{2})(\d{2})(\d{2})(\d{2})(?:\.(\d+))?")
_ISO = re.compile(r"(\d{4})-(\d{2})-(\d{2})T(\d{2}):(\d{2}):(\d{2})(?:\.(\d+))?Z?")


@dataclass(frozen=True)
class FdpFrame:
    """One frame of a `$CARDP`/`$CARFP` frame list (`crc;nbytes;data`): `data` is None when the CRC failed."""

    crc_ok: bool
    num_bytes: int
    data: bytes | None


def parse_int(text: str) -> int:
    if not _INT.fullmatch(text):
        raise ValueError("expected an integer (digits with an optional leading '-')")
    return int(text)


def parse_real(text: str) -> float:
    if not _REAL.fullmatch(text):
        raise ValueError("expected a decimal number (digits, optional '-' and '.')")
    return float(text)


def microseconds(fraction: str | None) -> int:
    """The microseconds of a fractional-second digit string; more digits are allowed only if they are zeros."""
    if not fraction:
        return 0
    if len(fraction) > 6 and fraction[6:].strip("0"):
        raise ValueError(f"{len(fraction)} fractional digits: finer than a microsecond, which would be lost")
    return int(fraction[:6].ljust(6, "0"))


def from_text(kind: str, text: str, values: tuple[str, ...] = ()):
    """The value of one field's text (already stripped of surrounding spaces). Raises ValueError. A `sentence`
    field is read by the registry instead (`registry.interpret`), since a nested sentence needs the table."""
    if kind in ("int", "clock_mode"):
        return parse_int(text)
    if kind == "float":
        return parse_real(text)
    if kind in ("str", "rest"):
        if values and text not in values:
            raise ValueError(f"expected one of {', '.join(values)}")
        return text
    if kind == "hex":
        if not _HEX.fullmatch(text):
            raise ValueError("expected hex digit pairs with no spaces")
        return bytes.fromhex(text)
    if kind == "hexint":
        if not _HEXINT.fullmatch(text):
            raise ValueError("expected hex digits (no 0x, no sign)")
        return int(text, 16)
    if kind == "hhmmss":
        m = _HHMMSS.fullmatch(text)
        if not m:
            raise ValueError("expected hhmmss[.ffffff]")
        return dt.time(int(m.group(1)), int(m.group(2)), int(m.group(3)), microseconds(m.group(4)))
    if kind == "date":
        m = _DATE.fullmatch(text)
        if not m:
            raise ValueError("expected YYYYMMDD")
        return dt.date(int(m.group(1)), int(m.group(2)), int(m.group(3)))
    if kind in ("timestamp", "iso8601"):
        m = (_TIMESTAMP if kind == "timestamp" else _ISO).fullmatch(text)
        if not m:
            raise ValueError("expected yyyyMMddHHmmss[.ffffff]" if kind == "timestamp" else "expected YYYY-MM-DDTHH:MM:SS[.ffffff][Z]")
        return dt.datetime(*(int(g) for g in m.groups()[:6]), microseconds(m.group(7)), tzinfo=UTC)
    if kind == "int_list":
        return tuple(parse_int(part) for part in text.split(";"))
    if kind == "fdp_frames":
        return fdp_frames(text)
    raise ValueError(f"unknown type {kind}")


def fdp_frames(text: str) -> tuple[FdpFrame, ...]:
    """`crc;nbytes;data;crc;nbytes;data...` (a trailing `;` allowed, as the UG prints it). Data are hex (the
    default, 2 digits a byte) or base64 (`recv.base64data`); `nbytes` tells them apart."""
    parts = text.split(";")
    if len(parts) % 3 == 1 and parts[-1] == "":
        parts = parts[:-1]
    if len(parts) % 3:
        raise ValueError(f"expected crc;nbytes;data triples, got {len(parts)} parts")
    frames = []
    for i in range(0, len(parts), 3):
        crc, count, data = parts[i : i + 3]
        if crc not in ("0", "1"):
            raise ValueError(f"frame CRC flag {crc!r} is not 0 or 1")
        size = parse_int(count)
        frames.append(FdpFrame(crc == "1", size, _frame_data(data, size) if data else (b"" if crc == "1" and size == 0 else None)))
    return tuple(frames)


def _frame_data(data: str, size: int) -> bytes:
    if len(data) == 2 * size and _HEX.fullmatch(data):
        return bytes.fromhex(data)
    if len(data) == 4 * -(-size // 3):
        try:
            decoded = base64.b64decode(data, validate=True)
        except (binascii.Error, ValueError):
            decoded = None
        if decoded is not None and len(decoded) == size:
            return decoded
    raise ValueError(f"frame data {data[:24]!r} is neither {size} bytes of hex nor of base64")


def to_text(kind: str, value, decimals: int | None = None, width: int | None = None) -> str:
    """The text of one field's value (the inverse of `from_text`, with the table's formatting hints)."""
    if kind in ("int", "clock_mode"):
        return str(int(value))
    if kind == "float":
        # Fixed point always: the shortest digits that read back exactly, never an exponent (no firmware writes one).
        return f"{value:.{decimals}f}" if decimals is not None else format(decimal.Decimal(repr(float(value))), "f")
    if kind in ("str", "rest"):
        return str(value)
    if kind == "hex":
        return bytes(value).hex()
    if kind == "hexint":
        return f"{int(value):0{width or 1}x}"
    if kind == "hhmmss":
        return value.strftime("%H%M%S") + _fraction(value.microsecond, decimals or 0)
    if kind == "date":
        return value.strftime("%Y%m%d")
    if kind == "timestamp":
        return value.strftime("%Y%m%d%H%M%S") + _fraction(value.microsecond, decimals or 0)
    if kind == "iso8601":
        return value.strftime("%Y-%m-%dT%H:%M:%S") + _fraction(value.microsecond, decimals or 0) + "Z"
    if kind == "sentence":  # text, a Sentence, or a NestedSentence as read
        if isinstance(value, NestedSentence):
            return value.text
        return value if isinstance(value, str) else ",".join((value.address,) + tuple(value.fields))
    if kind == "int_list":
        return ";".join(str(int(v)) for v in value)
    if kind == "fdp_frames":
        return ";".join(f"{int(f.crc_ok)};{f.num_bytes};{f.data.hex() if f.data else ''}" for f in value)
    raise ValueError(f"unknown type {kind}")


def _fraction(microsecond: int, decimals: int) -> str:
    if decimals <= 0:
        return ""
    return "." + f"{microsecond:06d}"[:decimals]
