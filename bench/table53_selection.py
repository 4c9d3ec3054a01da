"""Which events did the thesis' Table 5.3 use? It says 1283; `vo replay` keeps the 1294 with OWTT <= 4 s.

Reads the per-event results of `vo replay --arrivals bellhop --seeds gps --csv F` and prints, for candidate
selections, the |range error| quartiles and maximum per profile and criterion beside the published ones, with a
mismatch score (sum of |p25|, |median|, |p75| differences and of the maxima, the weighted-MBC maximum left out: it is
the 1491 m anomaly in every selection). Candidates: all 1294; without the 11 North -> Camp receptions (the only 11-event
link); without every reception at Camp (1252: the data README says Camp's GPS was the noisiest); and the best window
of 11 consecutive events.

Run: .venv/bin/vo replay --arrivals bellhop --seeds gps --csv out/bellhop.csv --quiet
     .venv/bin/python bench/table53_selection.py out/bellhop.csv
"""

from __future__ import annotations

import collections
import csv
import sys

import numpy as np

from onboard.fielddata import default_data_dir, read_modem_events

PUBLISHED = {("baseline", "mbc"): (4.96, 10.30, 15.81, 22.52), ("baseline", "nbc"): (0.99, 2.27, 5.51, 14.96),
             ("weighted", "mbc"): (6.26, 13.28, 19.75, 1491.0), ("weighted", "nbc"): (0.95, 2.12, 4.11, 20.21),
             ("hycom", "mbc"): (3.30, 6.41, 10.92, 19.55), ("hycom", "nbc"): (2.25, 4.61, 7.46, 15.81)}


def main(path: str) -> None:
    events = {e.event: e for e in read_modem_events(default_data_dir() / "modem_events.csv")}
    errors: dict = collections.defaultdict(dict)
    with open(path, newline="") as handle:
        for row in csv.DictReader(handle):
            errors[(row["profile"], row["criterion"])][int(row["event"])] = abs(float(row["error_m"]))
    ids = sorted(errors[("baseline", "nbc")])

    def table(excluded: set) -> tuple[float, dict]:
        score, out = 0.0, {}
        for key, published in PUBLISHED.items():
            v = np.array([errors[key][e] for e in ids if e not in excluded])
            q = (*np.percentile(v, [25, 50, 75]), v.max())
            out[key] = (v.size, q)
            score += sum(abs(a - b) for a, b in zip(q[:3], published[:3])) + (0.0 if key == ("weighted", "mbc") else abs(q[3] - published[3]))
        return score, out

    windows = sorted((table(set(ids[i:i + 11]))[0], i) for i in range(len(ids) - 10))
    best = windows[0][1]
    candidates = {
        "all OWTT <= 4 s": set(),
        "without North -> Camp (11)": {e for e in ids if (events[e].tx_node, events[e].rx_node) == ("North", "Camp")},
        "without receptions at Camp (42)": {e for e in ids if events[e].rx_node == "Camp"},
        f"without events {ids[best]}-{ids[best + 10]} (best 11-window)": set(ids[best:best + 11]),
    }
    for name, excluded in candidates.items():
        score, out = table(excluded)
        print(f"\n{name}: {len(ids) - len(excluded)} events, mismatch {score:.2f} m")
        print(f"  {'profile':<9}{'crit':<5}{'p25':>14}{'median':>14}{'p75':>14}{'max':>18}   (ours / thesis)")
        for key, (n, q) in out.items():
            p = PUBLISHED[key]
            print(f"  {key[0]:<9}{key[1]:<5}" + "".join(f"{a:>7.2f} /{b:>5.2f}" for a, b in zip(q[:3], p[:3])) + f"{q[3]:>9.2f} /{p[3]:>7.2f}")


if __name__ == "__main__":
    main(sys.argv[1])
