"""The codec's exception families. Framing and sentence problems are `NmeaError`s (they carry the offending
line); bit-packed message problems are `CodecError`s (they name message, field, value and bound)."""

from __future__ import annotations


class NmeaError(ValueError):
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


class ChecksumError(NmeaError):
    """The checksum is missing where required, malformed, or does not match."""


class FieldError(NmeaError):
    """A field of a known sentence has a value its type does not accept, or fields are missing."""

    def __init__(self, message: str, line: str = "", sentence: str = "", field: str = "", raw: str = ""):
        super().__init__(message, line)
        self.sentence = sentence
        self.field = field
        self.raw = raw


class CodecError(ValueError):
    """Root of every bit-packed message codec error."""


class SchemaError(CodecError):
    """A message schema is invalid; the message names the file and the key path."""

    def __init__(self, message: str, source: str = "", key: str = ""):
        where = ":".join(part for part in (source, key) if part)
        super().__init__(f"{where}: {message}" if where else message)
        self.source = source
        self.key = key


class OutOfRangeError(CodecError):
    """A value lies outside its field's bounds (or a string/bytes/repeat is too long or short)."""

    def __init__(self, message_name: str, field: str, value, bound: str):
        super().__init__(f"{message_name}.{field}: value {value!r} is outside {bound}")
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
