"""The twin (hwsim/twin.py) and the re-simulation of the record (hwsim/resimulate.py): reproducible for a seed, every
event kept, a re-simulated file scored by `vo replay --events` as the record is."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hwsim.errors import ScenarioError
from hwsim.resimulate import RECORD_COLUMNS, TRUTH_COLUMNS, resimulate
from hwsim.scenario import load_scenario
from hwsim.twin import TwinSpec, cast_finestructure, parse_twin_spec
from onboard.fielddata import default_data_dir, read_ctd_casts, read_modem_events

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "firmware_configs" / "scenarios" / "icex20_demo.toml"


@pytest.fixture(scope="module")
def few_events(tmp_path_factory) -> Path:
    """40 consecutive events of the record (two links of experiment 1, under half an hour: few truth states)."""
    rows = list(csv.DictReader((default_data_dir() / "modem_events.csv").open()))
    path = tmp_path_factory.mktemp("twin") / "few.csv"
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=rows[0].keys())
        writer.writeheader()
        writer.writerows(rows[:40])
    return path


def test_twin_parameters_come_from_the_casts():
    """The scenario's internal-wave figures are what cast_finestructure says of the RBR casts."""
    spec = load_scenario(DEMO).twin
    fine = cast_finestructure(read_ctd_casts(default_data_dir() / "ctd_casts.csv"), (2, 3, 4, 5), bottom_m=270)
    assert spec.internal_wave_rms_mps == pytest.approx(fine["rms_mps"], abs=0.01)
    assert spec.internal_wave_vertical_wavelength_m == pytest.approx(fine["vertical_wavelength_m"], abs=1.0)


def test_twin_table_errors_name_the_key():
    with pytest.raises(ScenarioError, match="twin.state_step_s"):
        parse_twin_spec({"state_step_s": 0}, "x.toml")
    with pytest.raises(ScenarioError, match="unknown key"):
        parse_twin_spec({"no_such_knob": 1}, "x.toml")
    assert parse_twin_spec({"enabled": False}, "x.toml") is None
    assert isinstance(parse_twin_spec({}, "x.toml"), TwinSpec)


def test_resimulate_is_reproducible_and_keeps_every_event(few_events, tmp_path):
    scenario = load_scenario(DEMO)
    a, b, c = tmp_path / "a.csv", tmp_path / "b.csv", tmp_path / "c.csv"
    resimulate(scenario, few_events, a, default_data_dir(), seed=3)
    resimulate(scenario, few_events, b, default_data_dir(), seed=3)
    resimulate(scenario, few_events, c, default_data_dir(), seed=4)
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()
    rows = list(csv.DictReader(a.open()))
    assert list(rows[0].keys()) == list(RECORD_COLUMNS + TRUTH_COLUMNS)
    record = read_modem_events(few_events)
    assert [int(r["event"]) for r in rows] == [e.event for e in record]
    for row, event in zip(rows, record):
        assert (row["tx_node"], row["rx_node"], float(row["tx_depth_m"])) == (event.tx_node, event.rx_node, event.tx_depth_m)
        # The simulated OWTT is the truth's travel time plus the TOA error, at the record's 10 us resolution.
        assert float(row["owtt_s"]) == pytest.approx(float(row["true_owtt_s"]) + float(row["toa_error_s"]), abs=6e-6)
        # The GPS range carries the GPS error; the truth range does not.
        assert float(row["gps_range_m"]) - float(row["true_range_m"]) == pytest.approx(float(row["gps_range_error_m"]), abs=2e-3)
    owtt = np.array([float(r["owtt_s"]) for r in rows])
    field = np.array([e.owtt_s for e in record])
    assert np.all(np.abs(owtt - field) < 0.02)  # the same links at the same ranges: the twin's OWTTs are ICEX20's


def test_vo_replay_scores_a_resimulated_file(few_events, tmp_path):
    sim = tmp_path / "sim.csv"
    resimulate(load_scenario(DEMO), few_events, sim, default_data_dir(), seed=1)
    run = subprocess.run([sys.executable, "-m", "vocli", "replay", "--events", str(sim), "--arrivals", "exact", "--seeds", "gps",
                          "--json", "--quiet"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    import json

    rows = json.loads(run.stdout)
    assert {(r["profile"], r["criterion"]) for r in rows} == {(p, c) for p in ("baseline", "weighted", "hycom") for c in ("mbc", "nbc")}
    assert all(r["n"] == 40 for r in rows)
