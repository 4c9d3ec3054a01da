"""`vo replay`: the group velocity estimator over the 1305 real ICEX20 beacon-to-beacon events.

Two seeds for the range q_hat that the estimator is given:

- ``gps``: the GPS range (the thesis' post-processing, Table 5.3), for every profile;
- ``insitu``: the range the navigation system extrapolated in real time (Tables 5.1-5.2), for the events that
  had one, each with the profile the vehicle actually ran.

Profiles: ``baseline`` (EOF-set mean), ``weighted`` (the field weights), ``hycom`` (HYCOM analysis), each a
`VirtualOcean`. Events with OWTT above `max_owtt_s` (4 s: bottom bounces) are discarded. Range error = estimated
range - GPS range; the tables summarise its absolute value in metres.

Arrivals (``arrivals``, a comma-separated list of settings, reported side by side): ``bellhop`` forms them as the
published BELLHOP runs did (`TraceConfig.bellhop_compatible`; each ray stepped once per profile and source depth for
a batch of events), ``exact`` with the exact rays of the tracer's default (`TraceConfig.exact`: second-order beam
delays, whole eigenrays; cached ray tables), ``exact1`` with the same rays but first-order beam delays and merging
within 0.05 rad (`TraceConfig.exact_first_order`). ``both`` is ``bellhop,exact`` (the comparison with BELLHOP),
``all`` all three.

`compare_modes` checks a choice between two settings against the subsets it could hide in: the medians per
profile and receiving buoy, and a paired bootstrap interval of the difference of the median |error|.
"""

from __future__ import annotations

import csv
import json
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from onboard import (CRITERIA, GroupVelocityConfig, ModemEvent, TraceConfig, VirtualOcean, estimate_group_velocity,
                     icex20, read_modem_events, read_profile_csv, receiver_grid, trace_arrivals_batch)

PROFILES = ("baseline", "weighted", "hycom")
# How each arrivals setting is made (`mode_config`); the order is the order of the report's columns.
ARRIVAL_SETTINGS = {"bellhop": TraceConfig.bellhop_compatible, "exact": TraceConfig.exact,
                    "exact1": TraceConfig.exact_first_order}
ARRIVAL_MODES = tuple(ARRIVAL_SETTINGS)
# Names for several settings at once: "both" keeps its meaning from before exact1 existed (BELLHOP against exact).
ARRIVAL_GROUPS = {"both": ("bellhop", "exact"), "all": ARRIVAL_MODES}
ARRIVAL_CHOICES = ARRIVAL_MODES + tuple(ARRIVAL_GROUPS)
# Runs per batch of the bellhop mode: each batch steps the fan once; the bound keeps the arrivals held in memory small.
_BATCH = 160
SEEDS = ("gps", "insitu")
STAT_COLUMNS = ("n", "min", "p25", "median", "p75", "p90", "max", "mean", "std")
# The South (30 m) -> North (30 m) events where the field method failed by 1491 m (thesis section 5.7).
ANOMALY_LINK = ("South", 30.0, "North", 30.0)


@dataclass(frozen=True)
class ReplayResult:
    """One estimate: an event, a seed, a profile and a criterion. Metres, seconds, m/s."""

    event: int
    seed: str
    profile: str
    criterion: str
    q_hat_m: float
    owtt_s: float
    bounces: int
    gvel_mps: float
    gvel_std_mps: float
    range_m: float
    error_m: float
    fallback: bool
    bounce_mean_delay_s: tuple
    tx_node: str
    rx_node: str
    tx_depth_m: float
    rx_depth_m: float
    arrivals: str = "bellhop"  # the arrivals setting, a key of ARRIVAL_SETTINGS


