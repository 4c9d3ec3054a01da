"""Errors of the topside console and its exit statuses. The front ends catch `ConsoleError`; subclasses say what the
operator does next. Anything else a command raises is a bug: logged with its traceback (`crashlog`), one line on
screen, and the session goes on (a script stops with EXIT_INTERNAL)."""

from __future__ import annotations

from ..errors import TopsideError

# Exit statuses of `vo topside`, documented in `vo topside --help` and README. A script that drives the console
# must tell "the command failed" (e.g. no Ack: try again) from "the console was called wrongly" (fix the call) and
# from "the console has a bug" (report it, with the log): each has its own number, and a crash is never 1.
EXIT_OK = 0
EXIT_FAILED = 1  # a command of the script failed (error line printed), or quitting was refused
EXIT_USAGE = 2  # the call is wrong: bad option, unreadable script or key, a port that cannot be opened
EXIT_INTERNAL = 3  # an unexpected error (a bug); its traceback is in STATE_DIR/topside_errors.log
EXIT_INTERRUPTED = 130  # Ctrl-C in script mode
EXIT_BROKEN_PIPE = 141  # the reader of stdout went away (`... --json | head`)

EXIT_STATUS_TEXT = (
    "exit status: 0 every command succeeded (interactive: the operator quit);\n"
    "  1 a script command failed (its error is printed; later lines did not run),\n"
    "    or a script's `quit` would drop a prepared, unsent message without --yes;\n"
    "  2 usage: a bad option, an unreadable script or key file, a port that cannot be opened;\n"
    "  3 internal error (a bug): one line on stderr, the traceback in STATE_DIR/topside_errors.log;\n"
    "  130 interrupted (Ctrl-C in script mode); 141 stdout closed by its reader."
)


class ConsoleError(TopsideError):
    """Root of every error a console command reports (printed as `error: ...`, the console goes on)."""


class UsageError(ConsoleError):
    """The command line is wrong: an unknown command, a missing or malformed argument. `help CMD` explains."""

    def __init__(self, message: str, command: str = ""):
        super().__init__(message)
        self.command = command


class NotReadyError(ConsoleError):
    """A command needs an earlier step first (a cast before `rank`, a ranking before `choose`, a port before `send`)."""


class LinkError(ConsoleError):
    """The topside modem cannot be reached or refused the transmission (after its limited retries).

    `maybe_sent` is True when the frame may have gone on the air all the same (a cycle that started, an
    interrupted wait): the console then treats the message as transmitted (not resent, `quit` does not call it
    unsent)."""

    def __init__(self, message: str, maybe_sent: bool = False):
        super().__init__(message)
        self.maybe_sent = maybe_sent


class AckTimeout(ConsoleError):
    """The message went out but no matching Ack came back in time; nothing was resent."""

    def __init__(self, message: str, sequence: int):
        super().__init__(message)
        self.sequence = sequence


class Rejected(ConsoleError):
    """The vehicle answered with an Ack whose result is not ACCEPTED."""

    def __init__(self, message: str, result: str, sequence: int):
        super().__init__(message)
        self.result = result
        self.sequence = sequence


class UnsendableRow(ConsoleError):
    """`choose N` refused a ranked row: one of its weights lies outside what the vehicle or the codec accepts.

    Carries the first offending EOF (1-based), its weight and the bound, so that a script can say which."""

    def __init__(self, message: str, rank: int, eof: int, weight_mps: float, bound: str, low_mps: float, high_mps: float):
        super().__init__(message)
        self.rank = rank
        self.eof = eof
        self.weight_mps = weight_mps
        self.bound = bound
        self.low_mps = low_mps
        self.high_mps = high_mps


class SequenceFileError(ConsoleError):
    """The console's state file (the outgoing sequence number) cannot be read or written."""


class Quit(Exception):
    """Not an error: raised by `quit` so that the front end leaves its loop."""
