"""Benchmark: group velocity per OWTT on the ICEX20 events, on cached ray tables and on the old every-ray path.

Run: .venv/bin/python bench/bench_gvel.py [--events N] [--old-events N] [--arrivals exact,exact1]
One thread, numba cache warm (run `vo warmup` once after installing), weighted profile, q_hat = GPS range, NBC and
MBC from one evaluation (3600 rays, 11 x 11 grid). Prints, for each exact-ray arrivals setting of `vo replay`
(`--arrivals`; the vehicle's own, GroupVelocityConfig(), is marked), since the choice between them is also a choice
of cost inside the vehicle's 1 s ranging budget:
- table build: a new profile (a weight change) -> its Medium, then one ray table per source depth (20, 30, 90 m);
- warm per-OWTT latency on the cached tables (`VirtualOcean.group_velocity`) over the events, median and p99;
- the old path (`estimate_group_velocity`, every ray traced again) over the first events, for comparison;
then the cold start of a one-event replay with a warm numba cache.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import numpy as np

from onboard import GroupVelocityConfig, default_data_dir, estimate_group_velocity, icex20, ray_tables
from topside.replay import ARRIVAL_SETTINGS, icex20_oceans, load_events, modes_of, vehicle_mode


def _ms(seconds) -> np.ndarray:
    return np.asarray(seconds) * 1000.0


def table_builds(ocean, depths, config: GroupVelocityConfig, repeats: int = 3) -> tuple[np.ndarray, np.ndarray, int]:
    """(Medium ms, table ms per source depth, bytes per table) for new profiles: each repeat nudges a weight."""
    medium_s, table_s = [], []
    for k in range(repeats):
        changed = ocean.with_weights({1: float(ocean.weights[0]) + 0.001 * (k + 1)})
        start = time.perf_counter()
        changed.medium
        medium_s.append(time.perf_counter() - start)
        for depth in depths:
            start = time.perf_counter()
            table = changed.ray_table(depth, config.trace)
            table_s.append(time.perf_counter() - start)
    return _ms(medium_s), _ms(table_s), table.nbytes


def warm_latency(ocean, events, config: GroupVelocityConfig) -> np.ndarray:
    ocean.prebuild_ray_tables(sorted({e.tx_depth_m for e in events}), config.trace)
    latencies = []
    for event in events:
        start = time.perf_counter()
        ocean.group_velocity(event.tx_depth_m, event.rx_depth_m, event.gps_range_m, event.owtt_s, config)
        latencies.append(time.perf_counter() - start)
    return _ms(latencies)


def old_latency(ocean, events, config: GroupVelocityConfig) -> np.ndarray:
    latencies = []
    for event in events:
        start = time.perf_counter()
        estimate_group_velocity(ocean.medium, event.tx_depth_m, event.rx_depth_m, event.gps_range_m, event.owtt_s,
                                config)
        latencies.append(time.perf_counter() - start)
    return _ms(latencies)


def cold_start_seconds(repeats: int = 3) -> list[float]:
    # "--arrivals both" as before exact1 existed, so that the figure stays comparable.
    command = [sys.executable, "-m", "vocli", "replay", "--limit", "1", "--seeds", "gps", "--profiles", "weighted",
               "--quiet", "--arrivals", "both"]
    subprocess.run(command, check=True, capture_output=True)  # make sure the cache is warm
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run(command, check=True, capture_output=True)
        times.append(time.perf_counter() - start)
    return times


def _line(name: str, values_ms: np.ndarray) -> str:
    return (f"{name}: median {np.median(values_ms):.2f} ms, p99 {np.percentile(values_ms, 99):.2f} ms,"
            f" max {values_ms.max():.2f} ms over {values_ms.size}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--events", type=int, default=None, help="only the first N events (default: all 1294)")
    parser.add_argument("--old-events", type=int, default=200, help="events for the old path (about 20 ms each)")
    parser.add_argument("--arrivals", default="exact,exact1",
                        help="exact-ray arrivals settings to time, as vo replay names them (BELLHOP's have no table)")
    args = parser.parse_args()
    modes = modes_of(args.arrivals)
    if "bellhop" in modes:
        parser.error("bellhop arrivals have no ray table to time here; each OWTT steps 3501 beams again (~1 s)")
    data = default_data_dir()
    events = [e for e in load_events(data) if e.owtt_s <= icex20.MAX_OWTT_S][: args.events]
    ocean = icex20_oceans(data)["weighted"]
    vehicle = vehicle_mode()
    for mode in modes:
        config = GroupVelocityConfig(trace=ARRIVAL_SETTINGS[mode]())
        print(f"{mode}{' (the vehicle setting)' if mode == vehicle else ''}:")
        ray_tables.clear()  # start empty, whatever ran before in this process
        ocean.group_velocity(30.0, 30.0, 2000.0, 1.4, config)  # load the cached kernels before timing

        depths = sorted({e.tx_depth_m for e in events})
        medium_ms, table_ms, nbytes = table_builds(ocean, depths, config)
        print(f"  table build after a weight change: Medium {np.median(medium_ms):.1f} ms, then per source depth"
              f" ({', '.join(f'{d:g}' for d in depths)} m) median {np.median(table_ms):.1f} ms,"
              f" max {table_ms.max():.1f} ms; {nbytes / 2**20:.1f} MiB per table")
        warm = warm_latency(ocean, events, config)
        print(_line("  warm per-OWTT group velocity on cached tables (1 thread)", warm))
        old = old_latency(ocean, events[: args.old_events], config)
        print(_line("  old path, every ray traced per OWTT (1 thread)", old))
        print(f"  speed-up of the median: x{np.median(old) / np.median(warm):.1f}")
    cold = cold_start_seconds()
    print(f"cold start, one-event replay with a warm numba cache: median {np.median(cold):.2f} s"
          f" (runs: {', '.join(f'{t:.2f}' for t in cold)})")


if __name__ == "__main__":
    main()
