"""The front ends: the interactive prompt_toolkit console and script mode. Both run `Console.execute` per line.

With --json every line either front end writes to stderr is one JSON object (notices, warnings, confirmations,
errors, where a script stopped), so a program reading stderr never has to parse prose or a traceback.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from prompt_toolkit import PromptSession
from prompt_toolkit.history import FileHistory
from prompt_toolkit.key_binding import KeyBindings
from prompt_toolkit.patch_stdout import patch_stdout

from . import render
from .render import wrap
from .completion import ConsoleCompleter, Names
from .core import Console
from .errors import EXIT_FAILED, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, Quit

PROMPT = "vo> "


class PromptUI:
    """Confirmation through a prompt on the same terminal; progress as one rewritten stderr line."""

    interactive = True

    def __init__(self, input=None, output=None, json_lines: bool = False):
        self.input, self.output = input, output
        self.json_lines = json_lines
        self._progress_shown = False

    def confirm(self, question: str, warning: str | None = None) -> bool:
        session = PromptSession(input=self.input, output=self.output)
        if warning:
            self.notice(f"WARNING: {warning}", kind="warning")
        *before, last = wrap(question).splitlines()
        for line in before:
            print(line, flush=True)
        try:
            answer = session.prompt(f"{last} [y/N] ")
        except (EOFError, KeyboardInterrupt):
            return False
        return answer.strip().lower() in ("y", "yes")

    def progress(self, done: int, total: int, what: str) -> None:
        if total and not self.json_lines:
            sys.stderr.write(f"\r{what}: {done}/{total}" + ("\n" if done >= total else ""))
            sys.stderr.flush()

    def notice(self, text: str, kind: str = "notice") -> None:
        if self.json_lines:
            print(json.dumps({kind: text}), file=sys.stderr, flush=True)
        else:
            print(wrap(text), flush=True)


class ScriptUI:
    """Non-interactive: confirms only when --yes was given; progress is not drawn. Every line goes to stderr (JSON
    objects with `json_lines`), so that stdout carries only the commands' results."""

    interactive = False

    def __init__(self, yes: bool, err=None, json_lines: bool = False):
        self.yes = yes
        self.err = err
        self.json_lines = json_lines

    def confirm(self, question: str, warning: str | None = None) -> bool:
        if warning:
            self.notice(f"WARNING: {warning}" if not self.json_lines else warning, kind="warning")
        answer = "yes (--yes)" if self.yes else "no: script mode confirms only with --yes"
        if self.json_lines:
            print(json.dumps({"confirm": question.replace("\n", " "), "answer": self.yes,
                              "reason": "--yes" if self.yes else "script mode confirms only with --yes"}),
                  file=self.err or sys.stderr, flush=True)
        else:
            print(f"{question} {answer}".replace("\n", " "), file=self.err or sys.stderr, flush=True)
        return self.yes

    def progress(self, done: int, total: int, what: str) -> None:
        pass

    def notice(self, text: str, kind: str = "notice") -> None:
        line = json.dumps({kind: text}) if self.json_lines else text
        print(line, file=self.err or sys.stderr, flush=True)


def key_bindings() -> KeyBindings:
    bindings = KeyBindings()

    @bindings.add("c-l")
    def _(event):
        event.app.renderer.clear()

    return bindings


def names_for(console: Console) -> Names:
    return Names(casts=console.cast_ids, ranks=console.rank_ids, sets=console.set_ids, levels=console.level_ids)


def _guarded_toolbar(console: Console):
    """The toolbar is drawn by prompt_toolkit's render loop, where an exception would end the prompt (and the
    session): a failure is logged once and the toolbar says where, instead."""
    failed: list = []

    def draw() -> str:
        try:
            return render.toolbar(console)
        except Exception as exc:  # noqa: BLE001 - logged once; the prompt must keep running
            if not failed:
                failed.append(console.crash_log.record(exc, "(bottom toolbar)"))
            return f" toolbar failed: {type(exc).__name__}; see {failed[0].log_path}"[:79]

    return draw


def make_session(console: Console, history_path: Path, input=None, output=None) -> PromptSession:
    history_path.parent.mkdir(parents=True, exist_ok=True)
    return PromptSession(
        history=FileHistory(str(history_path)), completer=ConsoleCompleter(names_for(console)),
        bottom_toolbar=_guarded_toolbar(console), refresh_interval=1.0, key_bindings=key_bindings(),
        input=input, output=output, enable_history_search=True,
    )


def _say(console: Console, key: str, text: str, **fields) -> None:
    """A front-end line on stderr: prose, or with --json one JSON object ({key: text, **fields})."""
    if console.options.json:
        print(json.dumps({key: text, **fields}), file=console.err, flush=True)
    else:
        print(wrap(text), file=console.err, flush=True)


def run_interactive(console: Console, history_path: Path, input=None, output=None) -> int:
    """The prompt loop. Ctrl-D is `quit` (which asks before dropping a prepared, unsent message); a second Ctrl-D
    right after that question leaves anyway, so that a closed input can never spin the loop."""
    session = make_session(console, history_path, input, output)
    print("Virtual Ocean topside console. help: commands; Tab: complete; Ctrl-D: leave")
    eof_in_a_row = 0
    with patch_stdout(raw=True):
        while True:
            try:
                line = session.prompt(PROMPT)
                eof_in_a_row = 0
            except KeyboardInterrupt:
                continue  # Ctrl-C at the prompt clears the line, as in a shell
            except EOFError:
                eof_in_a_row += 1
                if eof_in_a_row > 1:
                    if console.prepared is not None and not console.prepared_transmitted:
                        _say(console, "notice", f"leaving: {console.prepared.name} ({console.prepared.summary})"
                                                " was not sent")
                    break
                line = "quit"
            try:
                console.execute(line)
            except KeyboardInterrupt:
                _say(console, "notice", "interrupted")
            except Quit:
                break
    return EXIT_OK


def run_script(console: Console, path: str) -> int:
    """Run each line of `path` ('-' = stdin); stop at the first failing command. Exit statuses: see `errors.EXIT_*`
    (1 a command failed, 3 an internal error: the two need different reactions from whoever runs the script)."""
    try:
        text = sys.stdin.read() if path == "-" else Path(path).read_text()
    except OSError as exc:
        _say(console, "error", f"vo topside: error: cannot read the script {path}: {exc.strerror}", kind="UsageError",
             exit=EXIT_USAGE)
        return EXIT_USAGE
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if not console.options.json:
            print(f"{PROMPT}{line}", file=console.err, flush=True)
        try:
            ok = console.execute(line)
        except Quit:
            return EXIT_OK  # what quit would drop was confirmed (or there was nothing)
        except KeyboardInterrupt:
            _say(console, "notice", f"{path}:{number}: interrupted", script=path, line_number=number,
                 exit=EXIT_INTERRUPTED)
            return EXIT_INTERRUPTED
        if not ok:
            status = EXIT_INTERNAL if console.failure == "internal" else EXIT_FAILED
            _say(console, "notice", f"{path}:{number}: stopped at `{line}`", script=path, line_number=number,
                 line=line, exit=status)
            return status
    if console.prepared is not None and not console.prepared_transmitted:
        _say(console, "notice", f"end of script: {console.prepared.name} ({console.prepared.summary}) was prepared"
                                " and not sent")
    return EXIT_OK
