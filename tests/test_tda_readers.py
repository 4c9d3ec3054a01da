"""The cast readers on real files (tests/data/casts, sources in its README) and on the cases real files lack.

Every real file either parses into a profile with plausible values or is refused with one line saying why;
nothing here reads outside the checkout.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from onboard.acoustics import soundspeed
from onboard.acoustics.vofile import read_vo_file
from topside.tda import CastFileError, TdaError, TooFewDepthsError, load_cnv, load_generic_csv, load_rsk, preprocess
from topside.tda.readers import downcast_indices, read_text
from topside.tda.readers.profile import salinity_from_conductivity

CASTS = Path(__file__).parent / "data" / "casts"

# file -> None (parses and grids) or a phrase of the one-line refusal
REAL_FILES = {
    "ctd001.cnv": None,
    "arctic_aer205.cnv": "reaches only 2.97 m",
    "CTD_with_sigma_e00.cnv": None,
    "SBE19plus_01906398_2019_07_15_0033_cropped.cnv": None,
    "CAST0002_mod_filt_loop_min_v.cnv": None,
    "sta0860.cnv": None,
    "dPIRX010.cnv": None,
    "sbe16_sample1.cnv": "no depth (depSM",
    "dPIRX003.cnv": None,
    "PIRA001.cnv": "reaches only 2.22 m",
    "sbe56_timeJ.cnv": "no depth (depSM",
    "missing_whitespace_trimmed.cnv": "200 row(s) flagged bad",
}


@pytest.fixture(scope="module")
def eof_set(data_dir):
    return read_vo_file(data_dir / "eeof_itp_2013.nc")


def test_every_real_file_is_listed():
    assert sorted(p.name for p in CASTS.glob("*") if p.suffix.lower() == ".cnv") == sorted(REAL_FILES)


@pytest.mark.parametrize("name", sorted(REAL_FILES))
def test_a_real_file_parses_into_a_plausible_profile_or_is_refused_in_one_line(name, eof_set):
    refusal = REAL_FILES[name]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a reader reports in the cast's warnings, it does not warn
        try:
            cast = load_cnv(CASTS / name)
            gridded = preprocess(cast, eof_set.depth_m)
        except TdaError as exc:
            assert refusal is not None, f"{name} refused: {exc}"
            assert refusal in str(exc) and "\n" not in str(exc)
            return
    assert refusal is None, f"{name} parsed, expected a refusal ({refusal})"
    assert cast.num_samples >= 3 and cast.provenance.startswith(name)
    assert 0.0 <= cast.min_depth_m < cast.max_depth_m < 11000.0
    assert np.all((cast.temperature_c >= -2.5) & (cast.temperature_c <= 40.0))
    assert np.all((cast.salinity_psu >= 0.0) & (cast.salinity_psu <= 42.0))
    assert np.all((cast.c_mps > 1400.0) & (cast.c_mps < 1600.0))
    assert gridded.num_covered >= 1


def test_the_arctic_cast_reads_as_windows_1252_with_its_position_and_no_range_warning():
    # aer205 (74 deg 07' N, Barrow Strait) is the only permissively licensed Arctic .cnv found; it is an excerpt
    # of three surface bins, so the reader must take it and the preprocessing refuse it (see the README).
    cast = load_cnv(CASTS / "arctic_aer205.cnv")
    assert "read as Windows-1252" in cast.provenance
    assert cast.latitude_deg == pytest.approx(74 + 6.98 / 60) and cast.longitude_deg == pytest.approx(-(89 + 39.71 / 60))
    assert cast.time.isoformat() == "2004-07-25T14:55:24+00:00"
    assert "flag column holds 222 on 3 row(s)" in cast.provenance and cast.num_samples == 3
    assert cast.warnings == ()  # nothing out of range, no equation outside its validity


PSI_PER_DBAR = 1.450377  # 1 dbar = 10 kPa = 1.450377 psi


def _as_psi(tmp_path, name: str, code: str = "prDM") -> Path:
    """The real file `name` with its `code` pressure column rewritten as prdE in psi, in the same 11-character field.

    No permissively licensed real file with a psi column was found (oce's ctd_with_psi.cnv is GPL); this is the
    conversion SBE Data Processing does when asked for psi, applied to a real cast.
    """
    text = read_text(CASTS / name)
    column = next(int(line.split()[2]) for line in text.lines if line.startswith("# name") and f"= {code}:" in line)
    end = next(i for i, line in enumerate(text.lines) if line.startswith("*END*"))
    lines = [line.replace(f"= {code}: Pressure, Digiquartz [db]", "= prdE: Pressure, Strain Gauge [psi]")
             for line in text.lines[:end + 1]]
    for row in text.lines[end + 1:]:
        cells = [row[i:i + 11] for i in range(0, len(row), 11)]
        cells[column] = f"{float(cells[column]) * PSI_PER_DBAR:11.4f}"
        lines.append("".join(cells))
    path = tmp_path / f"psi_{name}"
    path.write_text("\r\n".join(lines) + "\r\n", encoding="ascii")
    return path


def test_psi_pressure_gives_the_same_cast_as_dbar(tmp_path):
    dbar, psi = load_cnv(CASTS / "ctd001.cnv"), load_cnv(_as_psi(tmp_path, "ctd001.cnv"))
    assert "prdE psi -> dbar" in psi.provenance and "prDM" not in psi.provenance
    assert psi.depth_m == pytest.approx(dbar.depth_m, abs=1e-3)  # psi written to 0.0001
    assert psi.c_mps == pytest.approx(dbar.c_mps, abs=1e-3)
    assert psi.latitude_deg == pytest.approx(56 + 52.31 / 60)  # '* NMEA Latitude = 56 52.31 N'


def test_salinity_from_conductivity_matches_sea_birds_own(tmp_path):
    # dPIRX003 carries both c0S/m and SBE's sal00: TEOS-10 from the conductivity reproduces it.
    text = read_text(CASTS / "dPIRX003.cnv")
    end = next(i for i, line in enumerate(text.lines) if line.startswith("*END*"))
    rows = np.array([[float(v) for v in line.split()] for line in text.lines[end + 1:] if line.split()])
    good = (rows[:, -1] == 0.0) & np.all(rows[:, :-1] != -9.99e-29, axis=1)  # neither flagged nor bad_flag
    p, t, c, sal = rows[good, 1], rows[good, 2], rows[good, 4], rows[good, 8]
    assert salinity_from_conductivity(c * 10.0, t, p) == pytest.approx(sal, abs=2e-3)


def test_a_file_with_conductivity_and_no_salinity_is_read():
    cast = load_cnv(CASTS / "SBE19plus_01906398_2019_07_15_0033_cropped.cnv")
    assert "salinity from conductivity (TEOS-10" in cast.provenance
    assert "down-cast kept: 206 of 400 samples" in cast.provenance
    assert np.all(np.diff(cast.depth_m) > 0)  # the down-cast only, monotone


def test_loop_edit_flags_are_removed_and_counted():
    cast = load_cnv(CASTS / "CAST0002_mod_filt_loop_min_v.cnv")
    assert any(w.startswith("559 row(s) flagged bad by SBE processing") for w in cast.warnings)


def test_the_secondary_sensors_can_be_chosen():
    primary = load_cnv(CASTS / "CTD_with_sigma_e00.cnv")
    secondary = load_cnv(CASTS / "CTD_with_sigma_e00.cnv", sensor="secondary")
    assert "t068C" in primary.provenance and "sal00" in primary.provenance
    assert "t168C" in secondary.provenance and "sal11" in secondary.provenance
    assert 0.0 < np.max(np.abs(primary.temperature_c - secondary.temperature_c)) < 0.2  # two sensors, one cast
    with pytest.raises(CastFileError, match="no secondary temperature"):
        load_cnv(CASTS / "sta0860.cnv", sensor="secondary")


def test_spikes_are_removed_and_reported_for_every_cast_not_once_per_session():
    # dPIRX010's primary temperature cell fails near 960 m: -22.98 degC and worse, named by their file lines.
    for _ in range(2):
        cast = load_cnv(CASTS / "dPIRX010.cnv")
        assert any(w.startswith("14 sample(s) with temperature_c outside -2.5..40 removed (values -22.9845, -20.5277,")
                   and "line(s) 1069, 1078, 1079, 1080, 1083 and 9 more" in w for w in cast.warnings)
    assert read_text(CASTS / "dPIRX010.cnv").lines[1069 - 1].split()[2] == "-14.7062"  # line numbers are the file's
    assert cast.num_samples == 1014 - 15  # 14 temperatures and 1 salinity of 1014 rows


def test_a_utf8_header_is_read_as_utf8():
    # An EcoFOCI SBE 16plus mooring file: sigma-theta's 'È' is UTF-8 (2 bytes), read as one character.
    text = read_text(CASTS / "sbe16_sample1.cnv")
    assert text.encoding == "utf-8" and text.note == ""
    with pytest.raises(CastFileError) as info:  # a moored record without pressure is not a cast
        load_cnv(CASTS / "sbe16_sample1.cnv")
    assert "'sigma-\u00c800'" in str(info.value) and "\u00c3" not in str(info.value)


def test_filled_in_depths_are_the_first_note_and_in_the_json(eof_set):
    gridded = preprocess(load_cnv(CASTS / "dPIRX003.cnv"), eof_set.depth_m)
    assert gridded.notes[0].startswith("NOT MEASURED, FILLED IN: 0-160 m hold the value of the 161 m bin")
    assert gridded.filled_m[:161].tolist() == list(range(161))
    record = gridded.to_json()
    assert record["filled_depths_m"].startswith("0-160, 179")
    assert set(eof_set.depth_m[eof_set.depth_m <= 160.0]) <= set(record["filled_levels_m"])
    assert record["provenance"].startswith("dPIRX003.cnv") and record["latitude_deg"] is None
    assert record["notes"] == list(gridded.notes)


def test_values_run_together_in_a_real_file_are_split_not_refused():
    # The first rows of castelao/seabird's missing_whitespace.cnv run conductivity into temperature
    # ("13.5173-460.180640"); all its rows are loop-edit flagged, which is the only reason it is refused.
    with pytest.raises(CastFileError) as info:
        load_cnv(CASTS / "missing_whitespace_trimmed.cnv")
    assert "unreadable" not in str(info.value)


def test_a_nul_byte_is_refused_with_its_line(tmp_path):
    path = tmp_path / "cast.cnv"
    path.write_bytes(b"* Sea-Bird SBE 9 Data File:\n# name 0 = prDM: Pressure\n\x00\x01binary\n")
    with pytest.raises(CastFileError) as info:
        load_cnv(path)
    assert info.value.line == 3 and "binary content" in str(info.value)


def test_latin_1_bytes_that_are_not_windows_1252_still_read(tmp_path):
    path = tmp_path / "cast.cnv"
    path.write_bytes(CNV.replace("* Sea-Bird", "** Station: Baie-\xe9 \x81\n* Sea-Bird").encode("latin-1"))
    cast = load_cnv(path)
    assert "read as Latin-1 (line 1 is not UTF-8)" in cast.provenance


CNV = """* Sea-Bird SBE19plus Data File:
* NMEA Latitude = 71 10.80 N
* NMEA Longitude = 142 24.60 W
# name 0 = prDM: Pressure, Digiquartz [db]
# name 1 = t090C: Temperature [ITS-90, deg C]
# name 2 = sal00: Salinity, Practical [PSU]
# name 3 = flag:  0.000e+00
# bad_flag = -9.990e-29
*END*
     -0.100    -1.6000    28.1000  0.000e+00
      2.500    -1.5000    28.2000  0.000e+00
     10.000    -1.4000    28.3000  0.000e+00
    100.000    -1.2000    30.1000  0.000e+00
"""


def _write(tmp_path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_an_arctic_cast_computes_without_a_range_warning_and_clips_the_surface(tmp_path):
    soundspeed._warned.clear()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cast = load_cnv(_write(tmp_path, "ice.cnv", CNV))
    assert cast.warnings == ()
    assert "1 surface pressure(s) between -0.1 and 0 read as 0" in cast.provenance
    assert cast.depth_m[0] == 0.0


def test_a_row_with_values_run_together_is_split_by_the_field_width(tmp_path):
    row = "     10.000    -1.4000    28.3000  0.000e+00"
    joined = "     10.000-1234.4000    28.3000  0.000e+00"  # an 11-character temperature runs into the pressure
    with pytest.raises(CastFileError, match="temperature_c outside"):  # split, then its -1234.4 is a sentinel
        load_cnv(_write(tmp_path, "joined.cnv", CNV.replace(row, joined).replace("-1.5000", "-1234.5000")
                        .replace("-1.6000", "-1234.6000").replace("-1.2000", "-1234.2000")))
    cast = load_cnv(_write(tmp_path, "joined2.cnv", CNV.replace(row, "     10.000-1234.4000    28.3000  0.000e+00")))
    assert "1 row(s) with values run together split by the 11-character field width" in cast.provenance
    assert any("-1234.4" in w and "line(s) 12" in w for w in cast.warnings)


@pytest.mark.parametrize("code,unit,value,expected_dbar", [
    ("depFM", "Depth [fresh water, m]", 101.9716, 100.0),
    ("depFF", "Depth [fresh water, ft]", 334.5525, 100.0),
    ("prdE", "Pressure, Strain Gauge [psi]", 145.0377, 100.0),
])
def test_fresh_water_depth_and_psi_become_sea_pressure(tmp_path, code, unit, value, expected_dbar):
    text = (f"# name 0 = {code}: {unit}\n# name 1 = t090C: Temperature [ITS-90, deg C]\n"
            "# name 2 = sal00: Salinity, Practical [PSU]\n** Latitude: N71 10.8\n*END*\n"
            f"{5.0:11.4f}{-1.5:11.4f}{30.0:11.4f}\n{value:11.4f}{-1.0:11.4f}{31.0:11.4f}\n")
    cast = load_cnv(_write(tmp_path, "f.cnv", text))
    assert cast.depth_m[-1] == pytest.approx(soundspeed.pressure_to_depth(expected_dbar, 71.18), abs=1e-3)
    assert cast.c_mps[-1] == pytest.approx(soundspeed.unesco(-1.0, 31.0, expected_dbar), abs=1e-3)


def test_ipts68_temperature_is_converted_to_its90(tmp_path):
    text = ("# name 0 = prDM: Pressure [db]\n# name 1 = t068C: Temperature [IPTS-68, deg C]\n"
            "# name 2 = sal00: Salinity [PSU]\n*END*\n      5.000    20.0048    35.0000\n     10.000    20.0048    35.0000\n")
    cast = load_cnv(_write(tmp_path, "t68.cnv", text))
    assert cast.temperature_c == pytest.approx(20.0048 / 1.00024)


def test_downcast_selection_drops_the_soak_the_loops_and_the_upcast():
    soak = [0.5, 5.0, 10.0, 10.1, 9.9, 6.0, 1.0]  # down to 10 m to soak, back up to 1 m
    down = [2.0, 4.0, 3.9, 6.0, 8.0, 12.0, 20.0]  # the cast, with one pressure reversal
    up = [15.0, 5.0, 0.5]
    kept, note = downcast_indices(np.array(soak + down + up))
    assert kept.tolist() == [6, 7, 8, 10, 11, 12, 13]  # from the 1 m turn-around, without the 3.9 reversal
    assert note.startswith("down-cast kept: 7 of 17 samples")
    assert downcast_indices(np.arange(5.0))[1] is None  # already monotone: kept whole
    assert downcast_indices(np.arange(5.0)[::-1])[1] is None


def test_a_generic_csv_error_lists_the_header_and_sentinels_are_removed(tmp_path):
    path = _write(tmp_path, "g.csv", "Depth (m),Temp,Sal\n3,-1.5,30\n10,-99,30\n20,-1.2,31\n")
    with pytest.raises(ValueError, match=r"the file's header is \['Depth \(m\)', 'Temp', 'Sal'\]"):
        load_generic_csv(path, columns={"depth_m": "Depth (m)"})
    cast = load_generic_csv(path, columns={"depth_m": "Depth (m)", "temperature_c": "Temp", "salinity_psu": "Sal"})
    assert cast.num_samples == 2
    assert any("temperature_c outside -2.5..40 removed (values -99; line(s) 3)" in w for w in cast.warnings)


def test_a_bad_generic_csv_row_is_skipped_and_named_and_a_mostly_bad_file_refused(tmp_path):
    path = _write(tmp_path, "g.csv", "depth_m,c_mps\n3,1440.5\n10,1441.0,9\n20,1442.5\n30,n/a\n40,inf\n50,1443\n")
    cast = load_generic_csv(path, columns={"depth_m": "depth_m", "c_mps": "c_mps"})
    assert cast.num_samples == 3 and cast.depth_m.tolist() == [3.0, 20.0, 50.0]
    assert cast.warnings[0] == ("3 unreadable row(s) skipped (line 3: 3 fields, the header has 2; line 5: column"
                                " 'c_mps': not a number: 'n/a'; line 6: column 'c_mps': not a finite number: 'inf')")
    path = _write(tmp_path, "h.csv", "depth_m,c_mps\n3,1440.5\n10,x\n20,y\n")
    with pytest.raises(CastFileError) as info:
        load_generic_csv(path, columns={"depth_m": "depth_m", "c_mps": "c_mps"})
    assert info.value.line == 3 and "2 of 3 rows unreadable" in str(info.value)


def test_a_windows_1252_csv_reads(tmp_path):
    path = tmp_path / "g.csv"
    path.write_bytes("# Station: Baie-Comeau (Québec)\ndepth_m,c_mps\n3,1440.5\n10,1441.0\n".encode("cp1252"))
    cast = load_generic_csv(path, columns={"depth_m": "depth_m", "c_mps": "c_mps"})
    assert "read as Windows-1252" in cast.provenance and cast.num_samples == 2


def test_an_rsk_file_without_pyrsktools_says_how_to_install_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrsktools", None)  # import fails as if it were not installed
    path = tmp_path / "cast.rsk"
    path.write_bytes(b"SQLite format 3\x00")
    with pytest.raises(CastFileError, match=r"pip install 'virtual-ocean\[rbr\]'"):
        load_rsk(path)


def test_an_rsk_file_written_by_rbrs_library_reads_as_a_down_cast(tmp_path):
    # No public .rsk file was found to ship; RBR's pyrsktools writes one from its documented CSV layout.
    pyrsktools = pytest.importorskip("pyrsktools")
    pressure = np.r_[np.linspace(0.5, 60.0, 120), np.linspace(60.0, 0.5, 60)]  # down, then up
    lines = ['"timestamp (ms)","conductivity (mS/cm)","temperature (°C)","pressure (dbar)"']
    lines += [f"{1583733900000 + 250 * i},{26.0 + 0.01 * p:.4f},{-1.5 + 0.02 * p:.4f},{p + 10.1325:.4f}"
              for i, p in enumerate(pressure)]
    (tmp_path / "cast.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    rsk = pyrsktools.RSK.csv2rsk(str(tmp_path / "cast.csv"), model="RBRconcerto", serialID=60662)
    written = Path(rsk.RSK2RSK(outputDir=str(tmp_path), suffix="concerto"))
    cast = load_rsk(tmp_path / written.name, latitude_deg=71.18)
    assert cast.source == "RBRconcerto" and cast.time.isoformat().startswith("2020-03-09T06:05")
    assert cast.num_samples == 120 and "salinity" in cast.provenance and cast.warnings == ()
    assert cast.depth_m[-1] == pytest.approx(soundspeed.pressure_to_depth(60.0, 71.18), abs=0.01)
    assert 30.0 < cast.salinity_psu.min() < cast.salinity_psu.max() < 35.0


def test_too_few_depths_from_a_real_file_is_a_tda_error(eof_set):
    with pytest.raises(TooFewDepthsError, match="reaches only 2.97 m"):
        preprocess(load_cnv(CASTS / "arctic_aer205.cnv"), eof_set.depth_m)
