"""`vo demo`: the whole system on the ICEX20 scenario, as on the ice: three programs joined by ptys, scored on truth.

It starts `vo hwsim` (the ICEX20 network; by default its truth is the twin of hwsim/twin.py: the ICEX20 casts varying
in time and range, internal waves, BELLHOP-compatible arrivals, GPS error and drift; `--truth cast N` keeps the old
frozen single cast, labelled as such), `vo onboard` on the vehicle's pty (on the EOF set's baseline profile) and, a
few simulated minutes in, `vo topside --script` on the topside pty, which fits the operator's cast (on the twin: the
last cast taken before the run, hours old, never the truth itself), ranks, chooses rank 1 and sends it with an
authentication tag. When the run ends it reads hwsim's truth file
and the daemon's log (through `vo log export`) and scores: ranges against the true ranges per beacon before and
after the update, the position error over time, the fallbacks, and the same for a vehicle that turns travel times
into ranges with a fixed 1440 m/s (`vo log replay --sound-speed 1440`). It imports none of the three programs, so a
bug in one cannot hide behind shared memory.
"""

from __future__ import annotations

import json
import math
import os
import secrets
import shutil
import signal
import subprocess
import sys
import time
import csv
import datetime as dt
import socket
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
SCENARIO = ROOT / "firmware_configs" / "scenarios" / "icex20_demo.toml"
VEHICLE = ROOT / "firmware_configs" / "vehicles" / "icex20.toml"
NAIVE_SPEED_MPS = 1440.0
TOPSIDE_SLOT, VEHICLE_SLOT = 5, 6  # the demo network's two non-beacon slots (see the scenario file)


def _vo(*args) -> list[str]:
    return [sys.executable, "-m", "vocli", *map(str, args)]


@dataclass
class DemoPlan:
    speed: float = 10.0  # simulated seconds per wall second (faster, and hwsim falls behind its clock while tracing)
    minutes: float = 30.0  # simulated run length
    update_at_min: float = 8.0  # when the operator sends the fitted weights
    cast: int | None = None  # the operator's CTD cast (None: the last one taken before the run starts)
    truth_cast: int | None = None  # None: the twin; N: the frozen single-cast truth of CTD cast N (the old inverse crime)
    operator_cast_age_h: float | None = None  # how old the operator's cast is at the start (the twin)
    converge_min: float = 3.0  # after the update, time allowed for navigation to settle before scoring "after"
    dead_reckoning: bool = True  # hwsim's simulated DVL/INS feeds the daemon's navigation socket


class DemoError(RuntimeError):
    pass


