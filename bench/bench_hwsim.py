"""Benchmark: hwsim on the ICEX20 scenario, with a host on the vehicle's pty as the navigation software would be.

Runs the scenario for --minutes simulated minutes at --speed and prints:
- the CPU time per simulated hour (keep it under 60 CPU-s);
- each link's reception rate of beacon cycles (cycle init and data both received: what a field reception needed),
  from hwsim's truth file, beside the rate derived from the ICEX20 field record (hwsim/calibrate.py); the vehicle's
  links have no field rate;
- the fates of every reception;
- timing fidelity at the vehicle: the OWTT its host computes (the cycle init's $CACST TOA minus the BeaconPing's
  transmit time) against the true travel time of the timed arrival.

Run: .venv/bin/python bench/bench_hwsim.py [--minutes 60] [--speed 60] [--perfect-channel] [--scenario FILE]
(default scenario: icex20.toml; `--scenario firmware_configs/scenarios/icex20_demo.toml` is the demo network, whose
truth ocean is the twin of hwsim/twin.py)
"""

from __future__ import annotations

import argparse
import collections
import math
import tempfile
import time
from pathlib import Path

import numpy as np
import serial

from codec.nmea import LineFramer, parse_typed
from hwsim.calibrate import field_link_rates
from hwsim.scenario import load_scenario
from hwsim.sim import Simulator
from hwsim.truth import read_truth
from onboard.fielddata import default_data_dir

SCENARIO = Path(__file__).resolve().parents[1] / "firmware_configs" / "scenarios" / "icex20.toml"


def _run(args, truth_path: Path):
    sim = Simulator(load_scenario(args.scenario), speed=args.speed, seed=args.seed, truth_path=truth_path,
                    perfect_channel=args.perfect_channel)
    port = serial.Serial(sim.port_map()["vehicle"]["link"], 19200, timeout=0.05)
    cpu0, wall0 = time.process_time(), time.monotonic()
    sim.start(duration_s=args.minutes * 60.0)
    framer, lines = LineFramer(), []
    while sim.running():
        lines.extend(framer.feed(port.read(4096)))
    lines.extend(framer.feed(port.read(65536)))
    cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
    port.close()
    sim.stop()
    return sim, lines, cpu, wall


def _host_owtts(sim, lines) -> list[tuple[int, float, float]]:
    """(beacon id, ping time, OWTT) as the vehicle's host pairs them: the cycle init's $CACST, then the data's ping."""
    init_toa, out = None, []
    for line in lines:
        typed = parse_typed(line)
        name = getattr(typed, "sentence_name", "")
        if name == "CACST" and typed.packet_type == 2:
            init_toa = typed.toa.timestamp()
        elif name == "CARXD" and init_toa is not None:
            ping = sim.codec.decode(typed.data, now_s=init_toa).values
            out.append((ping["beacon_id"], ping["time"], init_toa - ping["time"]))
            init_toa = None
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--speed", type=float, default=60.0)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--perfect-channel", action="store_true")
    parser.add_argument("--scenario", default=str(SCENARIO), help="scenario TOML (default: icex20.toml)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        truth_path = Path(folder) / "truth.jsonl"
        sim, lines, cpu, wall = _run(args, truth_path)
        records = read_truth(truth_path)
        sim.close()
    hours = args.minutes / 60.0
    print(f"{args.minutes:g} simulated min at x{args.speed:g} ({wall:.0f} s wall): {cpu / hours:.1f} CPU s per simulated hour"
          f" (process CPU, the pty client included); {sim.stats.transmissions} transmissions; channel traces {sim.channel.traces},"
          f" cache hits {sim.channel.cache_hits}; {'perfect channel' if args.perfect_channel else 'calibrated channel'}")

    transmissions = {r["id"]: r for r in records if r["type"] == "transmission"}
    receptions = [r for r in records if r["type"] == "reception"]
    cycles = collections.Counter(t["node"] for t in transmissions.values() if t["kind"] == "cycle_init")
    got = collections.Counter((r["tx_node"], r["rx_node"]) for r in receptions if r["kind"] == "data" and r["fate"] == "detected")
    fates = collections.Counter((r["kind"], r["fate"], r["reason"]) for r in receptions)
    field = field_link_rates(default_data_dir() / "modem_events.csv")
    beacons = [n for n in sim.nodes if sim.nodes[n].spec.role == "beacon"]
    print(f"\nbeacon-cycle reception rate per link over {args.minutes:g} simulated min (cycle init and data received)")
    print(f"{'link':<22} {'simulated':>16} {'field (ICEX20)':>20}")
    for tx in beacons:
        for rx in sim.nodes:
            if rx == tx:
                continue
            n = cycles[tx]
            sim_rate = got[(tx, rx)] / n if n else math.nan
            ref = field.get((tx, rx))
            ref_text = f"{ref.rate:6.3f} ({ref.received}/{ref.transmitted})" if ref else "      -"
            print(f"{tx + ' -> ' + rx:<22} {sim_rate:6.3f} ({got[(tx, rx)]:>3}/{n:>3}) {ref_text:>20}")
    print("\nfates (packet kind, fate, reason): count")
    for (kind, fate, reason), count in sorted(fates.items()):
        print(f"  {kind:<11} {fate:<12} {reason or '':<28} {count}")

    heard = {(r["tx_id"]): r for r in receptions if r["rx_node"] == "vehicle" and r["kind"] == "cycle_init" and r["fate"] == "detected"}
    truth_by_ping = {}
    for tx_id, r in heard.items():
        truth_by_ping[(transmissions[tx_id]["modem_id"], round(transmissions[tx_id]["t_s"], 3))] = r["travel_time_s"]
    errors_us = []
    for beacon_id, ping_time, owtt in _host_owtts(sim, lines):
        true = truth_by_ping.get((beacon_id, round(ping_time, 3)))
        if true is not None:
            errors_us.append((owtt - true) * 1e6)
    if errors_us:
        e = np.asarray(errors_us)
        print(f"\ntiming at the vehicle over {e.size} beacon receptions: host OWTT - true travel time = {e.mean():.1f} +- {e.std():.1f} us"
              f" (model: {sim.scenario.channel.toa_error_mean_us:g} +- {sim.scenario.channel.toa_error_std_us:g} us), max |error| {np.abs(e).max():.1f} us")


if __name__ == "__main__":
    main()
