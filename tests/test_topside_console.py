"""The console without a terminal: completion on plain strings, the interactive app through prompt_toolkit's pipe
input, the persistent sequence number and the exact quantisation shown before sending."""

from __future__ import annotations

import io
import json
import sys
import threading
import time
from pathlib import Path

import pytest
from prompt_toolkit.input import create_pipe_input
from prompt_toolkit.output import DummyOutput

from topside.console import Console, ConsoleError, Options
from topside.console.app import PromptUI, ScriptUI, run_interactive, run_script
from topside.console.commands import TABLE, help_text
from topside.console.completion import Names, suggest
from topside.console.state import SequenceStore, is_ahead


def names() -> Names:
    return Names(casts=lambda: ["1", "2", "10"], ranks=lambda: ["1", "2", "3"], sets=lambda: ["eeof_itp_2013"],
                 levels=lambda: ["0=", "1="])


@pytest.mark.parametrize("text, kind, expected", [
    ("", "command", "cast"),
    ("se", "command", "send"),
    ("cast ", "cast", "--file"),
    ("cast 1", "cast", "10"),
    ("cast --file ", "file", None),
    ("mode ", "mode", "thesis"),
    ("show ", "rank", "3"),
    ("choose 2", "rank", "2"),
    ("select-set ", "set", "eeof_itp_2013"),
    ("base-offset 0=1.0 ", "level", "1="),
    ("help ", "command", "base-offset"),
])
def test_suggest(text, kind, expected):
    got_kind, candidates = suggest(text, names())
    assert got_kind == kind
    if expected is not None:
        assert expected in candidates


def test_suggested_commands_narrow_to_the_typed_prefix():
    """`suggest` offers every command (prompt_toolkit narrows them to the word typed): what the operator sees for
    "se" is exactly the commands that start so."""
    _, candidates = suggest("se", names())
    assert sorted(c for c in candidates if c.startswith("se")) == ["select-set", "send", "sets"]


def test_suggest_offers_nothing_past_the_arguments():
    assert suggest("show 1 sketch ", names()) == ("none", [])
    assert suggest("rank --all ", names()) == ("none", [])
    assert suggest("rank ", names())[1] == ["--top", "--all"]
    assert suggest("nonsense ", names()) == ("none", [])


def test_help_covers_every_command_within_80_columns():
    for command in TABLE:
        text = help_text(command.name)
        assert text.startswith(f"usage: {command.name}")
        assert all(len(line) < 80 for line in text.splitlines()), command.name
    assert all(len(line) < 80 for line in help_text().splitlines())


def typed(pipe, *chunks: str, pause_s: float = 0.15) -> threading.Thread:
    """Keys as a person types them: completion runs in the background, so a Tab needs a moment before Enter."""

    def feed():
        for chunk in chunks:
            time.sleep(pause_s)
            pipe.send_text(chunk)

    thread = threading.Thread(target=feed, daemon=True)
    thread.start()
    return thread


@pytest.fixture
def options(tmp_path, data_dir):
    return Options(data_dir=data_dir, vo_dir=data_dir, state_dir=tmp_path / "state", out_dir=tmp_path / "out")


def test_interactive_console_through_pipe_input(tmp_path, options):
    out, err = io.StringIO(), io.StringIO()
    history = tmp_path / "history"
    with create_pipe_input() as pipe:
        console = Console(options, PromptUI(pipe, DummyOutput()), out=out, err=err)
        # Tab completes "hel" to "help"; "mode th<Tab>" to "mode thesis"; an unknown command is an error line,
        # not the end of the console; Ctrl-D leaves.
        typed(pipe, "hel\t", "\r", "mode th\t", "\r", "frobnicate\r", "help choose\r", "\x04")
        assert run_interactive(console, history, input=pipe, output=DummyOutput()) == 0
    text = out.getvalue()
    assert "commands:" in text and "mode thesis" in text and "usage: choose N" in text
    assert "unknown command 'frobnicate'" in err.getvalue()
    assert console.mode == "thesis"
    saved = history.read_text()
    assert "help" in saved and "mode thesis" in saved

    # A second session finds the history: Up recalls the last line ("help choose"), Up again the one before.
    out, err = io.StringIO(), io.StringIO()
    with create_pipe_input() as pipe:
        console = Console(options, PromptUI(pipe, DummyOutput()), out=out, err=err)
        typed(pipe, "\x1b[A", "\x1b[A", "\r", "quit\r")
        run_interactive(console, history, input=pipe, output=DummyOutput())
    assert "frobnicate" in err.getvalue()  # the second Up recalled the bad command, which failed again
    assert console.mode == "full"


