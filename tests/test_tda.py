"""The TDA core: ingest, preprocessing, the thesis and full rankings, set choice, inspection and figures."""

from __future__ import annotations

import json
import math
import threading
import tomllib
from pathlib import Path

import numpy as np
import pytest

from onboard.acoustics.soundspeed import mackenzie, unesco
from onboard.acoustics.vofile import read_vo_file
from onboard.icex20 import FIELD_WEIGHTS as FIELD_WEIGHTS_ICEX20
from topside.tda import (
    ICEX20_LAUNCH_ANGLES_DEG,
    ICEX20_TIMEFRONTS_S,
    Cast,
    CastFileError,
    CastSelectionError,
    RankConfig,
    RankConfigError,
    RankingCancelled,
    RayTraceError,
    TooFewDepthsError,
    choose_set,
    choose_set_text,
    enumerate_subsets,
    fit_subsets,
    load_casts_csv,
    load_cnv,
    load_generic_csv,
    nominal_ranging_error,
    pinned_reference,
    plot_choose_set,
    plot_tda,
    preprocess,
    rank,
    select_cast,
    show_text,
    sketch_profile,
    weight_percentiles,
)
from topside.tda import tracing

# UNESCO is fitted from 0 degC; Arctic water near -1.5 degC is computed anyway, with a once-per-run warning.
pytestmark = pytest.mark.filterwarnings("ignore::onboard.acoustics.soundspeed.SoundSpeedRangeWarning")

TABLE43 = tomllib.loads((Path(__file__).parent / "checkvalues" / "tda_table43.toml").read_text())


@pytest.fixture(scope="module")
def casts(data_dir):
    return load_casts_csv(data_dir / "ctd_casts.csv")


@pytest.fixture(scope="module")
def eof_set(data_dir):
    return read_vo_file(data_dir / "eeof_itp_2013.nc")


@pytest.fixture(scope="module")
def cast2(casts, eof_set):
    return preprocess(select_cast(casts, number=2), eof_set.depth_m)


@pytest.fixture(scope="module")
def thesis(cast2, eof_set):
    return rank(cast2, eof_set, mode="thesis")


@pytest.fixture(scope="module")
def full(cast2, eof_set):
    return rank(cast2, eof_set, mode="full")


# ------------------------------------------------------------------------------------------------ ingest


def test_shared_csv_has_ten_casts_with_local_times(casts):
    assert [c.number for c in casts] == list(range(1, 11))
    cast = select_cast(casts, number=2)
    assert cast.source == "RBR" and cast.num_samples == 929
    assert cast.time.strftime("%Y-%m-%d %H:%M") == "2020-03-09 06:05"
    assert cast.time.utcoffset().total_seconds() == -8 * 3600  # AKDT on 2020-03-09
    assert "lines 208-1136" in cast.provenance and "sound speed from the file" in cast.provenance


def test_select_by_time_picks_the_nearest_cast(casts):
    assert select_cast(casts, time="2020-03-09 06:00").number == 2
    assert select_cast(casts, time="2020-03-09T11:30").number == 3
    with pytest.raises(CastSelectionError, match="available: 1, 2"):
        select_cast(casts, number=11)
    with pytest.raises(CastSelectionError, match="no cast within"):
        select_cast(casts, time="2021-01-01 00:00")
    with pytest.raises(CastSelectionError, match="exactly one"):
        select_cast(casts)


