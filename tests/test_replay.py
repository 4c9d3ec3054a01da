"""The yardstick: the published ICEX20 results, replayed over every real event in the three arrivals settings (a few
minutes on 2 cores), and the vehicle's choice among them."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from topside.replay import (compare_modes, icex20_oceans, load_events, modes_of, paired_median_difference, run_replay,
                            summarize, vehicle_mode)


@pytest.fixture(scope="module")
def stats(data_dir):
    events = load_events(data_dir)
    results = run_replay(events, icex20_oceans(data_dir), workers=os.cpu_count() or 2, arrivals="all")
    table = {(r["arrivals"], r["seed"], r["profile"], r["criterion"]): r for r in summarize(results)}
    return table, results


# Table 5.3 of the thesis: median |range error| (m) with q_hat = GPS range.
THESIS_GPS = {("baseline", "mbc"): 10.30, ("baseline", "nbc"): 2.27, ("weighted", "mbc"): 13.28,
              ("weighted", "nbc"): 2.12, ("hycom", "mbc"): 6.41, ("hycom", "nbc"): 4.61}


def test_bellhop_arrivals_land_on_the_published_medians(stats):
    table, _ = stats
    for (profile, criterion), thesis in THESIS_GPS.items():
        row = table[("bellhop", "gps", profile, criterion)]
        assert row["n"] == 1294
        # Within GPS noise of the published numbers (the thesis used 1283 of these 1294 events).
        assert abs(row["median"] - thesis) <= (0.15 if criterion == "nbc" else 0.3), (profile, criterion)


@pytest.mark.parametrize("mode", ["exact", "exact1"])
def test_exact_arrivals_meet_the_published_yardstick(stats, mode):
    table, _ = stats
    assert table[(mode, "gps", "weighted", "nbc")]["median"] <= 2.3
    assert table[(mode, "gps", "baseline", "nbc")]["median"] <= 2.5
    assert table[(mode, "gps", "hycom", "nbc")]["median"] <= 5.0
    for profile in ("weighted", "baseline", "hycom"):
        assert abs(table[(mode, "gps", profile, "mbc")]["median"] - THESIS_GPS[(profile, "mbc")]) <= 1.5, profile


@pytest.mark.parametrize("mode", ["bellhop", "exact", "exact1"])
def test_insitu_seed_meets_the_published_yardstick(stats, mode):
    table, _ = stats
    assert table[(mode, "insitu", "baseline", "nbc")]["n"] == 243
    assert table[(mode, "insitu", "weighted", "nbc")]["n"] == 568
    assert table[(mode, "insitu", "baseline", "nbc")]["median"] <= 1.7
    assert table[(mode, "insitu", "weighted", "nbc")]["median"] <= 2.6


@pytest.mark.parametrize("mode", ["bellhop", "exact", "exact1"])
def test_the_ten_anomaly_events_are_fixed_by_nbc(stats, mode):
    _, results = stats
    anomaly = [r for r in results if (r.arrivals, r.seed, r.profile, r.tx_node, r.rx_node)
               == (mode, "gps", "weighted", "South", "North") and r.tx_depth_m == 30.0 and r.rx_depth_m == 30.0]
    nbc = [r for r in anomaly if r.criterion == "nbc"]
    mbc = [r for r in anomaly if r.criterion == "mbc"]
    assert len(nbc) == 10
    assert max(abs(r.error_m) for r in nbc) < 3.0
    assert all(r.bounces == 4 for r in nbc)
    # The field method's failure is reproduced: MBC falls back to a class with a ~750 m/s group velocity (BELLHOP's
    # 750.7-751.1 m/s; the exact rays' class mean moves with the beam terms, to 754.2 m/s with exact1's).
    assert all(abs(r.error_m) > 1000.0 and abs(r.gvel_mps - 750.9) < 4.0 for r in mbc)


def test_cli_json_and_csv_on_a_few_events(data_dir, tmp_path):
    out_csv = tmp_path / "events.csv"
    completed = subprocess.run(
        [sys.executable, "-m", "vocli", "replay", "--limit", "5", "--json", "--quiet", "--csv", str(out_csv),
         "--data", str(data_dir)],
        capture_output=True, text=True, check=True,
    )
    rows = json.loads(completed.stdout)
    keys = {"arrivals", "seed", "profile", "criterion", "n", "min", "p25", "median", "p75", "p90", "max", "mean", "std"}
    assert rows and all(set(r) == keys for r in rows)
    assert {r["seed"] for r in rows} <= {"gps", "insitu"}
    lines = out_csv.read_text().splitlines()
    assert lines[0].startswith("event,seed,profile,criterion,q_hat_m,bounces,gvel_mps,range_m,error_m,mean_delay_0")
    assert lines[0].endswith(",arrivals")
    seeds = [line.split(",")[1] for line in lines[1:]]
    insitu_events = sum(1 for e in load_events(data_dir)[:5] if e.insitu_range_m is not None)
    # Every arrivals setting by default, side by side: each estimate three times.
    assert seeds.count("gps") == 5 * 3 * 2 * 3
    assert seeds.count("insitu") == 2 * insitu_events * 3
    assert {line.rsplit(",", 1)[1] for line in lines[1:]} == {"bellhop", "exact", "exact1"}
    assert {r["arrivals"] for r in rows} == {"bellhop", "exact", "exact1"}


def test_onboard_commands_do_not_import_topside_or_plotting(tmp_path, data_dir):
    code = (
        "import sys, vocli\n"
        f"vocli.main(['gvel', '--vo', r'{data_dir / 'eeof_itp_2013.nc'}', '--source-depth', '30', '--receiver-depth',"
        " '30', '--seed-range', '2000', '--owtt', '1.39', '--rays', '200'])\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('topside', 'hwsim', 'matplotlib', 'prompt_toolkit')]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)


def test_the_vehicle_setting_is_chosen_on_the_in_situ_seeds(stats):
    """The vehicle's arrivals setting (GroupVelocityConfig's default) is the exact-ray setting with the lower NBC
    median on the in situ seeds over all their events: a vehicle's seed is its own extrapolated range, never GPS."""
    table, results = stats
    vehicle = vehicle_mode()
    assert vehicle in ("exact", "exact1")
    other = "exact" if vehicle == "exact1" else "exact1"
    comparison = compare_modes(results, vehicle, other, "insitu", resamples=2000)["criteria"]["nbc"]
    assert comparison["all"]["n"] == 243 + 568
    assert comparison["all"]["difference_m"] < 0.0
    for profile in ("baseline", "weighted"):
        assert table[(vehicle, "insitu", profile, "nbc")]["median"] < table[(other, "insitu", profile, "nbc")]["median"]


