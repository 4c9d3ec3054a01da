"""Where the console puts the traceback of an unexpected error, so that the operator sees one line and goes on.

On the ice a traceback across the screen helps nobody at the prompt, and the session it kills holds a cast, a
ranking and perhaps a prepared message; yet the traceback is exactly what the developer needs afterwards. So an
error that is not a `ConsoleError` (a bug: a ZeroDivisionError in the tracer, a KeyError in a handler) is appended,
with the time, the command line and the full traceback, to ``STATE_DIR/topside_errors.log``, and the console
prints one line naming the exception and that file. If the state folder cannot be written (full, read-only), the
log goes to the system's temporary folder instead, and the line says which file it was; if neither can be written,
the line says so and the traceback is lost rather than the session.
"""

from __future__ import annotations

import datetime
import os
import sys
import tempfile
import traceback
from dataclasses import dataclass
from pathlib import Path

LOG_NAME = "topside_errors.log"


@dataclass(frozen=True)
class Crash:
    """One unexpected error, as logged: what the one-line report and the JSON record carry."""

    exception: str  # the exception's class name, e.g. "ZeroDivisionError"
    message: str  # str(exc), on one line
    line: str  # the command line that raised (or "" outside a command)
    log_path: Path | None  # the file holding the traceback; None if it could not be written
    log_problem: str = ""  # why not, when log_path is None

    def text(self) -> str:
        where = f"in `{self.line}`" if self.line else "in the console"
        what = f"{self.exception}: {self.message}" if self.message else self.exception
        if self.log_path is not None:
            kept = f"traceback in {self.log_path}"
        else:
            kept = f"traceback not saved ({self.log_problem})"
        return f"internal error {where}: {what} (a bug, not your input; {kept})"

    def record(self) -> dict:
        return {"error": self.text(), "kind": "InternalError", "exception": self.exception, "message": self.message,
                "line": self.line, "log": str(self.log_path) if self.log_path else None}


class CrashLog:
    """Appends tracebacks to `STATE_DIR/topside_errors.log` (or the temporary folder's, if that refuses)."""

    def __init__(self, state_dir: Path):
        self.candidates = (Path(state_dir) / LOG_NAME, Path(tempfile.gettempdir()) / f"vo-{os.getuid()}-{LOG_NAME}")

    def record(self, exc: BaseException, line: str = "") -> Crash:
        """Log `exc` (with its traceback) and return what to tell the operator."""
        stamp = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
        body = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
        entry = f"--- {stamp} pid {os.getpid()} python {sys.version.split()[0]}\ncommand: {line or '(none)'}\n{body}\n"
        problems = []
        written = None
        for path in self.candidates:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                with open(path, "a", encoding="utf-8") as handle:
                    handle.write(entry)
                written = path
                break
            except OSError as os_error:
                problems.append(f"{path}: {os_error.strerror or os_error}")
        message = " ".join(str(exc).split())
        return Crash(type(exc).__name__, message, line.strip(), written, "; ".join(problems))