def test_preprocessing_follows_the_published_bins(casts, eof_set):
    g = preprocess(select_cast(casts, number=2), eof_set.depth_m)
    assert g.max_bin_m == 302 and g.bin_depth_m.size == 303
    assert g.num_covered == 25 and g.eof_depth_m[g.covered][-1] == 300
    # Surface fill: bins 0..2 m all hold the median of the 26 samples shallower than 4 m.
    raw = select_cast(casts, number=2)
    shallow = raw.c_mps[raw.depth_m < 4.0]
    assert shallow.size == 26 and np.all(g.bin_count[:3] == 26)
    assert np.all(g.bin_c_mps[:3] == np.median(shallow))
    # Bin 3 m onwards: mean of the samples with round(depth) == bin.
    in_bin = raw.c_mps[np.floor(raw.depth_m + 0.5) == 150]
    assert g.bin_c_mps[150] == pytest.approx(in_bin.mean(), abs=1e-12)
    # Gridding takes the bin at exactly the EOF depth.
    assert g.grid_c_mps[list(g.eof_depth_m).index(125.0)] == g.bin_c_mps[125]
    assert np.isnan(g.grid_c_mps[g.eof_depth_m > 302]).all()


def test_last_partial_bin_is_left_out_as_in_the_original(casts, eof_set):
    # Casts 5 and 10 end 0.77 and 0.67 m past a whole metre: the original bins stop at 398 and 850 m.
    for number, last in ((5, 398), (10, 850), (9, 1100)):
        g = preprocess(select_cast(casts, number=number), eof_set.depth_m)
        assert g.max_bin_m == last


def test_pinned_tail_offset(cast2, eof_set):
    grid = np.arange(0.0, 2681.0)
    reference = pinned_reference(cast2, eof_set, grid)
    assert reference[300] == cast2.bin_c_mps[300]
    i400 = list(eof_set.depth_m).index(400.0)
    offset = reference[400] - eof_set.baseval_mps[i400]
    assert offset == pytest.approx(1.5152, abs=5e-4)  # thesis-algorithms.md §1, CTD #2
    assert reference[:301] == pytest.approx(cast2.bin_c_mps[:301])


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_bad_csv_names_line_and_column(tmp_path):
    header = "cast,instrument,local_time_akt,depth_m,temperature_c,salinity_psu,sound_speed_mps\n"
    good = "1,RBR,2020-03-09T06:05,2.5,-1.5,28.2,1432.9\n"
    path = _write(tmp_path, "bad.csv", header + good + "1,RBR,2020-03-09T06:05,3.1,-1.5,abc,1432.9\n")
    with pytest.raises(CastFileError) as info:
        load_casts_csv(path)
    assert info.value.line == 3 and info.value.column == "salinity_psu"
    assert "bad.csv:3: column salinity_psu: not a number: 'abc'" in str(info.value)
    ragged = _write(tmp_path, "ragged.csv", header + good + "1,RBR,2020-03-09T06:05,3.1\n")
    with pytest.raises(CastFileError, match=r"ragged.csv:3: 4 fields, the header has 7"):
        load_casts_csv(ragged)
    missing = _write(tmp_path, "missing.csv", "cast,instrument,depth_m\n1,RBR,3\n")
    with pytest.raises(CastFileError, match=r"missing.csv:1: missing column\(s\) local_time_akt, temperature_c"):
        load_casts_csv(missing)
    with pytest.raises(CastFileError, match="no such file"):
        load_casts_csv(tmp_path / "absent.csv")


def test_csv_without_sound_speed_uses_unesco_or_mackenzie(tmp_path):
    rows = "".join(f"1,RBR,2020-03-09T06:05,{z},-1.0,30.0\n" for z in (5.0, 50.0, 200.0))
    path = _write(tmp_path, "ts.csv", "cast,instrument,local_time_akt,depth_m,temperature_c,salinity_psu\n" + rows)
    (cast,) = load_casts_csv(path)
    from onboard.acoustics.soundspeed import depth_to_pressure

    expected = unesco(-1.0, 30.0, depth_to_pressure(np.array([5.0, 50.0, 200.0]), 71.18))
    assert cast.c_mps == pytest.approx(expected, abs=1e-9)
    assert "computed with unesco" in cast.provenance
    (cast_m,) = load_casts_csv(path, equation="mackenzie")
    assert cast_m.c_mps == pytest.approx(mackenzie(-1.0, 30.0, np.array([5.0, 50.0, 200.0])), abs=1e-9)


