"""`vo replay` (the ICEX20 replay report) and `vo topside` (the TDA console): the operator's subcommands,
registered in vocli.py's table. `vo eof` and `vo duct` are topside/eof/cli.py's."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from onboard import icex20  # constants only: cheap
from onboard.cliargs import data_dir as _data_dir


def _cmd_replay(args) -> int:
    from topside import replay

    for given, allowed, what in ((args.seeds, replay.SEEDS, "seeds"), (args.profiles, replay.PROFILES, "profiles")):
        unknown = set(given) - set(allowed)
        if unknown:
            print(f"vo replay: error: unknown {what} {sorted(unknown)}; choose from {', '.join(allowed)}", file=sys.stderr)
            return 2
    try:
        modes = replay.modes_of(args.arrivals)
        compare = _comparisons(args.compare, modes, replay)
    except ValueError as exc:
        print(f"vo replay: error: {exc}", file=sys.stderr)
        return 2
    data = _data_dir(args)
    from onboard import FieldDataError

    try:
        # Any file with the record's columns: the record itself, or a re-simulated one (vo hwsim --resimulate).
        events = replay.read_events(Path(args.events)) if args.events else replay.load_events(data)
    except FieldDataError as exc:
        print(f"vo replay: error: {exc}", file=sys.stderr)
        return 2
    if args.limit:
        events = [e for e in events if e.owtt_s <= args.max_owtt][: args.limit]
    oceans = replay.icex20_oceans(data)
    progress = not args.quiet and sys.stderr.isatty() or args.progress
    results = replay.run_replay(
        events, oceans, seeds=args.seeds, profiles=args.profiles, max_owtt_s=args.max_owtt,
        workers=args.workers, progress=progress, arrivals=modes,
    )
    stats = replay.summarize(results)
    if args.beside_field:
        if not args.events:
            print("vo replay: error: --beside-field compares an --events FILE with the record; give --events", file=sys.stderr)
            return 2
        # The same events on both sides: those the record keeps (its OWTT <= max: the field's bottom bounces stay out
        # even where the file's simulated OWTT is short).
        record = [e for e in replay.load_events(data) if e.owtt_s <= args.max_owtt]
        kept = {e.event for e in record}
        events = [e for e in events if e.event in kept]
        results = replay.run_replay(events, oceans, seeds=args.seeds, profiles=args.profiles, max_owtt_s=args.max_owtt,
                                    workers=args.workers, progress=progress, arrivals=modes)
        stats = replay.summarize(results)
        chosen = {e.event for e in events}
        record = [e for e in record if e.event in chosen]
        field_stats = replay.summarize(replay.run_replay(
            record, oceans, seeds=("gps",), profiles=args.profiles, max_owtt_s=args.max_owtt, workers=args.workers,
            progress=progress, arrivals=modes))
        text, inside = replay.format_beside(stats, field_stats, args.band)
        print(text)
        return 0 if inside else 1
    if args.csv:
        replay.write_csv(results, Path(args.csv))
    if args.plot:
        from topside.figures import plot_replay_errors

        plot_replay_errors(results, Path(args.plot))
    if args.json:
        print(replay.stats_json(stats))
        return 0
    reference = replay.recorded_insitu_stats(events, args.max_owtt) if "insitu" in args.seeds else []
    print(replay.format_tables(stats, reference))
    anomaly = replay.format_anomaly(results)
    if anomaly:
        print(anomaly)
    for a, b in compare:
        for seed in (s for s in ("insitu", "gps") if s in args.seeds):
            print(replay.format_comparison(replay.compare_modes(results, a, b, seed, args.bootstrap)))
    if args.csv:
        print(f"per-event results: {args.csv}")
    if args.plot:
        print(f"figure: {args.plot}")
    return 0


def _comparisons(text: str | None, modes, replay) -> list[tuple[str, str]]:
    """`vo replay --compare`: "A,B" compares A against B, "none" nothing; by default the vehicle's arrivals setting
    against each other one that ran, since the report exists to check the vehicle's choice."""
    if text == "none":
        return []
    if text:
        pair = tuple(text.split(","))
        if len(pair) != 2 or pair[0] == pair[1] or not set(pair) <= set(modes):
            raise ValueError(f"--compare wants two different settings of the replayed {','.join(modes)}, got {text!r}")
        return [pair]
    vehicle = replay.vehicle_mode()
    return [(vehicle, m) for m in modes if vehicle in modes and m != vehicle]


