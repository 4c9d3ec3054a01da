"""The `vo` command: one entry point, subcommands imported lazily.

This module is the composition root. Each subcommand imports only what it needs, so `vo gvel` (what the
vehicle runs) never imports topside, hwsim or a plotting library.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path


def _data_dir(args) -> Path:
    from onboard import default_data_dir

    return Path(args.data) if args.data else default_data_dir()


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


def _weights(text: str) -> list[float]:
    """`--weights w1,...,wK` (argparse type): the list, or a usage error naming the value that is not a number."""
    values = []
    for item in text.split(","):
        if item.strip():
            try:
                values.append(float(item))
            except ValueError:
                raise argparse.ArgumentTypeError(f"not a number: {item.strip()!r} (want w1,...,wK in m/s)") from None
    return values


def _cmd_gvel(args) -> int:
    from dataclasses import replace

    from onboard import GroupVelocityConfig, TraceConfig, VirtualOcean

    ocean = VirtualOcean.from_file(args.vo, args.weights, args.bottom, args.interpolation)
    rays = {"num_rays": args.rays} if args.rays else {}
    # No --arrivals: the vehicle's own settings, whatever GroupVelocityConfig's default is.
    makers = {"bellhop": TraceConfig.bellhop_compatible, "exact": TraceConfig.exact,
              "exact1": TraceConfig.exact_first_order}
    trace = makers[args.arrivals](**rays) if args.arrivals else replace(GroupVelocityConfig().trace, **rays)
    config = GroupVelocityConfig(trace=trace)
    estimates = ocean.group_velocity(args.source_depth, args.receiver_depth, args.seed_range, args.owtt, config)
    print(f"EOF set 0x{ocean.set_id:08x}, profile {ocean.profile_hash}, OWTT {args.owtt:.6f} s,"
          f" seed range {args.seed_range:.2f} m")
    for name, e in estimates.items():
        flag = " (fallback: harmonic mean speed)" if e.fallback else ""
        print(f"{name}: v = {e.group_velocity_mps:.3f} +- {e.group_velocity_std_mps:.3f} m/s, bounces {e.bounces},"
              f" {e.arrival_count} arrivals, range {e.range_m:.2f} m{flag}")
    return 0


def _cmd_vofile(args) -> int:
    from onboard import read_vo_file

    eof_set = read_vo_file(args.file)
    print(f"{args.file}: EOF-set id 0x{eof_set.set_id:08x}, {eof_set.num_eofs} EOFs on {eof_set.num_depth} levels"
          f" ({eof_set.depth_m[0]:g}..{eof_set.depth_m[-1]:g} m)")
    for k in range(eof_set.num_eofs):
        x = eof_set.kde_weight_mps[k]
        print(f"  EOF {k + 1}: KDE support {x[0]:.3f}..{x[-1]:.3f} m/s")
    return 0


def _cmd_warmup(args) -> int:
    """Compile every numba kernel into the on-disk cache (first start after install)."""
    import numpy as np

    from onboard import (GroupVelocityConfig, Medium, SoundSpeedProfile, TraceConfig, VirtualOcean,
                         estimate_group_velocity, timefronts, trace_paths)

    profile = SoundSpeedProfile(np.array([0.0, 50.0, 1000.0]), np.array([1440.0, 1445.0, 1460.0]), "warmup")
    config = GroupVelocityConfig(trace=TraceConfig(num_rays=50))
    VirtualOcean.from_profile(profile, 1000.0, "linear").group_velocity(30.0, 30.0, 1000.0, 0.7, config)
    medium = Medium(profile.depth_m, profile.c_mps)
    estimate_group_velocity(medium, 30.0, 30.0, 1000.0, 0.7, config)
    trace_paths(medium, 30.0, [-5.0, 5.0], 500.0)
    timefronts(medium, 30.0, [-5.0, 5.0], [0.1])
    # BELLHOP's arrivals (their own stepping kernels), one receiver and many grids at once.
    from onboard import trace_arrivals_batch

    bellhop = TraceConfig.bellhop_compatible(num_rays=20)
    estimate_group_velocity(medium, 30.0, 30.0, 1000.0, 0.7, GroupVelocityConfig(trace=bellhop))
    trace_arrivals_batch(medium, 30.0, [([900.0], [30.0]), ([1000.0], [40.0])], bellhop)
    # The topside TDA's thesis-mode tracer (its own kernels, a port of the published MATLAB march), where the
    # topside extra is installed (a vehicle's install has no SciPy).
    try:
        from topside.tda.tracing import euler_paths, euler_timefronts, spline_tables

        tables = spline_tables(np.linspace(1440.0, 1460.0, 8), 1.0)
        euler_timefronts(tables, 3.0, [-5.0, 5.0], [0.001], 0.1, 50, 7.0)
        euler_paths(tables, 0, 3.0, [-5.0, 5.0], 0.1, 50, 7.0)
    except ModuleNotFoundError as exc:
        if _EXTRAS.get((exc.name or "").split(".")[0]) != "topside":
            raise
        print(f"numba kernels of onboard compiled and cached (the topside TDA's skipped: no {exc.name})")
        return 0
    print("numba kernels compiled and cached")
    return 0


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


def _hwsim_resimulate(args) -> int:
    """`vo hwsim --resimulate EVENTS --out SIM.csv`: every recorded event again through the scenario's twin."""
    from hwsim.errors import ScenarioError
    from hwsim.resimulate import ResimulateError, resimulate
    from hwsim.scenario import load_scenario
    from onboard import FieldDataError

    if not args.out:
        args.parser.error("argument --resimulate: needs --out SIM.csv")
    scenario_path = args.scenario or str(Path(__file__).resolve().parent / "firmware_configs" / "scenarios" / "icex20_demo.toml")
    try:
        scenario = load_scenario(scenario_path)
        counts = resimulate(scenario, Path(args.resimulate), Path(args.out), _data_dir(args), seed=args.seed,
                            progress=lambda done, total: print(f"\rresimulate: {done}/{total} events", end="", file=sys.stderr, flush=True))
    except (ScenarioError, ResimulateError, FieldDataError, OSError) as exc:
        print(f"\nvo hwsim: error: {exc}", file=sys.stderr)
        return 2
    print(f"\nresimulated {counts['events']} events of {args.resimulate} through the twin of {scenario.name} (seed {args.seed}):"
          f" {counts['first']} timed on the first arrival above threshold, {counts['strongest']} on the strongest (none cleared it);"
          f" {counts['table_builds']} truth tables, {counts['table_cpu_s']} CPU s -> {args.out}")
    return 0


