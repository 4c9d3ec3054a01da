"""`vo hwsim --resimulate modem_events.csv --out SIM.csv`: every recorded ICEX20 event again, through the twin.

Why: the record's range errors (NBC median ~2 m) are the target a simulator must reproduce before its demo numbers
mean anything. Each recorded event keeps its time, nodes, nominal depths and profile label; everything the field
measured is simulated: the buoys' true positions are the record's smoothed tracks (their drift, `twin.record_tracks`),
the true element depths carry the twin's offsets, the truth's multipath comes from the twin (`twin.Twin.arrivals`), the
modem times the first arrival above the detection threshold (the scenario's sonar equation, link excess loss, slow
and Rician fading; if none clears it, the strongest: the field did receive this packet), adds its TOA error, and the
GPS reports each end with the twin's GPS error. The output has the record's own columns (so `vo replay --events`
scores it as it scores the record) with the real-time estimator's columns left blank (no estimator ran), and truth
columns beside them (`TRUTH_COLUMNS`).
"""

from __future__ import annotations

import csv
import datetime as dt
import math
import random
from pathlib import Path

import numpy as np

from onboard import read_modem_events

from .channel import band_noise_db, timed_arrival
from .errors import HwsimError
from .fading import LinkFading, stream
from .scenario import Scenario
from .twin import Twin, record_tracks, track_position

RECORD_COLUMNS = ("event", "utc_time", "experiment", "tx_node", "rx_node", "tx_modem", "rx_modem", "tx_depth_m", "rx_depth_m",
                  "tx_x_m", "tx_y_m", "rx_x_m", "rx_y_m", "tx_lat", "tx_lon", "rx_lat", "rx_lon", "owtt_s", "gps_range_m",
                  "virtual_ocean", "insitu_range_m", "insitu_delay_s", "insitu_gvel_mps", "insitu_gvel_std_mps")
TRUTH_COLUMNS = ("true_owtt_s", "toa_error_s", "true_range_m", "gps_range_error_m", "true_tx_x_m", "true_tx_y_m", "true_rx_x_m",
                 "true_rx_y_m", "true_tx_depth_m", "true_rx_depth_m", "timed_bounces", "timed_by", "arrivals", "truth_state",
                 "truth_casts", "internal_wave_delay_s", "field_owtt_s")
METRES_PER_DEGREE_LAT = 111_320.0  # the record's lat/lon are moved by the simulated GPS error with this local scale


class ResimulateError(HwsimError, RuntimeError):
    """A record the twin cannot re-simulate (names the file and the event)."""


def _epoch(text: str) -> float:
    return dt.datetime.fromisoformat(text.replace("Z", "+00:00")).timestamp()