CNV = """* Sea-Bird SBE19plus Data File:
* FileName = C:\\casts\\ice.hex
* NMEA Latitude = 71 10.80 N
* NMEA Longitude = 142 24.60 W
* NMEA UTC (Time) = Mar 09 2020 14:05:00
# nquan = 4
# name 0 = prDM: Pressure, Digiquartz [db]
# name 1 = t090C: Temperature [ITS-90, deg C]
# name 2 = sal00: Salinity, Practical [PSU]
# name 3 = flag:  0.000e+00
# bad_flag = -9.990e-29
*END*
      2.500    -1.5000    28.2000  0.000e+00
     10.000    -1.4000    28.3000  0.000e+00
     20.000 -9.990e-29    28.3000  0.000e+00
    100.000    -1.2000    30.1000  0.000e+00
"""


def test_cnv_reads_header_and_computes_sound_speed(tmp_path):
    cast = load_cnv(_write(tmp_path, "ice.cnv", CNV))
    assert cast.latitude_deg == pytest.approx(71.18) and cast.longitude_deg == pytest.approx(-142.41)
    assert cast.time.isoformat() == "2020-03-09T14:05:00+00:00"
    assert cast.num_samples == 3  # the bad-flag row is skipped
    from onboard.acoustics.soundspeed import pressure_to_depth

    assert cast.depth_m == pytest.approx(pressure_to_depth(np.array([2.5, 10.0, 100.0]), 71.18))
    assert cast.c_mps == pytest.approx(unesco(np.array([-1.5, -1.4, -1.2]), np.array([28.2, 28.3, 30.1]),
                                              np.array([2.5, 10.0, 100.0])), abs=1e-9)
    assert "SBE19plus" in cast.source


def test_cnv_bad_rows_are_skipped_and_named_and_a_mostly_bad_file_is_refused(tmp_path):
    cast = load_cnv(_write(tmp_path, "bad.cnv", CNV.replace("    -1.4000", "    -1.4x00")))
    assert cast.num_samples == 2
    (warning,) = [w for w in cast.warnings if "unreadable" in w]
    assert "1 unreadable row(s) skipped (line 14: column t090C: not a number: '-1.4x00')" in warning
    mostly_bad = CNV.replace("    -1.5000", "    -1.5x00").replace("    -1.4000", "    -1.4x00").replace("-1.2000", "-1.2x00")
    with pytest.raises(CastFileError) as info:
        load_cnv(_write(tmp_path, "worse.cnv", mostly_bad))
    assert info.value.line == 13 and "column t090C: not a number" in str(info.value) and "3 of 4 rows" in str(info.value)
    with pytest.raises(CastFileError, match="no \\*END\\* line"):
        load_cnv(_write(tmp_path, "noend.cnv", "# name 0 = prDM: Pressure\n* no end\n"))
    with pytest.raises(CastFileError, match="noend2.cnv:2: data before the \\*END\\* header line"):
        load_cnv(_write(tmp_path, "noend2.cnv", "# name 0 = prDM: Pressure\n1.0\n"))
    short_row = load_cnv(_write(tmp_path, "bad2.cnv", CNV.replace("     10.000    -1.4000    28.3000  0.000e+00", "10 -1.4 28.3")))
    assert any("line 14: 3 values, the header declares 4 columns" in w for w in short_row.warnings)


