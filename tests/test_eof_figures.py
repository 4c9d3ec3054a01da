"""`vo eof build --figures`: the build figures name the inputs and their UTC time span, fit their axes, carry units."""

from __future__ import annotations

from pathlib import Path

import pytest

from figure_checks import legend_problems, limit_problems, title_text, unit_problems
from topside.eof import build_in_memory, open_source
from topside.eof.figures import build_figures

pytestmark = pytest.mark.filterwarnings("ignore::onboard.acoustics.soundspeed.SoundSpeedRangeWarning")
ARGO = Path(__file__).parent / "data" / "eof" / "2900313_prof.nc"


def test_build_figures_of_real_argo_profiles_say_what_they_show():
    result = build_in_memory(open_source(ARGO))
    problems = []
    for figure in build_figures(result):
        title = title_text(figure).replace("\n", " ")  # wrapped at spaces: the path length varies by checkout
        if "2900313_prof.nc" not in title or "2003-08-13 08:47 to 2003-10-22 08:05 UTC" not in title:
            problems.append(f"title {title!r} lacks the inputs or their UTC span")
        problems += legend_problems(figure)
        for ax in figure.axes:
            if ax.get_visible() and ax.axison:
                problems += limit_problems(ax, depth_window=True) + unit_problems(ax)
    assert not problems, "\n".join(problems)
    assert result.report["time_span_utc"] == ["2003-08-13T08:47:42Z", "2003-10-22T08:05:03Z"]
