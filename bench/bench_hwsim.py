"""Benchmark: hwsim on the ICEX20 scenario, as a host on the vehicle's pty would see it.

Runs the scenario for --minutes simulated minutes at --speed, listens on the vehicle port with pyserial, and prints
the CPU time per simulated hour, the beacon cycles seen, and the timing fidelity: the OWTT the vehicle's host would
compute (CACST TOA - the BeaconPing's transmit time) against the ray-traced detected arrival for the same geometry.

Run: .venv/bin/python bench/bench_hwsim.py [--minutes 10] [--speed 10]
"""

from __future__ import annotations

import argparse
import collections
import time
from pathlib import Path

import numpy as np
import serial

from codec.nmea import LineFramer, parse_typed
from hwsim.scenario import load_scenario
from hwsim.sim import Simulator

SCENARIO = Path(__file__).resolve().parents[1] / "firmware_configs" / "scenarios" / "icex20.toml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--speed", type=float, default=10.0)
    args = parser.parse_args()
    sim = Simulator(load_scenario(SCENARIO), speed=args.speed, seed=7)
    port = serial.Serial(sim.port_map()["vehicle"]["link"], 19200, timeout=0.05)
    cpu0, wall0 = time.process_time(), time.monotonic()
    sim.start(duration_s=args.minutes * 60.0)
    framer, lines = LineFramer(), []
    while sim.running():
        lines.extend(framer.feed(port.read(4096)))
    lines.extend(framer.feed(port.read(65536)))
    cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
    by_id = {node.spec.modem_id: node.spec for node in sim.nodes.values()}
    vehicle = sim.nodes["vehicle"].spec
    payload, errors_us, per_beacon = None, [], collections.Counter()
    for line in lines:
        typed = parse_typed(line)
        name = getattr(typed, "sentence_name", "")
        if name == "CARXD":
            payload = typed.data
        elif name == "CACST" and payload is not None:
            ping = sim.codec.decode(payload, now_s=typed.toa.timestamp()).values
            beacon = by_id[ping["beacon_id"]]
            t = ping["time"] - sim.scenario.start_epoch_s
            truth = sim.channel.propagate(beacon.position(t), beacon.tx_depth_m, vehicle.position(t), vehicle.rx_depth_m)
            if truth is not None:
                errors_us.append((typed.toa.timestamp() - ping["time"] - truth.delay_s) * 1e6)
            per_beacon[beacon.name] += 1
            payload = None
    simulated_h = args.minutes / 60.0
    print(f"{args.minutes:g} simulated min at x{args.speed:g} ({wall:.0f} s wall): {cpu / simulated_h:.1f} CPU s per simulated hour"
          f" (process CPU includes the pty client); {sim.stats.transmissions} transmissions, {sim.stats.receptions} receptions;"
          f" channel traces {sim.channel.traces}, cache hits {sim.channel.cache_hits}")
    cycles = args.minutes * 60.0 / sim.scenario.schedule.cycle_s
    print(f"beacon receptions at the vehicle ({cycles:.0f} cycles of {sim.scenario.schedule.cycle_s:g} s): {dict(per_beacon)}")
    if errors_us:
        e = np.asarray(errors_us)
        print(f"timing fidelity over {e.size} receptions: OWTT - ray-traced arrival = {e.mean():.1f} +- {e.std():.1f} us"
              f" (model: 84 +- 42 us), max |error| {np.abs(e).max():.1f} us")
    sim.close()


if __name__ == "__main__":
    main()