def test_generic_csv_with_declared_columns(tmp_path):
    text = "# exported by hand\nDepth (m);Speed\n3;1432.5\n10;1433.0\n"
    cast = load_generic_csv(_write(tmp_path, "g.csv", text), columns={"depth_m": "Depth (m)", "c_mps": "Speed"})
    assert list(cast.depth_m) == [3.0, 10.0] and list(cast.c_mps) == [1432.5, 1433.0]
    slip = load_generic_csv(_write(tmp_path, "g2.csv", text + "20;fast\n"), columns={"depth_m": "Depth (m)", "c_mps": "Speed"})
    assert slip.num_samples == 2  # the bad row is skipped and named, the cast kept
    assert slip.warnings[0] == "1 unreadable row(s) skipped (line 5: column 'Speed': not a number: 'fast')"
    with pytest.raises(CastFileError, match="declared column 'Temp'"):
        load_generic_csv(_write(tmp_path, "g3.csv", text), columns={"depth_m": "Depth (m)", "temperature_c": "Temp",
                                                                     "salinity_psu": "Speed"})
    with pytest.raises(ValueError, match="c_mps column, or both"):
        load_generic_csv(_write(tmp_path, "g4.csv", text), columns={"depth_m": "Depth (m)"})


def test_too_few_depths_is_refused_with_an_explanation(tmp_path, casts, eof_set):
    shallow = load_generic_csv(_write(tmp_path, "s.csv", "z,c\n" + "".join(f"{z},{1433 + 0.01 * z}\n" for z in range(2, 11))),
                               columns={"depth_m": "z", "c_mps": "c"})
    g = preprocess(shallow, eof_set.depth_m)
    assert g.num_covered == 6
    with pytest.raises(TooFewDepthsError, match=r"covers 6 of the 39 EOF depths \(0-10 m\).*at least 8"):
        rank(g, eof_set)
    # Cast 1 reaches only 50 m but covers 15 depths: enough to fit 7 EOFs.
    assert preprocess(select_cast(casts, number=1), eof_set.depth_m).fit_problem(7) is None


# ------------------------------------------------------------------------------------------------ fitting


def test_combo_index_order():
    subsets = enumerate_subsets(7)
    assert len(subsets) == 127
    assert subsets[7] == (1, 2) and subsets[14] == (2, 4)
    assert subsets[106] == (1, 2, 4, 6, 7) and subsets[123] == (1, 2, 4, 5, 6, 7) and subsets[126] == tuple(range(1, 8))


def test_cast3_all_eof_fit_gives_the_field_weights(casts, eof_set):
    # thesis-algorithms.md §2.8: the deployed ICEX20 weights are the all-7 projection of cast 3.
    fits = fit_subsets(preprocess(select_cast(casts, number=3), eof_set.depth_m), eof_set)
    assert np.round(fits.weights[126], 3) == pytest.approx(FIELD_WEIGHTS_ICEX20, abs=1e-9)


# ------------------------------------------------------------------------------------------------ thesis mode


def test_thesis_mode_setup(thesis):
    assert thesis.passed.size == 64 and thesis.traced.size == 64 and not thesis.dropped
    assert thesis.env_threshold_mps == pytest.approx(1.4464, abs=1e-4)
    assert thesis.num_steps == 10806 and thesis.tracer == "euler"
    # The cast's own rays at 5 s (thesis-algorithms.md §4): theta = 0 at (7150.8, 7.7) m; the steepest
    # downward ray, after its bottom reflection, at (6554.3, 1932.8) m.
    angles = list(thesis.config.launch_angles_deg)
    assert thesis.reference_r_m[angles.index(0.0), -1] == pytest.approx(7150.8, abs=0.05)
    assert thesis.reference_z_m[angles.index(0.0), -1] == pytest.approx(7.7, abs=0.05)
    # Thesis input -30 deg (positive up there) is +30 deg here (positive down).
    assert thesis.reference_r_m[angles.index(30.0), -1] == pytest.approx(6554.3, abs=0.05)
    assert thesis.reference_z_m[angles.index(30.0), -1] == pytest.approx(1932.8, abs=0.05)


