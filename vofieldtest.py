"""`vo fieldtest`: the daemon on the last field record, the regression test a lab runs before it deploys a build.

The ICEX20 record (`modem_events.csv`: 1305 real beacon-to-beacon receptions with GPS positions) is replayed by
`vo hwsim --replay` on the ICEX20 network's ptys, with one `vo onboard` daemon per chosen buoy on that buoy's pty: the
buoy acts as the vehicle, ranging on what it receives from the other nodes. Each daemon's file derives from
`firmware_configs/vehicles/icex20_field.toml` (the beacons' real schedule): the buoy's own modem id, the other nodes
as its beacons, the profile's weights (weighted: the field weights; baseline: zeros), authentication off (nothing is
commanded in a replay). hwsim's start gate (`--wait-for`) holds the replay clock until every daemon has opened its
port, so none misses an event.

While the record plays, this program feeds each daemon's navigation socket as the buoy's own sensors would: the
recorded receive depth (`{"depth_m": ...}` before each reception: it changed between experiments), with
`--velocity zero` (the default) a zero velocity once a simulated second (`sigma_mps` 0.01: the buoys are frozen into
the ice and drift with it at 0-6 mm/s in the record), and with `--fixes gps` the buoy's GPS position
as a fix line `{"t_s", "x_m", "y_m", "sigma_m": 1.0}` at the transmit instant of every recorded event the buoy took
part in (its position recorded at that event: the ice moves it by less than a centimetre in the seconds between).
Either way each daemon starts from the buoy's first GPS position (`[navigation] initial_position`, 1 m), as a
vehicle's filter starts from its surface fix before the dive; with `--fixes none` nothing but acoustics follows.

It then scores each daemon's ranges (`vo log export --kind range`) against the record's GPS ranges, per buoy and per
link, beside the offline replay of the same events (`vo replay --csv`, GPS seeds and the field system's in-situ seeds,
the same profile, criterion and the vehicle's arrivals, exact1) and the thesis' real-time figures. It imports none of
onboard, hwsim or topside (as `vo demo`), so a bug in one cannot hide behind shared memory.
"""

from __future__ import annotations

import csv
import datetime as dt
import json
import math
import os
import shutil
import socket
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vodemo import _terminate, _vo  # the other runner of programs: the same way to start and stop them

ROOT = Path(__file__).resolve().parent
SCENARIO = ROOT / "firmware_configs" / "scenarios" / "icex20.toml"
FIELD_CONFIG = ROOT / "firmware_configs" / "vehicles" / "icex20_field.toml"
EVENTS_FILE = "modem_events.csv"
BUOYS = ("north", "south", "east", "west")
PROFILES = {"weighted": (-6.112, 15.368, -1.441, 2.219, 0.138, -0.322, -1.994), "baseline": (0.0,) * 7}
MAX_OWTT_S = 4.0  # the published analysis discards bottom bounces above 4 s
# A buoy's GPS fix, 1-sigma per axis: its positions scatter 0.36 m east and 0.60 m north about a two-hour smooth of
# its own track in the record (the camp's hydrohole GPS: 1.4 / 2.1 m); 1 m covers the buoys with a margin.
FIX_SIGMA_M = 1.0
VELOCITY_SIGMA_MPS = 0.01
MATCH_S = 0.05  # a daemon's range belongs to the recorded reception whose time is this close to its TOA
REPLAY_LEAD_S = 30.0  # simulated seconds between the clock's start and the first reception: the daemons' handshake
# The thesis' real-time figures, median |range error| (m): Table 5.1 (the field's minimal-bounce estimate) and Table 5.2
# (the nearest-bounce criterion seeded with the field system's own ranges).
THESIS = {"weighted": {"table_5_1_mbc_realtime_m": 11.40, "table_5_2_nbc_insitu_m": 2.42},
          "baseline": {"table_5_1_mbc_realtime_m": 11.96, "table_5_2_nbc_insitu_m": 1.58}}


