"""The console's command table: one row per command (name, arguments, completion, help, handler).

Dispatch, `help`, the completer and the docs all read this table, so a command exists in one place only.
Argument kinds name what completion offers (see `completion.py`): `cast`, `rank`, `mode`, `set`, `file`,
`level`, `word`. Any command takes a trailing `--json` (see `Console.execute`).
"""

from __future__ import annotations

import shlex
from dataclasses import dataclass
from typing import Callable

from . import handlers
from .errors import UsageError


@dataclass(frozen=True)
class Arg:
    name: str
    kind: str = "word"
    optional: bool = False
    repeat: bool = False
    choices: tuple[str, ...] = ()

    def usage(self) -> str:
        text = "|".join(self.choices) if self.choices else self.name
        text += " ..." if self.repeat else ""
        return f"[{text}]" if self.optional else text


@dataclass(frozen=True)
class Command:
    name: str
    args: tuple[Arg, ...]
    summary: str
    help: str
    handler: Callable
    options: tuple[str, ...] = ()  # flags the completer offers, e.g. "--file"

    def usage(self) -> str:
        return " ".join([self.name, *(a.usage() for a in self.args)])


TABLE: tuple[Command, ...] = (
    Command("cast", (Arg("N", "cast", optional=True),), "load a CTD cast",
            "cast N            cast N (1-10) of the shared ctd_casts.csv\n"
            "cast --time T     the cast nearest to local time T (AKT, e.g. 2020-03-09T06:05)\n"
            "cast --file F     a Sea-Bird .cnv (UTF-8 or Windows-1252; psi, feet and\n"
            "                  conductivity converted; flagged rows and sentinels removed;\n"
            "                  the down-cast kept), an RBR .rsk (needs the rbr extra),\n"
            "                  or a CSV with depth_m and sound_speed_mps (or temperature_c\n"
            "                  and salinity_psu) columns; a bad CSV row is skipped and named\n"
            "cast --file F.csv FIELD=COLUMN ...\n"
            "                  a CSV with other column names: declare them, FIELD one of\n"
            "                  depth_m pressure_dbar c_mps temperature_c salinity_psu, e.g.\n"
            "                  cast --file ctd.csv 'depth_m=Depth (m)' c_mps=SV\n"
            "                  (quote names with spaces); an error lists the file's header\n"
            "The cast is binned to 1 m and gridded onto the EOF set's depths;\n"
            "notes name what the file lacked or held wrong, and depths that were\n"
            "filled in, not measured. A new cast clears the ranking.",
            handlers.cmd_cast, ("--file", "--time")),
    Command("mode", (Arg("MODE", "mode", optional=True, choices=("thesis", "full")),), "ranking mode",
            "mode thesis   exactly the published TDA (thesis-algorithms section 2),\n"
            "              quirks included\n"
            "mode full     the default: every timefront counts; per-timefront breakdown\n"
            "Without an argument, shows the current mode.", handlers.cmd_mode),
    Command("rank", (Arg("--top N|--all", "rank-option", optional=True),), "rank every EOF subset for the cast",
            "rank   fits every non-empty subset of the set's EOFs to the cast, traces the\n"
            "       ray fan and ranks the fits by environmental and acoustic penalty.\n"
            "       Ctrl-C interrupts it. Columns: rank, EOFs used, combo index,\n"
            "       mean |c - c_hat| (m/s), ray-shift error and spread (m), penalty,\n"
            "       send: ok, kde (sendable, a weight outside the training KDE) or NO\n"
            "       (a weight outside what the vehicle accepts, --kde-margin, or the\n"
            "       codec's +-32.767 m/s: `choose` refuses it).\n"
            "       Warns when the cast lies outside the set's training (more than\n"
            "       5 m/s from anything its EOFs span inside their KDE supports).\n"
            "       Shows up to 15 rows; `rank --top N` or `rank --all` for more\n"
            "       (--json prints every row).", handlers.cmd_rank, ("--top", "--all")),
    Command("sets", (Arg("ID", "set", optional=True),), "compare EOF sets / pick the mission's set",
            "sets      for the cast and every loaded VO file: the share of subset fits\n"
            "          with mean error <= 0.5 m/s and the best error (thesis Fig. 4.7)\n"
            "sets ID   rank with that set from now on (file name or 0x-id); sends nothing",
            handlers.cmd_sets),
    Command("show", (Arg("N", "rank"), Arg("PAGE", "page", optional=True, choices=("sketch",))), "inspect one rank",
            "show N          the weights and penalties of rank N, each weight's place in\n"
            "                its EOF's training KDE (percentile, tail warning), the\n"
            "                nominal ranging error per timefront and whether it can be\n"
            "                sent\n"
            "show N sketch   cast vs estimate, depth down the screen\n"
            "Each page fits 80 x 24; `show N --json` carries both.", handlers.cmd_show),
    Command("plot", (Arg("N", "rank", optional=True),), "write the TDA figures (PNG)",
            "plot [N]   writes the five TDA figures with rank N (default 1) highlighted\n"
            "           and prints their paths",
            handlers.cmd_plot),
    Command("choose", (Arg("N", "rank"),), "prepare an EnvironmentUpdate from rank N",
            "choose N   builds the EnvironmentUpdate for rank N: every EOF's weight as\n"
            "           the vehicle will decode it (0.001 m/s steps), the message size,\n"
            "           the frame and the rate. `send` transmits it. A row marked NO\n"
            "           by `rank` is refused, naming the EOF and the bound.",
            handlers.cmd_choose),
    Command("send", (), "transmit the prepared message (asks first)",
            "send   asks for confirmation (script mode: only with --yes), transmits the\n"
            "       prepared message through the topside modem (signed when a key is\n"
            "       configured), waits for the vehicle's Ack and reports accepted or the\n"
            "       rejection reason. After a timeout nothing is resent until you `send`\n"
            "       again (a new sequence number, after asking). A vehicle never heard\n"
            "       on this port (no VehicleStatus or Ack) is warned about in the question.",
            handlers.cmd_send),
    Command("select-set", (Arg("ID", "set"),), "prepare an EnvironmentSelect",
            "select-set ID   prepares the message that switches the vehicle to another\n"
            "                loaded EOF set (a file name or 0x-id) and zeroes its\n"
            "                weights; `send` transmits it", handlers.cmd_select_set),
    Command("base-offset", (Arg("LEVEL=OFFSET", "level", optional=True, repeat=True),), "prepare an EnvironmentBaseOffset",
            "base-offset LEVEL=OFFSET ...\n"
            "    the backdoor when no EOF set fits: the base profile becomes baseval + d(z),\n"
            "    linear between the listed levels (0-based indices into the set's depths;\n"
            "    offsets in m/s, 0.01 m/s steps; up to 8 pairs).\n"
            "base-offset   (no pairs) restores the file's baseval. `send` transmits it.",
            handlers.cmd_base_offset),
    Command("status", (), "the vehicle's last VehicleStatus",
            "status   position, uncertainty, EOF set, weights hash and last sequence of\n"
            "         the latest VehicleStatus heard by the topside modem, and its age",
            handlers.cmd_status),
    Command("link", (), "the topside modem port",
            "link   port, state, modem id, counters and the last modem error", handlers.cmd_link),
    Command("port", (Arg("DEVICE", "file"),), "attach the topside modem now",
            "port DEVICE   opens the topside modem on DEVICE (a serial device or a\n"
            "              pyserial URL) without leaving: the cast, the ranking and a\n"
            "              prepared message are kept. Replaces the current port once\n"
            "              the new one is open (the same device is reopened).",
            handlers.cmd_port),
    Command("help", (Arg("CMD", "command", optional=True),), "list commands, or explain one",
            "help       every command with one line each\nhelp CMD   the full help of CMD", None),
    Command("quit", (), "leave the console",
            "quit   (also Ctrl-D) closes the port and leaves. With a prepared message\n"
            "       that was never sent it asks first (a second Ctrl-D leaves anyway);\n"
            "       a script's `quit` then fails unless --yes, and says so.", handlers.cmd_quit),
)

BY_NAME = {c.name: c for c in TABLE}


def split(line: str) -> list[str]:
    try:
        return shlex.split(line, comments=True)
    except ValueError as exc:
        raise UsageError(f"cannot split the line: {exc}") from None


def lookup(name: str) -> Command:
    command = BY_NAME.get(name)
    if command is None:
        close = [c.name for c in TABLE if c.name.startswith(name[:2])]
        hint = f"; did you mean {', '.join(close)}?" if close else "; `help` lists the commands"
        raise UsageError(f"unknown command {name!r}{hint}", name)
    return command


def help_text(name: str | None = None) -> str:
    if name is None:
        width = max(len(c.usage()) for c in TABLE)
        lines = [f"  {c.usage():<{width}}  {c.summary}" for c in TABLE]
        return "commands:\n" + "\n".join(lines) + "\n`help CMD` explains one; CMD --json prints JSON."
    command = lookup(name)
    return f"usage: {command.usage()}\n{command.help}"
