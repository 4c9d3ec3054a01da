"""Fault stress of the vehicle daemon on hwsim: is every transmission inside its TDMA slot, every OWTT ranged, in time?

`vo hwsim` runs the demo network (firmware_configs/scenarios/icex20_demo.toml: five beacons in slots 0-4 of a 42 s
cycle, the topside modem in slot 5, the vehicle in slot 6) for --minutes of simulated time at --speed, its DVL/INS
velocity going to the daemon's navigation socket, and `vo onboard` runs as a process of its own on the vehicle's pty
(vodemo's vehicle file). Faults, all of which make modem lines reach the daemon late and in bursts:

- a port stall of the vehicle's pty (`hwsim --stall`, --stall-at/--stall-s simulated s): neither direction moves,
  then everything held comes at once;
- CPU starvation of the daemon: it is stopped (SIGSTOP) for U(--pause-min, --pause-max) wall seconds at random
  moments (on average every --pause-every s), then continued; what the modem said meanwhile arrives in one read;
- a CPU hog over the second half of the run: two busy-loop processes, on the 2 cores;
- an EnvironmentUpdate from the topside modem half way through, so the ray tables of every beacon depth change.

hwsim is the hardware: its threads get nice -10 where the OS permits (the bench says so), so that the hog delays
the daemon, not the simulated modems (a real modem has a processor of its own).

Printed, from hwsim's truth file and the daemon's log:
- the vehicle's transmissions and how many left or ended outside slot 6 (each listed), the longest gap between them;
- OWTTs in and ranges out (every OWTT must get exactly one), ranges that fell back on the budget;
- the serial-path OWTT -> range latency (the $CACST line that closed the reception, as the daemon logged it, to the
  range record; `bench_daemon.serial_paths`), p50 / p99 / max, idle and under the two busy loops; OWTTs whose path
  overlapped a SIGSTOP pause are counted apart (the daemon was not running);
- dead-reckoning velocities taken and refused, and the daemon's modem-clock counters.
Exit status 1 if any transmission was out of slot or any OWTT went unanswered.

Run: .venv/bin/vo warmup; .venv/bin/python bench/stress_daemon_faults.py [--minutes 60] [--speed 10] [--seed 1] [--keep]
(about 7 wall minutes at the defaults)
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import vodemo  # noqa: E402  (the demo network's vehicle file and schedule)
from bench_daemon import serial_paths  # noqa: E402
from stress_daemon_crash import KEY, DaemonProcess, Topside, start_hwsim  # noqa: E402

VEHICLE_SLOT = vodemo.VEHICLE_SLOT
TOPSIDE_SLOT = vodemo.TOPSIDE_SLOT
SET_ID = 0xF822094B  # eeof_itp_2013.nc, the vehicle's EOF set
UPDATE_WEIGHTS = (-6.112, 15.368, -1.441, 2.219, 0.138, -0.322, -1.994)  # the ICEX20 fit (README, `vo gvel`)
HWSIM_NICE = -10
BUSY_LOOP = "while True: pass"


def _renice(pid: int, niceness: int) -> bool:
    """Every thread of process `pid` to `niceness` (Linux nice is per thread); False where not permitted."""
    try:
        for task in Path(f"/proc/{pid}/task").iterdir():
            os.setpriority(os.PRIO_PROCESS, int(task.name), niceness)
    except (PermissionError, FileNotFoundError):
        return False
    return True


class Pauses(threading.Thread):
    """Stops and continues the daemon process at random moments: CPU starvation, lines piling up behind it."""

    def __init__(self, pid: int, rng: random.Random, every_s: float, low_s: float, high_s: float, until: float):
        super().__init__(daemon=True)
        self.pid, self.rng, self.every_s, self.low_s, self.high_s, self.until = pid, rng, every_s, low_s, high_s, until
        self.intervals: list[tuple[float, float]] = []  # monotonic (stop, continue)
        self.stop_flag = threading.Event()

    def run(self) -> None:
        while not self.stop_flag.wait(self.rng.expovariate(1.0 / self.every_s)):
            if time.monotonic() > self.until:
                return
            length = self.rng.uniform(self.low_s, self.high_s)
            began = time.monotonic()
            os.kill(self.pid, signal.SIGSTOP)
            self.stop_flag.wait(length)
            os.kill(self.pid, signal.SIGCONT)
            self.intervals.append((began, time.monotonic()))


class TopsideHost(threading.Thread):
    """The topside modem's host: polls its link all along, sends one EnvironmentUpdate when told."""

    def __init__(self, topside: Topside):
        super().__init__(daemon=True)
        self.topside, self.acks, self.outbox = topside, [], []
        self.stop_flag = threading.Event()

    def run(self) -> None:
        while not self.stop_flag.is_set():
            while self.outbox:
                self.topside.send(*self.outbox.pop(0))
            acks, _ = self.topside.poll(0.05)
            self.acks += acks


