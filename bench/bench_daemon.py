"""Benchmark the vehicle daemon as a process on hwsim's vehicle pty (the demo network, baseline profile).

Prints:
- cold start with a warm numba cache: process start -> "daemon started" (config, VO files, state, the ocean's
  medium) and -> modem Ready;
- OWTT-in to range-out latency through the serial path: the $CACST line that closes a beacon's reception (as the
  daemon's log recorded it coming in) -> the range record, median and p99;
- the ranger's own per-OWTT latency (warm, cached ray tables), median and p99;
- the daemon's resident memory: after its imports alone (a separate process importing what `vo onboard` imports),
  at "daemon started" (the ray tables come with the first OWTTs), and at the end: the peak (VmHWM), the split of
  what is resident then into anonymous memory and file-backed pages (shared libraries, chiefly llvmlite's: how many
  of those count depends on the kernel, so compare the anonymous part across machines), and the SciPy subpackages
  the daemon has mapped (numba's BLAS probe loads scipy.linalg when SciPy is installed).

The daemon runs as the vehicle installs it (`pip install virtual-ocean`, no topside extra, so no SciPy): in a venv
of its own, `--vehicle-venv` (default .venv-vehicle, created on first use with an editable install of this
checkout, which shares the source and its numba cache). `--vehicle-venv ''` runs it in this interpreter instead
(with SciPy installed beside it, numba's BLAS probe maps scipy.linalg: about 17 MB more).

Usage: .venv/bin/vo warmup; .venv/bin/python bench/bench_daemon.py [--minutes 6] [--speed 10] [--vehicle-venv DIR]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import vodemo  # noqa: E402  (the demo's helpers: the vehicle file for a run, the network's schedule)


# The daemon must reach modem Ready within this (wall clock); otherwise the run is void, not a hang.
READY_TIMEOUT_S = 120.0
# What `vo onboard` imports before it starts the daemon (onboard/daemon/cli.py: _cmd_onboard), measured in a process of its own.
_IMPORTS_ONLY = """
import sys, vocli, onboard.daemon.cli
import onboard.daemon.app, onboard.daemon.config, onboard.daemon.jsonlog
status = dict(line.split(":", 1) for line in open("/proc/self/status"))
# numba imports the scipy package itself to check its version (scipy.version, private modules): not counted.
scipy = sorted(m for m in sys.modules if m.count(".") == 1 and m.startswith("scipy.") and m[6] != "_"
               and m != "scipy.version")
