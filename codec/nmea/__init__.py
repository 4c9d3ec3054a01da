"""Micro-Modem NMEA sentences: framing (`LineFramer`), parsing and formatting (`parse`, `format_sentence`), and the
sentence table (`interpret`, `build`). Errors: `NmeaError` and its subclasses, each carrying the offending line."""

from ..errors import ChecksumError, FieldError, LineTooLongError, MalformedSentenceError, NmeaError
from .lines import DEFAULT_MAX_LINE_BYTES, LineFramer
from .registry import TABLE, ClockStatus, build, decode_clock_mode, interpret, spec_for
from .sentence import Checksum, Sentence, crc32_checksum, encode_line, format_sentence, parse, xor_checksum


def parse_typed(line, checksum: Checksum = Checksum.REQUIRE):
    """Parse a line and return its typed view, or the generic `Sentence` if the table does not know it."""
    sentence = parse(line, checksum)
    typed = interpret(sentence, line if isinstance(line, str) else line.decode("latin-1"))
    return sentence if typed is None else typed


__all__ = [
    "NmeaError", "ChecksumError", "FieldError", "LineTooLongError", "MalformedSentenceError",
    "LineFramer", "DEFAULT_MAX_LINE_BYTES", "TABLE", "ClockStatus", "build", "decode_clock_mode", "interpret",
    "spec_for", "Checksum", "Sentence", "crc32_checksum", "encode_line", "format_sentence", "parse", "parse_typed",
    "xor_checksum",
]