def _cmd_hwsim(args) -> int:
    import signal

    from hwsim.errors import ScenarioError
    from hwsim.scenario import load_scenario
    from hwsim.sim import Simulator

    if args.resimulate:
        return _hwsim_resimulate(args)
    if args.list_nodes:
        try:
            print(_hwsim_node_table(load_scenario(args.list_nodes)))
        except ScenarioError as exc:
            print(f"vo hwsim: error: {exc}", file=sys.stderr)
            return 2
        return 0
    if not args.scenario:
        args.parser.error("the following arguments are required: --scenario (or --list-nodes SCENARIO)")
    overrides = {}
    for key, value in (("drop_byte_probability", args.drop_bytes), ("corrupt_byte_probability", args.corrupt_bytes),
                       ("garbage_line_interval_s", args.garbage_every), ("frame_corruption_probability", args.corrupt_frames),
                       ("lose_pps_at_s", args.lose_pps_at), ("clock_skew_ppm", args.skew_ppm)):
        if value is not None:
            overrides[key] = value
    if (args.drop_bytes or 0.0) + (args.corrupt_bytes or 0.0) > 1.0:
        args.parser.error("argument --drop-bytes/--corrupt-bytes: the two probabilities must not add up to more than 1")
    if args.reopen_at:
        overrides["reopen_pty_at_s"] = tuple(args.reopen_at)
    if args.stall:
        overrides["stall"] = args.stall
    try:
        if args.fault_nodes:
            names = [n.name for n in load_scenario(args.scenario).nodes]
            unknown = [n for n in args.fault_nodes if n not in names]
            if unknown:
                args.parser.error(f"argument --fault-nodes: unknown node(s) {', '.join(unknown)}; the scenario has {', '.join(names)}")
            overrides["nodes"] = tuple(args.fault_nodes)
        scenario = load_scenario(args.scenario, overrides)
        dead_reckoning = _dead_reckoning_sockets(args, scenario)
        sim = Simulator(scenario, speed=args.speed, data_dir=Path(args.data) if args.data else None,
                        replay_csv=Path(args.replay) if args.replay else None, seed=args.seed,
                        run_dir=Path(args.run_dir) if args.run_dir else None, truth_path=Path(args.truth) if args.truth else None,
                        perfect_channel=args.perfect_channel, track_interval_s=args.track_interval, banner_on_open=args.banner_on_open,
                        dead_reckoning_sockets=dead_reckoning, start_gate=tuple(args.wait_for or ()),
                        host_floor_wall_s=args.host_floor, replay_lead_s=args.replay_lead)
    except (ScenarioError, OSError) as exc:
        print(f"vo hwsim: error: {exc}", file=sys.stderr)
        return 2

    def on_signal(_number, _frame):
        sim.stop()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    sim.map_path = Path(args.map) if args.map else sim.run_dir / "ports.json"
    kept = "" if args.truth or args.run_dir else " (in the run folder, removed on exit: give --truth FILE to keep it)"
    print(f"hwsim {scenario.name}: speed x{args.speed:g}, run folder {sim.run_dir}, port map {sim.map_path}, truth {sim.truth_path}{kept}")
    for name, entry in sim.port_map().items():
        host = "  (internal host)" if entry["internal_host"] else ""
        print(f"  {name:<12} modem {entry['modem_id']:>3}  {entry['role']:<11} {entry['link']} -> {entry['device']}{host}")
    if sim.start_gate:
        print(f"  the clock starts once a client has opened the port of: {', '.join(sim.start_gate)}")
    sys.stdout.flush()
    sim.start(args.duration)
    try:
        while sim.running():
            sim.join(0.2)
    finally:
        sim.stop()
        simulated = sim.clock.now() - sim.clock.start
        fates = ", ".join(f"{n} {f}" for f, n in sorted(sim.stats.fates.items()))
        print(f"hwsim stopped after {simulated:.0f} simulated s: {sim.stats.transmissions} transmissions ({fates or 'no receptions'}),"
              f" {sim.stats.replayed} replayed; {sim.cpu_seconds_per_sim_hour():.1f} CPU s per simulated hour")
        sim.close()
    return 0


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