print(int(status["VmRSS"].split()[0]), ",".join(scipy))
"""


def _vo(*args, python: str = sys.executable):
    return [python, "-m", "vocli", *map(str, args)]


def _vehicle_python(venv: Path) -> str:
    """The interpreter of a venv holding the vehicle's install of this checkout (created once, then reused)."""
    python = venv / "bin" / "python"
    if not python.exists():
        print(f"bench_daemon: creating the vehicle install in {venv} (once)", file=sys.stderr)
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "--quiet", "-e", str(ROOT)], check=True)
    subprocess.run(_vo("warmup", python=str(python)), cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    return str(python)


def _status_kb(pid: int) -> dict[str, int]:
    """The kB figures of /proc/PID/status (VmRSS, VmHWM, RssAnon, RssFile, ...)."""
    lines = Path(f"/proc/{pid}/status").read_text().splitlines()
    return {k: int(v.split()[0]) for k, v in (line.split(":", 1) for line in lines) if v.strip().endswith("kB")}


def _scipy_mapped(pid: int) -> str:
    """The SciPy subpackages whose extension modules the process has mapped (numba probes scipy.linalg for BLAS)."""
    parts = {Path(line.split()[-1]).parts for line in Path(f"/proc/{pid}/maps").read_text().splitlines()
             if "/scipy/" in line}
    names = {p[p.index("scipy") + 1] for p in parts if "scipy" in p[:-1] and p.index("scipy") + 2 < len(p)}
    return ",".join(sorted(n for n in names if not n.startswith((".", "_")))) or "none"


def _imports_rss(python: str) -> tuple[float, str]:
    """RSS (MB) of a process that has done the daemon's imports, and the public SciPy modules they loaded."""
    out = subprocess.run([python, "-c", _IMPORTS_ONLY], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout.split()
    return int(out[0]) / 1024, out[1] if len(out) > 1 else ""


def serial_paths(records: list[dict]) -> list[dict]:
    """Per range of a daemon log (`vo log export --kind line_rx,owtt,range`, in order): the monotonic time of the
    $CACST line that closed its beacon's reception (`cst_mono_s`), of the range record (`range_mono_s`), the ranger's
    own latency and the fallback reason. The serial-path latency is the difference of the first two."""
    last_cst = None
    closing: dict[int, float] = {}
    paths = []
    for r in records:
        if r["kind"] == "line_rx" and r["data"]["line"].startswith("$CACST"):
            last_cst = r["mono_s"]
        elif r["kind"] == "owtt" and last_cst is not None:
            closing[r["data"]["request"]] = last_cst
        elif r["kind"] == "range" and r["data"]["request"] in closing:
            paths.append({"request": r["data"]["request"], "cst_mono_s": closing[r["data"]["request"]],
                          "range_mono_s": r["mono_s"], "ranger_latency_s": r["data"]["latency_s"],
                          "reason": r["data"]["reason"]})
    return paths


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=6.0, help="simulated minutes")
    parser.add_argument("--speed", type=float, default=10.0)
    parser.add_argument("--vehicle-venv", default=str(ROOT / ".venv-vehicle"),
                        help="venv of the vehicle's install the daemon runs in ('' = this interpreter)")
    args = parser.parse_args()
    python = _vehicle_python(Path(args.vehicle_venv)) if args.vehicle_venv else sys.executable
    imports_mb, imports_scipy = _imports_rss(python)
    run = Path(tempfile.mkdtemp(prefix="vo-bench-daemon-"))
    hwsim = daemon = None
    try:
        hwsim = subprocess.Popen(_vo("hwsim", "--scenario", vodemo.SCENARIO, "--speed", args.speed, "--duration",
                                     args.minutes * 60, "--run-dir", run / "hwsim", "--map", run / "ports.json"),
                                 cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
        while not (run / "ports.json").exists():
            time.sleep(0.05)
        ports = json.loads((run / "ports.json").read_text())
        vodemo._write_private(run / "topside.key", "00" * 32)
        network = vodemo._network(ports) | {"speed": args.speed}
        config = vodemo._vehicle_config(run, ports["nodes"]["vehicle"]["link"], ports["nodes"]["topside"]["modem_id"],
                                        network)
        started = time.monotonic()
        daemon = subprocess.Popen(_vo("onboard", "--config", config, python=python), cwd=ROOT, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, text=True)
        start_s = ready_s = None
        watchdog = threading.Timer(READY_TIMEOUT_S, daemon.kill)  # its stderr then ends, and so does the loop
        watchdog.start()
        for line in daemon.stderr:
            event = json.loads(line).get("event") if line.startswith("{") else None
            if event == "start" and start_s is None:
                start_s = time.monotonic() - started
                started_kb = _status_kb(daemon.pid)["VmRSS"]
            if event == "link_ready":
                ready_s = time.monotonic() - started
                break
        watchdog.cancel()
        if ready_s is None or start_s is None:
            print(f"bench_daemon: the daemon did not start and reach modem Ready within {READY_TIMEOUT_S:.0f} s;"
                  f" its log and hwsim's are kept in {run} (a cold numba cache? run `vo warmup` first)", file=sys.stderr)
            return 1
        # Keep reading its log, or a full pipe would block the daemon's loop in a long run.
        threading.Thread(target=lambda: [None for _ in daemon.stderr], daemon=True).start()
        hwsim.wait()
        status = _status_kb(daemon.pid)
        scipy_at_end = _scipy_mapped(daemon.pid)
        daemon.terminate()
        daemon.wait(10)
        log = sorted((run / "log").glob("*.volog"))[-1]
        exported = subprocess.run(_vo("log", "export", log, "--format", "jsonl", "--kind", "line_rx,owtt,range"),
                                  cwd=ROOT, capture_output=True, text=True, check=True).stdout
    finally:
        for proc in (daemon, hwsim):
            if proc is not None and proc.poll() is None:
                proc.kill()
    paths = serial_paths([json.loads(line) for line in exported.splitlines()])
    serial = [p["range_mono_s"] - p["cst_mono_s"] for p in paths]
    ranger = [p["ranger_latency_s"] for p in paths]
    shutil.rmtree(run, ignore_errors=True)
    ms = lambda a, q: 1e3 * float(np.percentile(a, q))  # noqa: E731
    print(f"the daemon ran in {python} ({'the vehicle install' if args.vehicle_venv else 'this interpreter'})")
    print(f"daemon cold start (warm numba cache): started {start_s:.2f} s, modem ready {ready_s:.2f} s")
    print(f"OWTT in ($CACST line) -> range out, {len(serial)} ranges: median {ms(serial, 50):.1f} ms, p99 {ms(serial, 99):.1f} ms")
    print(f"ranger per OWTT (warm ray tables): median {ms(ranger, 50):.2f} ms, p99 {ms(ranger, 99):.2f} ms")
    print(f"daemon RSS after its imports alone: {imports_mb:.0f} MB"
          f" (SciPy subpackages: {imports_scipy or 'none'}); at 'daemon started' (VO files, medium):"
          f" {started_kb / 1024:.0f} MB")
    print(f"daemon peak RSS: {status['VmHWM'] / 1024:.0f} MB (at the end {status['VmRSS'] / 1024:.0f} MB:"
          f" anonymous {status['RssAnon'] / 1024:.0f} MB, file-backed {status['RssFile'] / 1024:.0f} MB;"
          f" SciPy subpackages mapped: {scipy_at_end})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