class FieldTestError(RuntimeError):
    """A program of the field test failed or wrote nothing to score; the message says which and where its log is."""


@dataclass
class Plan:
    nodes: tuple = BUOYS
    profile: str = "weighted"
    fixes: str = "none"  # "gps" or "none"
    velocity: str = "zero"  # "zero" or "none"
    speed: float = 200.0
    events: int | None = None  # only the first N receptions of the record (time order)
    until_utc: str | None = None  # only receptions up to this UTC time
    offline: bool = True  # also run `vo replay` on the same events


@dataclass
class Buoy:
    name: str
    modem_id: int
    link: str
    run: Path
    config: Path | None = None
    process: subprocess.Popen | None = None
    feed: list = field(default_factory=list)  # (mission time, JSON line), in time order
    lines_sent: int = 0  # of `feed`, written to the daemon's navigation socket before the record ended


def _epoch(utc_text: str) -> float:
    return dt.datetime.fromisoformat(utc_text.replace("Z", "+00:00")).timestamp()


# -- the record and its slice ---------------------------------------------------------------------------------------


def data_dir(given: str | None) -> Path:
    """--data, else $VO_DATA_DIR, else the copy shipped in the package (as onboard.default_data_dir, not imported)."""
    if given:
        return Path(given)
    return Path(os.environ["VO_DATA_DIR"]) if os.environ.get("VO_DATA_DIR") else ROOT / "onboard" / "data" / "icex20"