def _wait_for(path: Path, timeout_s: float, proc: subprocess.Popen, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not path.exists():
        if proc.poll() is not None:
            raise DemoError(f"{what} exited with status {proc.returncode} before writing {path.name}")
        if time.monotonic() > end:
            raise DemoError(f"{what} did not write {path} within {timeout_s:.0f} s")
        time.sleep(0.05)


AKDT_UTC_OFFSET_S = -8 * 3600.0  # the casts' local times (ctd_casts.csv) are AKDT


def _data_dir() -> Path:
    env = os.environ.get("VO_DATA_DIR")
    return Path(env) if env else ROOT / "onboard" / "data" / "icex20"


def cast_times_utc_s() -> dict[int, float]:
    """Each ICEX20 cast's time (POSIX s), from ctd_casts.csv (the demo imports no program: read here)."""
    times: dict[int, float] = {}
    with (_data_dir() / "ctd_casts.csv").open(newline="") as handle:
        for row in csv.DictReader(handle):
            number = int(float(row["cast"]))
            if number not in times:
                local = dt.datetime.fromisoformat(row["local_time_akt"]).replace(tzinfo=dt.timezone.utc)
                times[number] = local.timestamp() - AKDT_UTC_OFFSET_S
    return times


def scenario_start_utc_s() -> float:
    """The demo scenario's start (its own start_utc, else its base's)."""
    path = SCENARIO
    for _ in range(4):
        raw = tomllib.loads(path.read_text())
        if "start_utc" in raw:
            return dt.datetime.fromisoformat(str(raw["start_utc"]).replace("Z", "+00:00")).timestamp()
        path = path.parent / raw["base"]
    raise DemoError(f"{SCENARIO}: no start_utc")


def operator_cast(start_utc_s: float) -> tuple[int, float]:
    """The operator's cast on the twin: the last cast (of those reaching below the duct, 2-10) taken before the run,
    and its age at the start in hours."""
    before = {n: t for n, t in cast_times_utc_s().items() if t <= start_utc_s and n >= 2}
    if not before:
        raise DemoError("no ICEX20 cast was taken before the demo's start: give --cast N")
    number = max(before, key=before.get)
    return number, (start_utc_s - before[number]) / 3600.0


def _scenario_for(plan: DemoPlan, run: Path) -> Path:
    """The twin's scenario, or (--truth cast N) a variant of it with the frozen cast N and the twin off."""
    if plan.truth_cast is None:
        return SCENARIO
    path = run / "scenario_frozen.toml"
    path.write_text(f'# Written by vo demo --truth cast {plan.truth_cast}: the frozen single-cast truth.\n'
                    f'base = "{SCENARIO}"\nname = "icex20-demo-frozen-cast-{plan.truth_cast}"\n\n'
                    f'[ocean]\nctd_cast = {plan.truth_cast}\nbottom_depth_m = 2680.0\ninterpolation = "spline"\n\n'
                    '[twin]\nenabled = false\n')
    return path


class _Progress:
    """What the run is doing, once a simulated minute: the vehicle's travel times (hwsim's truth file) and ranges
    (the daemon's navigation socket, read as the autonomy would)."""

    def __init__(self, run: Path, log, start_s: float, speed: float, wall_start_s: float):
        self.run, self.log, self.start_s, self.speed, self.wall_start_s = run, log, start_s, speed, wall_start_s
        self.truth_offset, self.detected, self.ranges, self.navs = 0, 0, 0, 0
        self.errors: list[float] = []
        self.sock: socket.socket | None = None
        self.buffer = b""
        self.shown = -1

    def _read_truth(self) -> None:
        path = self.run / "truth.jsonl"
        if not path.exists():
            return
        with path.open("rb") as handle:
            handle.seek(self.truth_offset)
            data = handle.read()
        cut = data.rfind(b"\n") + 1
        self.truth_offset += cut
        for line in data[:cut].splitlines():
            if b"reception" not in line:
                continue
            try:
                record = json.loads(line)
            except ValueError:
                continue
            if (record.get("type"), record.get("rx_node"), record.get("kind"), record.get("fate")) == ("reception", "vehicle", "cycle_init", "detected"):
                self.detected += 1

    def _read_socket(self) -> None:
        if self.sock is None:
            path = self.run / "nav.sock"
            if not path.exists():
                return
            try:
                sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                sock.connect(str(path))
                sock.setblocking(False)
                self.sock = sock
            except OSError:
                return
        try:
            while True:
                chunk = self.sock.recv(65536)
                if not chunk:
                    break
                self.buffer += chunk
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            self.sock = None
        *lines, self.buffer = self.buffer.split(b"\n")
        for line in lines:
            try:
                record = json.loads(line)
            except ValueError:
                continue
            kind = record.get("type")
            self.ranges += kind == "range"
            self.navs += kind == "nav"

    def poll(self, note: str = "") -> None:
        minute = int((time.time() - self.wall_start_s) * self.speed / 60.0)
        if minute <= self.shown:
            return
        self.shown = minute
        self._read_truth()
        self._read_socket()
        self.log(f"  simulated minute {minute:>3}: {self.detected} packets detected at the vehicle (hwsim truth), {self.ranges} ranges,"
                 f" {self.navs} position fixes{note}")

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()


def _vehicle_config(run: Path, device: str, topside_id: int, scenario: dict) -> Path:
    """The sample vehicle configuration, with this run's device, folders, key, topside address and TDMA slot."""
    text = f"""# Written by vo demo: the sample vehicle file with this run's ports, folders and the demo network's schedule.
base = "{VEHICLE}"

[modem]
device = "{device}"
topside_id = {topside_id}
# hwsim runs {scenario["speed"]:g}x faster than the wall clock and the host answers $CADRQ in wall time: give the
# modem's data request timeout (simulated seconds) the same margin it has in the field.
nvram = {{ DTO = {max(2, math.ceil(2 * scenario["speed"] / 10))} }}

[environment]
vo_dir = "data"

[schedule]
cycle_s = {scenario["cycle_s"]}
slot_s = {scenario["slot_s"]}
epoch_s = {scenario["epoch_s"]}
own_slot = {scenario["vehicle_slot"]}

[paths]
state_dir = "{run / "state"}"
log_dir = "{run / "log"}"
key_file = "{run / "topside.key"}"
socket = "{run / "nav.sock"}"
status_socket = "{run / "status.sock"}"
"""
    path = run / "vehicle.toml"
    path.write_text(text)
    return path


def _write_private(path: Path, text: str) -> None:
    """A file only its owner may read (the daemon and the console refuse a key file others can read)."""
    path.unlink(missing_ok=True)
    with open(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600), "w") as handle:
        handle.write(text)


