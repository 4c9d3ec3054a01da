"""Cast files as text: the encodings field files come in, and errors that name the line.

SBE Data Processing runs on Windows and writes its headers in the Windows code page: `sigma-\xe900` (the
sigma-theta column), accented station names and folder paths arrive as Windows-1252 bytes that are not UTF-8.
The data rows are ASCII either way, so a file is read as UTF-8 when it is UTF-8, else as Windows-1252, else as
Latin-1 (which decodes every byte); the provenance says which. A file with NUL bytes is binary (an ``.rsk``
database, a raw ``.hex`` dump mislabelled) and is refused with the line where the binary content starts.
"""

from __future__ import annotations

import codecs
import re
from dataclasses import dataclass
from pathlib import Path

from ..errors import CastFileError

__all__ = ["TextFile", "read_text"]

_LINE_BREAK = re.compile(r"\r\n|\r|\n")


@dataclass(frozen=True)
class TextFile:
    """A file's lines (without line ends; line N is ``lines[N - 1]``) and the encoding they were read in."""

    path: Path
    lines: list[str]
    encoding: str

    @property
    def note(self) -> str:
        """'' for UTF-8 or ASCII, else 'read as Windows-1252' for the provenance."""
        return "" if self.encoding == "utf-8" else f"read as {self.encoding}"


def _line_of(raw: bytes, offset: int) -> int:
    return raw.count(b"\n", 0, offset) + 1 if b"\n" in raw else raw.count(b"\r", 0, offset) + 1


def _decode(path: Path, raw: bytes) -> tuple[str, str]:
    if raw.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        try:
            return raw.decode("utf-16"), "UTF-16"
        except UnicodeDecodeError as exc:
            raise CastFileError(str(path), f"not valid UTF-16 ({exc.reason})") from None
    nul = raw.find(b"\x00")
    if nul >= 0:
        raise CastFileError(str(path), "binary content (a NUL byte), not a text file: an RBR .rsk file is read with "
                            "load_rsk, a Sea-Bird .hex must be converted to .cnv by SBE Data Processing first",
                            _line_of(raw, nul))
    if raw.startswith(codecs.BOM_UTF8):
        raw = raw[len(codecs.BOM_UTF8):]
    try:
        return raw.decode("utf-8"), "utf-8"
    except UnicodeDecodeError as exc:
        first = _line_of(raw, exc.start)
    for encoding, name in (("cp1252", "Windows-1252"), ("latin-1", "Latin-1")):
        try:
            return raw.decode(encoding), f"{name} (line {first} is not UTF-8)"
        except UnicodeDecodeError:
            continue
    raise AssertionError("Latin-1 decodes every byte")  # pragma: no cover


def read_text(path: str | Path) -> TextFile:
    """The lines of a text cast file, in UTF-8, Windows-1252 or Latin-1 (see the module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise CastFileError(str(path), "no such file")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise CastFileError(str(path), f"cannot be read ({exc.strerror})") from None
    text, encoding = _decode(path, raw)
    lines = _LINE_BREAK.split(text)
    if lines and lines[-1] == "":
        lines.pop()
    return TextFile(path, lines, encoding)