def read_record(path: Path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    if not rows or "gps_range_m" not in rows[0]:
        raise FieldTestError(f"{path}: not an ICEX20 modem events file (no rows or no gps_range_m column)")
    return sorted(rows, key=lambda r: _epoch(r["utc_time"]))


def slice_record(rows: list[dict], events: int | None, until_utc: str | None) -> list[dict]:
    """The first `events` receptions and/or those up to `until_utc`: a short test of the same record."""
    if until_utc is not None:
        limit = _epoch(until_utc)
        rows = [r for r in rows if _epoch(r["utc_time"]) <= limit]
    return rows[:events] if events is not None else rows


def write_data_folder(source: Path, rows: list[dict], folder: Path) -> Path:
    """A data folder holding the slice as modem_events.csv and links to everything else of the source folder, so that
    hwsim and `vo replay --data` see the same events."""
    folder.mkdir(parents=True, exist_ok=True)
    for item in source.iterdir():
        if item.name != EVENTS_FILE and not (folder / item.name).exists():
            (folder / item.name).symlink_to(item.resolve())
    with open(folder / EVENTS_FILE, "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return folder / EVENTS_FILE


# -- each buoy's daemon configuration -------------------------------------------------------------------------------


def _toml_value(value) -> str:
    """A TOML literal for the values a vehicle file holds (no general serialiser: tomllib only reads)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a TOML basic string
    if isinstance(value, dt.datetime):
        return value.isoformat().replace("+00:00", "Z")
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise FieldTestError(f"cannot write {value!r} into a vehicle file")


def field_beacons(path: Path = FIELD_CONFIG) -> list[dict]:
    beacons = tomllib.loads(path.read_text())["beacon"]
    return [dict(b) for b in beacons]


def _base_nvram(path: Path = FIELD_CONFIG) -> dict:
    """The configuration burst of the field file's base chain (the buoy's own SRC goes into it)."""
    raw = tomllib.loads(path.read_text())
    nvram = dict(raw.get("modem", {}).get("nvram", {}))
    if "base" in raw:
        nvram = _base_nvram(path.parent / raw["base"]) | nvram
    return nvram


def deployment_fix(name: str, rows: list[dict]) -> tuple[float, float] | None:
    """The buoy's first GPS position in the record (camp frame, m): where a vehicle's filter starts, from its GPS fix
    at the surface before the dive (`[navigation] initial_position`), with or without fixes after it."""
    for row in rows:
        for role in ("rx", "tx"):
            if row[f"{role}_node"].lower() == name:
                return float(row[f"{role}_x_m"]), float(row[f"{role}_y_m"])
    return None


def buoy_config(buoy: Buoy, plan: Plan, start_xy_m: tuple[float, float] | None = None) -> Path:
    """icex20_field.toml for this buoy: its modem id and port, every other node as a beacon, the profile's weights,
    navigation inputs from the socket this program feeds, the start position, its own folders, no authentication."""
    beacons = [b for b in field_beacons() if b["name"] != buoy.name]
    nvram = _base_nvram() | {"SRC": buoy.modem_id}
    # A velocity line is stamped with mission time when written; at x speed, its wall-clock trip to the daemon counts
    # speed times over: allow a quarter of a wall second.
    skew_s = max(5.0, 0.25 * plan.speed)
    lines = [f"# Written by vo fieldtest: {buoy.name} as the vehicle on the ICEX20 record, profile {plan.profile}.",
             f"base = {_toml_value(str(FIELD_CONFIG))}", "",
             "[modem]", f"device = {_toml_value(buoy.link)}", f"modem_id = {buoy.modem_id}", f"nvram = {_toml_value(nvram)}", "",
             "[environment]", 'vo_dir = "data"', f"initial_weights = {_toml_value(list(PROFILES[plan.profile]))}", "",
             "[navigation]", 'depth_source = "socket"',
             f'velocity_source = "{"socket" if plan.velocity == "zero" else "none"}"', f"velocity_max_skew_s = {skew_s!r}",
             *([f"initial_position = {_toml_value(list(start_xy_m))}", f"initial_sigma_m = {FIX_SIGMA_M!r}"]
               if start_xy_m is not None else []), "",
             "[security]", 'authentication = "off"   # a replay commands nothing', "",
             "[paths]", f"state_dir = {_toml_value(str(buoy.run / 'state'))}", f"log_dir = {_toml_value(str(buoy.run / 'log'))}",
             f"socket = {_toml_value(str(buoy.run / 'nav.sock'))}", f"status_socket = {_toml_value(str(buoy.run / 'status.sock'))}"]
    for beacon in beacons:
        lines += ["", "[[beacon]]"] + [f"{k} = {_toml_value(v)}" for k, v in beacon.items()]
    path = buoy.run / "vehicle.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


# -- what each daemon's navigation socket is fed --------------------------------------------------------------------


def feed_lines(name: str, rows: list[dict], plan: Plan, start_s: float, end_s: float) -> list[tuple[float, str]]:
    """(mission time, line) for one buoy, in time order: depths, zero velocities, GPS fixes (see the module doc)."""
    lines = []
    for row in rows:
        tx_s = float(round(_epoch(row["utc_time"]) - float(row["owtt_s"])))  # the PPS edge it left on
        if row["rx_node"].lower() == name:
            lines.append((tx_s - 0.5, json.dumps({"depth_m": float(row["rx_depth_m"])})))
        if plan.fixes == "gps":
            for role in ("rx", "tx"):
                if row[f"{role}_node"].lower() == name:
                    lines.append((tx_s, json.dumps({"t_s": tx_s, "x_m": float(row[f"{role}_x_m"]),
                                                    "y_m": float(row[f"{role}_y_m"]), "sigma_m": FIX_SIGMA_M})))
    if plan.velocity == "zero":
        t = math.ceil(start_s)
        while t <= end_s:
            lines.append((float(t), json.dumps({"t_s": float(t), "vx_mps": 0.0, "vy_mps": 0.0, "sigma_mps": VELOCITY_SIGMA_MPS})))
            t += 1
    return sorted(lines, key=lambda item: item[0])


class SocketFeeder:
    """Writes each buoy's lines to its daemon's navigation socket when mission time reaches them, and drains what the
    daemon broadcasts (a client that reads nothing would be dropped as slow)."""

    def __init__(self, buoys: list[Buoy], start_s: float, speed: float, wall_start_s: float):
        self.buoys, self.start_s, self.speed, self.wall_start_s = buoys, start_s, speed, wall_start_s
        self.sockets: dict[str, socket.socket] = {}
        self.next_index = {b.name: 0 for b in buoys}
        self.sent = {b.name: 0 for b in buoys}

    def mission_time(self) -> float:
        return self.start_s + self.speed * (time.time() - self.wall_start_s)

    def _connect(self, buoy: Buoy) -> socket.socket | None:
        if buoy.name not in self.sockets:
            client = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                client.connect(str(buoy.run / "nav.sock"))
            except OSError:
                client.close()
                return None
            client.setblocking(False)
            self.sockets[buoy.name] = client
        return self.sockets[buoy.name]

    def step(self) -> None:
        now = self.mission_time()
        for buoy in self.buoys:
            client = self._connect(buoy)
            if client is None:
                continue
            self._drain(client)
            i = self.next_index[buoy.name]
            due = []
            while i < len(buoy.feed) and buoy.feed[i][0] <= now:
                due.append(buoy.feed[i][1])
                i += 1
            if due:
                client.setblocking(True)
                client.sendall(("\n".join(due) + "\n").encode())
                client.setblocking(False)
            self.next_index[buoy.name] = i
            self.sent[buoy.name] += len(due)

    @staticmethod
    def _drain(client: socket.socket) -> None:
        try:
            while client.recv(65536):
                pass
        except (BlockingIOError, InterruptedError):
            pass

    def close(self) -> None:
        for client in self.sockets.values():
            client.close()


# -- running the programs -------------------------------------------------------------------------------------------


def _wait_for_map(path: Path, proc: subprocess.Popen, key: str, timeout_s: float) -> dict:
    """hwsim's port map once it has `key` set (the devices at once, wall_start_s when the start gate opens)."""
    end = time.monotonic() + timeout_s
    while True:
        if path.exists():
            try:
                document = json.loads(path.read_text())
            except ValueError:
                document = {}
            if document.get(key) is not None:
                return document
        if proc.poll() is not None:
            raise FieldTestError(f"vo hwsim exited with status {proc.returncode} before its port map had {key}")
        if time.monotonic() > end:
            raise FieldTestError(f"no {key} in {path} within {timeout_s:.0f} s: "
                                 + ("the daemons did not all open their ports" if key == "wall_start_s" else "hwsim is stuck"))
        time.sleep(0.05)


def run_programs(plan: Plan, run: Path, events_csv: Path, rows: list[dict], log=print) -> list[Buoy]:
    """hwsim with its start gate, one daemon per buoy, the socket feed until the record ends; the buoys with logs."""
    first_s, last_s = _epoch(rows[0]["utc_time"]), _epoch(rows[-1]["utc_time"])
    duration_s = last_s - first_s + REPLAY_LEAD_S + 10.0
    outputs, procs = {}, {}
    buoys: list[Buoy] = []
    try:
        outputs["hwsim"] = open(run / "hwsim.log", "w")
        procs["hwsim"] = subprocess.Popen(
            _vo("hwsim", "--scenario", SCENARIO, "--replay", events_csv, "--speed", plan.speed, "--duration", duration_s,
                "--run-dir", run / "hwsim", "--map", run / "ports.json", "--truth", run / "truth.jsonl",
                "--replay-lead", REPLAY_LEAD_S, "--wait-for", ",".join(plan.nodes)),
            cwd=ROOT, stdout=outputs["hwsim"], stderr=subprocess.STDOUT)
        document = _wait_for_map(run / "ports.json", procs["hwsim"], "nodes", 120.0)
        start_s = document["start_s"]
        for name in plan.nodes:
            node = document["nodes"][name]
            buoy = Buoy(name, int(node["modem_id"]), node["link"], run / name)
            buoy.run.mkdir(parents=True, exist_ok=True)
            buoy.config = buoy_config(buoy, plan, deployment_fix(name, rows))
            buoy.feed = feed_lines(name, rows, plan, start_s, start_s + duration_s)
            outputs[name] = open(buoy.run / "onboard.log", "w")
            buoy.process = procs[name] = subprocess.Popen(_vo("onboard", "--config", buoy.config), cwd=ROOT,
                                                          stdout=outputs[name], stderr=subprocess.STDOUT)
            buoys.append(buoy)
        log(f"fieldtest: {len(rows)} receptions, daemons on {', '.join(plan.nodes)} ({plan.profile}, fixes {plan.fixes},"
            f" velocity {plan.velocity}), x{plan.speed:g}: {duration_s / plan.speed:.0f} s of wall time once all are up")
        document = _wait_for_map(run / "ports.json", procs["hwsim"], "wall_start_s", 180.0)
        (run / "ports.kept.json").write_text(json.dumps(document, indent=2))  # hwsim removes its map on exit
        _feed_until_done(procs, buoys, SocketFeeder(buoys, start_s, plan.speed, document["wall_start_s"]))
        for buoy in buoys:
            _terminate(buoy.process, timeout_s=15.0)
        return buoys
    finally:
        for proc in procs.values():
            _terminate(proc, timeout_s=15.0)
        for handle in outputs.values():
            handle.close()


def _feed_until_done(procs: dict, buoys: list[Buoy], feeder: SocketFeeder) -> None:
    try:
        while procs["hwsim"].poll() is None:
            for buoy in buoys:
                if buoy.process.poll() is not None:
                    raise FieldTestError(f"the {buoy.name} daemon exited with status {buoy.process.returncode};"
                                         f" see {buoy.run / 'onboard.log'}")
            feeder.step()
            time.sleep(0.01)
    finally:
        feeder.close()
        for buoy in buoys:
            buoy.lines_sent = feeder.sent[buoy.name]


def export_log(buoy: Buoy, kinds: str) -> list[dict]:
    logs = sorted((buoy.run / "log").glob("*.volog"))
    if not logs:
        raise FieldTestError(f"the {buoy.name} daemon wrote no log in {buoy.run / 'log'}; see {buoy.run / 'onboard.log'}")
    result = subprocess.run(_vo("log", "export", logs[-1], "--kind", kinds, "--format", "jsonl"), cwd=ROOT,
                            capture_output=True, text=True)
    if result.returncode != 0:
        raise FieldTestError(f"vo log export {logs[-1]} failed: {result.stderr.strip()[-300:]}")
    return [json.loads(line) for line in result.stdout.splitlines() if line.strip()]


def offline_replay(data: Path, profile: str, run: Path) -> dict:
    """`vo replay` on the same events, this profile, the vehicle's arrivals (exact1): {(event, seed): error_m} of the
    daemon's criterion. In-situ seeds exist only for the events whose field profile was this one."""
    out = run / "replay.csv"
    result = subprocess.run(_vo("replay", "--data", data, "--seeds", "gps,insitu", "--profiles", profile, "--arrivals", "exact1",
                                "--csv", out, "--quiet", "--json"), cwd=ROOT, capture_output=True, text=True)
    if result.returncode != 0:
        raise FieldTestError(f"vo replay failed: {result.stderr.strip()[-300:]}")
    criterion = field_criterion()
    with open(out, newline="") as handle:
        return {(int(r["event"]), r["seed"]): float(r["error_m"]) for r in csv.DictReader(handle) if r["criterion"] == criterion}


def field_criterion(path: Path = FIELD_CONFIG) -> str:
    """The daemon's ranging criterion, from the field file or its base chain."""
    raw = tomllib.loads(path.read_text())
    if "criterion" in raw.get("ranging", {}):
        return raw["ranging"]["criterion"]
    return field_criterion(path.parent / raw["base"]) if "base" in raw else "nbc"


# -- scoring --------------------------------------------------------------------------------------------------------


def _abs_stats(values) -> dict:
    a = np.abs(np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float))
    if a.size == 0:
        return {"n": 0, "median_m": None, "p90_m": None}
    return {"n": int(a.size), "median_m": round(float(np.median(a)), 3), "p90_m": round(float(np.percentile(a, 90)), 3)}