def mode_config(arrivals: str, config: GroupVelocityConfig = GroupVelocityConfig()) -> GroupVelocityConfig:
    """`config`'s receiver grid and bounce classes with the arrivals setting `arrivals` (ARRIVAL_SETTINGS)."""
    trace = ARRIVAL_SETTINGS[arrivals]()
    return GroupVelocityConfig(config.grid_ranges, config.grid_depths, config.grid_width_m, config.grid_height_m,
                               config.max_bounces, trace)


def vehicle_mode(config: GroupVelocityConfig = GroupVelocityConfig()) -> str | None:
    """The setting of ARRIVAL_SETTINGS that `config` (by default the vehicle's) traces with, None if none is."""
    return next((mode for mode, make in ARRIVAL_SETTINGS.items() if make() == config.trace), None)


def modes_of(arrivals) -> tuple[str, ...]:
    """The settings named by `arrivals`: a comma-separated string or a sequence of ARRIVAL_CHOICES, each once, in
    the report's order."""
    names = arrivals.split(",") if isinstance(arrivals, str) else list(arrivals)
    unknown = [n for n in names if n not in ARRIVAL_CHOICES]
    if unknown or not names:
        raise ValueError(f"arrivals must be among {', '.join(ARRIVAL_CHOICES)} (comma-separated), got {arrivals!r}")
    wanted = {m for n in names for m in ARRIVAL_GROUPS.get(n, (n,))}
    return tuple(m for m in ARRIVAL_MODES if m in wanted)


def icex20_oceans(data_dir: Path) -> dict[str, VirtualOcean]:
    """The three replay profiles as Virtual Oceans over the 2680 m flat bottom (not-a-knot spline at 1 m)."""
    vo_file = data_dir / icex20.VO_FILE
    return {
        "baseline": VirtualOcean.from_file(vo_file, None, name="baseline"),
        "weighted": VirtualOcean.from_file(vo_file, icex20.FIELD_WEIGHTS, name="weighted"),
        "hycom": VirtualOcean.from_profile(read_profile_csv(data_dir / icex20.HYCOM_FILE, "hycom")),
    }


def plan_runs(events: list[ModemEvent], seeds, profiles, max_owtt_s: float = icex20.MAX_OWTT_S) -> list[tuple[ModemEvent, str, str, float]]:
    runs = []
    for event in events:
        if event.owtt_s > max_owtt_s:
            continue
        if "gps" in seeds:
            runs.extend((event, "gps", profile, event.gps_range_m) for profile in profiles)
        if "insitu" in seeds and event.insitu_range_m is not None and event.virtual_ocean in profiles:
            runs.append((event, "insitu", event.virtual_ocean, event.insitu_range_m))
    return runs


def _results(run, estimates, mode: str) -> list[ReplayResult]:
    event, seed, profile, q_hat = run
    return [
        ReplayResult(
            event.event, seed, profile, criterion, q_hat, event.owtt_s, e.bounces, e.group_velocity_mps,
            e.group_velocity_std_mps, e.range_m, e.range_m - event.gps_range_m, e.fallback, e.bounce_mean_delay_s,
            event.tx_node, event.rx_node, event.tx_depth_m, event.rx_depth_m, mode,
        )
        for criterion, e in estimates.items()
    ]


def _exact_batch(runs, oceans, config, mode: str) -> list[list[ReplayResult]]:
    """One run at a time against the cached ray table of its profile and source depth."""
    out = []
    for run in runs:
        event, _, profile, q_hat = run
        estimates = oceans[profile].group_velocity(event.tx_depth_m, event.rx_depth_m, q_hat, event.owtt_s, config)
        out.append(_results(run, estimates, mode))
    return out


