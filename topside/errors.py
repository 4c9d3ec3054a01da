"""The root of every error the operator's tools raise: `TopsideError`. `vo` prints one as one line (exit status 2);
anything else that escapes is a bug and shows its traceback.

Branches: `TdaError` (tda/errors.py), `EofError` (eof/errors.py), `ConsoleError` (console/errors.py).
"""

from __future__ import annotations

__all__ = ["TopsideError"]


class TopsideError(Exception):
    """Root of every error of the `topside` package."""