@pytest.mark.parametrize("published", TABLE43["row"], ids=lambda r: f"rank{r['rank']}")
def test_thesis_mode_reproduces_table_4_3(thesis, published):
    row = thesis.row(published["rank"])
    assert row.eofs == tuple(published["eofs"])
    assert row.combo == published["combo"]
    assert round(row.env_mae_mps, 3) == pytest.approx(published["env_mae_mps"], abs=1e-9)
    assert row.ray_error_m == pytest.approx(published["ray_error_m"], abs=TABLE43["ray_tolerance_m"])
    assert row.ray_spread_m == pytest.approx(published["ray_spread_m"], abs=TABLE43["ray_tolerance_m"])
    assert row.ray_error_m == pytest.approx(published["ours"]["ray_error_m"], abs=TABLE43["ours_tolerance_m"])
    assert row.ray_spread_m == pytest.approx(published["ours"]["ray_spread_m"], abs=TABLE43["ours_tolerance_m"])


def test_thesis_rank1_weights_and_metric_is_the_last_timefront(thesis):
    row = thesis.row(1)
    assert np.round(row.weights, 3) == pytest.approx([-5.583, 15.874, 0.0, 2.450, 0.0, 0.522, -2.745], abs=1e-9)
    assert row.ray_error_m == row.per_timefront[-1].mean_m
    assert row.ray_spread_m == row.per_timefront[-1].spread_m
    penalties = [r.penalty for r in thesis.rows]
    assert penalties == sorted(penalties)


def test_json_rows_have_exactly_the_console_keys(thesis):
    rows = json.loads(json.dumps(thesis.to_json_rows()))
    assert len(rows) == 64
    assert set(rows[0]) == {"rank", "eofs", "combo", "env_mae_mps", "ray_error_m", "ray_spread_m", "weights", "penalty"}
    assert rows[0]["eofs"] == [1, 2, 4, 6, 7] and rows[0]["combo"] == 107 and len(rows[0]["weights"]) == 7
    assert rows[0]["weights"][2] == 0.0 and rows[16]["combo"] == 15


def test_table_text_fits_80_columns(thesis):
    text = thesis.table_text(20)
    assert max(len(line) for line in text.splitlines()) <= 80
    assert "   1  1 2 - 4 - 6 7    107     0.418     15.52    18.89" in text


# ------------------------------------------------------------------------------------------------ full mode


def test_full_mode_counts_every_timefront(full, thesis):
    assert full.tracer == "exact" and full.passed.size == 64
    for row in full.rows[:5]:
        assert len(row.per_timefront) == 6
        assert row.ray_error_m == pytest.approx(np.mean([tf.mean_m for tf in row.per_timefront]))
        assert row.ray_spread_m == pytest.approx(np.mean([tf.spread_m for tf in row.per_timefront]))
    # The environmental half is the same fit in both modes.
    assert full.row_for_combo(107).env_mae_mps == thesis.row_for_combo(107).env_mae_mps
    assert full.row_for_combo(107).ray_error_m != pytest.approx(thesis.row_for_combo(107).ray_error_m, abs=0.5)


def test_full_mode_euler_tracer_matches_thesis_at_the_last_timefront(cast2, eof_set, thesis):
    ranking = rank(cast2, eof_set, mode="full", config=RankConfig(tracer="euler", timefronts_s=(5.0,)))
    assert ranking.row_for_combo(107).ray_error_m == pytest.approx(thesis.row_for_combo(107).ray_error_m, abs=1e-9)


def test_progress_and_cancellation(cast2, eof_set):
    calls = []
    rank(cast2, eof_set, mode="full", config=RankConfig(chunk=16), progress=lambda d, t: calls.append((d, t)))
    assert calls[0] == (1, 65) and calls[-1] == (65, 65)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)
    stop = threading.Event()
    stop.set()
    with pytest.raises(RankingCancelled, match="after 0 of 65"):
        rank(cast2, eof_set, cancel=stop)
    polls = iter([False, False, True])
    with pytest.raises(RankingCancelled, match="after 17 of 65"):
        rank(cast2, eof_set, config=RankConfig(chunk=16), cancel=lambda: next(polls))


def _cast2_with(casts, change, label):
    """Cast 2's samples with `change(depth, c)` applied to the sound speeds (a noisy real cast's features)."""
    cast = select_cast(casts, number=2)
    c = change(cast.depth_m, cast.c_mps.copy())
    return Cast(label, cast.time, cast.latitude_deg, cast.longitude_deg, cast.depth_m, c, None, None, cast.source,
                "test: " + label, 2)