def _bellhop_batch(runs, oceans, config, mode: str = "bellhop") -> list[list[ReplayResult]]:
    """Runs of one profile and source depth: BELLHOP's beams stepped once for all their receiver grids."""
    event0, _, profile, _ = runs[0]
    ocean = oceans[profile]
    grids = [receiver_grid(q_hat, event.rx_depth_m, config, ocean.bottom_depth_m) for event, _, _, q_hat in runs]
    arrivals = trace_arrivals_batch(ocean.medium, event0.tx_depth_m, grids, config.trace)
    out = []
    for run, arrival in zip(runs, arrivals):
        event, _, _, q_hat = run
        estimates = estimate_group_velocity(ocean.medium, event.tx_depth_m, event.rx_depth_m, q_hat, event.owtt_s,
                                            config, arrival)
        out.append(_results(run, estimates, mode))
    return out


class _Progress:
    def __init__(self, total: int, stream, enabled: bool):
        self.total, self.stream, self.enabled = total, stream, enabled
        self.start = time.perf_counter()
        self.shown = -1

    def update(self, done: int) -> None:
        if not self.enabled:
            return
        percent = int(100 * done / max(self.total, 1))
        if percent != self.shown and (percent % 5 == 0 or done == self.total):
            self.shown = percent
            elapsed = time.perf_counter() - self.start
            eta = elapsed / done * (self.total - done) if done else float("nan")
            self.stream.write(f"\rreplay: {done}/{self.total} estimates ({percent}%), {elapsed:.0f} s elapsed, ~{eta:.0f} s left ")
            if done == self.total:
                self.stream.write("\n")
            self.stream.flush()


def run_replay(
    events: list[ModemEvent],
    oceans: dict[str, VirtualOcean],
    seeds=SEEDS,
    profiles=PROFILES,
    max_owtt_s: float = icex20.MAX_OWTT_S,
    config: GroupVelocityConfig = GroupVelocityConfig(),
    workers: int = 1,
    progress: bool = False,
    arrivals="bellhop",
) -> list[ReplayResult]:
    """Estimates for every planned (event, seed, profile), both criteria, in event order, for each arrivals setting
    named by `arrivals` (`modes_of`: "bellhop", "exact,exact1", "both", ...); `config` gives the receiver grid and
    bounce classes."""
    runs = plan_runs(events, seeds, profiles, max_owtt_s)
    modes = modes_of(arrivals)
    # Jobs of one (profile, source depth): a ray table or one pass of BELLHOP's fan serves a whole job, and the
    # bounded table cache never thrashes.
    order = sorted(range(len(runs)), key=lambda i: (runs[i][2], runs[i][0].tx_depth_m, runs[i][3]))
    jobs = []
    for mode in modes:
        size = _BATCH if _steps_beams(mode) else 1
        group: list[int] = []
        for i in order:
            if group and (len(group) == size or _source(runs[group[0]]) != _source(runs[i])):
                jobs.append((mode, group))
                group = []
            group.append(i)
        if group:
            jobs.append((mode, group))
    configs = {mode: mode_config(mode, config) for mode in modes}
    meter = _Progress(len(runs) * len(modes), sys.stderr, progress)
    batches: dict[tuple[str, int], list[ReplayResult]] = {}

    def work(job):
        mode, group = job
        evaluate = _bellhop_batch if _steps_beams(mode) else _exact_batch
        return job, evaluate([runs[i] for i in group], oceans, configs[mode], mode)

    # The numba kernels release the GIL, so threads share the ray work without copying tables.
    done = 0
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        for (mode, group), results in pool.map(work, jobs):
            for i, batch in zip(group, results):
                batches[(mode, i)] = batch
            done += len(group)
            meter.update(done)
    return [result for i in range(len(runs)) for mode in modes for result in batches[(mode, i)]]


def _steps_beams(mode: str) -> bool:
    """BELLHOP's arrivals have no ray table: their fan is stepped once for a batch of receiver grids instead."""
    return ARRIVAL_SETTINGS[mode]().arrivals == "bellhop"


def _source(run) -> tuple[str, float]:
    return run[2], run[0].tx_depth_m


