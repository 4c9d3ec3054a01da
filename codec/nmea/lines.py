"""A sans-I/O line framer for modem serial streams: bytes in, complete lines out.

It accepts `\\r\\n`, `\\n` and a lone `\\r` as line ends, discards anything before a `$` (binary noise,
partial lines after a reconnect), restarts the line when a new `$` arrives mid-line, and bounds memory:
a line longer than `max_line_bytes` is dropped and reported as a `LineTooLongError`. It never raises on input.
"""

from __future__ import annotations

from collections import deque

from ..errors import LineTooLongError, NmeaError

DEFAULT_MAX_LINE_BYTES = 8192
_MAX_KEPT_ERRORS = 64


class LineFramer:
    """Feed it bytes; it returns the complete lines (str, without terminator) found so far."""

    def __init__(self, max_line_bytes: int = DEFAULT_MAX_LINE_BYTES):
        if max_line_bytes < 16:
            raise ValueError(f"max_line_bytes must be at least 16, got {max_line_bytes}")
        self.max_line_bytes = max_line_bytes
        self._buffer = bytearray()
        self._in_line = False
        self._overflow = False
        self.garbage_bytes = 0
        self.dropped_lines = 0
        self.restarted_lines = 0
        self.errors: deque[NmeaError] = deque(maxlen=_MAX_KEPT_ERRORS)

    def feed(self, data: bytes) -> list[str]:
        lines: list[str] = []
        for byte in data:
            if byte == 0x24:  # '$'
                if self._in_line and (self._buffer or self._overflow):
                    self.restarted_lines += 1
                self._buffer = bytearray(b"$")
                self._in_line = True
                self._overflow = False
            elif byte in (0x0A, 0x0D):
                if self._in_line:
                    self._finish(lines)
            elif self._in_line:
                if self._overflow:
                    continue
                if len(self._buffer) >= self.max_line_bytes:
                    self._overflow = True
                    self.dropped_lines += 1
                    self.errors.append(LineTooLongError(f"line longer than {self.max_line_bytes} bytes dropped", bytes(self._buffer[:64])))
                    self._buffer = bytearray()
                    continue
                self._buffer.append(byte)
            else:
                self.garbage_bytes += 1
        return lines

    def _finish(self, lines: list[str]) -> None:
        if not self._overflow and self._buffer:
            lines.append(self._buffer.decode("latin-1"))
        self._buffer = bytearray()
        self._in_line = False
        self._overflow = False

    def pop_errors(self) -> list[NmeaError]:
        errors = list(self.errors)
        self.errors.clear()
        return errors