@pytest.mark.parametrize("feature", ["minimum", "flat layer"])
def test_a_cast_with_a_minimum_or_a_flat_layer_at_the_source_ranks(casts, eof_set, feature):
    # Issue 18: such casts crashed `rank` with a ZeroDivisionError in the exact tracer (the 0 deg ray of the fan).
    def change(depth, c):
        bins = np.floor(depth + 0.5)
        if feature == "minimum":  # the 30 m bin 0.05 m/s below both neighbours
            at = bins == 30
            c[at] = c[at] - c[at].mean() + min(c[bins == 29].mean(), c[bins == 31].mean()) - 0.05
        else:  # the 29 m bin equal to the 30 m one: a flat 1 m layer above the source
            c[bins == 29] = c[bins == 29] - c[bins == 29].mean() + c[bins == 30].mean()
        return c

    gridded = preprocess(_cast2_with(casts, change, feature), eof_set.depth_m)
    ranking = rank(gridded, eof_set, mode="full")
    assert len(ranking.rows) > 40 and not ranking.dropped
    assert all(math.isfinite(row.penalty) for row in ranking.rows)
    zero = ICEX20_LAUNCH_ANGLES_DEG.index(0.0)
    if feature == "minimum":  # the cast's horizontal ray runs along the minimum at its sound speed
        assert np.all(ranking.reference_z_m[zero] == 30.0)
        c30 = float(np.interp(30.0, ranking.grid_depth_m, ranking.reference_c_mps))
        assert ranking.reference_r_m[zero] == pytest.approx(c30 * np.array(ICEX20_TIMEFRONTS_S), rel=1e-12)


# A cast the property tests drew (tests/test_raytrace_properties.py): 1 m samples from 2 m at a 0.1 m/s resolution.
GRAZING_CAST_C_MPS = np.round(np.array([
    1432.9, 1433.2, 1433.2, 1433.6, 1433.7, 1433.9, 1434.0, 1434.2, 1434.3, 1434.5, 1434.6, 1434.7, 1434.8, 1434.9,
    1435.0, 1435.0, 1435.2, 1435.3, 1435.2, 1435.4, 1435.4, 1435.4, 1435.5, 1435.5, 1435.5, 1435.5, 1435.5, 1435.5,
    1435.5, 1435.3, 1435.4, 1435.4, 1435.4, 1435.3, 1435.2, 1435.1, 1435.1, 1435.0, 1435.0, 1434.8, 1434.7]) / 0.1) * 0.1


@pytest.mark.parametrize("mode", ["thesis", "full"])
def test_a_horizontal_ray_from_the_flat_surface_fill_is_an_answer_not_a_crash(eof_set, mode):
    # From a 2 m source, in the flat 0-2 m surface fill, both tracers divided by zero on the 0 deg ray: the exact
    # one by the zero range of its half-cycle, the thesis' Euler march by sin(theta) = 0 after a horizontal
    # reflection left the ray a rounding error above the surface. The exact tracer's horizontal ray now stays in
    # the flat layer at 2 m. The march, as published, then meets a reflection angle with |cos| > 1 (the original's
    # "caught ray error", complex in MATLAB) on the cast itself: a RayTraceError, which the console reports.
    depth = np.arange(2.0, 2.0 + GRAZING_CAST_C_MPS.size)
    cast = Cast("grazing", None, None, None, depth, GRAZING_CAST_C_MPS, None, None, "SBE 19plus", "test")
    gridded = preprocess(cast, eof_set.depth_m)
    if mode == "thesis":
        with pytest.raises(RayTraceError, match="with the euler tracer"):
            rank(gridded, eof_set, mode=mode, config=RankConfig(source_depth_m=2.0))
        return
    ranking = rank(gridded, eof_set, mode=mode, config=RankConfig(source_depth_m=2.0))
    assert len(ranking.rows) > 40 and all(math.isfinite(row.penalty) for row in ranking.rows)
    assert np.all(ranking.reference_z_m[ICEX20_LAUNCH_ANGLES_DEG.index(0.0)] == 2.0)