def abs_error_stats(errors_m) -> dict:
    e = np.abs(np.asarray(errors_m, dtype=np.float64))
    if e.size == 0:
        return {key: float("nan") for key in STAT_COLUMNS} | {"n": 0}
    return {
        "n": int(e.size),
        "min": float(e.min()),
        "p25": float(np.percentile(e, 25)),
        "median": float(np.median(e)),
        "p75": float(np.percentile(e, 75)),
        "p90": float(np.percentile(e, 90)),
        "max": float(e.max()),
        "mean": float(e.mean()),
        "std": float(e.std(ddof=1)) if e.size > 1 else 0.0,
    }


def summarize(results: list[ReplayResult]) -> list[dict]:
    """One row per (arrivals, seed, profile, criterion) present: the statistics of |error| in metres."""
    rows = []
    for mode in ARRIVAL_MODES:
        for seed in SEEDS:
            for profile in PROFILES:
                for criterion in CRITERIA:
                    key = (mode, seed, profile, criterion)
                    errors = [r.error_m for r in results if (r.arrivals, r.seed, r.profile, r.criterion) == key]
                    if errors:
                        rows.append({"arrivals": mode, "seed": seed, "profile": profile, "criterion": criterion}
                                    | abs_error_stats(errors))
    return rows


def recorded_insitu_stats(events: list[ModemEvent], max_owtt_s: float = icex20.MAX_OWTT_S) -> list[dict]:
    """The field system's own real-time MBC errors (insitu_gvel x OWTT - GPS range), per profile: Table 5.1."""
    rows = []
    for profile in ("baseline", "weighted"):
        errors = [
            e.insitu_gvel_mps * e.owtt_s - e.gps_range_m
            for e in events
            if e.owtt_s <= max_owtt_s and e.insitu_gvel_mps is not None and e.virtual_ocean == profile
        ]
        if errors:
            rows.append({"seed": "insitu", "profile": profile, "criterion": "field-mbc"} | abs_error_stats(errors))
    return rows


_TITLES = {
    "insitu": "In situ seed (q_hat = real-time range, profile the vehicle ran; cf. thesis Tables 5.1-5.2)",
    "gps": "GPS seed (q_hat = GPS range; cf. thesis Table 5.3)",
}
_MODE_TITLES = {"bellhop": "BELLHOP arrivals (as the published runs)",
                "exact": "exact-ray arrivals (second-order beam delays, whole eigenrays)",
                "exact1": "exact-ray arrivals (first-order beam delays, merged within 0.05 rad)"}
# The thesis' NBC medians: GPS seed (Table 5.3) and in situ seed (Table 5.2), m.
THESIS_NBC_MEDIAN_M = {("gps", "baseline"): 2.27, ("gps", "weighted"): 2.12, ("gps", "hycom"): 4.61,
                       ("insitu", "baseline"): 1.58, ("insitu", "weighted"): 2.42}


def _modes_present(items, key=lambda r: r.get("arrivals")) -> list[str]:
    present = {key(r) for r in items}
    return [m for m in ARRIVAL_MODES if m in present]