def _cmd_demo(args) -> int:
    import vodemo

    return vodemo.main(args)


def _cmd_fieldtest(args) -> int:
    import vofieldtest

    return vofieldtest.main(args)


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


def _topside_usage_error(message: str, as_json: bool) -> int:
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
        return _topside_usage_error(str(exc).removeprefix("vo: error: "), args.json)
    if args.kde_margin is not None and not (math.isfinite(args.kde_margin) and 0 <= args.kde_margin <= 10):
        return _topside_usage_error(f"--kde-margin must be 0..10 (as the vehicle's kde_margin), got {args.kde_margin}",
                                    args.json)
    margin = {} if args.kde_margin is None else {"kde_margin": args.kde_margin}
    options = Options(data_dir=data, vo_dir=Path(args.vo_dir) if args.vo_dir else data,
                      state_dir=Path(args.state_dir) if args.state_dir else default_state_dir(), out_dir=Path(args.out),
                      port=args.port, key_file=Path(args.key) if args.key else None, vehicle_id=args.vehicle,
                      modem_id=args.modem_id,
                      ack_timeout_s=args.ack_timeout, retries=args.retries, json=args.json, yes=args.yes,
                      tx_window=tx_window, **margin)
    return main(options, script=args.script, history=args.history)


def _cmd_eof(args) -> int:
    from topside.eof.cli import run_eof

    return run_eof(args)


def _cmd_duct(args) -> int:
    from topside.eof.cli import run_duct

    return run_duct(args)