def test_interactive_confirmation_declines_by_default(options):
    with create_pipe_input() as pipe:
        ui = PromptUI(pipe, DummyOutput())
        pipe.send_text("\r")
        assert ui.confirm("send?") is False
        pipe.send_text("y\r")
        assert ui.confirm("send?") is True


def test_script_mode_stops_at_the_first_error_and_json_goes_to_the_right_stream(tmp_path, options):
    options.json = True
    script = tmp_path / "s.vo"
    script.write_text("# comment\nmode thesis\nhelp rank\nshow 1\nmode full\n")
    out, err = io.StringIO(), io.StringIO()
    console = Console(options, ScriptUI(False, err), out=out, err=err)
    assert run_script(console, str(script)) == 1
    assert console.mode == "thesis"  # "mode full" after the failing line never ran
    assert json.loads(out.getvalue().splitlines()[0])["help"].startswith("usage: rank")
    errors = [json.loads(line) for line in err.getvalue().splitlines() if line.startswith("{")]
    assert errors[0] == {"mode": "thesis"}
    assert errors[1]["kind"] == "NotReadyError" and errors[1]["line"] == "show 1"


def test_sequence_store_survives_restart_and_follows_the_vehicle(tmp_path):
    path = tmp_path / "seq.json"
    store = SequenceStore(path)
    assert [store.allocate(), store.allocate()] == [1, 2]
    assert SequenceStore(path).next_sequence == 3
    assert store.observe_vehicle(40) is True and SequenceStore(path).next_sequence == 41
    assert store.observe_vehicle(10) is False  # 41 is already ahead of 10
    store.next_sequence = 255
    assert store.allocate() == 255 and store.next_sequence == 0 and is_ahead(0, 255)
    path.write_text("{not json")
    with pytest.raises(ConsoleError, match="seq.json"):
        SequenceStore(path)


def test_quantised_weights_are_what_the_codec_decodes(options):
    console = Console(options, ScriptUI(False))
    weights = [-6.11249, 15.3685, 0.0, 2.2194, 0.0, -0.3216, -1.9944]
    prepared = console.builder.prepare_update(console.eof_set.set_id, weights, "test")
    sent = [item["weight"] for item in prepared.quantised["weights"]]
    assert sent == [-6.112, 15.369, 0.0, 2.219, 0.0, -0.322, -1.994]  # DCCL round half-up to 0.001
    assert [item["index"] for item in prepared.quantised["weights"]] == list(range(1, 8))
    assert prepared.size_bytes == 26 and not prepared.authenticated
    with pytest.raises(ConsoleError, match="weight"):
        console.builder.prepare_update(console.eof_set.set_id, [40.0] + weights[1:], "too large")


def test_ctrl_c_interrupts_a_ranking_not_the_console(tmp_path, options):
    import os
    import signal

    out, err = io.StringIO(), io.StringIO()
    calls = []

    def ctrl_c_at_first_progress(done, total, what):
        calls.append(done)
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGINT)  # what the terminal does on Ctrl-C, mid-ranking

    with create_pipe_input() as pipe:
        console = Console(options, PromptUI(pipe, DummyOutput()), out=out, err=err)
        console.execute("cast 2")
        console.ui.progress = ctrl_c_at_first_progress
        typed(pipe, "rank\r", "mode\r", "quit\r")
        run_interactive(console, tmp_path / "history", input=pipe, output=DummyOutput())
    assert "interrupted" in err.getvalue()
    assert len(calls) == 1  # the ranking stopped at once
    assert console.ranking is None  # nothing half-done was kept
    assert "mode full" in out.getvalue()  # and the console went on