def match_ranges(name: str, rows: list[dict], records: list[dict], ids: dict) -> list[dict]:
    """Each recorded reception at this buoy (OWTT <= 4 s) with the daemon's range of it (None if it made none)."""
    data = [(r["kind"], r["data"]) for r in records]
    ranges = {}
    for kind, d in data:
        if kind == "range":
            ranges.setdefault(d["beacon"], []).append(d)
    matched = []
    for row in rows:
        if row["rx_node"].lower() != name or float(row["owtt_s"]) > MAX_OWTT_S:
            continue
        toa = _epoch(row["utc_time"])
        beacon = ids[row["tx_node"].lower()]
        got = min(ranges.get(beacon, []), key=lambda d: abs(d["t_s"] - toa), default=None)
        if got is not None and abs(got["t_s"] - toa) > MATCH_S:
            got = None
        matched.append({"event": int(row["event"]), "tx": row["tx_node"].lower(), "gps_range_m": float(row["gps_range_m"]),
                        "range": got, "error_m": None if got is None else got["range_m"] - float(row["gps_range_m"])})
    return matched


def score_link(matched: list[dict], offline: dict | None) -> dict:
    ranged = [m for m in matched if m["range"] is not None]
    out = {"receptions": len(matched), "ranges": len(ranged), "fallbacks": sum(bool(m["range"]["fallback"]) for m in ranged),
           "daemon": _abs_stats(m["error_m"] for m in ranged)}
    if offline is not None:
        out["offline_gps"] = _abs_stats(offline.get((m["event"], "gps")) for m in matched)
        out["offline_insitu"] = _abs_stats(offline.get((m["event"], "insitu")) for m in matched)
    return out