def _add_eof_parsers(sub) -> None:
    """`vo eof build|benchmarks` and `vo duct` (topside/eof; see its cli.py for what each option does)."""
    inputs = argparse.ArgumentParser(add_help=False)
    inputs.add_argument("inputs", nargs="+", help="profile files or folders: CSV (long format), NetCDF (CF profiles), ITP grd")
    inputs.add_argument("--format", default="auto", choices=("auto", "csv", "netcdf", "itp"))
    inputs.add_argument("--id-column", help="CSV column that names the profile (default: profile_id, cast, source...)")
    inputs.add_argument("--equation", default="unesco", choices=("unesco", "mackenzie", "del_grosso"),
                        help="sound speed where the input has only T and S")
    inputs.add_argument("--nonmonotonic", default="sort", choices=("sort", "reject"), help="profiles whose depth goes back up")
    inputs.add_argument("--json", action="store_true", help="print a JSON summary")
    inputs.add_argument("--figures", metavar="DIR", help="write PNG figures into DIR (needs matplotlib)")
    inputs.add_argument("--quiet", action="store_true", help="no progress lines on stderr")

    p = sub.add_parser("eof", help="build Virtual Ocean EOF sets from training profiles; benchmark profiles")
    eof = p.add_subparsers(dest="action", required=True)
    b = eof.add_parser("build", parents=[inputs], help="training profiles in, a VO file out")
    b.add_argument("-o", "--out", required=True, help="VO NetCDF file to write")
    b.add_argument("--levels", default="icex20", help="'icex20' (39 levels, 0-4000 m) or comma-separated depths (m)")
    b.add_argument("--min-coverage", type=float, default=0.5, help="fraction of profiles a level needs to be covered")
    b.add_argument("--min-profile-coverage", type=float, default=0.5, help="fraction of covered levels a profile needs")
    b.add_argument("--outlier-sigma", type=float, default=5.0, help="reject profiles beyond N std at a level (0: off)")
    b.add_argument("-k", "--k", type=int, help="number of EOFs (default: the K rule)")
    b.add_argument("--variance", type=float, default=0.95, help="cumulative variance target of the K rule")
    b.add_argument("--max-k", type=int, default=12)
    b.add_argument("--smooth", default="none", choices=("none", "sgolay", "loess"))
    b.add_argument("--smooth-factor", type=float, default=0.2, help="fraction of the levels in a smoothing window")
    b.add_argument("--split", action="store_true", help="70/15/15 split: test-set MAE against K and smoothing factor")
    b.add_argument("--split-factors", default="0,0.1,0.2,0.3,0.4,0.6", help="smoothing factors of the split table")
    b.add_argument("--seed", type=int, default=0, help="seed of the split")
    b.add_argument("--dask", nargs="?", const="threads", metavar="SCHEDULER",
                   help="run on Dask: threads (default), processes, sync, local (a LocalCluster) or tcp://HOST:PORT")
    b.add_argument("--chunk", type=int, default=50_000, help="profiles per Dask chunk")
    b.add_argument("--title", default="", help="title attribute of the VO file")
    b.set_defaults(func=_cmd_eof)

    m = eof.add_parser("benchmarks", parents=[inputs], help="k-means canonical profiles, bootstrapped profiles, ray cloud")
    m.add_argument("--vo", required=True, help="the VO file whose EOFs give the weights")
    m.add_argument("--clusters", type=int, default=2, help="k of k-means")
    m.add_argument("--cutoff", type=float, default=750.0, help="k-means uses the profile above this depth (m)")
    m.add_argument("--bootstrap", type=int, default=1000, help="N synthetic profiles drawn through the inverse KDE CDFs")
    m.add_argument("--cloud", type=int, default=100, help="ensemble members traced for the ray cloud (0: none)")
    m.add_argument("--source-depth", type=float, default=50.0, help="m")
    m.add_argument("--angles", default="-60:5:60", help="launch angles START:STEP:STOP (deg, positive down)")
    m.add_argument("--times", default="1,2,3,4,5", help="timefront travel times (s)")
    m.add_argument("--bottom", type=float, default=4000.0, help="flat bottom (m)")
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--out", help="write the bootstrapped profiles to this CSV (long format)")
    m.set_defaults(func=_cmd_eof)

    d = sub.add_parser("duct", parents=[inputs], help="Beaufort Lens duct per profile: knee, bottom, kappa, Duda's P, dT, SLD")
    d.add_argument("--prominence", type=float, default=0.5, help="minimum knee prominence (m/s)")
    d.add_argument("--spacing", type=float, default=20.0, help="minimum spacing between candidate knees (m)")
    d.add_argument("--search", default="20,300", help="knee search depths MIN,MAX (m)")
    d.add_argument("--map-grid", default="1,2", help="map cell size DLAT,DLON (deg)")
    d.add_argument("--csv", help="write the per-profile results to this CSV")
    d.set_defaults(func=_cmd_duct)