def format_tables(stats: list[dict], reference: list[dict] = ()) -> str:
    """The thesis-style tables, one set per arrivals setting present, then (with several) the medians and p90s side
    by side, the vehicle's setting marked."""
    lines = []
    modes = _modes_present(stats)
    for mode in modes:
        for seed in ("insitu", "gps"):
            rows = [r for r in list(reference) + [r for r in stats if r.get("arrivals") == mode] if r["seed"] == seed]
            if not rows:
                continue
            lines.append(f"{_TITLES[seed]}, {_MODE_TITLES[mode]}, |range error| in m")
            lines.append(f"{'profile':<9} {'criterion':<10}" + "".join(f"{c:>9}" for c in STAT_COLUMNS))
            for r in sorted(rows, key=lambda r: (PROFILES.index(r["profile"]), r["criterion"])):
                cells = f"{r['n']:>9d}" + "".join(f"{r[c]:>9.2f}" for c in STAT_COLUMNS[1:])
                lines.append(f"{r['profile']:<9} {r['criterion']:<10}" + cells)
            lines.append("")
    if len(modes) > 1:
        vehicle = vehicle_mode()
        names = [m + ("*" if m == vehicle else "") for m in modes]
        lines.append("|range error| (m) side by side, median and p90 per arrivals setting, and the thesis' NBC median"
                     + (" (* the vehicle's setting, GroupVelocityConfig())" if vehicle in modes else ""))
        lines.append(f"{'seed':<7} {'profile':<9} {'criterion':<10}" + "".join(f"{n:>9}" for n in names)
                     + "".join(f"{n + ' p90':>13}" for n in names) + f"{'thesis':>9}")
        by_key = {(r["arrivals"], r["seed"], r["profile"], r["criterion"]): r for r in stats}
        for seed in ("insitu", "gps"):
            for profile in PROFILES:
                for criterion in CRITERIA:
                    cells = [by_key.get((m, seed, profile, criterion)) for m in modes]
                    if not all(cells):
                        continue
                    thesis = THESIS_NBC_MEDIAN_M.get((seed, profile)) if criterion == "nbc" else None
                    medians = "".join(f"{c['median']:>9.2f}" for c in cells)
                    tails = "".join(f"{c['p90']:>13.2f}" for c in cells)
                    lines.append(f"{seed:<7} {profile:<9} {criterion:<10}{medians}{tails}"
                                 + (f"{thesis:>9.2f}" if thesis else ""))
        lines.append("")
    return "\n".join(lines)


def _abs_errors_by_event(results, mode: str, seed: str, criterion: str) -> dict[tuple[int, str], ReplayResult]:
    return {(r.event, r.profile): r for r in results
            if (r.arrivals, r.seed, r.criterion) == (mode, seed, criterion)}


def paired_median_difference(a_m, b_m, resamples: int = 10000, seed: int = 20200310) -> dict:
    """median|a| - median|b| over paired errors (one event each), with a percentile bootstrap 95 % interval.

    The events are resampled as pairs, so what the interval measures is how much the difference of the medians
    would move on another draw of events like these, with each event's own difficulty shared by both settings.
    A fixed `seed` makes the interval reproducible from run to run."""
    a = np.abs(np.asarray(a_m, dtype=np.float64))
    b = np.abs(np.asarray(b_m, dtype=np.float64))
    if a.shape != b.shape:
        raise ValueError(f"paired errors differ in length: {a.size} and {b.size}")
    if a.size == 0:
        return {"n": 0, "difference_m": float("nan"), "low_m": float("nan"), "high_m": float("nan"),
                "a_better_fraction": float("nan")}
    rng = np.random.default_rng(seed)
    draws = []
    for start in range(0, resamples, 1000):  # chunks bound the memory to 1000 x n indices
        index = rng.integers(0, a.size, size=(min(1000, resamples - start), a.size))
        draws.append(np.median(a[index], axis=1) - np.median(b[index], axis=1))
    draws = np.concatenate(draws)
    return {"n": int(a.size), "difference_m": float(np.median(a) - np.median(b)),
            "low_m": float(np.percentile(draws, 2.5)), "high_m": float(np.percentile(draws, 97.5)),
            # how often the bootstrap says a's median is the lower one: a one-line answer to "is it a fluke?"
            "a_better_fraction": float(np.mean(draws < 0.0))}