def score_buoy(buoy: Buoy, rows: list[dict], ids: dict, offline: dict | None) -> tuple[dict, list[dict]]:
    """The buoy's figures per link and over all, and its matched receptions."""
    records = export_log(buoy, "owtt,range,event,velocity")
    matched = match_ranges(buoy.name, rows, records, ids)
    refusals: dict = {}
    for r in records:
        if r["kind"] == "event" and r["data"].get("what") == "owtt_refused":
            reason = r["data"].get("reason", "?")
            refusals[reason] = refusals.get(reason, 0) + 1
    links = {tx: score_link([m for m in matched if m["tx"] == tx], offline) for tx in sorted({m["tx"] for m in matched})}
    total = score_link(matched, offline)
    total["owtts"] = sum(r["kind"] == "owtt" for r in records)
    total["ranges_logged"] = sum(r["kind"] == "range" for r in records)
    total["refusals"] = refusals
    total["velocities_used"] = sum(r["kind"] == "velocity" for r in records)
    total["socket_lines_sent"] = buoy.lines_sent
    return {"links": links, "all": total}, matched


def summarize(plan: Plan, buoys: list[Buoy], rows: list[dict], ids: dict, offline: dict | None) -> dict:
    per_buoy, everything = {}, []
    for buoy in buoys:
        per_buoy[buoy.name], matched = score_buoy(buoy, rows, ids, offline)
        everything += matched
    return {"plan": dict(vars(plan)), "receptions": len(rows),
            "first_utc": rows[0]["utc_time"], "last_utc": rows[-1]["utc_time"],
            "buoys": per_buoy, "all": score_link(everything, offline), "thesis": THESIS[plan.profile]}