def _hwsim_node_table(scenario) -> str:
    schedule = scenario.schedule
    lines = [f"{scenario.name} ({scenario.path}): {len(scenario.nodes)} nodes, start {scenario.start_utc.isoformat()},"
             f" beacon cycle {schedule.cycle_s:g} s, slots of {schedule.slot_s:g} s, rate {schedule.rate}",
             f"{'name':<12} {'id':>3}  {'role':<11} {'tx m':>6} {'rx m':>6}  {'slot':>4}  where"]
    for node in scenario.nodes:
        if len(node.track_t_s) == 1:
            where = f"fixed at ({node.track_x_m[0]:g}, {node.track_y_m[0]:g}) m"
        else:
            where = (f"track of {len(node.track_t_s)} points over {node.track_t_s[-1] - node.track_t_s[0]:g} s"
                     + (", repeated" if node.track_repeat else ""))
        if node.transponder_channel:
            where += f"; transponder channel {'ABCD'[node.transponder_channel - 1]}"
        if node.role == "beacon" and node.slot is not None:
            where += "; internal host (beacon autopilot)"
        slot = "" if node.slot is None else str(node.slot)
        lines.append(f"{node.name:<12} {node.modem_id:>3}  {node.role:<11} {node.tx_depth_m:>6g} {node.rx_depth_m:>6g}  {slot:>4}  {where}")
    return "\n".join(lines)