def compare_modes(results: list[ReplayResult], a: str, b: str, seed: str = "insitu", resamples: int = 10000) -> dict:
    """Is setting `a` better than `b` (lower median |error|) everywhere, or only on some subset? For the seed
    `seed`, per criterion: the paired bootstrap of the median difference a - b (`paired_median_difference`) over
    all events, per profile and with each receiving or transmitting buoy left out; both settings' medians per
    profile and receiving buoy, with a's median lower in how many of those cells; the events each wins; and the
    links on which the two choose different bounce classes. Events only one setting has (none, when both ran on
    the same plan) are left out."""
    out: dict = {"a": a, "b": b, "seed": seed, "criteria": {}}
    for criterion in CRITERIA:
        ra = _abs_errors_by_event(results, a, seed, criterion)
        rb = _abs_errors_by_event(results, b, seed, criterion)
        keys = sorted(ra.keys() & rb.keys())
        if not keys:
            continue
        profiles = [p for p in PROFILES if any(k[1] == p for k in keys)]
        overall = paired_median_difference([ra[k].error_m for k in keys], [rb[k].error_m for k in keys], resamples)
        per_profile = {}
        for profile in profiles:
            mine = [k for k in keys if k[1] == profile]
            per_profile[profile] = paired_median_difference([ra[k].error_m for k in mine],
                                                            [rb[k].error_m for k in mine], resamples)
        cells = []
        for profile in profiles:
            for rx in sorted({ra[k].rx_node for k in keys if k[1] == profile}):
                mine = [k for k in keys if k[1] == profile and ra[k].rx_node == rx]
                cells.append({"profile": profile, "rx_node": rx, "n": len(mine),
                              "median_a_m": float(np.median([abs(ra[k].error_m) for k in mine])),
                              "median_b_m": float(np.median([abs(rb[k].error_m) for k in mine])),
                              "p90_a_m": float(np.percentile([abs(ra[k].error_m) for k in mine], 90)),
                              "p90_b_m": float(np.percentile([abs(rb[k].error_m) for k in mine], 90))})
        # Leave one buoy out: a difference that one receiver's or one transmitter's events carry vanishes here.
        without = {}
        for role, node_of in (("rx", lambda r: r.rx_node), ("tx", lambda r: r.tx_node)):
            nodes = sorted({node_of(ra[k]) for k in keys})
            for node in nodes if len(nodes) > 1 else ():
                rest = [k for k in keys if node_of(ra[k]) != node]
                without[f"{role} {node}"] = paired_median_difference([ra[k].error_m for k in rest],
                                                                     [rb[k].error_m for k in rest], resamples)
        # Links where the settings pick different bounce classes for a tenth of the events or more: there a whole
        # class spacing (6-16 m) moves between them, not the centimetres of a beam-delay term.
        links = []
        by_link: dict[tuple, list] = {}
        for k in keys:
            r = ra[k]
            by_link.setdefault((k[1], r.tx_node, r.tx_depth_m, r.rx_node, r.rx_depth_m), []).append(k)
        for (profile, tx, tx_depth, rx, rx_depth), mine in sorted(by_link.items()):
            changed = sum(ra[k].bounces != rb[k].bounces for k in mine)
            if changed >= 0.1 * len(mine):
                links.append({"profile": profile, "link": f"{tx} {tx_depth:g} m -> {rx} {rx_depth:g} m",
                              "n": len(mine), "class_changed": changed,
                              "median_a_m": float(np.median([abs(ra[k].error_m) for k in mine])),
                              "median_b_m": float(np.median([abs(rb[k].error_m) for k in mine]))})
        out["criteria"][criterion] = {"all": overall, "profiles": per_profile, "buoys": cells,
                                      "a_lower_cells": sum(c["median_a_m"] < c["median_b_m"] for c in cells),
                                      "cells": len(cells), "without": without, "class_links": links,
                                      "a_lower_events": sum(abs(ra[k].error_m) < abs(rb[k].error_m) for k in keys),
                                      "b_lower_events": sum(abs(ra[k].error_m) > abs(rb[k].error_m) for k in keys)}
    return out