def test_a_cast_the_tracer_refuses_is_a_ray_trace_error_naming_the_depth(casts, eof_set):
    # A bin that holds only Sea-Bird's bad flag (-9.99e-29) has no sound speed: the rank says so, it does not crash.
    def change(depth, c):
        c[np.floor(depth + 0.5) == 40] = -9.99e-29
        return c

    gridded = preprocess(_cast2_with(casts, change, "bad flag"), eof_set.depth_m)
    with pytest.raises(RayTraceError, match=r"sound speed must be positive, min is -9.99e-29 m/s at 40 m"):
        rank(gridded, eof_set, mode="full")


def test_config_is_validated(cast2, eof_set):
    with pytest.raises(RankConfigError, match="source depth"):
        rank(cast2, eof_set, config=RankConfig(source_depth_m=3000.0))
    with pytest.raises(RankConfigError, match="mode"):
        rank(cast2, eof_set, mode="fast")
    with pytest.raises(RankConfigError, match="timefronts"):
        rank(cast2, eof_set, config=RankConfig(timefronts_s=(2.0, 1.0)))


# ------------------------------------------------------------------------------------------------ Euler kernel


def _naive_ray(z, c, zs, angle_down_deg, num_steps, ds, bottom):
    """A literal, slow transcription of the published march (thesis-algorithms.md §3) with scipy splines."""
    from scipy.interpolate import CubicSpline

    fc, fcz = CubicSpline(z, c), CubicSpline(z, np.gradient(c, z))
    th = [math.radians(angle_down_deg)]
    c0, th0 = float(fc(zs)), th[0]
    r, zz, cc, tau = [0.0], [zs], [c0], [0.0]
    xi, zeta = [math.cos(th0) / c0], [math.sin(th0) / c0]
    i = 0
    while i + 1 < num_steps:
        rn, zn = r[i] + ds * math.cos(th[i]), zz[i] + ds * math.sin(th[i])
        if zn > bottom or zn < 0:
            surface = zn < 0
            d = ((0.0 if surface else bottom) - zz[i]) / math.sin(th[i])
            tau.append(tau[i] + d / cc[i])
            zz.append(zz[i] + d * math.sin(th[i]))
            r.append(r[i] + d * math.cos(th[i]))
            cc.append(float(fc(zz[i + 1])))
            th.append(math.acos(cc[i + 1] / c0 * math.cos(th0)))
            c0, th0 = cc[i + 1], (th[i + 1] if surface else -th[i + 1])
            tau.append(tau[i + 1] + d / (cc[i] if surface else cc[i + 1]))
            r.append(r[i + 1] + d * math.cos(th0))
            zz.append(zz[i + 1] + d * math.sin(th0))
            cc.append(float(fc(zz[i + 2])))
            xi += [xi[i], math.cos(th0) / c0]
            zeta += [zeta[i], math.sin(th0) / c0]
            th.append(math.acos(cc[i + 2] / c0 * math.cos(th0)) if surface else math.atan2(zeta[i + 2], xi[i + 2]))
            i += 2
            continue
        r.append(rn)
        zz.append(zn)
        cc.append(float(fc(zn)))
        zeta.append(zeta[i] - float(fcz(zn)) / cc[i + 1] ** 2 * ds)
        xi.append(xi[i])
        th.append(math.atan2(zeta[i + 1], xi[i + 1]))
        tau.append(tau[i] + ds / cc[i])
        i += 1
    return np.array(r[:num_steps]), np.array(zz[:num_steps]), np.array(tau[:num_steps])