def _number(kind, test, what: str):
    """An argparse type: `kind(text)` that passes `test`, else an argparse error saying what was expected."""
    def convert(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not test(value):
            raise argparse.ArgumentTypeError(f"{text!r}: must be {what}")
        return value
    return convert


_POSITIVE = _number(float, lambda v: math.isfinite(v) and v > 0, "a positive number")
_NON_NEGATIVE = _number(float, lambda v: math.isfinite(v) and v >= 0, "a number >= 0")
_PROBABILITY = _number(float, lambda v: 0.0 <= v <= 1.0, "a probability between 0 and 1")
_FINITE = _number(float, math.isfinite, "a finite number")


def _dead_reckoning_sockets(args, scenario) -> dict:
    """--dead-reckoning NODE=SOCKET, checked against the scenario: the node must exist and move."""
    sockets = {}
    for item in args.dead_reckoning or []:
        name, sep, path = item.partition("=")
        node = next((n for n in scenario.nodes if n.name == name), None)
        if not sep or not path:
            args.parser.error(f"argument --dead-reckoning: expected NODE=SOCKET, got {item!r}")
        if node is None or len(node.track_t_s) < 2:
            moving = ", ".join(n.name for n in scenario.nodes if len(n.track_t_s) > 1) or "none"
            args.parser.error(f"argument --dead-reckoning: {name!r} is not a moving node of the scenario (moving: {moving})")
        sockets[name] = Path(path)
    return sockets


def _stall(text: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        start, duration = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected START,DURATION in seconds") from None
    if not (math.isfinite(start) and start >= 0 and math.isfinite(duration) and duration > 0):
        raise argparse.ArgumentTypeError(f"{text!r}: START must be >= 0 and DURATION > 0")
    return start, duration


def _node_names(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError("give at least one node name")
    return names


def build_parser() -> argparse.ArgumentParser:
    from onboard import icex20  # constants only: cheap

    parser = argparse.ArgumentParser(prog="vo", description="Virtual Ocean: adaptive acoustic navigation under ice")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("replay", help="run the group velocity estimator over the ICEX20 modem events")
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

    p = sub.add_parser("gvel", help="one OWTT to range with the ray-traced group velocity (MBC and NBC)")
    p.add_argument("--vo", required=True, help="Virtual Ocean NetCDF file")
    p.add_argument("--weights", type=_weights, help="comma-separated EOF weights in m/s (default: all zero)")
    p.add_argument("--source-depth", type=float, required=True, help="m")
    p.add_argument("--receiver-depth", type=float, required=True, help="m")
    p.add_argument("--seed-range", type=float, required=True, help="extrapolated horizontal range q_hat, m")
    p.add_argument("--owtt", type=float, required=True, help="measured one-way travel time, s")
    p.add_argument("--bottom", type=float, default=icex20.BOTTOM_DEPTH_M, help="flat bottom depth, m")
    p.add_argument("--interpolation", default="spline", choices=("linear", "pchip", "spline"))
    p.add_argument("--arrivals", choices=("bellhop", "exact", "exact1"), default=None,
                   help="how arrivals are formed (as in vo replay; default: the vehicle's, GroupVelocityConfig)")
    p.add_argument("--rays", type=int, default=None, help="rays of the fan (default: 3600, or 3501 BELLHOP beams)")
    p.set_defaults(func=_cmd_gvel)

    p = sub.add_parser("vofile", help="describe a Virtual Ocean (EOF set) file")
    p.add_argument("file")
    p.set_defaults(func=_cmd_vofile)

    p = sub.add_parser("codec", help="size, encode or decode bit-packed messages (DCCL v4 compatible)")
    p.add_argument("action", choices=("size", "encode", "decode"))
    p.add_argument("schema", help="schema TOML file(s), comma-separated")
    p.add_argument("args", nargs="*", help="size: [MESSAGE]; encode: MESSAGE JSON; decode: HEX")
    p.add_argument("--policy", default="strict", choices=("strict", "clamp", "dccl"), help="out-of-range handling")
    p.add_argument("--now", type=float, default=None,
                   help="reference clock for time-of-day fields (s since epoch; default: this computer's clock)")
    p.set_defaults(func=_cmd_codec)

    p = sub.add_parser("nmea", help="check a file of Micro-Modem sentences, one per line (exit 1 if any line is bad)")
    p.add_argument("action", choices=("check",))
    p.add_argument("file")
    p.add_argument("--allow-missing-checksum", action="store_true", help="accept sentences without *hh (host input)")
    p.set_defaults(func=_cmd_nmea_check)

    p = sub.add_parser("hwsim", help="virtual Micro-Modems on ptys joined by a ray-traced acoustic channel")
    p.add_argument("--scenario", help="scenario TOML (e.g. firmware_configs/scenarios/icex20.toml)")
    p.add_argument("--list-nodes", metavar="SCENARIO", help="list the nodes of a scenario and exit")
    p.add_argument("--speed", type=_POSITIVE, default=1.0, help="simulated seconds per wall second (> 0)")
    p.add_argument("--duration", type=_POSITIVE, default=None, help="stop after this many simulated seconds")
    p.add_argument("--map", help="write the port map (JSON) here (default: RUN_DIR/ports.json)")
    p.add_argument("--run-dir", help="folder for the port links, map and truth (default: a temporary folder, removed on exit)")
    p.add_argument("--truth", help="write the ground truth (JSON lines, see hwsim/truth.py) here (default: RUN_DIR/truth.jsonl)")
    p.add_argument("--track-interval", type=_POSITIVE, default=1.0, help="truth: sample moving nodes every S simulated seconds")
    p.add_argument("--perfect-channel", action="store_true",
                   help="a channel that never fails: every packet with an eigenray is detected and decodes")
    p.add_argument("--banner-on-open", action="store_true", help="replay the $CAREV boot banner when a client opens a port")
    p.add_argument("--replay", help="deliver the receptions of modem_events.csv instead of computing the channel")
    p.add_argument("--replay-lead", type=_NON_NEGATIVE, default=5.0,
                   help="replay: start the clock this many simulated seconds before the first reception (default 5)")
    p.add_argument("--wait-for", type=_node_names, metavar="NODES",
                   help="start gate: start the clock only once a client has opened the port of each of these nodes"
                        " (comma-separated), so that a late client misses nothing")
    p.add_argument("--host-floor", type=_NON_NEGATIVE, default=0.5, metavar="WALL_S",
                   help="a host answer's deadline (DTO) is at least this many wall seconds (x speed in simulated"
                        " seconds), so that a host a few ms late at a high speed factor still makes it (default 0.5)")
    p.add_argument("--resimulate", metavar="EVENTS", help="re-simulate every event of EVENTS (modem_events.csv) through the"
                   " scenario's twin (default scenario: icex20_demo.toml) and write them to --out (no ptys)")
    p.add_argument("--out", help="--resimulate: the CSV to write (the record's columns, then truth columns)")
    p.add_argument("--data", help="ICEX20 data folder (default: $VO_DATA_DIR, else the copy packaged in onboard/data/icex20)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random stream (channel, faults)")
    p.add_argument("--drop-bytes", type=_PROBABILITY, help="fault: probability of dropping each byte to the host")
    p.add_argument("--corrupt-bytes", type=_PROBABILITY, help="fault: probability of corrupting each byte to the host")
    p.add_argument("--garbage-every", type=_POSITIVE, help="fault: inject a garbage line every S simulated seconds")
    p.add_argument("--corrupt-frames", type=_PROBABILITY, help="fault: probability that a received frame fails its CRC")
    p.add_argument("--reopen-at", type=_NON_NEGATIVE, action="append", help="fault: close and reopen the ptys at T s (repeatable)")
    p.add_argument("--dead-reckoning", action="append", metavar="NODE=SOCKET",
                   help="send NODE's dead-reckoning velocity ([node.dead_reckoning]) as JSON lines to the Unix socket"
                        " SOCKET, e.g. the vehicle daemon's navigation socket (repeatable)")
    p.add_argument("--stall", type=_stall, help="fault: START,DURATION in s: the port neither reads nor writes")
    p.add_argument("--lose-pps-at", type=_NON_NEGATIVE, help="fault: the modems lose their PPS at T s")
    p.add_argument("--skew-ppm", type=_FINITE, help="fault: clock drift (ppm) once PPS is lost")
    p.add_argument("--fault-nodes", type=_node_names, help="comma-separated nodes the faults apply to (default: all)")
    p.set_defaults(func=_cmd_hwsim, parser=p)

    p = sub.add_parser("log", help="show or export a daemon log (msgpack records); `vo log kinds` lists the kinds")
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

    p = sub.add_parser("onboard", help="the vehicle daemon: modem, Virtual Ocean, ranging inside a budget, navigation")
    p.add_argument("--config", help="vehicle TOML (e.g. firmware_configs/vehicles/icex20.toml)")
    p.add_argument("--device", help="override the modem's serial device")
    p.add_argument("--state-dir", help="override the state folder (the acked environment)")
    p.add_argument("--log-dir", help="override the folder of the binary log")
    p.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))
    p.add_argument("--status", metavar="SOCKET", help="print the health report of the daemon listening on SOCKET")
    p.set_defaults(func=_cmd_onboard)

    p = sub.add_parser("demo", help="the end-to-end ICEX20 demo: hwsim, the daemon and the topside console, scored on truth")
    p.add_argument("--speed", type=float, default=10.0, help="simulated seconds per wall second")
    p.add_argument("--minutes", type=float, default=30.0, help="simulated minutes")
    p.add_argument("--update-at", type=float, default=8.0, help="simulated minute at which the operator sends weights")
    p.add_argument("--cast", type=int, default=None,
                   help="the operator's CTD cast (default: on the twin the last cast before the run, cast 5; with --truth cast N, N)")
    p.add_argument("--truth", nargs="+", default=["twin"], metavar="twin|cast N",
                   help="the truth ocean: 'twin' (default, hwsim/twin.py) or 'cast N' (the frozen single cast N, labelled as such)")
    p.add_argument("--out", default="out", help="folder for the figure and the run's files")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--no-dead-reckoning", action="store_true",
                   help="navigate on the acoustic ranges alone (no DVL/INS velocity from hwsim)")
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("fieldtest", help="the daemon on the ICEX20 field record: one daemon per buoy on hwsim's replay,"
                                         " scored against GPS beside the offline replay and the thesis")
    p.add_argument("--node", default="all", choices=("north", "south", "east", "west", "all"),
                   help="the buoy(s) whose daemon ranges on what it receives (default: all four)")
    p.add_argument("--profile", default="weighted", choices=("weighted", "baseline"),
                   help="the daemons' profile: the field weights or the EOF set's mean")
    p.add_argument("--fixes", default="none", choices=("gps", "none"),
                   help="gps: the buoy's GPS position as a fix line on its navigation socket at every event")
    p.add_argument("--velocity", default="zero", choices=("none", "zero"),
                   help="zero (default): a zero velocity once a simulated second, what a buoy frozen into the ice"
                        " knows of its motion without outside help; none: no velocity at all")
    p.add_argument("--speed", type=_POSITIVE, default=200.0, help="simulated seconds per wall second (default 200)")
    p.add_argument("--events", type=_number(int, lambda v: v > 0, "a positive integer"),
                   help="only the first N receptions of the record (a short test)")
    p.add_argument("--until", metavar="UTC", help="only receptions up to this UTC time, e.g. 2020-03-10T17:00:00Z")
    p.add_argument("--no-offline", action="store_true", help="skip the offline `vo replay` of the same events")
    p.add_argument("--data", help="ICEX20 data folder (default: $VO_DATA_DIR or the packaged copy)")
    p.add_argument("--out", default="out", help="folder for the run's files (OUT/fieldtest-run)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=_cmd_fieldtest)

    p = sub.add_parser("topside", help="the TDA console: fit a CTD cast, rank EOF weights, send them to the vehicle",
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
    p.add_argument("--modem-id", type=int, help="the topside modem's id (default: asked from the modem)")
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

    _add_eof_parsers(sub)

    p = sub.add_parser("warmup", help="compile the numba kernels into the on-disk cache")
    p.set_defaults(func=_cmd_warmup)
    return parser


def _with_exit_statuses(parser: argparse.ArgumentParser):
    """`vo topside --help` ends with the console's exit statuses (topside.console.errors, their one definition),
    imported only when help is asked for: building the parser must not import topside (the vehicle runs `vo`)."""
    plain = parser.format_help

    def format_help() -> str:
        from topside.console.errors import EXIT_STATUS_TEXT

        parser.epilog = EXIT_STATUS_TEXT
        return plain()

    return format_help


def _parse_topside_json(parser: argparse.ArgumentParser, argv: list[str]):
    """Parse `vo topside ... --json`: that call promises JSON objects only on stderr, so argparse's usage error
    (prose, from the main parser or the subcommand's) is caught and printed as one object; the status stays 2."""
    import contextlib
    import io
    import json

    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured):
            return parser.parse_args(argv)
    except SystemExit as exc:
        if exc.code in (0, None):
            raise
        lines = captured.getvalue().strip().splitlines()
        message = next((line.split("error: ", 1)[1] for line in reversed(lines) if "error: " in line),
                       " ".join(lines) or "bad arguments")
        usage = " ".join(line.strip() for line in lines if "error: " not in line)
        print(json.dumps({"error": message, "kind": "UsageError", "usage": usage, "exit": 2}), file=sys.stderr,
              flush=True)
        raise SystemExit(2) from None


# Options whose value is a comma-separated list of numbers, which may start with a minus sign.
_LIST_OPTIONS = ("--weights",)


def _joined_list_values(argv: list[str]) -> list[str]:
    """`--weights -6.1,15.4` as `--weights=-6.1,15.4`: argparse would take a value starting with '-' for an option."""
    out = []
    i = 0
    while i < len(argv):
        arg = argv[i]
        if arg in _LIST_OPTIONS and i + 1 < len(argv) and argv[i + 1].startswith("-") and _looks_numeric(argv[i + 1]):
            out.append(f"{arg}={argv[i + 1]}")
            i += 2
            continue
        out.append(arg)
        i += 1
    return out


def _looks_numeric(text: str) -> bool:
    try:
        float(text.split(",")[0])
    except ValueError:
        return False
    return True


# Each package's root error, by the module that defines it.
_ROOT_ERRORS = {"codec.errors": "WireError", "onboard.errors": "OnboardError", "topside.errors": "TopsideError",
                "hwsim.errors": "HwsimError"}


def _is_project_error(exc: BaseException) -> bool:
    """An error under one of the packages' roots (bad input, a malformed file: the user's to fix), or a file that
    cannot be read. Anything else is our bug. A root whose module was never imported cannot have been raised."""
    roots = tuple(getattr(sys.modules[name], root) for name, root in _ROOT_ERRORS.items() if name in sys.modules)
    return isinstance(exc, (OSError, *roots))


# Libraries outside the vehicle's install (pyproject.toml), and the extra that brings each.
_EXTRAS = {"scipy": "topside", "prompt_toolkit": "topside", "gsw": "topside", "matplotlib": "plot", "dask": "scale",
           "distributed": "scale"}


def main(argv=None) -> int:
    argv = _joined_list_values(list(sys.argv[1:] if argv is None else argv))
    parser = build_parser()
    args = _parse_topside_json(parser, argv) if argv[:1] == ["topside"] and "--json" in argv else parser.parse_args(argv)
    try:
        return args.func(args)
    except ModuleNotFoundError as exc:
        extra = _EXTRAS.get((exc.name or "").split(".")[0])
        if extra is None:
            raise
        message = f"it needs {exc.name}, which this install lacks: pip install 'virtual-ocean[{extra}]'"
        if args.command == "topside" and args.json:
            return _topside_usage_error(message, True)
        print(f"vo {args.command}: error: {message}", file=sys.stderr)
        return 2
    except Exception as exc:
        # A project error is the user's to fix: one line, exit status 2. Anything else is a bug: the traceback.
        if not _is_project_error(exc):
            raise
        message = " ".join(str(exc).split()) or type(exc).__name__
        print(f"vo {args.command}: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