def format_comparison(comparison: dict) -> str:
    """`compare_modes` as text: the bootstrap intervals, then the medians per profile and receiving buoy."""
    a, b, seed = comparison["a"], comparison["b"], comparison["seed"]
    lines = [f"{a} against {b}, {seed} seed: median |error| difference {a} - {b} (m), paired bootstrap 95 % interval"]
    for criterion, c in comparison["criteria"].items():
        for name, d in [("all", c["all"])] + list(c["profiles"].items()):
            lines.append(f"  {criterion:<4} {name:<9} n {d['n']:>5d}: {d['difference_m']:+7.2f} m"
                         f" [{d['low_m']:+.2f}, {d['high_m']:+.2f}], {a} lower in {100 * d['a_better_fraction']:.0f} %"
                         " of resamples")
    for criterion, c in comparison["criteria"].items():
        lines.append(f"  {criterion.upper()} per event: {a} lower on {c['a_lower_events']}, {b} lower on"
                     f" {c['b_lower_events']} of {c['all']['n']}; with one buoy's events left out:")
        for name, d in c["without"].items():
            lines.append(f"    without {name:<9} n {d['n']:>5d}: {d['difference_m']:+7.2f} m"
                         f" [{d['low_m']:+.2f}, {d['high_m']:+.2f}]")
        if c["class_links"]:
            lines.append(f"    links where the chosen bounce class differs on >= 10 % of the events (median |error|,"
                         f" m: {a} / {b}):")
        for link in c["class_links"]:
            lines.append(f"    {link['profile']:<9} {link['link']:<24} n {link['n']:>4d}, class differs on"
                         f" {link['class_changed']:>4d}: {link['median_a_m']:6.2f} / {link['median_b_m']:6.2f}")
    for criterion, c in comparison["criteria"].items():
        lines.append(f"  {criterion.upper()} per receiving buoy (median / p90 |error|, m): {a} lower in"
                     f" {c['a_lower_cells']} of {c['cells']}")
        lines.append(f"    {'profile':<9} {'rx':<6} {'n':>5} {a + ' med':>11} {b + ' med':>11}"
                     f" {a + ' p90':>11} {b + ' p90':>11}")
        for cell in c["buoys"]:
            lines.append(f"    {cell['profile']:<9} {cell['rx_node']:<6} {cell['n']:>5d} {cell['median_a_m']:>11.2f}"
                         f" {cell['median_b_m']:>11.2f} {cell['p90_a_m']:>11.2f} {cell['p90_b_m']:>11.2f}")
    return "\n".join(lines) + "\n"


def format_anomaly(results: list[ReplayResult]) -> str:
    """The South (30 m) -> North (30 m) events, one block per arrivals mode present."""
    blocks = [_format_anomaly(results, mode) for mode in _modes_present(results, key=lambda r: r.arrivals)]
    return "\n".join(b for b in blocks if b)


def _format_anomaly(results: list[ReplayResult], mode: str) -> str:
    tx, tx_depth, rx, rx_depth = ANOMALY_LINK
    chosen = [r for r in results if r.seed == "gps" and r.arrivals == mode
              and (r.tx_node, r.tx_depth_m, r.rx_node, r.rx_depth_m) == ANOMALY_LINK]
    if not chosen:
        return ""
    lines = [f"Anomaly events {tx} ({tx_depth:g} m) -> {rx} ({rx_depth:g} m), GPS seed, {_MODE_TITLES[mode]}:"
             " bounces / v (m/s) / error (m)"]
    header = f"{'event':>6} {'owtt_s':>9} {'gps_m':>8}"
    for profile in PROFILES:
        header += f" | {profile + ' mbc':>22} {profile + ' nbc':>22}"
    lines.append(header)
    by_event: dict[int, dict] = {}
    for r in chosen:
        by_event.setdefault(r.event, {})[(r.profile, r.criterion)] = r
    for event, cells in sorted(by_event.items()):
        any_row = next(iter(cells.values()))
        line = f"{event:>6} {any_row.owtt_s:>9.5f} {any_row.q_hat_m:>8.1f}"
        for profile in PROFILES:
            line += " |"
            for criterion in CRITERIA:
                r = cells.get((profile, criterion))
                line += f" {r.bounces:>2d} {r.gvel_mps:>8.2f} {r.error_m:>9.2f}" if r else f" {'':>22}"
        lines.append(line)
    return "\n".join(lines) + "\n"