def _network(ports: dict) -> dict:
    """The demo network's TDMA schedule: slots from the scenario file (the demo imports no hwsim code), counted from
    the simulation's start (hwsim's ports.json)."""
    schedule = tomllib.loads(SCENARIO.read_text())["schedule"]
    return {"cycle_s": float(schedule["cycle_s"]), "slot_s": float(schedule["slot_s"]), "epoch_s": ports["start_s"],
            "vehicle_slot": VEHICLE_SLOT}


def _terminate(proc: subprocess.Popen | None, timeout_s: float = 10.0) -> None:
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def run_programs(plan: DemoPlan, run: Path, log=print) -> dict:
    """Start the three programs, send the update, wait for the end; returns the paths and the topside's output."""
    _write_private(run / "topside.key", secrets.token_hex(32) + "\n")
    duration_s = plan.minutes * 60.0
    procs = {}
    out = {name: open(run / f"{name}.log", "w") for name in ("hwsim", "onboard", "topside")}
    try:
        truth = (f"the twin (casts in time and range, internal waves, GPS error and drift); the operator fits cast {plan.cast}"
                 if plan.truth_cast is None else
                 f"CTD cast {plan.truth_cast}, frozen and range-independent (the operator fits cast {plan.cast}: an inverse crime if the same)")
        log(f"hwsim: ICEX20 network, truth = {truth}, x{plan.speed:g}, {plan.minutes:g} simulated min"
            + (", the vehicle's DVL/INS velocity on the daemon's navigation socket" if plan.dead_reckoning else ""))
        procs["hwsim"] = subprocess.Popen(
            _vo("hwsim", "--scenario", _scenario_for(plan, run), "--speed", plan.speed, "--duration", duration_s, "--run-dir", run / "hwsim",
                "--map", run / "ports.json", "--truth", run / "truth.jsonl",
                *(("--dead-reckoning", f"vehicle={run / 'nav.sock'}") if plan.dead_reckoning else ())),
            cwd=ROOT, stdout=out["hwsim"], stderr=subprocess.STDOUT)
        _wait_for(run / "ports.json", 120, procs["hwsim"], "vo hwsim")
        document = json.loads((run / "ports.json").read_text())
        (run / "ports.kept.json").write_text(json.dumps(document, indent=2))  # hwsim removes its map on exit
        vehicle, topside = document["nodes"]["vehicle"], document["nodes"]["topside"]
        network = _network(document) | {"speed": plan.speed}
        config = _vehicle_config(run, vehicle["link"], topside["modem_id"], network)
        log(f"onboard: daemon on {vehicle['link']} (baseline profile)")
        procs["onboard"] = subprocess.Popen(_vo("onboard", "--config", config), cwd=ROOT, stdout=out["onboard"],
                                            stderr=subprocess.STDOUT)
        # Simulation time = start_s + speed * (wall - wall_start_s) (hwsim's ports.json).
        update_wall = document["wall_start_s"] + plan.update_at_min * 60.0 / plan.speed
        meter = _Progress(run, log, document["start_s"], plan.speed, document["wall_start_s"])
        while time.time() < update_wall:
            _check_alive(procs)
            meter.poll()
            time.sleep(0.1)
        script = run / "operator.vo"
        script.write_text(f"cast {plan.cast}\nrank\nchoose 1\nsend\n")
        log(f"topside: cast {plan.cast} -> rank -> choose 1 -> send (authenticated), on {topside['link']}")
        topside_run = subprocess.run(
            _vo("topside", "--port", topside["link"], "--key", run / "topside.key",
                "--state-dir", run / "topside", "--out", run / "topside", "--modem-id", topside["modem_id"],
                "--vehicle", vehicle["modem_id"], "--ack-timeout", max(10.0, 4 * network["cycle_s"] / plan.speed),
                "--tx-slot", f"{network['cycle_s']},{network['slot_s']},{TOPSIDE_SLOT},{network['epoch_s']}",
                "--script", script, "--json", "--yes"),
            cwd=ROOT, capture_output=True, text=True, timeout=max(120.0, 600.0 / plan.speed))
        (run / "topside.json").write_text(topside_run.stdout)
        out["topside"].write(topside_run.stderr)
        if topside_run.returncode != 0:
            log(f"topside exited with status {topside_run.returncode}: {topside_run.stderr.strip()[-500:]}")
        answer = _topside_result(topside_run.stdout)
        log(f"topside: the update was {'accepted' if answer['applied'] else 'not accepted'} ({answer['result'] or 'no answer'})")
        while procs["hwsim"].poll() is None:
            _check_alive({k: v for k, v in procs.items() if k != "hwsim"})
            meter.poll()
            time.sleep(0.2)
        meter.poll()
        meter.close()
        _terminate(procs["onboard"])
        return {"topside_stdout": topside_run.stdout, "topside_status": topside_run.returncode}
    finally:
        for proc in procs.values():
            _terminate(proc)
        for f in out.values():
            f.close()


