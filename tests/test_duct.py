"""`vo duct`: kappa and Duda's P on analytic triangular ducts, and the checks on the shared ICEX16 and ICEX20 data."""

import json

import numpy as np
import pytest

from topside.eof.duct import DuctConfig, analyse_profiles, duct_metrics, kappa_class, summarise
from topside.eof import open_source
from vocli import main


def triangle(z, z_knee=50.0, z_min=120.0, z_bottom=220.0, c_knee=1446.0, dc=5.0):
    """Mixed layer rising to the knee, a triangular duct down to c_knee - dc, back to c_knee at z_bottom, then up."""
    c = np.where(z <= z_knee, c_knee - 12.0 * (z_knee - z) / z_knee, 0.0)
    down = (z > z_knee) & (z <= z_min)
    c = np.where(down, c_knee - dc * (z - z_knee) / (z_min - z_knee), c)
    up = z > z_min
    c = np.where(up, c_knee - dc + dc * (z - z_min) / (z_bottom - z_min), c)
    return c


def test_triangular_duct_has_closed_form_kappa_and_p():
    z = np.arange(0.0, 501.0, 1.0)
    r = duct_metrics(z, triangle(z))
    assert r.status == "duct"
    assert r.knee_depth_m == 50.0 and r.knee_c_mps == pytest.approx(1446.0)
    assert r.bottom_depth_m == pytest.approx(220.0)
    assert r.min_depth_m == 120.0 and r.min_c_mps == pytest.approx(1441.0)
    # kappa is the triangle's area, 0.5 * dc * (z_bottom - z_knee); P is dc * (z_bottom - z_knee).
    assert r.kappa_m2ps == pytest.approx(0.5 * 5.0 * 170.0, rel=1e-9)
    assert r.duda_p_m2ps == pytest.approx(5.0 * 170.0, rel=1e-9)


def test_the_bottom_crossing_is_interpolated_between_grid_points():
    z = np.arange(0.0, 501.0, 1.0)
    r = duct_metrics(z, triangle(z, z_knee=48.0, z_min=131.0, z_bottom=207.4, dc=3.0))
    assert r.bottom_depth_m == pytest.approx(207.4, abs=1e-9)
    assert r.kappa_m2ps == pytest.approx(0.5 * 3.0 * (207.4 - 48.0), rel=1e-9)
    assert r.duda_p_m2ps == pytest.approx(3.0 * (207.4 - 48.0), rel=1e-9)


def test_dense_irregular_samples_give_the_closed_forms_to_the_knee_bin_smoothing():
    rng = np.random.default_rng(1)
    z = np.sort(np.concatenate([[0.0, 600.0], rng.uniform(0, 600, 3000)]))  # XCTD-like: 5 samples per metre
    r = duct_metrics(z, triangle(z, z_knee=48.0, z_min=131.0, z_bottom=207.4, dc=3.0))
    # The 1 m bins average the samples around the sharp knee, lowering c_knee by about slope * bin / 4
    # (0.25 (m/s)/m * 0.25 m): the bottom then comes ~1.6 m early on the 0.039 (m/s)/m slope. Real knees are round.
    assert r.knee_c_mps == pytest.approx(1446.0, abs=0.1)
    assert r.bottom_depth_m == pytest.approx(207.4, abs=2.5)
    assert r.kappa_m2ps == pytest.approx(0.5 * 3.0 * (207.4 - 48.0), rel=0.06)
    assert r.duda_p_m2ps == pytest.approx(3.0 * (207.4 - 48.0), rel=0.03)


def test_the_largest_of_two_ducts_is_kept_and_weak_bumps_are_no_knee():
    z = np.arange(0.0, 601.0, 1.0)
    small = triangle(z, z_knee=30.0, z_min=40.0, z_bottom=60.0, dc=1.0)
    big = triangle(z, z_knee=80.0, z_min=150.0, z_bottom=260.0, c_knee=1450.0, dc=6.0)
    c = np.where(z < 70.0, small, big)
    r = duct_metrics(z, c)
    assert r.knee_depth_m == 80.0 and r.kappa_m2ps == pytest.approx(0.5 * 6.0 * 180.0, rel=1e-6)
    gentle = triangle(z, dc=0.2) + 0.0
    assert duct_metrics(z, np.maximum.accumulate(gentle)).status == "no_knee"  # monotonic: no local maximum
    open_duct = np.where(z > 120.0, 1441.0, triangle(z))  # c never recovers to the knee value
    assert duct_metrics(z, open_duct).status == "no_bottom"
    assert duct_metrics(z[z < 200], triangle(z[z < 200])).status == "insufficient_coverage"