def test_euler_kernel_matches_a_literal_transcription(thesis):
    grid = thesis.grid_depth_m
    tables = tracing.spline_tables(thesis.reference_c_mps[None, :], 1.0)
    # A surface-ducted ray (many surface bounces) and the steepest downward ray (a bottom bounce before 5 s).
    for angle in (-8.0, 30.0):
        r, z, t = _naive_ray(grid, thesis.reference_c_mps, 30.0, angle, 8000, 1.0, 2680.0)
        assert t[-1] > 5.0
        fast_r, fast_z, ok = tracing.euler_timefronts(tables, 30.0, [angle], [5.0], 1.0, 8000, 2680.0)
        assert ok[0]
        assert fast_r[0, 0, 0] == pytest.approx(np.interp(5.0, t, r), abs=1e-6)
        assert fast_z[0, 0, 0] == pytest.approx(np.interp(5.0, t, z), abs=1e-6)
    # Too few steps to reach a time: NaN, as MATLAB's interp1 outside the samples.
    short_r, _, _ = tracing.euler_timefronts(tables, 30.0, [0.0], [5.0], 1.0, 100, 2680.0)
    assert np.isnan(short_r[0, 0, 0])


# ------------------------------------------------------------------------------------------------ set choice


def test_choose_set_share_and_best(cast2, eof_set, casts, tmp_path):
    (choice,) = choose_set(cast2, [eof_set])
    assert choice.num_subsets == 127 and choice.good_count == int(np.sum(np.asarray(choice.mae_mps) <= 0.5))
    assert choice.best_eofs == (1, 2, 4, 6, 7) and choice.best_mae_mps == pytest.approx(0.418, abs=5e-4)
    text = choose_set_text([choice])
    assert "eeof_itp_2013" in text and max(map(len, text.splitlines())) <= 80
    shallow = load_generic_csv(_write(tmp_path, "s.csv", "z,c\n3,1433\n6,1434\n"), columns={"depth_m": "z", "c_mps": "c"})
    (refused,) = choose_set(shallow, [eof_set])
    assert refused.problem and "needs at least 8" in refused.problem
    assert plot_choose_set([choice, refused], tmp_path / "choice.png").stat().st_size > 10_000


# ------------------------------------------------------------------------------------------------ inspection


def test_weight_percentiles_and_tail_warnings(eof_set):
    p = weight_percentiles(eof_set, [0.0, 15.874, 0, 0, 0, 0, -30.0], eofs=(1, 2, 7))
    assert 30 < p[0].percentile < 70 and p[0].warning is None
    assert p[1].percentile > 97.5 and "upper 2.5 % tail" in p[1].warning
    assert p[6].percentile == 0.0 and "outside the training KDE" in p[6].warning
    assert not p[2].used and p[2].warning is None


def test_show_text_sketch_and_ranging_error(thesis, cast2, eof_set):
    text = show_text(thesis, 1)
    assert max(len(line) for line in text.splitlines()) <= 80
    assert "combo 107" in text and "w2 =   15.874" in text and "tail" in text
    errors = nominal_ranging_error(thesis, 1)
    assert [e.time_s for e in errors] == [0.6, 1.3, 2.0, 3.0, 4.0, 5.0]
    assert errors[-1].spread_m == thesis.row(1).ray_spread_m
    assert errors[-1].nominal_range_m == pytest.approx(1440.807 * 5.0, abs=0.01)
    sketch = sketch_profile(cast2, eof_set, thesis.row(1).weights, width=80, height=12)
    lines = sketch.splitlines()
    assert len(lines) == 12 + 4 and max(map(len, lines)) <= 80
    assert sum(line.count("o") + line.count("@") for line in lines[2:-2]) == 12


def test_plot_tda_writes_five_pngs(thesis, tmp_path):
    paths = plot_tda(thesis, 1, tmp_path)
    assert [p.name for p in paths] == [f"cast2-rank1-{n}.png" for n in
                                       ("all-combinations", "kde", "env-error", "ray-shift-on-raytrace", "ray-shift")]
    for path in paths:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 20_000