def _check_alive(procs: dict) -> None:
    for name, proc in procs.items():
        if proc.poll() is not None:
            raise DemoError(f"vo {name} exited early with status {proc.returncode}; see its log")


def _export(log_file: Path, kind: str, *extra) -> list[dict]:
    result = subprocess.run(_vo("log", "export", log_file, "--format", "jsonl", "--kind", kind, *extra), cwd=ROOT,
                            capture_output=True, text=True, check=True)
    return [json.loads(line) for line in result.stdout.splitlines() if line.strip()]


# -- scoring ----------------------------------------------------------------------------------------------------------


def read_truth(path: Path) -> dict:
    """hwsim's truth file: the vehicle track, and per transmission the true range to each receiver."""
    header, tracks, transmissions, receptions = None, {}, {}, {}
    with open(path, encoding="utf-8") as handle:
        for line in handle:
            try:
                record = json.loads(line)
            except ValueError:
                continue  # a torn last line
            kind = record.get("type")
            if kind == "header":
                header = record
            elif kind == "track":
                tracks.setdefault(record["node"], []).append((record["t_s"], record["x_m"], record["y_m"]))
            elif kind == "transmission":
                transmissions[record["id"]] = record
            elif kind == "reception":
                receptions[(record["tx_id"], record["rx_node"])] = record
    if header is None:
        raise DemoError(f"{path}: no header record: not a hwsim truth file")
    return {"header": header, "tracks": {k: np.array(v) for k, v in tracks.items()}, "transmissions": transmissions,
            "receptions": receptions}


def true_range(truth: dict, beacon_id: int, tx_utc_s: float, rx_node: str = "vehicle") -> float | None:
    """The horizontal range of the transmission beacon `beacon_id` made at its slot instant `tx_utc_s`."""
    for tx in truth["transmissions"].values():
        if tx["modem_id"] == beacon_id and abs(tx["t_s"] - tx_utc_s) < 0.5:
            reception = truth["receptions"].get((tx["id"], rx_node))
            return None if reception is None else reception["range_m"]
    return None