def test_kappa_classes_are_bands_of_the_weak_duct_threshold():
    assert [kappa_class(v) for v in (0.0, 89.9, 90.0, 359.0, 700.0, 5000.0)] == ["0-90", "0-90", "90-180", "270-360", "360-720", ">720"]


def test_icex16_itp_profile_shows_a_duct_and_woa09_and_hycom_do_not(data_dir):
    results, _, _ = analyse_profiles(open_source(data_dir / "icex16_profiles.csv").read_all())
    by_source = {r.profile_id: r for r in results}
    itp = by_source["itp"]
    assert itp.status == "duct"
    assert 60.0 <= itp.knee_depth_m <= 90.0 and 200.0 <= itp.bottom_depth_m <= 280.0
    assert itp.kappa_m2ps > 90.0  # stronger than a weak duct
    assert 0.5 < itp.kappa_m2ps / itp.duda_p_m2ps < 0.8
    assert itp.delta_t_c > 1.0
    assert by_source["woa09"].status == "no_knee"
    assert by_source["hycom"].status == "no_knee"


def test_icex20_casts_show_the_lens_weakening_between_9_and_11_march(data_dir, tmp_path, capsys):
    out_csv = tmp_path / "ducts.csv"
    assert main(["duct", str(data_dir / "ctd_casts.csv"), "--json", "--quiet", "--csv", str(out_csv)]) == 0
    report = json.loads(capsys.readouterr().out)
    rows = {r["profile_id"]: r for r in report["profiles"]}
    assert rows["1"]["status"] == "insufficient_coverage"  # cast 1 stops at 50 m
    march9 = [rows[c] for c in ("2", "3", "4", "5")]
    march11 = [rows[c] for c in ("7", "8", "9")]
    assert all(r["status"] == "duct" for r in march9 + march11)
    kappa9 = np.median([r["kappa_m2ps"] for r in march9])
    kappa11 = np.median([r["kappa_m2ps"] for r in march11])
    assert kappa11 < 0.75 * kappa9
    assert max(r["knee_c_mps"] for r in march11) < min(r["knee_c_mps"] for r in march9)
    assert np.median([r["delta_t_c"] for r in march11]) < np.median([r["delta_t_c"] for r in march9]) - 0.5
    for r in march9:
        assert 1446.5 < r["knee_c_mps"] < 1448.5  # the lens maximum near 1447 m/s at about 40-45 m
        assert 15.0 < r["sld_m"] < 40.0
    assert report["summary"]["by_year"]["2020"]["ducts"] == 9
    assert out_csv.read_text().count("\n") == 11


def test_summaries_group_by_year_month_and_map_cell():
    z = np.arange(0.0, 400.0, 2.0)
    meta = [("a", np.datetime64("2013-03-01"), 75.2, -145.5), ("b", np.datetime64("2013-04-02"), 75.7, -144.1),
            ("c", np.datetime64("2019-03-05"), 72.1, -150.0)]
    results = [duct_metrics(z, triangle(z, dc=d), config=DuctConfig(), meta=m) for d, m in zip((2.0, 6.0, 10.0), meta)]
    summary = summarise(results, (1.0, 2.0))
    assert summary["by_year"]["2013"]["ducts"] == 2 and summary["by_year"]["2019"]["ducts"] == 1
    assert set(summary["by_month"]) == {"3", "4"}
    assert summary["by_map_cell"]["(75.0, -146.0)"]["profiles"] == 2
    assert summary["overall"]["kappa_median_m2ps"] == pytest.approx(0.5 * 6.0 * 170.0)