def _utc_text(t_s: float) -> str:
    return dt.datetime.fromtimestamp(t_s, dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"


def twin_for_record(scenario: Scenario, events, data_dir: Path, seed: int) -> Twin:
    """A twin whose elements are the record's: each node at every nominal depth it transmits or receives at."""
    elements = set()
    for e in events:
        elements.add((e.tx_node, "camp" if e.tx_node.lower() == "camp" else "beacon", e.tx_depth_m))
        elements.add((e.rx_node, "camp" if e.rx_node.lower() == "camp" else "beacon", e.rx_depth_m))
    return Twin(scenario.twin, data_dir, seed, sorted(elements), scenario.ocean.bottom_depth_m)


def resimulate(scenario: Scenario, events_path: Path, out_path: Path, data_dir: Path, seed: int = 0, progress=None) -> dict:
    """Re-simulate every event of `events_path` into `out_path`; returns counts (events, how each was timed, table
    builds and their CPU seconds)."""
    if scenario.twin is None:
        raise ResimulateError(f"{scenario.path}: the scenario has no [twin] table (or it is disabled); --resimulate needs one")
    events_path = Path(events_path)
    events = read_modem_events(events_path)
    if not events:
        raise ResimulateError(f"{events_path}: no events")
    with events_path.open(newline="") as handle:
        raw_rows = {int(row["event"]): row for row in csv.DictReader(handle)}
    twin = twin_for_record(scenario, events, data_dir, seed)
    tracks = record_tracks(events, scenario.twin.drift_window_s)
    channel = scenario.channel
    noise_db = band_noise_db(channel)
    fading: dict[tuple[str, str], LinkFading] = {}
    t0 = min(_epoch(e.utc_time) for e in events) - 3600.0
    toa_rng = stream(seed, "resimulate", "toa")
    counts = {"events": 0, "first": 0, "strongest": 0, "neighbour_geometry": 0}
    # GPS errors and fading are processes in time: visit the events in time order (the output keeps the file's order).
    order = sorted(range(len(events)), key=lambda i: (_epoch(events[i].utc_time), events[i].event))
    rows: dict[int, dict] = {}
    for done, i in enumerate(order):
        e = events[i]
        rows[i] = _one(e, raw_rows.get(e.event, {}), twin, tracks, scenario, noise_db, fading, t0, seed, toa_rng, counts, events_path)
        if progress is not None and (done + 1) % 100 == 0:
            progress(done + 1, len(events))
    out_path = Path(out_path)
    tmp = out_path.with_name(out_path.name + ".tmp")
    with tmp.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=RECORD_COLUMNS + TRUTH_COLUMNS)
        writer.writeheader()
        for i in range(len(events)):
            writer.writerow(rows[i])
    tmp.replace(out_path)
    counts["events"] = len(events)
    counts["table_builds"] = twin.table_builds
    counts["table_cpu_s"] = round(twin.table_cpu_s, 1)
    counts["truth"] = twin.describe()
    return counts