def _cast2_csv(data_dir, path, header="depth_m,sound_speed_mps", bad_line: int | None = None):
    rows = [line.split(",") for line in (data_dir / "ctd_casts.csv").read_text().splitlines()[1:] if line.startswith("2,")]
    lines = [header] + [f"{r[3]},{r[6]}" for r in rows]
    if bad_line is not None:
        lines[bad_line - 1] = "12.5,not-a-number"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_cast_from_files_and_their_errors(tmp_path, options, data_dir):
    options.json = True
    out, err = io.StringIO(), io.StringIO()
    console = Console(options, ScriptUI(False, err), out=out, err=err)
    assert console.execute(f"cast --file {_cast2_csv(data_dir, tmp_path / 'ours.csv')}")
    assert json.loads(err.getvalue().splitlines()[-1])["covered_levels"] == 25
    theirs = _cast2_csv(data_dir, tmp_path / "theirs.csv", header="Depth (m),SV")
    assert not console.execute(f"cast --file {theirs}")  # unknown header names: say how to declare them
    assert "declare them" in json.loads(err.getvalue().splitlines()[-1])["error"]
    assert console.execute(f"cast --file {theirs} 'depth_m=Depth (m)' c_mps=SV")
    bad = _cast2_csv(data_dir, tmp_path / "bad.csv", bad_line=7)
    assert console.execute(f"cast --file {bad}")  # one bad row is skipped and named, not the whole cast lost
    record = json.loads(err.getvalue().splitlines()[-1])
    assert record["warnings"][0] == ("1 unreadable row(s) skipped (line 7: column 'sound_speed_mps': not a number:"
                                     " 'not-a-number')")
    assert record["samples"] == len(bad.read_text().splitlines()) - 2  # every data row but line 7
    garbled = tmp_path / "garbled.csv"
    garbled.write_text("depth_m,sound_speed_mps\n3,1440.1\n4,x\n5,y\n")
    assert not console.execute(f"cast --file {garbled}")  # mostly bad: not the file its header says
    message = json.loads(err.getvalue().splitlines()[-1])["error"]
    assert "garbled.csv:3" in message and "2 of 3 rows unreadable" in message  # the first bad line, the count


CASTS = Path(__file__).parent / "data" / "casts"


def test_cast_json_carries_the_gridded_casts_record(tmp_path, options):
    # A script must see what a person sees: where the cast was, how it was read, what was removed or filled in.
    options.json = True
    out, err = io.StringIO(), io.StringIO()
    console = Console(options, ScriptUI(False, err), out=out, err=err)
    assert console.execute(f"cast --file {CASTS / 'dPIRX003.cnv'}"), err.getvalue()
    # The cast's record, then (a temperate cast against the Arctic set) its outside-the-training warning.
    record, warning = map(json.loads, err.getvalue().splitlines()[-2:])
    assert warning["kind"] == "outside_training" and warning["cast"] == "dPIRX003.cnv"
    gridded = console.gridded
    assert record["provenance"] == console.cast.provenance and record["provenance"].startswith("dPIRX003.cnv")
    assert record["warnings"] == list(console.cast.warnings) and record["notes"] == list(gridded.notes)
    assert record["filled_depths_m"] == gridded.filled_ranges and record["filled_depths_m"].startswith("0-160")
    assert record["filled_levels_m"][:3] == [0.0, 2.0, 4.0] and record["min_depth_m"] > 160.0
    assert record["cast"] == "dPIRX003.cnv" and record["eof_set"] == console.eof_set_name  # the console's own keys
    assert console.execute(f"cast --file {CASTS / 'ctd001.cnv'}")
    record = json.loads(err.getvalue().splitlines()[-2])
    assert record["latitude_deg"] == pytest.approx(56 + 52.31 / 60)
    assert record["longitude_deg"] == pytest.approx(-(164 + 3.02 / 60))
    assert record["time"] == "2018-04-30T19:11:51+00:00" and record["warnings"] == []