def _tx_window(text: str | None):
    """`CYCLE_S,SLOT_S,SLOT[,EPOCH_S]` as the TDMA window of our own transmissions."""
    if not text:
        return None
    from onboard.modem import SessionConfigError, TxWindow

    try:
        parts = text.split(",")
        if len(parts) not in (3, 4):
            raise ValueError(f"{len(parts)} values")
        epoch = float(parts[3]) if len(parts) == 4 else 0.0
        return TxWindow(float(parts[0]), float(parts[1]), int(parts[2]), epoch)
    except (ValueError, SessionConfigError) as exc:
        raise SystemExit(f"vo: error: --tx-slot wants CYCLE_S,SLOT_S,SLOT[,EPOCH_S] (e.g. 42,6,5): {exc}") from None


def topside_usage_error(message: str, as_json: bool) -> int:
    """A usage error of `vo topside`: exit 2, and with --json a JSON object (its stderr carries nothing else)."""
    import json

    if as_json:
        print(json.dumps({"error": message, "kind": "UsageError", "exit": 2}), file=sys.stderr, flush=True)
    else:
        print(f"vo topside: error: {message}", file=sys.stderr, flush=True)
    return 2


def _cmd_topside(args) -> int:
    from topside.console import Options, main
    from topside.console.state import default_state_dir

    data = _data_dir(args)
    try:
        tx_window = _tx_window(args.tx_slot)
    except SystemExit as exc:  # _tx_window's message; here a usage error (2), not SystemExit's status 1
        return topside_usage_error(str(exc).removeprefix("vo: error: "), args.json)
    if args.kde_margin is not None and not (math.isfinite(args.kde_margin) and 0 <= args.kde_margin <= 10):
        return topside_usage_error(f"--kde-margin must be 0..10 (as the vehicle's kde_margin), got {args.kde_margin}",
                                    args.json)
    margin = {} if args.kde_margin is None else {"kde_margin": args.kde_margin}
    options = Options(data_dir=data, vo_dir=Path(args.vo_dir) if args.vo_dir else data,
                      state_dir=Path(args.state_dir) if args.state_dir else default_state_dir(), out_dir=Path(args.out),
                      port=args.port, key_file=Path(args.key) if args.key else None, vehicle_id=args.vehicle,
                      modem_id=args.modem_id,
                      ack_timeout_s=args.ack_timeout, retries=args.retries, json=args.json, yes=args.yes,
                      tx_window=tx_window, **margin)
    return main(options, script=args.script, history=args.history)


def _with_exit_statuses(parser: argparse.ArgumentParser):
    """`vo topside --help` ends with the console's exit statuses (topside.console.errors, their one definition),
    imported only when help is asked for: building the parser must not import topside (the vehicle runs `vo`)."""
    plain = parser.format_help

    def format_help() -> str:
        from topside.console.errors import EXIT_STATUS_TEXT

        parser.epilog = EXIT_STATUS_TEXT
        return plain()

    return format_help