def test_paired_bootstrap_interval_covers_a_known_shift():
    rng = np.random.default_rng(1)
    b = rng.normal(0.0, 2.0, 800)
    a = 0.5 * b  # every |error| halved: the medians differ by half of median |b|
    d = paired_median_difference(a, b, resamples=2000)
    assert d["n"] == 800 and d["low_m"] <= d["difference_m"] <= d["high_m"] < 0.0
    assert d["difference_m"] == pytest.approx(-0.5 * np.median(np.abs(b)))
    assert d["a_better_fraction"] == 1.0
    # Reproducible: the same seed gives the same interval.
    assert paired_median_difference(a, b, resamples=2000) == d


def test_arrivals_names_and_comparisons_on_the_command_line(data_dir):
    assert modes_of("both") == ("bellhop", "exact")
    assert modes_of("exact1,exact") == ("exact", "exact1")
    assert modes_of(["all"]) == ("bellhop", "exact", "exact1")
    with pytest.raises(ValueError, match="arrivals must be among"):
        modes_of("exact2")
    completed = subprocess.run(
        [sys.executable, "-m", "vocli", "replay", "--limit", "8", "--quiet", "--arrivals", "exact,exact1",
         "--compare", "exact1,exact", "--bootstrap", "200", "--data", str(data_dir)],
        capture_output=True, text=True, check=True)
    assert "exact1 against exact, insitu seed" in completed.stdout
    assert "exact1 against exact, gps seed" in completed.stdout
    assert "NBC per receiving buoy" in completed.stdout
    refused = subprocess.run([sys.executable, "-m", "vocli", "replay", "--limit", "1", "--arrivals", "exact",
                              "--compare", "exact1,exact"], capture_output=True, text=True)
    assert refused.returncode == 2 and "--compare wants two different settings" in refused.stderr


def test_cli_refuses_unknown_seeds_and_profiles(data_dir):
    completed = subprocess.run([sys.executable, "-m", "vocli", "replay", "--profiles", "weighted,levitus", "--limit", "1"],
                               capture_output=True, text=True)
    assert completed.returncode == 2 and "unknown profiles ['levitus']" in completed.stderr
