"""`vo demo` end to end, shortened: the three programs on ptys, the update, the scoring, and the log replay of the run.

The full run (30 simulated minutes, README's first command) is what the closing notes quote; this one keeps the
suite's time: 14 simulated minutes at x15, the update sent at minute 6. "Before" is scored from 3 min after the first
fix (the filter needs three beacons: minute 2-3) to the update's arrival, "after" from 3 min after it: with the update
sent at minute 4 the update sometimes arrived (minute 5.5) before the before-window opened."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    run = subprocess.run([sys.executable, "-m", "vocli", "demo", "--minutes", "14", "--update-at", "6", "--speed", "15",
                          "--json", "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    return json.loads(run.stdout), out


def test_the_update_is_applied_and_every_travel_time_gets_a_range(demo):
    summary, out = demo
    assert summary["update"] == summary["update"] | {"applied": True, "acked": True, "sequence": 1, "result": "ACCEPTED"}
    assert summary["owtts"] >= 20 and summary["ranges_out"] == summary["owtts"]
    assert summary["velocities_in"] > 500  # 14 simulated minutes of 1 Hz dead reckoning, less the start-up
    assert (out / "demo_track.png").stat().st_size > 10_000


def test_the_fitted_ocean_ranges_better_than_the_baseline_and_navigates_inside_the_goal(demo):
    """On the twin the truth is not the operator's cast: the update must help, by whatever it comes out at (no
    sub-metre figure is owed any more: that was the frozen single cast fitting itself)."""
    summary, _ = demo
    before, after = summary["range_error_m"]["before"], summary["range_error_m"]["after"]
    assert before["n"] >= 3, f"no settled range before the update: {summary['range_error_m']}"
    assert after["n"] >= 10 and after["median"] < before["median"]
    assert summary["position_error_m"]["p95"] < 10.0
    assert summary["truth_ocean"]["kind"] == "twin" and summary["plan"]["cast"] == 5  # hours before the run, not the truth


def test_the_log_replays_to_the_same_ranges_and_positions(demo):
    _, out = demo
    log = next((out / "demo-run" / "log").glob("*.volog"))
    run = subprocess.run([sys.executable, "-m", "vocli", "log", "replay", str(log), "--json"], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    result = json.loads(run.stdout.splitlines()[-1])
    assert result["compared"] == result["ranges"] > 0 and result["identical"] == result["compared"]
    # Every fix the daemon logged is made again, at the same time and beacon, to the micrometre. (How many ranges come
    # before the filter's first fix depends on which beacons the start-up hears first: not the replay's business.)
    export = subprocess.run([sys.executable, "-m", "vocli", "log", "export", str(log), "--format", "jsonl", "--kind", "nav"],
                            cwd=ROOT, capture_output=True, text=True, timeout=300, check=True)
    logged_navs = sum(1 for line in export.stdout.splitlines() if line.strip())
    assert logged_navs >= 10 and result["navs_compared"] == result["navs"] == logged_navs
    assert result["max_position_difference_m"] < 1e-6