def true_position(truth: dict, t_s: float, node: str = "vehicle") -> tuple[float, float]:
    track = truth["tracks"][node]
    return float(np.interp(t_s, track[:, 0], track[:, 1])), float(np.interp(t_s, track[:, 0], track[:, 2]))


def _stats(values) -> dict:
    a = np.abs(np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float))
    if a.size == 0:
        return {"n": 0, "median": None, "p95": None}
    return {"n": int(a.size), "median": float(np.median(a)), "p95": float(np.percentile(a, 95))}


def score(truth: dict, ranges: list[dict], navs: list[dict], update_utc_s: float | None, settle_s: float) -> dict:
    """Errors against truth in two settled windows: from `settle_s` after the first fix to the update ("before"),
    and from `settle_s` after the update to the end ("after"), so that neither counts the filter's start-up."""
    names = {n["modem_id"]: n["name"] for n in truth["header"]["nodes"]}
    fixes = []
    for nav in navs:
        x, y = true_position(truth, nav["t_s"])
        fixes.append((nav["t_s"], math.hypot(nav["x_m"] - x, nav["y_m"] - y), nav["x_m"], nav["y_m"], nav["sigma_h_m"]))
    first_fix = fixes[0][0] if fixes else math.inf
    end = math.inf
    update = update_utc_s if update_utc_s is not None else end

    def window(t: float) -> str | None:
        if first_fix + settle_s <= t < update:
            return "before"
        if t >= update + settle_s:
            return "after"
        return None

    rows = []
    for r in ranges:
        truth_m = true_range(truth, r["beacon"], r["tx_utc_s"])
        rows.append({**r, "true_range_m": truth_m, "error_m": None if truth_m is None else r["range_m"] - truth_m,
                     "window": window(r["t_s"])})
    links = []
    for beacon in sorted({r["beacon"] for r in rows}):
        mine = [r for r in rows if r["beacon"] == beacon]
        before = _stats(r["error_m"] for r in mine if r["window"] == "before")
        after = _stats(r["error_m"] for r in mine if r["window"] == "after")
        links.append({"beacon": names.get(beacon, str(beacon)), "modem_id": beacon, "n": len(mine),
                      "n_before": before["n"], "n_after": after["n"],
                      "median_abs_error_m_before": before["median"], "median_abs_error_m_after": after["median"]})
    return {
        "rows": rows, "links": links, "fixes": fixes,
        "range_before": _stats(r["error_m"] for r in rows if r["window"] == "before"),
        "range_after": _stats(r["error_m"] for r in rows if r["window"] == "after"),
        "position_before": _stats(e for t, e, *_ in fixes if window(t) == "before"),
        "position_after": _stats(e for t, e, *_ in fixes if window(t) == "after"),
        "position_all": _stats(e for _, e, *_ in fixes),
    }


# -- the report -------------------------------------------------------------------------------------------------------


def _replay_naive(log_file: Path) -> tuple[list[dict], list[dict]]:
    """The same travel times turned into ranges with a fixed 1440 m/s and navigated: a vehicle without a Virtual Ocean."""
    result = subprocess.run(_vo("log", "replay", log_file, "--sound-speed", NAIVE_SPEED_MPS, "--jsonl"), cwd=ROOT,
                            capture_output=True, text=True)
    if result.returncode != 0:
        raise DemoError(f"vo log replay failed: {result.stderr.strip()[-500:]}")
    records = [json.loads(line) for line in result.stdout.splitlines() if line.strip()]
    return [r for r in records if r.get("kind") == "range"], [r for r in records if r.get("kind") == "nav"]


def _topside_result(stdout: str) -> dict:
    """What the console's `send` said, from its JSON lines: accepted or the rejection reason, and the sequence."""
    outcome = {"applied": False, "acked": False, "sequence": None, "result": None}
    for line in stdout.splitlines():
        try:
            obj = json.loads(line)
        except ValueError:
            continue
        if isinstance(obj, dict) and "sent" in obj and obj.get("message", "").startswith("Environment"):
            outcome["acked"] = obj.get("result") is not None
            outcome["result"] = obj.get("result")
            outcome["applied"] = obj.get("result") == "ACCEPTED"
            outcome["sequence"] = obj.get("sequence")
        elif isinstance(obj, dict) and obj.get("line") == "send" and "error" in obj:
            outcome["result"], outcome["sequence"] = obj["kind"], obj.get("sequence")
    return outcome


