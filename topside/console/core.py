"""The console's state and its one entry point, `Console.execute(line)`, shared by the interactive app and script mode.

A command's handler returns a `Result`; `execute` renders it as text for people or as JSON for machines, and turns
a `ConsoleError` into one `error: ...` line. Any other exception is a bug somewhere below the handler (the tracer,
a reader): it becomes one `internal error` line too, with its traceback in the crash log (`crashlog.CrashLog`),
and the console goes on: a session holding a cast, a ranking and a prepared message must not die of one command.
Nothing here knows about prompt_toolkit: the front end passes a `UI` (confirmation, progress, asynchronous notices).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, TextIO

from . import commands
from .crashlog import Crash, CrashLog
from .errors import ConsoleError, Quit, UsageError
from .messages import MessageBuilder, Prepared, read_key
from .render import Result, wrap
from .state import SequenceStore, default_state_dir


def _default_kde_margin() -> float:
    """The vehicle daemon's own default `[environment] kde_margin`, read from its configuration class, so that the
    console's idea of what the vehicle accepts cannot drift from the daemon's when nobody says otherwise."""
    import dataclasses

    from onboard.daemon import EnvironmentConfig

    return next(f.default for f in dataclasses.fields(EnvironmentConfig) if f.name == "kde_margin")


class UI(Protocol):
    interactive: bool

    def confirm(self, question: str, warning: str | None = None) -> bool: ...

    def progress(self, done: int, total: int, what: str) -> None: ...

    def notice(self, text: str) -> None: ...


@dataclass
class Options:
    """The console's settings, from `vo topside`'s options: data and VO folders, state and output folders, the
    modem port and key file, the vehicle's id, Ack timeout and retries, the transmit window, output mode."""

    data_dir: Path
    vo_dir: Path
    state_dir: Path = field(default_factory=default_state_dir)
    out_dir: Path = Path("out/topside")
    port: str | None = None
    key_file: Path | None = None
    vehicle_id: int = 1
    modem_id: int | None = None  # the topside modem's own id; None: learned in the driver's handshake ($CCCFQ,SRC)
    ack_timeout_s: float = 60.0
    retries: int = 2
    tx_window: object = None  # onboard.daemon.TxWindow: the topside modem's own TDMA slot; None: send at once
    json: bool = False
    yes: bool = False
    # The vehicle accepts weights inside each EOF's KDE support widened by this fraction of its width on either
    # side (its configuration's [environment] kde_margin; onboard.daemon.state.weight_bounds): `rank` marks and
    # `choose` refuses rows outside it, so that the operator never sends what the vehicle would reject.
    kde_margin: float = field(default_factory=_default_kde_margin)


