"""Real Argo files through `vo eof build`'s readers: adjusted values, QC flags, duplicates, too-few-profile errors.

The files (tests/data/eof/README.md) are real GDAC profiles; where a case needs a flag or a fill the real file does
not have, the test copies the file into tmp_path and changes only that.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import netCDF4
import numpy as np
import pytest

from onboard.acoustics.soundspeed import pressure_to_depth
from topside.eof import BuildConfig, TooFewProfilesError, build_in_memory, clean_profiles, open_source
from topside.eof.argo import ArgoSource
from topside.eof.readers import read_itp_file
from vocli import main

DATA = Path(__file__).parent / "data" / "eof"
DELAYED = DATA / "D2900313_000.nc"
ADJUSTED = DATA / "R2902746_001.nc"
MULTI = DATA / "2900313_prof.nc"


def _raw(path, name):
    with netCDF4.Dataset(path) as ds:
        return np.ma.filled(ds.variables[name][0].astype(float), np.nan)


def _copy(path, tmp_path) -> Path:
    return Path(shutil.copy(path, tmp_path / path.name))


def test_delayed_mode_profile_uses_the_adjusted_values(tmp_path):
    source = open_source(DELAYED)
    assert isinstance(source, ArgoSource)
    p = source.read_all()
    adjusted, raw = _raw(DELAYED, "PSAL_ADJUSTED"), _raw(DELAYED, "PSAL")
    assert not np.allclose(adjusted, raw)  # the delayed-mode correction is real: -0.005
    assert np.allclose(p.salinity_psu, adjusted)
    assert np.allclose(p.depth_m, pressure_to_depth(_raw(DELAYED, "PRES_ADJUSTED"), np.full(70, p.lat_deg[0])))
    assert p.profile_id.tolist() == ["2900313_000"]
    assert str(p.time[0]) == "2003-08-13T08:47:42"  # JULD 19582.366458 days since 1950-01-01 UTC
    assert p.reading == {f"argo {v} from {v}_ADJUSTED": 1 for v in ("PRES", "TEMP", "PSAL")}


def test_adjusted_all_fill_falls_back_to_raw_and_says_so(tmp_path):
    path = _copy(ADJUSTED, tmp_path)
    with netCDF4.Dataset(path, "a") as ds:
        ds.variables["PSAL_ADJUSTED"][0, :] = np.ma.masked
    p = open_source(path).read_all()
    assert np.allclose(p.salinity_psu, _raw(ADJUSTED, "PSAL"))
    assert p.reading["argo PSAL from raw PSAL (PSAL_ADJUSTED all fill)"] == 1
    assert p.reading["argo TEMP from TEMP_ADJUSTED"] == 1
    _, counts = clean_profiles(p)
    assert counts.as_dict()["reading"]["argo PSAL from raw PSAL (PSAL_ADJUSTED all fill)"] == 1


def test_qc_flags_keep_1_2_5_8_and_count_rejections_per_flag_and_variable(tmp_path):
    path = _copy(DELAYED, tmp_path)
    flags = {3: "4", 4: "4", 5: "4", 6: "3", 7: "9", 8: "2", 9: "5", 11: "8", 12: "0"}
    with netCDF4.Dataset(path, "a") as ds:
        qc = ds.variables["TEMP_ADJUSTED_QC"]
        for level, flag in flags.items():
            qc[0, level] = flag.encode()
        ds.variables["PRES_ADJUSTED_QC"][0, 20] = b"4"
        ds.variables["JULD_QC"][0] = b"3"
    p = open_source(path).read_all()
    assert p.reading["argo TEMP QC flag '4' rejected samples"] == 3
    assert p.reading["argo TEMP QC flag '3' rejected samples"] == 1
    assert p.reading["argo TEMP QC flag '9' rejected samples"] == 1
    assert p.reading["argo TEMP QC flag '0' rejected samples"] == 1
    assert p.reading["argo PRES QC flag '4' rejected samples"] == 1
    assert p.reading["argo JULD QC flag '3' rejected profiles' juld"] == 1
    assert np.isnat(p.time[0])
    assert p.num_samples.tolist() == [69]  # the level with a bad pressure has no depth: gone
    temperature = _raw(DELAYED, "TEMP_ADJUSTED")
    kept = np.delete(temperature, 20)
    rejected = [3, 4, 5, 6, 7, 12]
    assert np.all(np.isnan(p.temperature_c[rejected]))
    assert np.allclose(p.temperature_c[[8, 9, 11]], kept[[8, 9, 11]])  # flags 2, 5, 8 are kept


def test_the_same_real_profile_in_two_files_is_one_profile():
    result = build_in_memory(open_source([MULTI, DELAYED]), BuildConfig())
    qc = result.report["qc"]
    assert qc["profiles_in"] == 9 and qc["profiles_rejected"] == {"duplicate_profile": 1}
    assert result.report["profiles_used"] == 8
    assert 1530 < result.eof_set.baseval_mps[0] < 1550  # a tropical Pacific float: ~1541 m/s at the surface
    assert qc["reading"]["argo PSAL from PSAL_ADJUSTED"] == 9


def test_a_file_given_twice_says_which_rule_took_the_profiles(tmp_path, capsys):
    with pytest.raises(TooFewProfilesError) as caught:
        build_in_memory(open_source([DELAYED, DELAYED]))
    error = caught.value
    assert error.left == 1 and error.profiles_in == 2 and error.rejected == {"duplicate_profile": 1}
    assert "duplicate_profile 1 (the same time, position and values" in str(error)
    assert "std_outlier 0" in str(error) and "profile_coverage 0" in str(error)
    assert main(["eof", "build", str(DELAYED), str(DELAYED), "-o", str(tmp_path / "x.nc")]) == 2
    assert "duplicate_profile 1" in capsys.readouterr().err


def test_an_itp_file_given_twice_and_a_relabelled_copy_are_duplicates(tmp_path):
    text = ("%ITP 41, profile 1: year day longitude(E+) latitude(N+) ndepths\n 2013   60.25000 -145.0000   75.0000     4\n"
            "%pressure(dbar) temperature(C) salinity nobs\n"
            "  10.0 -1.50 29.0 5\n  50.0 -1.40 30.1 5\n 100.0 -1.30 31.5 5\n 200.0 0.20 33.9 5\n")
    first = tmp_path / "itp41grd0001.dat"
    first.write_text(text)
    moved = tmp_path / "itp41grd0002.dat"
    moved.write_text(text.replace("-145.0000", "-146.0000"))  # same values, another position
    source = open_source([str(first), str(first), str(moved)])
    _, counts = clean_profiles(source.read_all())
    assert counts.rejected == {"duplicate_profile": 1, "duplicate_values": 1}
    with pytest.raises(TooFewProfilesError, match="duplicate_profile 1 .* duplicate_values 1"):
        build_in_memory(source)
    assert read_itp_file(str(first))["profile_id"] == "itp41grd0001"


def test_every_profile_rejected_by_qc_is_counted(tmp_path):
    path = _copy(DELAYED, tmp_path)
    with netCDF4.Dataset(path, "a") as ds:
        ds.variables["TEMP_ADJUSTED_QC"][0, :] = np.full(70, b"4")
    with pytest.raises(TooFewProfilesError, match=r"0 profile\(s\) passed quality control of the 1 read") as caught:
        build_in_memory(open_source(path))
    assert caught.value.rejected == {"no_valid_samples": 1}
