"""Micro-Modem NMEA sentences: framing (`LineFramer`), parsing and formatting (`parse`, `format_sentence`), and the
sentence table (`interpret`, `build`, `parse_typed`). Errors: `NmeaError` and its subclasses, each carrying the
offending line."""

from ..errors import (
    ChecksumError, FieldCountError, FieldError, LineTooLongError, MalformedSentenceError, NestingTooDeepError, NmeaError,
    TableError, UnknownTalkerError,
)
from .fieldtypes import FdpFrame
from .lines import DEFAULT_MAX_LINE_BYTES, LineFramer
from .registry import TABLE, TRAILING_EMPTY_FIELD, ClockStatus, build, decode_clock_mode, interpret, spec_for
from .sentence import KNOWN_TALKERS, Checksum, Sentence, crc32_checksum, encode_line, format_sentence, parse, xor_checksum
from .views import NestedSentence, SentenceView, UnknownSentence


def parse_typed(line, checksum: Checksum = Checksum.REQUIRE) -> SentenceView:
    """Parse a line and return its typed view: a table view, or `UnknownSentence` for an address the table does not
    know. Every view has `known`, `sentence_name`, `layout_version`, `extra_fields`, `anomaly` and `quirks`."""
    sentence = parse(line, checksum)
    typed = interpret(sentence, line if isinstance(line, str) else line.decode("latin-1"))
    return UnknownSentence.of(sentence) if typed is None else typed


__all__ = [
    "NmeaError", "ChecksumError", "FieldError", "FieldCountError", "LineTooLongError", "MalformedSentenceError",
    "NestingTooDeepError", "TableError", "UnknownTalkerError",
    "LineFramer", "DEFAULT_MAX_LINE_BYTES", "TABLE", "TRAILING_EMPTY_FIELD", "ClockStatus", "FdpFrame", "build", "decode_clock_mode", "interpret",
    "spec_for", "Checksum", "KNOWN_TALKERS", "NestedSentence", "Sentence", "SentenceView", "UnknownSentence", "crc32_checksum",
    "encode_line", "format_sentence", "parse", "parse_typed", "xor_checksum",
]
