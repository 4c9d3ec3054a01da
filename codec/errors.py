"""The codec's exception families, under one root, `WireError`: everything that crosses a wire and fails raises one.

Framing, sentence and sentence-table problems are `NmeaError`s (they carry the offending line); bit-packed message
problems are `CodecError`s (they name message, field, value and bound). `WireError` subclasses `ValueError`, so
older `except ValueError` handlers keep working.
"""

from __future__ import annotations


class WireError(ValueError):
    """Root of every error the codec package raises on bad input, bad tables or bad schemas."""


class NmeaError(WireError):
    """Root of every NMEA framing or sentence error. `line` is the offending input (str or bytes)."""

    def __init__(self, message: str, line: str | bytes = ""):
        shown = line if len(line) <= 200 else line[:200] + ("..." if isinstance(line, str) else b"...")
        super().__init__(f"{message}: {shown!r}" if line else message)
        self.line = line
        self.reason = message


class LineTooLongError(NmeaError):
    """A line exceeded the framer's maximum length and was dropped."""


class MalformedSentenceError(NmeaError):
    """Not a sentence: no `$`, a bad address, non-printable characters, a misplaced `*`..."""


class UnknownTalkerError(MalformedSentenceError):
    """The address is well formed but its talker (`talker`) is not one the Micro-Modem uses."""

    def __init__(self, message: str, line: str = "", talker: str = ""):
        super().__init__(message, line)
        self.talker = talker


class ChecksumError(NmeaError):
    """The checksum is missing where required, malformed, or does not match (`found` is the text after `*`)."""

    def __init__(self, message: str, line: str = "", found: str | None = None, expected: str | None = None):
        super().__init__(message, line)
        self.found = found
        self.expected = expected


class FieldError(NmeaError):
    """A field of a known sentence has a value its type does not accept, or fields are missing."""

    def __init__(self, message: str, line: str = "", sentence: str = "", field: str = "", raw: str = ""):
        super().__init__(message, line)
        self.sentence = sentence
        self.field = field
        self.raw = raw


class FieldCountError(FieldError):
    """A known sentence has a number of fields (`count`) that no layout of its version has (`expected`), so its
    values cannot be read without risking a shift."""

    def __init__(self, message: str, line: str = "", sentence: str = "", count: int = 0, expected: tuple = ()):
        super().__init__(message, line, sentence)
        self.count = count
        self.expected = tuple(expected)


class NestingTooDeepError(NmeaError):
    """A sentence nested in a sentence nested in... deeper than the reader follows (`depth` > `limit`). No modem
    writes that; the bound only keeps a crafted line from recursing without end."""

    def __init__(self, message: str, line: str = "", depth: int = 0, limit: int = 0):
        super().__init__(message, line)
        self.depth = depth
        self.limit = limit


class TableError(NmeaError):
    """The sentence table (`sentences.toml`) is inconsistent, or a caller asked it for something it does not have."""


class CodecError(WireError):
    """Root of every bit-packed message codec error."""


class SchemaError(CodecError):
    """A message schema is invalid; the message names the file and the key path."""

    def __init__(self, message: str, source: str = "", key: str = ""):
        where = ":".join(part for part in (source, key) if part)
        super().__init__(f"{where}: {message}" if where else message)
        self.source = source
        self.key = key


class OutOfRangeError(CodecError):
    """A value lies outside its field's bounds (or a string/bytes/repeat is too long or short).

    `value` is what was given (for repeats: the number of elements), `bound` the limit it broke."""

    def __init__(self, message_name: str, field: str, value, bound: str, text: str | None = None):
        super().__init__(f"{message_name}.{field}: {text}" if text else f"{message_name}.{field}: value {value!r} is outside {bound}")
        self.message_name = message_name
        self.field = field
        self.value = value
        self.bound = bound


class DecodeError(CodecError):
    """A frame cannot be decoded: unknown id, truncated, or a decoded value outside the schema."""


class AuthenticationError(DecodeError):
    """The authentication tag does not match (wrong key or a corrupted frame)."""


class ReplayError(DecodeError):
    """An authenticated message's sequence number did not increase (a replay or a stale message)."""
