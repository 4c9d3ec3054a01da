"""Errors of the TDA. Callers catch `TdaError`; subclasses say what went wrong and carry the context."""

from __future__ import annotations

from ..errors import TopsideError


class TdaError(TopsideError):
    """Root of every error the TDA raises."""


class CastFileError(TdaError):
    """A cast file is missing or malformed. Names the file and, where it applies, the line and the column."""

    def __init__(self, path: str, problem: str, line: int | None = None, column: str | None = None):
        where = str(path)
        if line is not None:
            where += f":{line}"
        if column is not None:
            where += f": column {column}"
        super().__init__(f"{where}: {problem}")
        self.path = str(path)
        self.line = line
        self.column = column
        self.problem = problem


class CastSelectionError(TdaError):
    """No cast matches the requested number or time (the message lists what is available)."""


class TooFewDepthsError(TdaError):
    """A cast covers too few EOF depths to be fitted; the message explains what it covers and what is needed."""


class RankConfigError(TdaError):
    """A ranking setting is out of its meaningful range."""


class RayTraceError(TdaError):
    """The reference profile (the cast itself) cannot be ray traced, so nothing can be ranked."""


class RankingCancelled(TdaError):
    """The ranking was cancelled (Ctrl-C in the console, or its cancel event was set)."""

    def __init__(self, done: int, total: int):
        super().__init__(f"ranking cancelled after {done} of {total} ray traces")
        self.done = done
        self.total = total
