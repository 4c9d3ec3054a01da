"""The twin's calibration check: re-simulate the whole ICEX20 record through the demo scenario's twin and score it
beside the record (q_hat = GPS range, the vehicle's exact arrivals, baseline / weighted / HYCOM, MBC and NBC).

The band: NBC p25, median and p75 of |range error| within a factor --band (1.33) of the field's, every profile. The
twin's parameters come from the data (see [twin] in icex20_demo.toml); this script checks them, it fits nothing.
Exit status 1 when a quartile is outside the band.

Run: nice .venv/bin/python bench/calibrate_twin.py [--seeds 1,2] [--band 1.33] [--arrivals exact|bellhop]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from hwsim.resimulate import resimulate
from hwsim.scenario import load_scenario
from onboard.fielddata import default_data_dir
from topside import replay

SCENARIO = Path(__file__).resolve().parents[1] / "firmware_configs" / "scenarios" / "icex20_demo.toml"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", default="1", help="comma-separated twin seeds")
    parser.add_argument("--band", type=float, default=1.33)
    parser.add_argument("--arrivals", default="exact", choices=("exact", "bellhop"))
    parser.add_argument("--scenario", default=str(SCENARIO))
    args = parser.parse_args()
    data = default_data_dir()
    scenario = load_scenario(args.scenario)
    oceans = replay.icex20_oceans(data)
    record = [e for e in replay.load_events(data) if e.owtt_s <= 4.0]
    kept = {e.event for e in record}
    started = time.process_time()
    field = replay.summarize(replay.run_replay(record, oceans, seeds=("gps",), workers=2, arrivals=args.arrivals))
    print(f"field: {len(record)} events scored in {time.process_time() - started:.0f} CPU s")
    inside_all = True
    for seed in (int(s) for s in args.seeds.split(",")):
        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / "sim.csv"
            started = time.process_time()
            counts = resimulate(scenario, data / "modem_events.csv", path, data, seed=seed)
            cpu = time.process_time() - started
            events = [e for e in replay.read_events(path) if e.event in kept]
        sim = replay.summarize(replay.run_replay(events, oceans, seeds=("gps",), workers=2, arrivals=args.arrivals, max_owtt_s=10.0))
        text, inside = replay.format_beside(sim, field, args.band)
        inside_all &= inside
        print(f"\ntwin seed {seed}: {counts['events']} events re-simulated in {cpu:.0f} CPU s ({counts['table_builds']} truth"
              f" tables, {counts['table_cpu_s']} s; timed on the first arrival above threshold {counts['first']}, on the"
              f" strongest {counts['strongest']}); scored on the record's {len(events)} events with OWTT <= 4 s")
        print(text)
    print("\ncalibration:", "inside the band" if inside_all else "OUTSIDE the band")
    return 0 if inside_all else 1


if __name__ == "__main__":
    sys.exit(main())