class Console:
    """The TDA console's state and commands, without a terminal: `execute(line)` runs one command (cast, rank,
    choose, send, port, ...) and reports through its `UI`; the prompt_toolkit app and script mode both drive it."""

    def __init__(self, options: Options, ui: UI, out: TextIO | None = None, err: TextIO | None = None):
        self.options = options
        self.ui = ui
        self._out, self._err = out, err
        key = read_key(options.key_file) if options.key_file else None
        self.builder = MessageBuilder(key)
        self.sequences = SequenceStore(Path(options.state_dir) / "topside_sequence.json")
        self.link = None  # link.ModemLink: opened by `attach` (--port at start, or the `port` command)
        self.crash_log = CrashLog(Path(options.state_dir))
        self.failure: str | None = None  # why the last `execute` returned False: "command" or "internal"
        # TDA state, filled by the commands in order: cast -> rank -> choose -> send
        self.mode = "full"
        self.eof_sets: dict | None = None  # name -> EofSet, read lazily from vo_dir
        self.eof_set_name: str | None = None
        self.casts = None
        self.cast = None
        self.cast_label = ""
        self.gridded = None
        self.ranking = None
        self.ranking_label = ""
        self.plausibility = None  # topside.tda.TrainingCheck of the cast against the set, from `rank`
        self.row_checks: dict = {}  # rank -> topside.tda.RowCheck (sendable, outside the KDE), from `rank`
        self.checked_ranking = None  # the ranking `row_checks` were made for
        self.prepared: Prepared | None = None
        self.prepared_transmitted = False  # the prepared message went on the air at least once (then quit asks not)
        self.last_accepted: dict | None = None  # the last send the vehicle accepted
        self.last_plot: list[Path] = []

    @property
    def out(self) -> TextIO:
        """The given stream, else the *current* sys.stdout (prompt_toolkit's patch_stdout swaps it while prompting)."""
        return self._out or sys.stdout

    @property
    def err(self) -> TextIO:
        return self._err or sys.stderr

    # --- names for completion -------------------------------------------------------------------------------------

    def cast_ids(self) -> list[str]:
        """The cast numbers of ctd_casts.csv (its first column), read once without the TDA."""
        if getattr(self, "_cast_ids", None) is None:
            path = Path(self.options.data_dir) / "ctd_casts.csv"
            ids: dict[str, None] = {}
            try:
                with open(path) as handle:
                    next(handle, None)
                    for line in handle:
                        ids.setdefault(line.split(",", 1)[0], None)
            except OSError:
                pass
            self._cast_ids = sorted(ids, key=lambda s: (len(s), s))
        return self._cast_ids

    def rank_ids(self) -> list[str]:
        return [str(n) for n in range(1, len(self.ranking.rows) + 1)] if self.ranking is not None else []

    def set_ids(self) -> list[str]:
        try:
            sets = self.load_eof_sets()
        except ConsoleError:
            return []
        return list(sets) + [f"0x{s.set_id:08x}" for s in sets.values()]

    def level_ids(self) -> list[str]:
        try:
            return [f"{k}=" for k in range(self.eof_set.num_depth)]
        except ConsoleError:
            return []

    # --- the EOF sets ---------------------------------------------------------------------------------------------

    def load_eof_sets(self) -> dict:
        if self.eof_sets is None:
            from onboard.acoustics import read_vo_file

            files = sorted(Path(self.options.vo_dir).glob("*.nc"))
            sets = {}
            for path in files:
                try:
                    sets[path.stem] = read_vo_file(path)
                except Exception as exc:  # noqa: BLE001 - a non-VO NetCDF (e.g. bathymetry) is skipped with a word
                    if "etopo" not in path.name:
                        self.ui.notice(f"skipped {path.name}: not a Virtual Ocean file ({exc})")
            if not sets:
                raise ConsoleError(f"no Virtual Ocean (.nc) files in {self.options.vo_dir}; use --vo-dir")
            self.eof_sets = sets
            self.eof_set_name = next(iter(sets))
        return self.eof_sets

    @property
    def eof_set(self):
        sets = self.load_eof_sets()
        return sets[self.eof_set_name]

    def find_set(self, text: str):
        """A loaded set by file name or by its id (0x-hex or decimal)."""
        sets = self.load_eof_sets()
        if text in sets:
            return text, sets[text]
        try:
            wanted = int(text, 0)
        except ValueError:
            wanted = None
        for name, eof_set in sets.items():
            if eof_set.set_id == wanted:
                return name, eof_set
        known = ", ".join(f"{n} (0x{s.set_id:08x})" for n, s in sets.items())
        raise UsageError(f"no loaded EOF set {text!r}; loaded: {known}")

    # --- the topside modem -----------------------------------------------------------------------------------------

    def attach(self, url: str) -> None:
        """Open the topside modem on `url` (the --port option at start, or `port DEVICE` at any time).

        Nothing of the TDA state is touched: a modem plugged in after an hour of ranking must not cost the ranking.
        The same device is closed before it is reopened (a serial port is opened once); another device is opened
        first, and the old link is closed only once the new one is there, so a failure leaves the old link working.
        Raises `LinkError` when the port cannot be opened or the modem does not tell its id.
        """
        from .link import ModemLink

        old = self.link
        if old is not None and old.url == url:
            old.close()
            self.link = old = None
        link = ModemLink(url, self.builder, notice=self.ui.notice, modem_id=self.options.modem_id,
                         tx_window=self.options.tx_window, on_crash=self.crash_log.record)
        link.open()
        self.link = link
        if old is not None:
            old.close()

    # --- time -----------------------------------------------------------------------------------------------------

    def now_s(self) -> float:
        """The time put into outgoing messages and used to decode received ones: the modem's clock when the link
        has read it (so the console agrees with the acoustic network), else the system clock."""
        if self.link is not None:
            return self.link.now_s()
        return time.time()

    # --- running commands -----------------------------------------------------------------------------------------

    def run(self, line: str) -> Result | None:
        words = commands.split(line)
        if not words:
            return None
        command = commands.lookup(words[0])
        if command.name == "help":
            if len(words) > 2:
                raise UsageError("usage: help [CMD]", "help")
            text = commands.help_text(words[1] if len(words) > 1 else None)
            return Result(text, {"help": text})
        return command.handler(self, words[1:])

    def execute(self, line: str) -> bool:
        """Run one command line and print its outcome. Returns False if it failed (the console goes on).

        A trailing `--json` on any command (`rank --json`) prints that one result as JSON, as the --json option
        does for every command."""
        as_json = self.options.json
        words = line.split()
        if words and words[-1] == "--json":
            as_json, line = True, line.rstrip()[: -len("--json")]
        self.failure = None
        try:
            result = self.run(line)
            if result is not None:
                self.render(result, as_json)
        except (Quit, KeyboardInterrupt, BrokenPipeError):
            raise  # leaving, Ctrl-C and a closed stdout are the front end's to handle
        except ConsoleError as exc:
            self.failure = "command"
            self.report_error(line, exc, as_json)
            return False
        except Exception as exc:  # noqa: BLE001 - a bug below a handler: logged, one line, the session goes on
            self.failure = "internal"
            self.report_crash(self.crash_log.record(exc, line), as_json)
            return False
        return True

    def render(self, result: Result, as_json: bool | None = None) -> None:
        """Text (then its warnings, the last thing read before the prompt) or JSON: data on stdout, state changes on
        stderr, and each warning as its own JSON object on stderr, so that stdout stays pure data for a pipe."""
        if not (self.options.json if as_json is None else as_json):
            if result.text:
                print(result.text, file=self.out, flush=True)
            for warning in result.warnings:
                print(wrap(f"WARNING: {warning['warning']}"), file=self.out, flush=True)
            return
        stream = self.err if result.state else self.out
        if result.rows:
            for row in result.data:
                print(json.dumps(row), file=stream)
        elif result.data is not None:
            print(json.dumps(result.data), file=stream)
        stream.flush()
        for warning in result.warnings:
            print(json.dumps(warning), file=self.err, flush=True)

    def report_error(self, line: str, exc: ConsoleError, as_json: bool | None = None) -> None:
        if self.options.json if as_json is None else as_json:
            record = {"error": str(exc), "kind": type(exc).__name__, "line": line.strip()}
            for name in ("result", "sequence", "rank", "eof", "weight_mps", "bound", "low_mps", "high_mps"):
                if hasattr(exc, name):
                    record[name] = getattr(exc, name)
            print(json.dumps(record), file=self.err, flush=True)
        else:
            print(wrap(f"error: {exc}"), file=self.err, flush=True)

    def report_crash(self, crash: Crash, as_json: bool | None = None) -> None:
        if self.options.json if as_json is None else as_json:
            print(json.dumps(crash.record()), file=self.err, flush=True)
        else:
            print(wrap(crash.text()), file=self.err, flush=True)

    def close(self) -> None:
        if self.link is not None:
            self.link.close()