CSV_COLUMNS = ("event", "seed", "profile", "criterion", "q_hat_m", "bounces", "gvel_mps", "range_m", "error_m") + tuple(
    f"mean_delay_{j}_bounce_s" for j in range(5)
) + ("arrivals",)


def write_csv(results: list[ReplayResult], path: Path) -> None:
    with Path(path).open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_COLUMNS)
        for r in results:
            means = list(r.bounce_mean_delay_s)[:5] + [float("nan")] * (5 - len(r.bounce_mean_delay_s))
            writer.writerow(
                [r.event, r.seed, r.profile, r.criterion, f"{r.q_hat_m:.3f}", r.bounces, f"{r.gvel_mps:.4f}",
                 f"{r.range_m:.3f}", f"{r.error_m:.3f}"]
                + ["" if not np.isfinite(m) else f"{m:.7f}" for m in means] + [r.arrivals]
            )


def stats_json(stats: list[dict]) -> str:
    return json.dumps(stats, indent=2)


def load_events(data_dir: Path) -> list[ModemEvent]:
    return read_modem_events(data_dir / icex20.MODEM_EVENTS_FILE)


def read_events(path: Path) -> list[ModemEvent]:
    """Any events CSV with the record's columns (extra columns, such as a re-simulated file's truth, are ignored)."""
    return read_modem_events(path)


def format_beside(sim_stats: list[dict], field_stats: list[dict], band: float = 1.33) -> tuple[str, bool]:
    """A file's |range error| quartiles beside the record's for the same events (GPS seed), per arrivals mode,
    profile and criterion, with the ratio file / record; NBC p25, median and p75 must lie within a factor `band`.
    Returns the text and whether every NBC quartile is inside the band."""
    lines = [f"|range error| (m), GPS seed: this file beside the record's same events (NBC quartiles within x{band:g})",
             f"{'arrivals':<8} {'profile':<9} {'crit':<4} {'n':>5} {'p25':>13} {'median':>13} {'p75':>13}   ratio p25/med/p75"]
    inside = True
    by_key = {(r["arrivals"], r["seed"], r["profile"], r["criterion"]): r for r in field_stats}
    for r in sim_stats:
        if r["seed"] != "gps":
            continue
        f = by_key.get((r["arrivals"], "gps", r["profile"], r["criterion"]))
        if f is None:
            continue
        ratios = [r[k] / f[k] if f[k] > 0 else float("inf") for k in ("p25", "median", "p75")]
        ok = all(1.0 / band <= x <= band for x in ratios)
        if r["criterion"] == "nbc":
            inside &= ok
        cells = "".join(f" {r[k]:>5.2f} / {f[k]:>5.2f}" for k in ("p25", "median", "p75"))
        flag = ("in band" if ok else "OUTSIDE") if r["criterion"] == "nbc" else "(not banded)"
        lines.append(f"{r['arrivals']:<8} {r['profile']:<9} {r['criterion']:<4} {r['n']:>5}{cells}   "
                     + "/".join(f"{x:.2f}" for x in ratios) + f"  {flag}")
    lines.append("(each cell: this file / the record)")
    return "\n".join(lines), inside


__all__ = [
    "ReplayResult", "ARRIVAL_MODES", "ARRIVAL_CHOICES", "ARRIVAL_SETTINGS", "ARRIVAL_GROUPS", "mode_config",
    "modes_of", "vehicle_mode", "icex20_oceans", "plan_runs", "run_replay", "summarize", "recorded_insitu_stats",
    "format_tables", "format_anomaly", "compare_modes", "format_comparison", "paired_median_difference", "write_csv",
    "stats_json", "load_events", "abs_error_stats", "read_events", "format_beside",
]