def test_cast_text_shows_filled_in_depths_first_after_the_summary(tmp_path, options):
    out, err = io.StringIO(), io.StringIO()
    console = Console(options, ScriptUI(False, err), out=out, err=err)
    assert console.execute(f"cast --file {CASTS / 'dPIRX003.cnv'}"), err.getvalue()
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("dPIRX003.cnv (") and lines[1].startswith("  1 m bins to")
    assert lines[2].startswith("  FILLED IN, NOT MEASURED: 0-160, 179, ")  # before any note
    assert "(EOF levels 0, 2, 4, 6, 8, 10, 12, 15, 20," in " ".join(lines[2:5])
    assert all(len(line) < 80 for line in lines)
    assert console.execute("cast")  # shown again with the cast
    assert out.getvalue().splitlines()[len(lines) + 2] == lines[2]
    assert console.execute("cast 2")  # the ICEX20 casts fill nothing in: no such line
    assert "FILLED IN" not in out.getvalue().split("cast 2 (")[-1]


def test_cast_file_rsk_is_read_by_the_rsk_reader(tmp_path, options, monkeypatch):
    # An .rsk is an SQLite database: the CSV reader would refuse it as binary; the RBR reader says what it needs.
    options.json = True
    out, err = io.StringIO(), io.StringIO()
    console = Console(options, ScriptUI(False, err), out=out, err=err)
    path = tmp_path / "cast.rsk"
    path.write_bytes(b"SQLite format 3\x00")
    with monkeypatch.context() as patch:
        patch.setitem(sys.modules, "pyrsktools", None)  # as if the rbr extra were not installed
        assert not console.execute(f"cast --file {path}")
    assert "pip install 'virtual-ocean[rbr]'" in json.loads(err.getvalue().splitlines()[-1])["error"]
    assert not console.execute(f"cast --file {path} depth_m=Depth")
    assert "names its own columns" in json.loads(err.getvalue().splitlines()[-1])["error"]


def test_cast_file_rsk_loads_an_rbr_cast(tmp_path, options):
    pyrsktools = pytest.importorskip("pyrsktools")
    pressure = [0.5 + 0.5 * i for i in range(120)]  # a 60 m down-cast at 0.5 dbar steps
    lines = ['"timestamp (ms)","conductivity (mS/cm)","temperature (°C)","pressure (dbar)"']
    lines += [f"{1583733900000 + 250 * i},{26.0 + 0.01 * p:.4f},{-1.5 + 0.02 * p:.4f},{p + 10.1325:.4f}"
              for i, p in enumerate(pressure)]
    (tmp_path / "cast.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    rsk = pyrsktools.RSK.csv2rsk(str(tmp_path / "cast.csv"), model="RBRconcerto", serialID=60662)
    written = tmp_path / Path(rsk.RSK2RSK(outputDir=str(tmp_path), suffix="concerto")).name
    options.json = True
    out, err = io.StringIO(), io.StringIO()
    console = Console(options, ScriptUI(False, err), out=out, err=err)
    assert console.execute(f"cast --file {written}"), err.getvalue()
    record = json.loads(err.getvalue().splitlines()[-1])
    assert record["source"] == "RBRconcerto" and record["samples"] == 120 and record["deepest_bin_m"] >= 59.0


def test_sets_show_and_plot_through_the_console(tmp_path, options):
    options.json = True
    out, err = io.StringIO(), io.StringIO()
    console = Console(options, ScriptUI(False, err), out=out, err=err)
    for line in ("cast 2", "mode thesis", "rank", "sets", "show 2", "plot 2"):
        assert console.execute(line), err.getvalue()
    options.json = False
    assert console.execute("rank --json")  # a trailing --json: this one result as JSON, one object per row
    rows = [json.loads(line) for line in out.getvalue().splitlines()[-64:]]
    assert [r["rank"] for r in rows] == list(range(1, 65)) and rows[0]["combo"] == 107
    records = [json.loads(line) for line in out.getvalue().splitlines()[:-64]]
    sets = [r for r in records if "good_share" in r]
    assert sets and sets[0]["file"] == "eeof_itp_2013" and sets[0]["best_eofs"] == [1, 2, 4, 6, 7]
    shown = next(r for r in records if "percentiles" in r)
    assert shown["rank"] == 2 and shown["combo"] == 124 and len(shown["ranging_error"]) == 6
    figures = next(r for r in records if "figures" in r)["figures"]
    assert len(figures) == 5 and all(Path(f).stat().st_size > 10_000 for f in figures)