def _cell(stats: dict | None) -> str:
    if not stats or stats["n"] == 0:
        return f"{'-':>15}"
    return f"{stats['median_m']:7.2f} {stats['p90_m']:7.2f}"


def format_summary(s: dict) -> str:
    p = s["plan"]
    lines = [f"vo fieldtest: ICEX20 record {s['first_utc']} .. {s['last_utc']} ({s['receptions']} receptions), profile"
             f" {p['profile']}, fixes {p['fixes']}, velocity {p['velocity']}, x{p['speed']:g}",
             "  |range error| against GPS, median and p90 (m); receptions with OWTT <= 4 s",
             f"  {'buoy':<7}{'link':<8}{'rx':>5}{'ranges':>7}{'fallb':>6}   {'daemon':^15}   {'offline GPS':^15}"
             f"   {'offline in situ':^15}"]
    for name, buoy in s["buoys"].items():
        for tx, link in list(buoy["links"].items()) + [("all", buoy["all"])]:
            lines.append(f"  {name:<7}{tx:<8}{link['receptions']:>5}{link['ranges']:>7}{link['fallbacks']:>6}   "
                         f"{_cell(link['daemon'])}   {_cell(link.get('offline_gps'))}   {_cell(link.get('offline_insitu'))}")
        a = buoy["all"]
        refused = ", ".join(f"{k} {v}" for k, v in sorted(a["refusals"].items())) or "none"
        lines.append(f"  {'':<7}{a['owtts']} OWTTs, {a['ranges_logged']} ranges logged; refused: {refused}")
    a = s["all"]
    lines.append(f"  {'all':<15}{a['receptions']:>5}{a['ranges']:>7}{a['fallbacks']:>6}   {_cell(a['daemon'])}   "
                 f"{_cell(a.get('offline_gps'))}   {_cell(a.get('offline_insitu'))}")
    t = s["thesis"]
    lines.append(f"  thesis, real time ({p['profile']}): Table 5.1 MBC median {t['table_5_1_mbc_realtime_m']:.2f} m;"
                 f" Table 5.2 NBC with the field's seeds {t['table_5_2_nbc_insitu_m']:.2f} m")
    return "\n".join(lines)


