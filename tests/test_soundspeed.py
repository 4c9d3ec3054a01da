import csv
import warnings
from pathlib import Path

import numpy as np
import pytest

from onboard.acoustics import soundspeed as ss
from onboard import read_ctd_casts

CHECKS = [row for row in csv.reader((Path(__file__).parent / "checkvalues" / "soundspeed.csv").open()) if row and not row[0].startswith("#")]


@pytest.mark.parametrize("equation,t,s,zp,expected,tolerance,source", CHECKS, ids=[f"{r[0]}-{r[4]}" for r in CHECKS])
def test_published_check_values(equation, t, s, zp, expected, tolerance, source):
    value = getattr(ss, equation)(float(t), float(s), float(zp))
    assert value == pytest.approx(float(expected), abs=float(tolerance)), source


def test_del_grosso_agrees_with_unesco_in_the_open_ocean():
    t = np.array([2.0, 10.0, 20.0, 4.0])
    s = np.array([34.5, 35.0, 36.0, 34.9])
    p = np.array([0.0, 1000.0, 100.0, 4000.0])
    # The two standards differ by tenths of a m/s; UNESCO runs ~0.6 m/s fast at 4000 dbar (Dushaw et al. 1993).
    difference = ss.del_grosso(t, s, p) - ss.unesco(t, s, p)
    assert np.max(np.abs(difference)) < 0.7
    assert difference[3] < -0.4


def test_saunders_depth_matches_the_unesco_check_value_and_inverts():
    # Fofonoff & Millard (1983): 10000 dbar at 30 deg latitude is 9712.653 m; Saunders is good to 0.1 %.
    assert ss.pressure_to_depth(10000.0, 30.0) == pytest.approx(9712.653, rel=1e-3)
    z = np.linspace(0.0, 8000.0, 17)
    assert np.allclose(ss.pressure_to_depth(ss.depth_to_pressure(z, 71.2), 71.2), z, atol=1e-9)


def test_out_of_range_input_warns_once_and_still_computes():
    ss._warned.clear()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        first = ss.mackenzie(-1.5, 24.0, 20.0)
        ss.mackenzie(-1.5, 23.0, 25.0)
    messages = [str(w.message) for w in caught if issubclass(w.category, ss.SoundSpeedRangeWarning)]
    assert len(messages) == 1 and "salinity" in messages[0] and "24" in messages[0]
    assert 1425.0 < first < 1440.0


def test_unesco_accepts_polar_water_and_still_warns_below_minus_2_degc():
    # Arctic water between the freezing point and 0 degC is ordinary: no warning (the paper's fit starts at 0 degC,
    # the equation is routinely used to -2 degC; see the module docstring).
    ss._warned.clear()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ss.unesco(np.array([-1.9, -1.2, 0.5]), np.array([28.0, 31.0, 34.9]), np.array([0.0, 50.0, 300.0]))
    assert not [w for w in caught if issubclass(w.category, ss.SoundSpeedRangeWarning)]
    assert ss.outside_validity("unesco", -1.9, 30.0, 10.0) == ()
    (problem,) = ss.outside_validity("unesco", np.array([-2.5, 1.0]), 30.0, 10.0)
    assert "temperature spans -2.5..1 degC" in problem and "-2..40" in problem


def test_outside_validity_answers_every_call_while_the_warning_comes_once():
    ss._warned.clear()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ss.mackenzie(5.0, 20.0, 10.0)
        ss.mackenzie(5.0, 20.0, 10.0)
    assert len([w for w in caught if issubclass(w.category, ss.SoundSpeedRangeWarning)]) == 1
    assert len(ss.outside_validity("mackenzie", 5.0, 20.0, 10.0)) == 1
    assert len(ss.outside_validity("mackenzie", 5.0, 20.0, 10.0)) == 1
    # Del Grosso's pressure range is in kg/cm^2; the check converts from dbar as the function does.
    assert ss.outside_validity("del_grosso", 5.0, 35.0, 9000.0) == ()
    assert "pressure" in ss.outside_validity("del_grosso", 5.0, 35.0, 9900.0)[0]


def test_vectorised_and_scalar_results_agree():
    t, s, z = np.array([0.0, 5.0]), np.array([30.0, 34.0]), np.array([10.0, 500.0])
    vector = ss.unesco(t, s, z)
    assert isinstance(ss.unesco(0.0, 30.0, 10.0), float)
    assert vector[1] == pytest.approx(ss.unesco(5.0, 34.0, 500.0))


def _median_offsets(data_dir):
    casts = read_ctd_casts(data_dir / "ctd_casts.csv")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ss.SoundSpeedRangeWarning)
        out = {}
        for instrument in ("RBR", "XCTD"):
            chosen = [c for c in casts.values() if c.instrument == instrument]
            t = np.concatenate([c.temperature_c for c in chosen])
            s = np.concatenate([c.salinity_psu for c in chosen])
            z = np.concatenate([c.depth_m for c in chosen])
            c_inst = np.concatenate([c.sound_speed_mps for c in chosen])
            out[instrument] = (
                np.median(np.abs(ss.unesco(t, s, ss.depth_to_pressure(z, 71.18)) - c_inst)),
                np.median(np.abs(ss.unesco(t, s, z) - c_inst)),
            )
    return out


def test_unesco_reproduces_the_icex20_instrument_sound_speeds(data_dir):
    offsets = _median_offsets(data_dir)
    # RBR: UNESCO with the Saunders pressure reproduces the instrument to well within 0.05 m/s.
    assert offsets["RBR"][0] < 0.05
    # XCTD: the vendor software evidently feeds depth (m) as pressure (dbar); with that reading it matches to
    # 0.05 m/s, while the physically right pressure puts it ~0.1 m/s (its depth-pressure difference) away.
    assert offsets["XCTD"][1] < 0.05
    assert offsets["XCTD"][0] > 0.05
