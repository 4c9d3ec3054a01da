"""`vo onboard` (the vehicle daemon, or `--status` of a running one) and `vo log` (show, export or replay a
daemon log): the daemon's subcommands, registered in vocli.py's table."""

from __future__ import annotations

import sys
from pathlib import Path


def _cmd_log(args) -> int:
    import contextlib

    from onboard.daemon import logview
    from onboard.daemon.recorder import RecorderError

    if args.action == "kinds":
        print(logview.format_kinds())
        return 0
    if args.action == "replay":
        return _log_replay(args)
    if not args.file:
        print(f"vo log {args.action}: error: a log FILE is needed", file=sys.stderr)
        return 2
    kinds = [k for part in args.kind for k in part.split(",") if k] or None
    try:
        if args.action == "show":
            return logview.show_log(args.file, kinds, sys.stdout, sys.stderr)
        with open(args.out, "w", newline="") if args.out else contextlib.nullcontext(sys.stdout) as out:
            return logview.export_log(args.file, args.format, kinds, out, sys.stderr)
    except (RecorderError, OSError) as exc:
        print(f"vo log {args.action}: error: {exc}", file=sys.stderr)
        return 2


def _log_replay(args) -> int:
    import json

    from onboard.daemon.logreplay import replay_log
    from onboard.daemon.recorder import RecorderError

    if not args.file:
        print("vo log replay: error: a log FILE is needed", file=sys.stderr)
        return 2
    try:
        result = replay_log(args.file, vo_dir=Path(args.vo_dir) if args.vo_dir else None,
                            sound_speed_mps=args.sound_speed, config_path=Path(args.config) if args.config else None)
    except (RecorderError, OSError) as exc:
        print(f"vo log replay: error: {exc}", file=sys.stderr)
        return 2
    # A corrupt log (bytes that are no record) is a failed replay, exit 1, as for `vo log show`; a cut tail (kill -9)
    # is not. The figures of the good records before it are still printed.
    status = 1 if result.tail == "corrupt" else 0
    if status:
        print(f"vo log replay: error: {args.file} is corrupt past its last good record; only the records before it"
              " were replayed", file=sys.stderr)
    if args.jsonl:
        for row in result.ranges + result.navs:
            print(json.dumps(row))
        return status
    summary = result.summary()
    if args.json:
        print(json.dumps(summary))
    else:
        how = f"OWTT x {args.sound_speed:g} m/s" if args.sound_speed else "the logged Virtual Ocean"
        print(f"replayed {summary['ranges']} travel times with {how}: {summary['navs']} navigation updates,"
              f" {summary['environment_changes']} environment changes")
        if not args.sound_speed:
            print(f"  {summary['identical']} of {summary['compared']} ranges identical to the log (to 1 mm), largest"
                  f" difference {summary['max_range_difference_m']:.3g} m; {summary['budget_fallbacks_in_log']} were"
                  " budget fallbacks in the log (recomputed here)")
    return status


def _cmd_onboard(args) -> int:
    from onboard.daemon.config import load_config

    if args.status:
        import json

        from onboard.daemon.sockets import StatusReplyError, query_status

        try:
            print(json.dumps(query_status(Path(args.status)), indent=2))
        except OSError as exc:
            print(f"vo onboard: error: no daemon answers on {args.status}: {exc}", file=sys.stderr)
            return 2
        except StatusReplyError as exc:
            print(f"vo onboard: error: {exc}", file=sys.stderr)
            return 2
        return 0
    if not args.config:
        print("vo onboard: error: --config is required (or --status SOCKET)", file=sys.stderr)
        return 2
    from onboard.daemon.app import run_daemon
    from onboard.daemon.jsonlog import configure_json_logging

    configure_json_logging(level=args.log_level)
    config = load_config(args.config).with_overrides(
        device=args.device, state_dir=args.state_dir, log_dir=args.log_dir)
    return run_daemon(config)


def _add_log(sub, help_text: str) -> None:
    p = sub.add_parser("log", help=help_text)
    p.add_argument("action", choices=("show", "export", "kinds", "replay"))
    p.add_argument("file", nargs="?", help="the .volog file")
    p.add_argument("--kind", action="append", default=[], help="only these kinds (repeatable or comma-separated)")
    p.add_argument("--format", default="jsonl", choices=("jsonl", "csv"), help="export format")
    p.add_argument("--out", help="export to this file (default: stdout)")
    p.add_argument("--sound-speed", type=float, help="replay: ranges = OWTT x this speed (m/s) instead of the Virtual Ocean")
    p.add_argument("--vo-dir", help="replay: the VO files (default: the logged configuration's)")
    p.add_argument("--config", help="replay: the vehicle configuration (default: the one the log names)")
    p.add_argument("--jsonl", action="store_true", help="replay: print every replayed range and nav update as JSON lines")
    p.add_argument("--json", action="store_true", help="replay: print the comparison as JSON")
    p.set_defaults(func=_cmd_log)


def _add_onboard(sub, help_text: str) -> None:
    p = sub.add_parser("onboard", help=help_text)
    p.add_argument("--config", help="vehicle TOML (e.g. firmware_configs/vehicles/icex20.toml)")
    p.add_argument("--device", help="override the modem's serial device")
    p.add_argument("--state-dir", help="override the state folder (the acked environment)")
    p.add_argument("--log-dir", help="override the folder of the binary log")
    p.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))
    p.add_argument("--status", metavar="SOCKET", help="print the health report of the daemon listening on SOCKET")
    p.set_defaults(func=_cmd_onboard)


# The subcommands this package adds to `vo` (vocli.py's table names each with its help line).
COMMANDS = {"log": _add_log, "onboard": _add_onboard}
