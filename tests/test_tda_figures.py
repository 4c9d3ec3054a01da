"""The TDA figures (`plot N`) say what they show: fitted axes, units, cast and UTC in titles, complete legends.

Checked on ICEX20 cast 2 and on a synthetic temperate cast near 1500 m/s, where the old fixed 1425-1465 m/s axis
hid the whole cast. The checks themselves are shown to fail on a figure with those defects.
"""

from __future__ import annotations

from datetime import datetime
from zoneinfo import ZoneInfo

import numpy as np
import pytest

from figure_checks import legend_problems, limit_problems, title_text, unit_problems
from onboard.acoustics.soundspeed import mackenzie
from onboard.acoustics.vofile import read_vo_file
from topside.tda import FIGURE_NAMES, load_casts_csv, preprocess, rank, select_cast
from topside.tda.figures import _figure, tda_figures
from topside.tda.ingest import Cast

pytestmark = pytest.mark.filterwarnings("ignore::onboard.acoustics.soundspeed.SoundSpeedRangeWarning")

DEPTH_WINDOWED = {"all-combinations", "env-error"}  # these show the cast's depths, not the EOF set's 5000 m


@pytest.fixture(scope="module")
def eof_set(data_dir):
    return read_vo_file(data_dir / "eeof_itp_2013.nc")


@pytest.fixture(scope="module")
def cast2_ranking(data_dir, eof_set):
    cast = select_cast(load_casts_csv(data_dir / "ctd_casts.csv"), number=2)
    return rank(preprocess(cast, eof_set.depth_m), eof_set, mode="thesis")


@pytest.fixture(scope="module")
def temperate_ranking(eof_set):
    z = np.arange(0.0, 301.0, 1.0)
    t = 10.0 + 8.0 * np.exp(-z / 60.0)
    s = np.full_like(z, 35.2)
    cast = Cast("temperate_test", datetime(2021, 7, 1, 12, 30, tzinfo=ZoneInfo("Europe/Lisbon")), 38.5, -9.5, z,
                mackenzie(t, s, z), t, s, "csv", "synthetic temperate profile", None)
    return rank(preprocess(cast, eof_set.depth_m), eof_set, mode="thesis")


def _check(ranking, cast_text: str, utc_text: str):
    row = ranking.row(1)
    figures = dict(zip(FIGURE_NAMES, tda_figures(ranking, row)))
    problems = []
    for name, figure in figures.items():
        titles = title_text(figure)
        if cast_text not in titles or utc_text not in titles or "UTC" not in titles:
            problems.append(f"{name}: title {titles!r} lacks {cast_text!r} / {utc_text!r} UTC")
        problems += [f"{name}: {p}" for p in legend_problems(figure)]
        for ax in figure.axes:
            problems += [f"{name}: {p}" for p in limit_problems(ax, depth_window=name in DEPTH_WINDOWED)]
            problems += [f"{name}: {p}" for p in unit_problems(ax)]
    assert not problems, "\n".join(problems)
    return figures


def test_cast2_figures_fit_their_data_and_say_what_they_show(cast2_ranking):
    figures = _check(cast2_ranking, "cast 2", "2020-03-09 14:05 UTC")  # 06:05 AKDT is UTC-8
    assert "AKDT" in title_text(figures["all-combinations"])
    box = [t.get_text() for t in figures["all-combinations"].axes[0].texts]
    assert any(text.count("m/s") == len(cast2_ranking.row(1).weights) for text in box), box


def test_temperate_cast_is_inside_the_sound_speed_axis(temperate_ranking):
    figures = _check(temperate_ranking, "temperate_test", "2021-07-01 11:30 UTC")  # WEST is UTC+1
    low, high = figures["all-combinations"].axes[0].get_xlim()
    cast_c = temperate_ranking.gridded.bin_c_mps
    assert low < cast_c.min() and cast_c.max() < high and high > 1500.0


def test_ray_shifts_are_drawn_in_metres(cast2_ranking):
    figure = tda_figures(cast2_ranking, cast2_ranking.row(1))[FIGURE_NAMES.index("ray-shift")]
    first = figure.axes[0].collections[0].get_offsets()
    assert np.allclose(first[:, 0], cast2_ranking.shift_r_m[:, :, 0].ravel(), equal_nan=True)
    assert np.allclose(first[:, 1], cast2_ranking.shift_z_m[:, :, 0].ravel(), equal_nan=True)
    assert all("(m" in ax.get_xlabel() and "(m" in ax.get_ylabel() for ax in figure.axes)


def test_the_checks_catch_the_old_defects():
    figure = _figure(4.0, 4.0)
    ax = figure.add_subplot(1, 1, 1)
    ax.plot([1500.0, 1510.0], [0.0, 100.0])  # unlabelled, not in a legend
    ax.scatter([1505.0], [50.0], label="cast")
    ax.legend()
    ax.set_xlim(1425, 1465)
    ax.set_xlabel("sound speed")
    ax.set_ylabel("% depth shift")
    ax.set_title("CTD: RBR at 2020 Mar 09 0605")
    assert limit_problems(ax) and len(unit_problems(ax)) == 2 and len(legend_problems(figure)) == 1
    assert "UTC" not in title_text(figure)
    wide = _figure(4.0, 4.0).add_subplot(1, 1, 1)
    wide.plot([1440.0, 1441.0], [0.0, 1.0])
    wide.set_xlim(1300, 1600)
    assert any("fills less" in p for p in limit_problems(wide))