def _slot_check(transmissions: list[dict], epoch_s: float, cycle_s: float, slot_s: float) -> list[dict]:
    """The transmissions that begin before slot `VEHICLE_SLOT` opens or end after it closes (simulation time)."""
    opens = VEHICLE_SLOT * slot_s
    bad = []
    for tx in transmissions:
        phase = (tx["t_s"] - epoch_s) % cycle_s
        if not (opens - 1e-6 <= phase and phase + tx["duration_s"] <= opens + slot_s + 1e-6):
            bad.append({**tx, "phase_s": phase})
    return bad


def _percentiles(values: list[float]) -> str:
    if not values:
        return "none"
    ms = 1e3 * np.asarray(values)
    return (f"p50 {np.percentile(ms, 50):.1f} ms, p99 {np.percentile(ms, 99):.1f} ms, max {ms.max():.1f} ms"
            f" (n={len(ms)})")


def _export(log: Path, kinds: str) -> list[dict]:
    out = subprocess.run([sys.executable, "-m", "vocli", "log", "export", str(log), "--format", "jsonl", "--kind", kinds],
                         cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return [json.loads(line) for line in out.splitlines() if line.strip()]


def run(args, work: Path) -> dict:
    rng = random.Random(args.seed)
    duration_s = args.minutes * 60.0
    extra = ("--duration", duration_s, "--truth", work / "truth.jsonl", "--fault-nodes", "vehicle",
             "--stall", f"{args.stall_at * 60.0},{args.stall_s}", "--dead-reckoning", f"vehicle={work / 'nav.sock'}")
    hwsim, network = start_hwsim(vodemo.SCENARIO, args.speed, args.seed, work, extra)
    processes: list[subprocess.Popen] = [hwsim]
    figures: dict = {"hwsim_reniced": _renice(hwsim.pid, HWSIM_NICE)}
    try:
        ports = network.ports
        (work / "topside.key").write_text(KEY.hex())
        schedule = vodemo._network(ports) | {"speed": args.speed}
        config = vodemo._vehicle_config(work, ports["nodes"]["vehicle"]["link"], ports["nodes"]["topside"]["modem_id"],
                                        schedule)
        topside = TopsideHost(Topside(ports["nodes"]["topside"]["link"], network, TOPSIDE_SLOT, node="topside",
                                      epoch_s=schedule["epoch_s"]))
        topside.start()
        daemon = DaemonProcess(config, work / "onboard.log")
        wall_end = ports["wall_start_s"] + duration_s / args.speed
        mono_end = time.monotonic() + (wall_end - time.time())
        half = time.monotonic() + (wall_end - time.time()) / 2.0
        pauses = Pauses(daemon.process.pid, rng, args.pause_every, args.pause_min, args.pause_max, mono_end - 5.0)
        pauses.start()
        while time.monotonic() < half:
            time.sleep(0.2)
        topside.outbox.append(("EnvironmentUpdate", {
            "eof_set_id": SET_ID, "sequence": 1, "time": network.sim_now(),
            "weights": [{"index": i + 1, "weight": w} for i, w in enumerate(UPDATE_WEIGHTS)]}))
        load_began = time.monotonic()
        hogs = [subprocess.Popen([sys.executable, "-c", BUSY_LOOP]) for _ in range(2)]
        processes += hogs
        hwsim.wait()
        load_ended = time.monotonic()
        for hog in hogs:
            hog.kill()
        pauses.stop_flag.set()
        pauses.join(10)
        topside.stop_flag.set()
        topside.join(5)
        topside.topside.link.close()
        daemon.process.send_signal(signal.SIGCONT)
        daemon.process.terminate()
        daemon.process.wait(20)
        daemon._reader.join(5)
        figures |= {"epoch_s": schedule["epoch_s"], "cycle_s": network.cycle_s, "slot_s": network.slot_s,
                    "load": (load_began, load_ended), "pauses": pauses.intervals, "acks": topside.acks}
    finally:
        for process in processes:
            if process.poll() is None:
                process.kill()
    return figures


def report(work: Path, figures: dict) -> int:
    truth = [json.loads(line) for line in (work / "truth.jsonl").read_text().splitlines() if line.strip()]
    sent = [r for r in truth if r["type"] == "transmission" and r["node"] == "vehicle"]
    stalls = [r for r in truth if r["type"] == "event" and r["what"] in ("stall", "unstall")]
    bad = _slot_check(sent, figures["epoch_s"], figures["cycle_s"], figures["slot_s"])
    log = sorted((work / "log").glob("*.volog"))[-1]
    records = _export(log, "line_rx,owtt,range,event")
    owtts = {r["data"]["request"] for r in records if r["kind"] == "owtt"}
    ranges = [r for r in records if r["kind"] == "range"]
    unanswered = owtts - {r["data"]["request"] for r in ranges}
    budget = sum(1 for r in ranges if r["data"]["reason"] == "budget")
    health = next((r["data"]["health"] for r in reversed(records) if r["kind"] == "event"
                   and r["data"].get("what") == "stop"), {})
    load_began, load_ended = figures["load"]
    idle, load, paused = [], [], 0
    for path in serial_paths([r for r in records if r["kind"] in ("line_rx", "owtt", "range")]):
        begin, end = path["cst_mono_s"], path["range_mono_s"]
        if any(stop < end and begin < cont for stop, cont in figures["pauses"]):
            paused += 1
        elif load_began <= begin and end <= load_ended:
            load.append(end - begin)
        elif end < load_began:
            idle.append(end - begin)
    starts = sorted(tx["t_s"] for tx in sent if tx["kind"] in ("cycle_init", "data"))
    gap_s = max(np.diff(starts), default=float("nan")) if len(starts) > 1 else float("nan")
    daemon = health.get("daemon", {})
    print(f"hwsim: {figures['hwsim_reniced'] and f'nice {HWSIM_NICE}' or 'nice 0 (renice not permitted)'};"
          f" stalls {[(round(r['t_s'] - figures['epoch_s'], 1), r['what']) for r in stalls]} (s from the start);"
          f" SIGSTOP pauses of the daemon: {len(figures['pauses'])},"
          f" {sum(c - s for s, c in figures['pauses']):.1f} wall s in all")
    print(f"vehicle transmissions: {len(sent)}; out of slot {VEHICLE_SLOT}: {len(bad)};"
          f" longest gap between cycles {gap_s:.0f} s; Acks heard by topside: {figures['acks']}")
    for tx in bad[:10]:
        print(f"  OUT OF SLOT: {tx['kind']} at {tx['t_s'] - figures['epoch_s']:.2f} s (phase {tx['phase_s']:.2f} s of"
              f" the cycle, {tx['duration_s']:.2f} s long; the slot is {VEHICLE_SLOT * figures['slot_s']:g}-"
              f"{(VEHICLE_SLOT + 1) * figures['slot_s']:g} s)")
    print(f"OWTTs in {len(owtts)}, ranges out {len(ranges)}, unanswered {len(unanswered)}, budget fallbacks {budget}")
    print(f"OWTT -> range, idle: {_percentiles(idle)}")
    print(f"OWTT -> range, two busy loops: {_percentiles(load)}")
    print(f"OWTT -> range paths overlapping a SIGSTOP pause (not counted above): {paused}")
    print(f"velocities taken {daemon.get('velocities_in')}, refused {daemon.get('velocities_refused')};"
          f" VehicleStatus sent {daemon.get('status_sent')}; ranger {health.get('ranger')}")
    session = health.get("session", {})
    print("modem clock: " + ", ".join(f"{k} {v}" for k, v in session.items() if k.startswith(("clock_", "tx_"))))
    return 1 if bad or unanswered else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=60.0, help="simulated minutes")
    parser.add_argument("--speed", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--stall-at", type=float, default=12.0, help="simulated minute at which the vehicle's port stalls")
    parser.add_argument("--stall-s", type=float, default=40.0, help="simulated seconds the stall lasts")
    parser.add_argument("--pause-every", type=float, default=25.0, help="mean wall s between SIGSTOP pauses")
    parser.add_argument("--pause-min", type=float, default=0.2, help="shortest pause, wall s")
    parser.add_argument("--pause-max", type=float, default=2.0, help="longest pause, wall s")
    parser.add_argument("--keep", action="store_true", help="keep the work folder (logs, truth)")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="vo-stress-faults-"))
    try:
        figures = run(args, work)
        return report(work, figures)
    finally:
        if args.keep:
            print(f"work folder kept: {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
