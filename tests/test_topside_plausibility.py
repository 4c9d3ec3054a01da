"""`rank` warns about a cast outside the EOF set's training (with the figure) and marks rows that cannot be sent;
`choose` refuses such a row naming the EOF and the bound, instead of failing later with a codec message."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from topside.console import Console, Options
from topside.console.app import ScriptUI

CASTS = Path(__file__).parent / "data" / "casts"


def session(tmp_path, data_dir, *lines: str, json_mode: bool = True, **extra):
    options = Options(data_dir=data_dir, vo_dir=data_dir, state_dir=tmp_path / "state", out_dir=tmp_path / "out",
                      json=json_mode, **extra)
    out, err = io.StringIO(), io.StringIO()
    console = Console(options, ScriptUI(False, err, json_lines=json_mode), out=out, err=err)
    results = [console.execute(line) for line in lines]
    return console, results, out.getvalue(), err.getvalue()


def test_a_temperate_cast_warns_marks_every_row_and_choose_refuses(tmp_path, data_dir):
    console, ok, out, err = session(tmp_path, data_dir, f"cast --file {CASTS / 'ctd001.cnv'}", "mode thesis", "rank",
                                    "choose 1")
    assert ok == [True, True, True, False]
    rows = [json.loads(line) for line in out.splitlines()]
    assert len(rows) == 63 and not any(r["sendable"] for r in rows) and {r["send"] for r in rows} == {"NO"}
    assert all(r["refusal"] for r in rows)
    records = [json.loads(line) for line in err.splitlines()]  # stderr: JSON objects only
    outside = next(r for r in records if r.get("kind") == "outside_training")
    assert outside["residual_max_mps"] == pytest.approx(21.78, abs=0.05) and outside["residual_depth_m"] == 0.0
    assert "21.8 m/s at 0 m" in outside["warning"]
    unsendable = next(r for r in records if r.get("kind") == "unsendable_rows")
    assert unsendable["rows"] == 63 and unsendable["best_sendable_rank"] is None
    refusal = records[-1]
    assert refusal["kind"] == "UnsendableRow" and refusal["rank"] == 1
    assert refusal["eof"] == 2 and refusal["bound"] == "wire" and refusal["high_mps"] == 32.767
    assert refusal["error"].startswith("rank 1 cannot be sent: EOF 2's weight 54.275 m/s is outside the codec's"
                                       " bounds -32.768..32.767 m/s")
    assert "codec" not in refusal["error"].split("EofWeight.weight")[1]  # not the codec's own message
    assert console.prepared is None


def test_the_text_table_has_a_send_column_and_fits_the_screen(tmp_path, data_dir):
    _, ok, out, _ = session(tmp_path, data_dir, f"cast --file {CASTS / 'ctd001.cnv'}", "mode thesis", "rank",
                            json_mode=False)
    shown = out.split("mode thesis\n", 1)[1]
    lines = shown.splitlines()
    assert lines[1].endswith("penalty  send") and lines[2].split()[-1] == "NO"
    assert any(line.startswith("WARNING: ctd001.cnv lies outside what set eeof_itp_2013 was trained on") for line in lines)
    assert len(lines) <= 21 and all(len(line) < 80 for line in lines)  # with `vo> rank`, the prompt, the toolbar: 24


def test_an_icex20_cast_ranks_without_warnings_and_sends_rank_1(tmp_path, data_dir):
    console, ok, out, err = session(tmp_path, data_dir, "cast 2", "mode thesis", "rank", "choose 1")
    assert all(ok)
    records = [json.loads(line) for line in err.splitlines()]
    assert not [r for r in records if r.get("kind") in ("outside_training", "unsendable_rows")]
    rows = [json.loads(line) for line in out.splitlines() if '"combo"' in line and '"penalty"' in line]
    assert rows[0]["combo"] == 107 and rows[0]["sendable"] is True
    assert console.prepared is not None and console.prepared.name == "EnvironmentUpdate"


def test_the_vehicles_kde_margin_moves_rows_from_kde_to_no(tmp_path, data_dir):
    # With the vehicle's margin 0 it accepts only the KDE support itself: exactly the rows marked "kde" at the
    # default margin become "NO", the rest stay as they were.
    def marks(margin):
        _, _, out, _ = session(tmp_path, data_dir, "cast 6", "mode thesis", "rank", kde_margin=margin)
        return {r["combo"]: r["send"] for r in map(json.loads, out.splitlines()) if "send" in r}

    default, strict = marks(0.25), marks(0.0)
    assert "kde" in default.values()  # cast 6 has fits past the training KDE
    assert "kde" not in strict.values()
    for combo, mark in default.items():
        assert strict[combo] == ("NO" if mark == "kde" else mark)


def test_the_cast_itself_warns_before_any_ranking(tmp_path, data_dir):
    # `rank` takes a minute (or fails): whether the set can represent the cast at all is said at `cast`.
    console, ok, out, err = session(tmp_path, data_dir, f"cast --file {CASTS / 'sta0860.cnv'}", "cast 2",
                                    json_mode=False)
    assert ok == [True, True]
    first, second = out.split("cast 2 (RBR", 1)
    assert ("WARNING: sta0860.cnv lies outside what set eeof_itp_2013 was trained on: 89.3 m/s at 0 m"
            in " ".join(first.split()))
    assert "WARNING" not in second and console.plausibility is not None and not console.plausibility.outside