def _one(e, raw: dict, twin: Twin, tracks, scenario: Scenario, noise_db: float, fading, t0: float, seed: int,
         toa_rng: random.Random, counts: dict, path: Path) -> dict:
    spec = scenario.channel
    received = _epoch(e.utc_time)
    tx_time = float(round(received - e.owtt_s))  # beacons transmitted on whole-second PPS edges
    tx_track, rx_track = tracks.get(e.tx_node.lower()), tracks.get(e.rx_node.lower())
    if tx_track is None or rx_track is None:
        raise ResimulateError(f"{path}: event {e.event}: no track for {e.tx_node} or {e.rx_node}")
    tx_xy = track_position(tx_track, tx_time)
    rx_xy = track_position(rx_track, received)
    tx_z = twin.true_depth_m(e.tx_node, e.tx_depth_m)
    rx_z = twin.true_depth_m(e.rx_node, e.rx_depth_m)
    arrivals = twin.arrivals(tx_xy, tx_z, rx_xy, rx_z, tx_time)
    if arrivals is None or len(arrivals) == 0:
        # No beam within two range bins: take the geometry 20 m closer (a gap in the beams, never seen at ICEX20 ranges).
        counts["neighbour_geometry"] += 1
        scale = max(0.0, 1.0 - 20.0 / max(math.dist(tx_xy, rx_xy), 21.0))
        near = (tx_xy[0] + scale * (rx_xy[0] - tx_xy[0]), tx_xy[1] + scale * (rx_xy[1] - tx_xy[1]))
        arrivals = twin.arrivals(tx_xy, tx_z, near, rx_z, tx_time)
        if arrivals is None or len(arrivals) == 0:
            raise ResimulateError(f"{path}: event {e.event}: the twin has no arrival from {e.tx_node} to {e.rx_node}")
    link = (e.tx_node.lower(), e.rx_node.lower())
    fade = fading.get(link)
    if fade is None:
        fade = fading[link] = LinkFading(spec, t0, seed, *link)
    ice_db = spec.ice_reflection_loss_db * arrivals.surface_bounces
    amplitude = np.maximum(arrivals.amplitude * 10.0 ** (-ice_db / 20.0), 1e-300)
    snr = spec.source_level_db + 20.0 * np.log10(amplitude) - noise_db - scenario.excess_loss_db(*link) + fade.gain_db(tx_time)
    pick = timed_arrival(snr, spec.detection_threshold_db, spec.detection)
    timed_by = "first" if spec.detection == "first" else "strongest"
    if pick is None:
        pick, timed_by = int(np.argmax(snr)), "strongest_below_threshold"
        counts["strongest"] += 1
    else:
        counts["first"] += 1
    true_owtt = float(arrivals.delay_s[pick])
    toa_error = toa_rng.gauss(spec.toa_error_mean_us, spec.toa_error_std_us) * 1e-6
    owtt = round(true_owtt + toa_error, 5)  # the record's resolution: 10 us
    rx_time = tx_time + owtt
    tx_err = twin.gps.error_m(e.tx_node, received)
    rx_err = twin.gps.error_m(e.rx_node, received)
    tx_gps = (tx_xy[0] + tx_err[0], tx_xy[1] + tx_err[1])
    rx_gps = (rx_xy[0] + rx_err[0], rx_xy[1] + rx_err[1])
    gps_range = math.dist(tx_gps, rx_gps)
    true_range = math.dist(tx_xy, rx_xy)
    early, late, weight = twin.ocean.bracketing_casts(twin.ocean.state_age_s(arrivals.state))
    row = {key: raw.get(key, "") for key in RECORD_COLUMNS}
    row.update({
        "utc_time": _utc_text(rx_time), "tx_x_m": f"{tx_gps[0]:.3f}", "tx_y_m": f"{tx_gps[1]:.3f}", "rx_x_m": f"{rx_gps[0]:.3f}",
        "rx_y_m": f"{rx_gps[1]:.3f}", "owtt_s": f"{owtt:.5f}", "gps_range_m": f"{gps_range:.3f}",
        "insitu_range_m": "", "insitu_delay_s": "", "insitu_gvel_mps": "", "insitu_gvel_std_mps": "",
    })
    for side, gps, recorded in (("tx", tx_gps, (e.tx_x_m, e.tx_y_m)), ("rx", rx_gps, (e.rx_x_m, e.rx_y_m))):
        lat_key, lon_key = f"{side}_lat", f"{side}_lon"
        if raw.get(lat_key) and raw.get(lon_key):
            lat = float(raw[lat_key])
            row[lat_key] = f"{lat + (gps[1] - recorded[1]) / METRES_PER_DEGREE_LAT:.7f}"
            row[lon_key] = f"{float(raw[lon_key]) + (gps[0] - recorded[0]) / (METRES_PER_DEGREE_LAT * math.cos(math.radians(lat))):.7f}"
    row.update({
        "true_owtt_s": f"{true_owtt:.7f}", "toa_error_s": f"{toa_error:.7f}", "true_range_m": f"{true_range:.3f}",
        "gps_range_error_m": f"{gps_range - true_range:.3f}", "true_tx_x_m": f"{tx_xy[0]:.3f}", "true_tx_y_m": f"{tx_xy[1]:.3f}",
        "true_rx_x_m": f"{rx_xy[0]:.3f}", "true_rx_y_m": f"{rx_xy[1]:.3f}", "true_tx_depth_m": f"{tx_z:.2f}",
        "true_rx_depth_m": f"{rx_z:.2f}", "timed_bounces": int(arrivals.bounces[pick]), "timed_by": timed_by,
        "arrivals": len(arrivals), "truth_state": arrivals.state, "truth_casts": f"{early}-{late}@{weight:.2f}",
        "internal_wave_delay_s": f"{arrivals.internal_wave_delay_s:.7f}", "field_owtt_s": f"{e.owtt_s:.5f}",
    })
    return row


__all__ = ["resimulate", "twin_for_record", "ResimulateError", "RECORD_COLUMNS", "TRUTH_COLUMNS"]
