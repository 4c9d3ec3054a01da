"""NMEA-style sentences of the Micro-Modem: parse a line into a `Sentence`, format a `Sentence` into a line.

A sentence is `$` + talker (2 letters) + sentence id (3 letters) + `,`-separated fields + `*hh` + CRLF. The
checksum is the XOR of the bytes between `$` and `*` as two hex digits (compared case-insensitively), or,
for MM2 ports with `uart<n>.crc32=1`, a CRC-32 as 8 hex digits (reflected polynomial 0xD663B05D, init and
final xor 0xFFFFFFFF, as in WHOI's pyAcomms).

Checksum policy is stated at each call (`Checksum.REQUIRE` by default: a modem always appends one);
`Checksum.ALLOW_MISSING` is for host input, where the modem itself accepts commands without a checksum.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from ..errors import ChecksumError, MalformedSentenceError

__all__ = ["Sentence", "Checksum", "parse", "format_sentence", "encode_line", "xor_checksum", "crc32_checksum"]


class Checksum(enum.Enum):
    REQUIRE = "require"  # a valid XOR or CRC-32 checksum must be present
    ALLOW_MISSING = "allow-missing"  # no `*` is accepted; a present checksum must still be valid


def xor_checksum(body: str) -> int:
    value = 0
    for byte in body.encode("latin-1"):
        value ^= byte
    return value


def _crc32_table() -> list[int]:
    table = []
    for n in range(256):
        c = n
        for _ in range(8):
            c = (c >> 1) ^ 0xD663B05D if c & 1 else c >> 1
        table.append(c)
    return table


_CRC32_TABLE = _crc32_table()


def crc32_checksum(body: str) -> int:
    crc = 0xFFFFFFFF
    for byte in body.encode("latin-1"):
        crc = (crc >> 8) ^ _CRC32_TABLE[(crc ^ byte) & 0xFF]
    return crc ^ 0xFFFFFFFF


@dataclass(frozen=True)
class Sentence:
    """A parsed sentence. `fields` are the raw strings after the address, in order."""

    talker: str
    sentence_id: str
    fields: tuple[str, ...]
    checksum_kind: str = "xor"  # "xor", "crc32" or "none" (what the line carried / what to write)

    @property
    def address(self) -> str:
        return self.talker + self.sentence_id

    def field(self, number: int) -> str:
        """Field by its 1-based number, as the manuals count."""
        return self.fields[number - 1]


_HEX = set("0123456789abcdefABCDEF")


def _check_address(address: str, line: str) -> None:
    if len(address) != 5 or not address.isascii() or not address.isalnum() or not address[:2].isalpha():
        raise MalformedSentenceError("address must be 2 talker letters and a 3-character sentence id", line)
    if not address.isupper():
        raise MalformedSentenceError("address must be upper case", line)


def parse(line: str | bytes, checksum: Checksum = Checksum.REQUIRE) -> Sentence:
    """Parse one line (with or without its CR/LF). Raises `MalformedSentenceError` or `ChecksumError`."""
    if isinstance(line, (bytes, bytearray)):
        line = bytes(line).decode("latin-1")
    text = line.rstrip("\r\n")
    if not text.startswith("$"):
        raise MalformedSentenceError("a sentence starts with '$'", line)
    if any(not (32 <= ord(ch) < 127) for ch in text):
        raise MalformedSentenceError("non-printable or non-ASCII character in sentence", line)
    star = text.rfind("*")
    body, tail = (text[1:star], text[star + 1 :]) if star >= 0 else (text[1:], None)
    if "*" in body:
        raise MalformedSentenceError("more than one '*' in sentence", line)
    parts = body.split(",")
    _check_address(parts[0], line)
    if tail is not None:
        kind = _verify_checksum(body, tail, line)
    elif checksum is Checksum.REQUIRE:
        raise ChecksumError("checksum required but missing", line)
    else:
        kind = "none"
    return Sentence(parts[0][:2], parts[0][2:], tuple(parts[1:]), kind)


def _verify_checksum(body: str, tail: str, line: str) -> str:
    if len(tail) not in (2, 8) or not set(tail) <= _HEX:
        raise ChecksumError("checksum must be 2 (XOR) or 8 (CRC-32) hex digits", line)
    if len(tail) == 2:
        expected, kind = xor_checksum(body), "xor"
    else:
        expected, kind = crc32_checksum(body), "crc32"
    if int(tail, 16) != expected:
        width = len(tail)
        raise ChecksumError(f"checksum {tail} does not match computed {expected:0{width}X}", line)
    return kind


def format_sentence(sentence: Sentence, checksum_kind: str | None = None) -> str:
    """The line for a sentence (no terminator). Fields must not contain `,`, `*`, `$` or line breaks."""
    for value in sentence.fields:
        if any(ch in value for ch in ",*$\r\n") or any(not (32 <= ord(ch) < 127) for ch in value):
            raise MalformedSentenceError(f"field {value!r} contains a character a sentence cannot carry")
    _check_address(sentence.address, sentence.address)
    body = ",".join((sentence.address,) + tuple(sentence.fields))
    kind = checksum_kind or sentence.checksum_kind
    if kind == "xor":
        return f"${body}*{xor_checksum(body):02X}"
    if kind == "crc32":
        return f"${body}*{crc32_checksum(body):08X}"
    if kind == "none":
        return f"${body}"
    raise ValueError(f"unknown checksum kind {kind!r}")


def encode_line(sentence: Sentence, checksum_kind: str | None = None) -> bytes:
    """The bytes to write to a port: the formatted sentence and CR LF."""
    return (format_sentence(sentence, checksum_kind) + "\r\n").encode("ascii")
