"""`vo hwsim`: virtual Micro-Modems on ptys (or `--resimulate` of a record through the twin), registered in
vocli.py's table."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from onboard.cliargs import (FINITE as _FINITE, NON_NEGATIVE as _NON_NEGATIVE, POSITIVE as _POSITIVE,
                              PROBABILITY as _PROBABILITY, data_dir as _data_dir)

ROOT = Path(__file__).resolve().parents[1]


def _hwsim_resimulate(args) -> int:
    """`vo hwsim --resimulate EVENTS --out SIM.csv`: every recorded event again through the scenario's twin."""
    from hwsim.errors import ScenarioError
    from hwsim.resimulate import ResimulateError, resimulate
    from hwsim.scenario import load_scenario
    from onboard import FieldDataError

    if not args.out:
        args.parser.error("argument --resimulate: needs --out SIM.csv")
    scenario_path = args.scenario or str(ROOT / "firmware_configs" / "scenarios" / "icex20_demo.toml")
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


def _add_hwsim(sub, help_text: str) -> None:
    p = sub.add_parser("hwsim", help=help_text)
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


# The subcommands this package adds to `vo` (vocli.py's table names each with its help line).
COMMANDS = {"hwsim": _add_hwsim}