def summarize(plan: DemoPlan, truth: dict, daemon: dict, naive: dict, update: dict, counts: dict) -> dict:
    return {
        "update": {k: update[k] for k in ("applied", "acked", "sequence")} | {"result": update.get("result"),
                                                                             "utc_s": update.get("utc_s")},
        "owtts": counts["owtts"], "ranges_out": counts["ranges"], "fallbacks": counts["fallbacks"],
        "links": daemon["links"],
        "range_error_m": {"before": daemon["range_before"], "after": daemon["range_after"]},
        "position_error_m": {"p50": daemon["position_after"]["median"], "p95": daemon["position_after"]["p95"],
                             "n": daemon["position_after"]["n"], "before_update": daemon["position_before"]},
        "naive_1440": {"median_abs_range_error_m": naive["range_window"]["median"],
                       "position_error_m_p95": naive["position_window"]["p95"],
                       "position_error_m_p50": naive["position_window"]["median"]},
        "dead_reckoning": next((n.get("dead_reckoning") for n in truth["header"]["nodes"] if n["name"] == "vehicle"), None),
        "velocities_in": counts["velocities"],
        "plan": vars(plan),
        "truth_ocean": truth["header"].get("truth_ocean"),
    }


def _fmt(value, unit="m") -> str:
    return "   -  " if value is None else f"{value:6.2f} {unit}"


def _dead_reckoning_line(s: dict) -> str:
    dr = s["dead_reckoning"]
    if not dr:
        return "  navigation: acoustic ranges only (no dead reckoning)"
    return (f"  navigation: acoustic ranges + {s['velocities_in']} dead-reckoning velocities (simulated DVL/INS:"
            f" {dr['heading_bias_deg']:g} deg heading bias, {100 * dr['scale_error']:g} % scale, {dr['noise_mps']:g} m/s noise)")


def format_summary(s: dict) -> str:
    u = s["update"]
    plan = s["plan"]
    ocean = s.get("truth_ocean") or {}
    if ocean.get("kind") == "twin":
        truth = (f"the twin: casts {ocean['casts'][0]}-{ocean['casts'][-1]} in time, carried at {ocean['advection_speed_mps']:g} m/s"
                 f" (range-dependent), internal waves {ocean['internal_wave_rms_mps']:g} m/s rms, {ocean['arrivals']},"
                 f" GPS error {ocean['gps_sigma_m'][0]:g}/{ocean['gps_sigma_m'][1]:g} m (camp"
                 f" {ocean['camp_gps_sigma_m'][0]:g}/{ocean['camp_gps_sigma_m'][1]:g} m), element depths +-{ocean['depth_error_sigma_m']:g} m")
    else:
        truth = (f"CTD cast {ocean.get('cast', plan.get('truth_cast'))}, FROZEN and range-independent, traced by the vehicle's own"
                 " tracer (a self-consistent case: not a vehicle's error)")
    lines = [
        "Virtual Ocean demo: ICEX20 network in hwsim; the vehicle starts on the baseline profile",
        f"  truth: {truth}",
        f"  operator: fits CTD cast {plan['cast']}" + (f", taken {plan['operator_cast_age_h']:.1f} h before the run" if plan.get("operator_cast_age_h") is not None else ""),
        f"  update: {'applied' if u['applied'] else 'NOT applied'} ({u['result'] or 'no answer'}), sequence {u['sequence']}",
        f"  {s['owtts']} travel times -> {s['ranges_out']} ranges, {s['fallbacks']} fallbacks",
        _dead_reckoning_line(s),
        "",
        "  |range error| per beacon (median)      before update    after update",
    ]
    if ocean.get("kind") == "twin":  # the field's ~2 m is against GPS ranges; these are against the truth's ranges
        lines.insert(-1, "  (against the true range: no GPS error in it, unlike the field's ~2 m against GPS ranges;"
                         " README, the twin)")
    for link in s["links"]:
        lines.append(f"    {link['beacon']:<8} n={link['n']:<4}                  {_fmt(link['median_abs_error_m_before'])}"
                     f"        {_fmt(link['median_abs_error_m_after'])}")
    rb, ra = s["range_error_m"]["before"], s["range_error_m"]["after"]
    lines.append(f"    all                                {_fmt(rb['median'])}        {_fmt(ra['median'])}")
    pe, naive = s["position_error_m"], s["naive_1440"]
    lines += [
        "",
        f"  position error after the update and {s['plan']['converge_min']:g} min to settle: median {_fmt(pe['p50'])}, 95 % {_fmt(pe['p95'])}"
        f" ({pe['n']} fixes)",
        f"  position error before the update (baseline profile): median {_fmt(pe['before_update']['median'])},"
        f" 95 % {_fmt(pe['before_update']['p95'])}",
        f"  fixed 1440 m/s over the same window{' (same dead reckoning)' if s['dead_reckoning'] else ''}:"
        f" median |range error| {_fmt(naive['median_abs_range_error_m'])},"
        f" position 95 % {_fmt(naive['position_error_m_p95'])}",
    ]
    lines.append(f"  median |range error|: before the update {_fmt(rb['median'])}, after {_fmt(ra['median'])},"
                 f" fixed 1440 m/s {_fmt(naive['median_abs_range_error_m'])}")
    return "\n".join(lines)


