"""`vo codec` (size, encode or decode bit-packed messages) and `vo nmea check` (a file of Micro-Modem
sentences): the codec's subcommands, registered in vocli.py's table."""

from __future__ import annotations

import sys


def _cmd_codec(args) -> int:
    import json
    import time

    from codec.bits import Codec, load_schema
    from codec.bits.jsonvalues import from_json, to_json
    from codec.errors import CodecError

    try:
        schemas = load_schema(*args.schema.split(","))
        codec = Codec(schemas)
        if args.action == "size":
            names = [args.args[0]] if args.args else [n for n, s in schemas.items() if s.id is not None]
            for name in names:
                low, high = codec.size(name)
                schema = codec.schema(name)
                limit = f" / max_bytes {schema.max_bytes}" if schema.max_bytes else ""
                print(f"{name} (id {schema.id}): {low}..{high} bytes{limit}")
        elif args.action == "encode":
            if len(args.args) != 2:
                raise CodecError("usage: vo codec encode SCHEMA.toml MESSAGE '<json>'")
            name, text = args.args
            try:
                values = json.loads(text)
            except json.JSONDecodeError as exc:
                raise CodecError(f"values are not valid JSON: {exc}") from None
            print(codec.encode(name, from_json(codec.schema(name), values), policy=args.policy).hex())
        elif args.action == "decode":
            if len(args.args) != 1:
                raise CodecError("usage: vo codec decode SCHEMA.toml HEX")
            try:
                data = bytes.fromhex(args.args[0])
            except ValueError:
                raise CodecError(f"not a hex string: {args.args[0]!r}") from None
            # The CLI's clock is the wall clock unless --now is given (the codec itself never reads one).
            now_s = args.now if args.now is not None else time.time()
            messages = codec.decode_all(data, policy=args.policy, now_s=now_s)
            out = [{"message": m.name, "values": to_json(m.values), "bytes": m.size} for m in messages]
            print(json.dumps(out[0] if len(out) == 1 else out, indent=2))
    except CodecError as exc:
        print(f"vo codec {args.action}: error: {exc}", file=sys.stderr)
        return 2
    return 0


def _cmd_nmea_check(args) -> int:
    import re

    from codec.nmea import DEFAULT_MAX_LINE_BYTES, Checksum, NmeaError, parse_typed

    with open(args.file, "rb") as handle:
        data = handle.read()
    counts = {"parsed": 0, "unknown": 0, "error": 0}
    policy = Checksum.ALLOW_MISSING if args.allow_missing_checksum else Checksum.REQUIRE
    # A log is checked line by line: anything that is not a sentence (no '$' first, too long) is an error here,
    # not garbage to skip as a stream reader would.
    for number, raw in enumerate(re.split(rb"\r\n|\n|\r", data), start=1):
        if not raw.strip():
            continue
        line = raw.decode("latin-1")
        try:
            if len(raw) > DEFAULT_MAX_LINE_BYTES:
                raise NmeaError(f"line of {len(raw)} bytes is longer than {DEFAULT_MAX_LINE_BYTES}")
            typed = parse_typed(line, policy)
        except NmeaError as exc:
            counts["error"] += 1
            print(f"{number}: error: {type(exc).__name__}: {exc.reason}: {line[:200]!r}")
            continue
        counts["parsed" if typed.known else "unknown"] += 1
        note = f" (anomaly: {typed.anomaly})" if typed.anomaly else ""
        print(f"{number}: {'parsed' if typed.known else 'unknown sentence'}: {typed}{note}")
    print(f"{counts['parsed']} parsed, {counts['unknown']} unknown, {counts['error']} errors")
    return 1 if counts["error"] else 0


def _add_codec(sub, help_text: str) -> None:
    p = sub.add_parser("codec", help=help_text)
    p.add_argument("action", choices=("size", "encode", "decode"))
    p.add_argument("schema", help="schema TOML file(s), comma-separated")
    p.add_argument("args", nargs="*", help="size: [MESSAGE]; encode: MESSAGE JSON; decode: HEX")
    p.add_argument("--policy", default="strict", choices=("strict", "clamp", "dccl"), help="out-of-range handling")
    p.add_argument("--now", type=float, default=None,
                   help="reference clock for time-of-day fields (s since epoch; default: this computer's clock)")
    p.set_defaults(func=_cmd_codec)


def _add_nmea(sub, help_text: str) -> None:
    p = sub.add_parser("nmea", help=help_text)
    p.add_argument("action", choices=("check",))
    p.add_argument("file")
    p.add_argument("--allow-missing-checksum", action="store_true", help="accept sentences without *hh (host input)")
    p.set_defaults(func=_cmd_nmea_check)


# The subcommands this package adds to `vo` (vocli.py's table names each with its help line).
COMMANDS = {"codec": _add_codec, "nmea": _add_nmea}
