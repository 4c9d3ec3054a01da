"""Plausibility of a cast against an EOF set, and of a ranked row's weights against the training KDE, the
vehicle's bounds and the codec's: the figures on real casts (ICEX20 inside, a temperate Sea-Bird cast outside)."""

from __future__ import annotations

from pathlib import Path

import pytest

from onboard.acoustics.vofile import read_vo_file
from onboard.daemon.state import weight_bounds
from topside import tda
from topside.console.messages import MessageBuilder

CASTS = Path(__file__).parent / "data" / "casts"


@pytest.fixture(scope="module")
def eof_set(data_dir):
    return read_vo_file(data_dir / "eeof_itp_2013.nc")


@pytest.fixture(scope="module")
def bounds(eof_set):
    return tda.WeightBounds.for_set(eof_set, 0.25, MessageBuilder().weight_wire_bounds())


def test_the_icex20_casts_lie_inside_the_icex20_set(data_dir, eof_set):
    for cast in tda.load_casts_csv(data_dir / "ctd_casts.csv"):
        check = tda.training_check(tda.preprocess(cast, eof_set.depth_m), eof_set)
        assert not check.outside and check.text() == "", (cast.number, check)
        assert check.residual_max_mps < 4.0  # cast 8 is the farthest, 3.6 m/s at 40 m


def test_a_temperate_cast_lies_outside_with_the_figure(eof_set):
    gridded = tda.preprocess(tda.load_cnv(CASTS / "ctd001.cnv"), eof_set.depth_m)  # Bering Sea, 3.6 degC
    check = tda.training_check(gridded, eof_set)
    assert check.outside
    assert check.residual_max_mps == pytest.approx(21.78, abs=0.05) and check.residual_depth_m == 0.0
    assert check.mean_deviation_max_mps == pytest.approx(28.04, abs=0.05) and check.levels == 16
    text = check.text()
    assert "21.8 m/s at 0 m" in text and "limit 5" in text and "eeof_itp_2013" in text
    # The in-support weights really are inside the supports (that is what the residual is measured against).
    for k, w in enumerate(check.weights_mps):
        assert eof_set.kde_weight_mps[k, 0] - 1e-9 <= w <= eof_set.kde_weight_mps[k, -1] + 1e-9


def test_bounds_are_the_vehicles_own_and_the_codecs(eof_set, bounds):
    assert list(bounds.vehicle) == weight_bounds(eof_set, 0.25)  # the function the vehicle runs
    assert bounds.wire == (-32.768, 32.767)  # codec/messages/environment.toml EofWeight.weight
    assert bounds.kde[1] == pytest.approx((-12.214, 17.667), abs=1e-3)


def test_rows_are_judged_against_each_bound(bounds):
    inside = tda.check_row([-6.1, 15.4, 0, 2.2, 0, -0.3, -2.0], (1, 2, 4, 6, 7), bounds)
    assert inside.sendable and inside.mark == "ok" and inside.refusal() is None
    atypical = tda.check_row([0, 20.0, 0, 0, 0, 0, 0], (2,), bounds)  # past the KDE (17.667), inside the vehicle's
    assert atypical.sendable and atypical.mark == "kde" and atypical.outside_kde == (2,)
    vehicle = tda.check_row([0, 26.0, 0, 0, 0, 0, 0], (2,), bounds)  # past the vehicle's 25.137, not the codec's
    assert not vehicle.sendable and vehicle.mark == "NO"
    assert vehicle.refusal() == ("EOF 2's weight 26.000 m/s is outside what the vehicle accepts -19.684..25.137 m/s"
                                 " (EOF 2's KDE support -12.214..17.667 widened by kde_margin 0.25)")
    wire = tda.check_row([201.8, 154.7, 0, 0, 0, 0, 86.6], (1, 2, 7), bounds)
    first = wire.first_refusal()
    assert (first.eof, first.bound) == (1, "wire")
    assert wire.refusal().startswith("EOF 1's weight 201.800 m/s is outside the codec's bounds -32.768..32.767 m/s")
    assert wire.refusal().endswith("; EOFs 2, 7 too")
    assert tda.check_row([0, 0, 0, 0, 0, 0, 0], (), bounds).sendable  # the set's mean profile