def _add_replay(sub, help_text: str) -> None:
    p = sub.add_parser("replay", help=help_text)
    p.add_argument("--data", help="folder with the ICEX20 files (default: $VO_DATA_DIR or the packaged copy)")
    p.add_argument("--seeds", type=lambda s: tuple(s.split(",")), default=("gps", "insitu"), help="gps,insitu")
    p.add_argument("--arrivals", default="all",
                   help="comma-separated arrivals settings, side by side: bellhop (as the published BELLHOP runs),"
                        " exact (exact rays, second-order beam delays, whole eigenrays), exact1 (exact rays,"
                        " first-order beam delays, merged within 0.05 rad); both = bellhop,exact; all (the default)")
    p.add_argument("--compare", default=None,
                   help="A,B: per-buoy medians and a bootstrap interval of the median difference A - B (default: the"
                        " vehicle's setting against each other one replayed; none: no comparison)")
    p.add_argument("--bootstrap", type=int, default=10000, help="resamples of the --compare interval")
    p.add_argument("--profiles", type=lambda s: tuple(s.split(",")), default=("baseline", "weighted", "hycom"))
    p.add_argument("--max-owtt", type=float, default=icex20.MAX_OWTT_S, help="discard events with a longer OWTT (s)")
    p.add_argument("--limit", type=int, default=0, help="only the first N events (quick look)")
    p.add_argument("--workers", type=int, default=2, help="threads (the kernels release the GIL)")
    p.add_argument("--json", action="store_true", help="print the statistics as JSON rows")
    p.add_argument("--csv", help="write per-event results to this CSV file")
    p.add_argument("--plot", help="draw range error against OWTT into this PNG (needs matplotlib)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--progress", action="store_true", help="progress line even when stderr is not a terminal")
    p.add_argument("--events", help="score this events CSV (the record's columns, e.g. from vo hwsim --resimulate) instead of the record")
    p.add_argument("--beside-field", action="store_true",
                   help="with --events: score the record's same events too and print both side by side (exit 1 outside --band)")
    p.add_argument("--band", type=float, default=1.33, help="--beside-field: NBC p25/median/p75 must agree within this factor")
    p.set_defaults(func=_cmd_replay)


def _add_topside(sub, help_text: str) -> None:
    p = sub.add_parser("topside", help=help_text,
                       description="The Tactical Decision Aid console: cast -> rank -> choose -> send (`help` inside).",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--port", help="the topside modem's serial device or pyserial URL (needed for send/status;"
                                  " `port DEVICE` attaches one later)")
    p.add_argument("--vo-dir", help="folder of Virtual Ocean .nc files (default: the ICEX20 data folder)")
    p.add_argument("--data", help="ICEX20 data folder with ctd_casts.csv (default: $VO_DATA_DIR, else the copy packaged"
                                  " in onboard/data/icex20)")
    p.add_argument("--kde-margin", type=float, default=None, metavar="M",
                   help="the vehicle's [environment] kde_margin: it accepts weights inside each EOF's KDE support"
                        " widened by M times its width (default: the daemon's default, 0.25); rank marks, choose"
                        " refuses rows outside")
    p.add_argument("--key", help="authentication key file (>= 16 bytes, raw or hex): outgoing messages are signed")
    p.add_argument("--script", help="run the commands of this file ('-' = stdin) instead of the prompt")
    p.add_argument("--json", action="store_true", help="each command prints JSON (tables: one object per row)")
    p.add_argument("--yes", action="store_true", help="script mode: confirm every send")
    p.add_argument("--vehicle", type=int, default=1, help="the vehicle's modem id (default 1)")
    p.add_argument("--modem-id", type=int, help="the topside modem's id (default: learned from the modem in the driver's handshake)")
    p.add_argument("--ack-timeout", type=float, default=60.0, help="seconds to wait for the vehicle's Ack")
    p.add_argument("--tx-slot", metavar="CYCLE_S,SLOT_S,SLOT[,EPOCH_S]",
                   help="transmit only at the start of this TDMA slot: slot k of cycle starts at EPOCH_S + SLOT*SLOT_S +"
                        " k*CYCLE_S, POSIX s (default EPOCH_S 0; default: transmit at once)")
    p.add_argument("--retries", type=int, default=2, help="retries of a data cycle the modem refused before sending")
    p.add_argument("--state-dir", help="history and sequence file (default: $VO_STATE_DIR or ~/.local/state/virtual-ocean)")
    p.add_argument("--history", help="history file (default: STATE_DIR/topside_history)")
    p.add_argument("--out", default="out/topside", help="folder for the TDA figures")
    p.set_defaults(func=_cmd_topside)
    p.format_help = _with_exit_statuses(p)


# The subcommands this package adds to `vo` (vocli.py's table names each with its help line).
COMMANDS = {"replay": _add_replay, "topside": _add_topside}