def plot(path: Path, truth: dict, daemon: dict, naive: dict, update_utc_s: float | None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0 = truth["header"]["start_s"]
    fig, (ax_track, ax_err) = plt.subplots(1, 2, figsize=(13, 5.5))
    track = truth["tracks"]["vehicle"]
    ax_track.plot(track[:, 1], track[:, 2], color="#000000", lw=1.5, label="truth")
    for source, colour, label in ((naive, "#E69F00", "fixed 1440 m/s"), (daemon, "#0072B2", "Virtual Ocean")):
        if source["fixes"]:
            f = np.array([(x, y) for _, _, x, y, _ in source["fixes"]])
            ax_track.plot(f[:, 0], f[:, 1], ".", ms=3, color=colour, label=label)
    for node in truth["header"]["nodes"]:
        if "x_m" in node and node["role"] not in ("vehicle", "camp"):  # "camp": the topside modem, in the camp's hole
            ax_track.plot(node["x_m"], node["y_m"], "^", color="#009E73", ms=8)
            ax_track.annotate(node["name"], (node["x_m"], node["y_m"]), textcoords="offset points", xytext=(5, 5))
    ax_track.set(xlabel="east (m)", ylabel="north (m)", title="vehicle track", aspect="equal")
    ax_track.legend(loc="best")
    plotted = []
    for source, colour, label in ((naive, "#E69F00", "range error, 1440 m/s"), (daemon, "#0072B2", "range error, Virtual Ocean")):
        rows = [r for r in source["rows"] if r["error_m"] is not None]
        ax_err.plot([(r["t_s"] - t0) / 60 for r in rows], [r["error_m"] for r in rows], ".", ms=4, color=colour, label=label)
        plotted += [r["error_m"] for r in rows]
    for source, colour, label in ((naive, "#E69F00", "position error, 1440 m/s"), (daemon, "#CC79A7", "position error, Virtual Ocean")):
        if source["fixes"]:
            f = np.array([(t, e) for t, e, *_ in source["fixes"]])
            ax_err.plot((f[:, 0] - t0) / 60, f[:, 1], "-", lw=1, color=colour, label=label)
            plotted += list(f[:, 1])
    if update_utc_s is not None:
        ax_err.axvline((update_utc_s - t0) / 60, color="#555555", ls="--", label="update applied")
    ax_err.axhline(0, color="#999999", lw=0.5)
    ax_err.set(xlabel="simulated minutes", ylabel="error (m)", title="range and position errors against hwsim truth")
    # Wide enough for nearly every point (a rare blunder may fall outside), never narrower than +-10 m.
    limit = float(np.clip(1.2 * np.percentile(np.abs(plotted), 99), 10.0, 60.0)) if plotted else 60.0
    ax_err.set_ylim(-limit, limit)
    ax_err.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(args) -> int:
    truth_cast = None
    if args.truth and args.truth != ["twin"]:
        if len(args.truth) != 2 or args.truth[0] != "cast" or not args.truth[1].isdigit() or not 1 <= int(args.truth[1]) <= 10:
            print("vo demo: error: --truth must be 'twin' or 'cast N' (N = 1..10)", file=sys.stderr)
            return 2
        truth_cast = int(args.truth[1])
    cast, age_h = args.cast, None
    try:
        if cast is None and truth_cast is None:
            cast, age_h = operator_cast(scenario_start_utc_s())
        elif cast is None:
            cast = truth_cast
    except (DemoError, OSError, KeyError, ValueError) as exc:
        print(f"vo demo: error: {exc}", file=sys.stderr)
        return 2
    plan = DemoPlan(speed=args.speed, minutes=args.minutes, update_at_min=args.update_at, cast=cast, truth_cast=truth_cast,
                    dead_reckoning=not args.no_dead_reckoning)
    if age_h is not None:
        plan.operator_cast_age_h = round(age_h, 2)
    if not 0 < plan.update_at_min < plan.minutes:
        print("vo demo: error: --update-at must fall inside the run (0 < update-at < minutes)", file=sys.stderr)
        return 2
    out = Path(args.out).resolve()  # the vehicle file names paths that must not depend on its own folder
    out.mkdir(parents=True, exist_ok=True)
    run = out / "demo-run"
    shutil.rmtree(run, ignore_errors=True)
    run.mkdir(parents=True)
    say = (lambda *_: None) if args.json else (lambda text: print(text, file=sys.stderr, flush=True))
    try:
        programs = run_programs(plan, run, say)
        truth = read_truth(run / "truth.jsonl")
        logs = sorted((run / "log").glob("*.volog"))
        if not logs:
            raise DemoError(f"the daemon wrote no log in {run / 'log'}")
        records = _export(logs[-1], "owtt,range,nav,environment,velocity")
    except (DemoError, subprocess.SubprocessError, OSError, KeyError) as exc:
        print(f"vo demo: error: {exc} (the programs' logs are in {run})", file=sys.stderr)
        return 1
    data = [r.get("data", r) for r in records]
    kinds = [r.get("kind") for r in records]
    ranges = [d for k, d in zip(kinds, data) if k == "range"]
    navs = [d for k, d in zip(kinds, data) if k == "nav"]
    applied = [d for k, d in zip(kinds, data) if k == "environment" and d.get("changed")]
    update = _topside_result(programs["topside_stdout"])
    update["utc_s"] = applied[0]["t_s"] if applied else None
    update["applied"] = update["applied"] and bool(applied)
    settle_s = plan.converge_min * 60.0
    daemon = score(truth, ranges, navs, update["utc_s"], settle_s)
    naive_ranges, naive_navs = _replay_naive(logs[-1])
    naive = score(truth, naive_ranges, naive_navs, update["utc_s"], settle_s)
    naive["range_window"], naive["position_window"] = naive["range_after"], naive["position_after"]
    counts = {"owtts": sum(k == "owtt" for k in kinds), "ranges": len(ranges), "fallbacks": sum(bool(r["fallback"]) for r in ranges),
              "velocities": sum(k == "velocity" for k in kinds)}
    summary = summarize(plan, truth, daemon, naive, update, counts)
    figure = out / "demo_track.png"
    plot(figure, truth, daemon, naive, update["utc_s"])
    summary["figure"] = str(figure)
    summary["run_dir"] = str(run)
    if args.json:
        print(json.dumps(summary, indent=None))
    else:
        print(format_summary(summary))
        print(f"\n  figure: {figure}\n  logs, truth and the daemon's binary log: {run}")
    return 0
