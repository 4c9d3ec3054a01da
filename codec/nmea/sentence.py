"""NMEA-style sentences of the Micro-Modem: parse a line into a `Sentence`, format a `Sentence` into a line.

A sentence is `$` + talker (2 letters) + sentence id (3 letters) + `,`-separated fields + `*hh` + CRLF. The
checksum is the XOR of the bytes between `$` and `*` as two hex digits (compared case-insensitively), or,
for MM2 ports with `uart<n>.crc32=1`, a CRC-32 as 8 hex digits (reflected polynomial 0xD663B05D, init and
final xor 0xFFFFFFFF, as in WHOI's pyAcomms).

Talkers are checked against the ones the Micro-Modem uses (UG Table 1, plus `UP` for firmware updates, whose
replies `$UPMFWA`, `$UPDATA` and `$UPDONE` have 4-letter ids). A field may contain `$` (the `$CAPST` revision
string `CSAC($Rev: 16967 $)`); `*` only introduces the checksum.

Checksum policy is stated at each call (`Checksum.REQUIRE` by default: a modem always appends one, except to
`$CABBD` baseband dumps, UG p.59); `Checksum.ALLOW_MISSING` is for host input, where the modem itself accepts
commands without a checksum.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from ..errors import ChecksumError, MalformedSentenceError, NmeaError, UnknownTalkerError

__all__ = ["Sentence", "Checksum", "KNOWN_TALKERS", "parse", "format_sentence", "encode_line", "xor_checksum",
           "crc32_checksum", "checksum_matches"]

# UG Table 1: CC host, CA acoustic comms, SN LBL navigation, GP/PG GPS (aux port), XB transponder beacon; UG p.96:
# UP firmware update.
KNOWN_TALKERS = frozenset({"CC", "CA", "SN", "GP", "PG", "XB", "UP"})
# Sentences the firmware writes without a checksum (UG p.59: the legacy baseband dump).
UNCHECKSUMMED = frozenset({"CABBD"})


class Checksum(enum.Enum):
    """How `parse` treats a sentence's checksum."""

    REQUIRE = "require"  # a valid XOR or CRC-32 checksum must be present
    ALLOW_MISSING = "allow-missing"  # no `*` is accepted; a present checksum must still be valid


def xor_checksum(body: str) -> int:
    """The NMEA 0183 checksum of a sentence body (between `$` and `*`): the XOR of its bytes."""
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
    """The CRC-32 of a sentence body (between `$` and `*`), as the Micro-Modem's `*XXXXXXXX` checksums have it."""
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


def address_is_valid(address: str) -> bool:
    """2 upper-case talker letters and a 3-character upper-case id; the `UP` talker also has 4-letter ids."""
    if not address.isascii() or not address.isalnum() or not address.isupper() or not address[:2].isalpha():
        return False
    return len(address) == 5 or (len(address) == 6 and address.startswith("UP") and address.isalpha())


def _check_address(address: str, line: str) -> None:
    if not address_is_valid(address):
        raise MalformedSentenceError(f"address {address!r} is not 2 upper-case talker letters and a 3-character id", line)
    if address[:2] not in KNOWN_TALKERS:
        raise UnknownTalkerError(f"talker {address[:2]!r} (address {address!r}) is not one the Micro-Modem uses"
                                 f" ({', '.join(sorted(KNOWN_TALKERS))})", line, address[:2])


def parse(line: str | bytes, checksum: Checksum = Checksum.REQUIRE) -> Sentence:
    """Parse one line (with or without its CR/LF). Raises `MalformedSentenceError` (`UnknownTalkerError`) or
    `ChecksumError`, each naming what it found."""
    if isinstance(line, (bytes, bytearray)):
        line = bytes(line).decode("latin-1")
    text = line.rstrip("\r\n")
    if not text.startswith("$"):
        raise MalformedSentenceError(f"a sentence starts with '$', this line with {text[:1]!r}", line)
    bad = next((ch for ch in text if not 32 <= ord(ch) < 127), None)
    if bad is not None:
        raise MalformedSentenceError(f"non-printable or non-ASCII character {bad!r} in sentence", line)
    star = text.rfind("*")
    body, tail = (text[1:star], text[star + 1 :]) if star >= 0 else (text[1:], None)
    if "*" in body:
        raise MalformedSentenceError(f"more than one '*' in sentence ({text.count('*')})", line)
    parts = body.split(",")
    _check_address(parts[0], line)
    if tail is not None:
        kind = _verify_checksum(body, tail, line)
    elif checksum is Checksum.REQUIRE and parts[0] not in UNCHECKSUMMED:
        raise ChecksumError(f"checksum required but missing (no '*' after {parts[0]})", line)
    else:
        kind = "none"
    return Sentence(parts[0][:2], parts[0][2:], tuple(parts[1:]), kind)


def checksum_matches(body: str, tail: str) -> bool:
    """Whether `tail` (the text after `*`) is a valid XOR or CRC-32 checksum of `body` (the text between $ and *)."""
    if len(tail) not in (2, 8) or not set(tail) <= _HEX:
        return False
    return int(tail, 16) == (xor_checksum(body) if len(tail) == 2 else crc32_checksum(body))


def _verify_checksum(body: str, tail: str, line: str) -> str:
    if len(tail) not in (2, 8) or not set(tail) <= _HEX:
        raise ChecksumError(f"checksum {tail!r} is not 2 (XOR) or 8 (CRC-32) hex digits", line, found=tail)
    if len(tail) == 2:
        expected, kind = xor_checksum(body), "xor"
    else:
        expected, kind = crc32_checksum(body), "crc32"
    if int(tail, 16) != expected:
        width = len(tail)
        raise ChecksumError(f"checksum {tail} does not match computed {expected:0{width}X}", line,
                            found=tail, expected=f"{expected:0{width}X}")
    return kind


def format_sentence(sentence: Sentence, checksum_kind: str | None = None) -> str:
    """The line for a sentence (no terminator). Fields must be printable ASCII without `,` or `*` (a `$` is
    allowed: real firmware writes one inside `$CAPST` strings, and `LineFramer` keeps such lines whole)."""
    for value in sentence.fields:
        if any(ch in value for ch in ",*") or any(not (32 <= ord(ch) < 127) for ch in value):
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
    raise NmeaError(f"unknown checksum kind {kind!r}: use 'xor', 'crc32' or 'none'")


def encode_line(sentence: Sentence, checksum_kind: str | None = None) -> bytes:
    """The bytes to write to a port: the formatted sentence and CR LF."""
    return (format_sentence(sentence, checksum_kind) + "\r\n").encode("ascii")
