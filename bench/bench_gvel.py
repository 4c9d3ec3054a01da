"""Benchmark: per-event group velocity latency on the ICEX20 events, and cold start of a one-event replay.

Run: .venv/bin/python bench/bench_gvel.py [--events N]
Latency is one thread, with the on-disk numba cache warm (run `vo warmup` once after installing):
each event is one NBC+MBC estimate (3600 rays, 11 x 11 grid) with the weighted profile, q_hat = GPS range.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import numpy as np

from onboard.acoustics.gvel import estimate_group_velocity
from onboard.fielddata import default_data_dir
from topside.replay import icex20_media, load_events


def per_event_latency(limit: int | None) -> np.ndarray:
    data = default_data_dir()
    events = [e for e in load_events(data) if e.owtt_s <= 4.0][:limit]
    medium = icex20_media(data)["weighted"]
    estimate_group_velocity(medium, 30.0, 30.0, 2000.0, 1.4)  # load the cached kernels before timing
    latencies = []
    for event in events:
        start = time.perf_counter()
        estimate_group_velocity(medium, event.tx_depth_m, event.rx_depth_m, event.gps_range_m, event.owtt_s)
        latencies.append(time.perf_counter() - start)
    return np.asarray(latencies)


def cold_start_seconds(repeats: int = 3) -> list[float]:
    command = [sys.executable, "-m", "vocli", "replay", "--limit", "1", "--seeds", "gps", "--profiles", "weighted", "--quiet"]
    subprocess.run(command, check=True, capture_output=True)  # make sure the cache is warm
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run(command, check=True, capture_output=True)
        times.append(time.perf_counter() - start)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--events", type=int, default=None, help="only the first N events")
    args = parser.parse_args()
    latency_ms = per_event_latency(args.events) * 1000.0
    print(f"per-event NBC latency over {latency_ms.size} events (1 thread): median {np.median(latency_ms):.1f} ms,"
          f" p99 {np.percentile(latency_ms, 99):.1f} ms, max {latency_ms.max():.1f} ms")
    cold = cold_start_seconds()
    print(f"cold start, one-event replay with a warm numba cache: median {np.median(cold):.2f} s"
          f" (runs: {', '.join(f'{t:.2f}' for t in cold)})")


if __name__ == "__main__":
    main()
