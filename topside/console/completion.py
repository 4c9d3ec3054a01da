"""What fits at the cursor: a pure function over the command table and a few lists of names, plus the thin
prompt_toolkit `Completer` around it (file names after `--file` come from prompt_toolkit's PathCompleter)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from prompt_toolkit.completion import Completer, Completion, PathCompleter
from prompt_toolkit.document import Document

from .commands import BY_NAME, TABLE, split


@dataclass
class Names:
    """The names completion may offer; callables, so they are read only when asked (the casts file is large)."""

    casts: Callable[[], list[str]] = lambda: []
    ranks: Callable[[], list[str]] = lambda: []
    sets: Callable[[], list[str]] = lambda: []
    levels: Callable[[], list[str]] = lambda: []
    extra: dict = field(default_factory=dict)


def suggest(text_before_cursor: str, names: Names) -> tuple[str, list[str]]:
    """(kind, candidates) for the word being typed. kind is "command", an argument kind, "file" or "none"."""
    try:
        words = split(text_before_cursor)
    except Exception:  # noqa: BLE001 - an open quote: nothing sensible to offer
        return "none", []
    if not text_before_cursor or text_before_cursor[-1].isspace():
        words.append("")
    if len(words) <= 1:
        return "command", [c.name for c in TABLE]
    command = BY_NAME.get(words[0])
    if command is None:
        return "none", []
    position = len(words) - 2  # index of the argument being typed
    if position >= 1 and words[-2] == "--file":
        return "file", []
    if command.args and position < len(command.args) and command.args[position].kind == "file":
        return "file", []  # e.g. `port /dev/tty...`
    if not command.args:
        return "none", []
    arg = command.args[min(position, len(command.args) - 1)]
    if position >= len(command.args) and not arg.repeat:
        return "none", []
    values = {
        "cast": lambda: names.casts() + list(command.options),
        "rank": names.ranks,
        "mode": lambda: list(arg.choices),
        "set": names.sets,
        "command": lambda: [c.name for c in TABLE],
        "level": names.levels,
        "page": lambda: list(arg.choices),
        "rank-option": lambda: list(command.options) if position == 0 else [],
    }.get(arg.kind, lambda: [])()
    if position > 0 and arg.kind == "cast":
        return "none", []
    return arg.kind, values


class ConsoleCompleter(Completer):
    def __init__(self, names: Names):
        self.names = names
        self.paths = PathCompleter(expanduser=True)

    def get_completions(self, document: Document, complete_event):
        text = document.text_before_cursor
        kind, candidates = suggest(text, self.names)
        if kind == "file":
            word = text.split()[-1] if text and not text[-1].isspace() else ""
            yield from self.paths.get_completions(Document(word, len(word)), complete_event)
            return
        word = "" if not text or text[-1].isspace() else text.split()[-1]
        for candidate in candidates:
            if candidate.startswith(word):
                meta = BY_NAME[candidate].summary if kind == "command" else None
                yield Completion(candidate, start_position=-len(word), display_meta=meta)