def _node_ids(document_path: Path) -> dict:
    """Node name -> modem id, from hwsim's port map (kept after it exits)."""
    document = json.loads(document_path.read_text())
    return {name: int(node["modem_id"]) for name, node in document["nodes"].items()}


def main(args) -> int:
    plan = Plan(nodes=BUOYS if args.node == "all" else (args.node,), profile=args.profile, fixes=args.fixes,
                velocity=args.velocity, speed=args.speed, events=args.events, until_utc=args.until,
                offline=not args.no_offline)
    say = (lambda *_: None) if args.json else (lambda text: print(text, file=sys.stderr, flush=True))
    run = Path(args.out).resolve() / "fieldtest-run"
    try:
        source = data_dir(args.data)
        rows = slice_record(read_record(source / EVENTS_FILE), plan.events, plan.until_utc)
        if not rows:
            raise FieldTestError("the slice of the record is empty (--events / --until)")
        _fresh(run)
        events_csv = write_data_folder(source, rows, run / "data")
        buoys = run_programs(plan, run, events_csv, rows, say)
        offline = offline_replay(run / "data", plan.profile, run) if plan.offline else None
        summary = summarize(plan, buoys, rows, _node_ids(run / "ports.kept.json"), offline)
    except (FieldTestError, OSError, KeyError, ValueError, subprocess.SubprocessError) as exc:
        print(f"vo fieldtest: error: {exc} (the programs' logs are in {run})", file=sys.stderr)
        return 1
    summary["run_dir"] = str(run)
    print(json.dumps(summary) if args.json else format_summary(summary))
    return 0


def _fresh(run: Path) -> None:
    shutil.rmtree(run, ignore_errors=True)
    run.mkdir(parents=True)
