"""`vo fieldtest` on a short slice of the ICEX20 record: hwsim's replay behind its start gate, a daemon on North's pty,
scored against GPS beside the offline replay. With the field schedule no reception is refused and every one ranges."""

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import vofieldtest

ROOT = Path(__file__).resolve().parents[1]


def test_a_short_slice_ranges_every_reception_at_north_and_matches_the_offline_replay(tmp_path):
    result = subprocess.run([sys.executable, "-m", "vocli", "fieldtest", "--node", "north", "--events", "40", "--fixes", "none",
                             "--velocity", "zero", "--speed", "200", "--out", str(tmp_path), "--json"],
                            cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads(result.stdout)
    north = summary["buoys"]["north"]["all"]
    assert summary["receptions"] == 40 and north["receptions"] == 17  # the slice's receptions at North
    assert north["ranges"] == north["receptions"] == north["owtts"] and north["refusals"] == {}
    assert set(summary["buoys"]["north"]["links"]) == {"camp", "east"}
    # The daemon's nearest-bounce ranges agree with the offline replay of the same events within a metre in median.
    daemon, offline = north["daemon"], north["offline_gps"]
    assert daemon["median_m"] < 10.0 and abs(daemon["median_m"] - offline["median_m"]) < 1.0
    assert summary["thesis"] == {"table_5_1_mbc_realtime_m": 11.40, "table_5_2_nbc_insitu_m": 2.42}
    # Zero velocities reached the daemon once a simulated second (the slice spans 8 simulated minutes).
    assert north["velocities_used"] > 400
    config = tomllib.loads((Path(summary["run_dir"]) / "north" / "vehicle.toml").read_text())
    assert config["navigation"]["velocity_source"] == "socket" and config["modem"]["nvram"]["SRC"] == 11
    assert [b["name"] for b in config["beacon"]] == ["camp", "south", "east", "west"]


def test_feed_lines_give_depths_before_receptions_and_fixes_at_each_event():
    rows = [{"utc_time": "2020-03-10T16:38:47.494Z", "owtt_s": "1.49478", "rx_node": "North", "tx_node": "East",
             "rx_depth_m": "30", "rx_x_m": "473.352", "rx_y_m": "1405.158", "tx_x_m": "1414.884", "tx_y_m": "-526.485"}]
    plan = vofieldtest.Plan(nodes=("north",), fixes="gps", velocity="none")
    tx_s = 1583858326.0
    lines = vofieldtest.feed_lines("north", rows, plan, tx_s - 30, tx_s + 30)
    assert [(t, json.loads(text)) for t, text in lines] == [
        (tx_s - 0.5, {"depth_m": 30.0}), (tx_s, {"t_s": tx_s, "x_m": 473.352, "y_m": 1405.158, "sigma_m": 1.0})]
    east = vofieldtest.feed_lines("east", rows, plan, tx_s - 30, tx_s + 30)
    assert [json.loads(text) for _, text in east] == [{"t_s": tx_s, "x_m": 1414.884, "y_m": -526.485, "sigma_m": 1.0}]
