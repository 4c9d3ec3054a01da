"""The topside Tactical Decision Aid console (`vo topside`): cast -> rank -> choose -> send, interactive or scripted.

Modules: `commands` (the command table), `handlers` (what each command does), `core` (state, `Console.execute`,
text/JSON rendering), `completion`, `app` (prompt_toolkit and script front ends), `messages` (building and
quantising the environment messages), `state` (the persistent sequence number), `link` (the topside modem:
the onboard Micro-Modem driver in a thread).
"""

from __future__ import annotations

from .core import Console, Options, Result
from .errors import AckTimeout, ConsoleError, LinkError, NotReadyError, Rejected, UnsendableRow, UsageError

__all__ = ["Console", "Options", "Result", "main", "ConsoleError", "UsageError", "NotReadyError", "LinkError",
           "AckTimeout", "Rejected", "UnsendableRow"]


def main(options: Options, script: str | None = None, history: str | None = None) -> int:
    """Run the console with `options`: the script's lines if given, else the interactive prompt.

    Returns an exit status of `errors.EXIT_*`. Nothing escapes as a traceback: a bug anywhere in here is logged
    (`crashlog`), reported in one line (a JSON object with --json) and exits 3, never 1, which means a command
    failed. With --json, Python warnings and log records go to stderr as JSON objects too.
    """
    import os
    import sys
    from pathlib import Path

    from .crashlog import CrashLog
    from .errors import EXIT_BROKEN_PIPE, EXIT_INTERNAL, EXIT_USAGE

    def say_error(text: str, kind: str, **fields) -> None:
        if options.json:
            import json

            print(json.dumps({"error": text, "kind": kind, **fields}), file=sys.stderr, flush=True)
        else:
            print(f"vo topside: error: {text}", file=sys.stderr, flush=True)

    if options.json:
        _json_warnings_and_logs()
    console = None
    try:
        from .app import PromptUI, ScriptUI, run_interactive, run_script

        ui = ScriptUI(options.yes, json_lines=options.json) if script else PromptUI(json_lines=options.json)
        try:
            console = Console(options, ui)
        except ConsoleError as exc:
            say_error(str(exc), type(exc).__name__, exit=EXIT_USAGE)
            return EXIT_USAGE
        if options.port:
            try:
                console.attach(options.port)
            except LinkError as exc:
                say_error(str(exc), type(exc).__name__, exit=EXIT_USAGE)
                return EXIT_USAGE
        if script:
            return run_script(console, script)
        return run_interactive(console, Path(history) if history else Path(options.state_dir) / "topside_history")
    except ModuleNotFoundError:
        raise  # an extra this install lacks (prompt_toolkit, scipy): `vo` names the extra to install
    except BrokenPipeError:  # `vo topside --script F --json | head`: the reader left; leave quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except Exception as exc:  # noqa: BLE001 - a bug outside any command: one line and the log, exit 3
        crash = (console.crash_log if console is not None else CrashLog(Path(options.state_dir))).record(exc)
        if options.json:
            import json

            print(json.dumps({**crash.record(), "exit": EXIT_INTERNAL}), file=sys.stderr, flush=True)
        else:
            print(f"vo topside: {crash.text()}", file=sys.stderr, flush=True)
        return EXIT_INTERNAL
    finally:
        if console is not None:
            console.close()


def _json_warnings_and_logs() -> None:
    """--json promises JSON objects only on stderr: a library's `warnings.warn` (e.g. sound speed inputs outside
    the equation's range) and any log record would otherwise print prose there."""
    import json
    import logging
    import sys
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):
        print(json.dumps({"warning": str(message), "kind": category.__name__}), file=sys.stderr, flush=True)

    warnings.showwarning = show

    class JsonLines(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            try:
                text = json.dumps({record.levelname.lower(): record.getMessage(), "logger": record.name})
                print(text, file=sys.stderr, flush=True)
            except Exception:  # noqa: BLE001 - logging must never raise into the console
                self.handleError(record)

    root = logging.getLogger()
    root.handlers[:] = [JsonLines(logging.WARNING)]
