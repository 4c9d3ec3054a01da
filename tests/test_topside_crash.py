"""The console never dies on a command: an unexpected exception below a handler (here the ray tracer raising
ZeroDivisionError, as it did for casts whose source depth sits on a local minimum) is one line on screen, its
traceback goes to STATE_DIR/topside_errors.log, the interactive session goes on, and a script stops with exit
status 3 (an internal error), never 1 (a failed command)."""

from __future__ import annotations

import io
import json

import pytest
from prompt_toolkit.input import create_pipe_input
from prompt_toolkit.output import DummyOutput

import topside.console as console_package
from topside.console import Console, Options
from topside.console.app import PromptUI, ScriptUI, run_interactive, run_script
from topside.console.errors import EXIT_FAILED, EXIT_INTERNAL
from test_topside_console import typed


@pytest.fixture
def options(tmp_path, data_dir):
    return Options(data_dir=data_dir, vo_dir=data_dir, state_dir=tmp_path / "state", out_dir=tmp_path / "out")


@pytest.fixture
def broken_tracer(monkeypatch):
    """The exact tracer of `rank` (full mode) divides by zero, as the real one did on a local minimum."""
    from topside.tda import tracing

    def exact_timefronts(*args, **kwargs):
        return 1.0 / 0.0

    monkeypatch.setattr(tracing, "exact_timefronts", exact_timefronts)


def test_script_mode_reports_one_line_logs_the_traceback_and_exits_3(tmp_path, options, broken_tracer):
    script = tmp_path / "s.vo"
    script.write_text("cast 2\nrank\nmode thesis\n")
    out, err = io.StringIO(), io.StringIO()
    console = Console(options, ScriptUI(False, err), out=out, err=err)
    assert run_script(console, str(script)) == EXIT_INTERNAL
    text = err.getvalue()
    assert "Traceback" not in text and "File \"" not in text
    # One message (folded at 80 columns, continuation indented), nothing else between the prompt lines.
    message = text.split("vo> rank\n", 1)[1].split(f"{script}:2:")[0].replace("\n  ", " ").strip()
    log = options.state_dir / "topside_errors.log"
    assert message.startswith("internal error in `rank`: ZeroDivisionError: float division by zero")
    assert "\n" not in message and str(log) in message
    logged = log.read_text()
    assert "command: rank" in logged and "Traceback (most recent call last)" in logged
    assert "in exact_timefronts" in logged and logged.rstrip().endswith("ZeroDivisionError: float division by zero")
    assert f"{script}:2: stopped at `rank`" in text.replace("\n  ", " ")
    assert console.mode == "full" and console.cast is not None  # the next line never ran; the cast is kept


def test_a_failed_command_still_exits_1_not_3(tmp_path, options):
    script = tmp_path / "s.vo"
    script.write_text("show 1\n")
    console = Console(options, ScriptUI(False, io.StringIO()), out=io.StringIO(), err=io.StringIO())
    assert run_script(console, str(script)) == EXIT_FAILED
    assert not (options.state_dir / "topside_errors.log").exists()


def test_json_mode_reports_the_crash_as_a_json_object(tmp_path, options, broken_tracer):
    options.json = True
    script = tmp_path / "s.vo"
    script.write_text("cast 2\nrank\n")
    out, err = io.StringIO(), io.StringIO()
    console = Console(options, ScriptUI(False, err, json_lines=True), out=out, err=err)
    assert run_script(console, str(script)) == EXIT_INTERNAL
    records = [json.loads(line) for line in err.getvalue().splitlines()]  # every stderr line is JSON
    crash = next(r for r in records if r.get("kind") == "InternalError")
    assert crash["exception"] == "ZeroDivisionError" and crash["line"] == "rank"
    assert crash["log"] == str(options.state_dir / "topside_errors.log")
    assert records[-1]["exit"] == EXIT_INTERNAL and records[-1]["line_number"] == 2


def test_the_interactive_console_goes_on_after_an_internal_error(tmp_path, options, broken_tracer):
    out, err = io.StringIO(), io.StringIO()
    with create_pipe_input() as pipe:
        console = Console(options, PromptUI(pipe, DummyOutput()), out=out, err=err)
        typed(pipe, "cast 2\r", "rank\r", "mode thesis\r", "cast\r", "quit\r", pause_s=0.3)
        assert run_interactive(console, tmp_path / "history", input=pipe, output=DummyOutput()) == 0
    assert "internal error in `rank`: ZeroDivisionError" in err.getvalue()
    assert "Traceback" not in err.getvalue() + out.getvalue()
    assert console.mode == "thesis"  # the commands after the crash ran
    assert out.getvalue().count("cast 2 (RBR") == 2  # and the cast survived it
    assert "in exact_timefronts" in (options.state_dir / "topside_errors.log").read_text()


def test_a_crash_outside_any_command_exits_3_with_one_json_line(tmp_path, options, monkeypatch, capsys):
    # The console cannot even start (a bug in its set-up): still one line and the log, status 3, not a traceback.
    from topside.console import core

    def broken(*args, **kwargs):
        raise KeyError("next_sequence")

    monkeypatch.setattr(core, "SequenceStore", broken)
    options.json = True
    script = tmp_path / "s.vo"
    script.write_text("help\n")
    assert console_package.main(options, script=str(script)) == EXIT_INTERNAL
    [line] = capsys.readouterr().err.splitlines()
    record = json.loads(line)
    assert record["kind"] == "InternalError" and record["exception"] == "KeyError" and record["exit"] == EXIT_INTERNAL
    assert "KeyError: 'next_sequence'" in (options.state_dir / "topside_errors.log").read_text()


def test_an_unwritable_state_dir_sends_the_log_to_the_temporary_folder(tmp_path, data_dir, monkeypatch):
    import tempfile

    from topside.console.crashlog import CrashLog

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    blocked = tmp_path / "not-a-folder"
    blocked.write_text("a file where the state folder should be")
    try:
        raise ZeroDivisionError("division by zero")
    except ZeroDivisionError as exc:
        crash = CrashLog(blocked).record(exc, "rank")
    assert crash.log_path is not None and crash.log_path.parent == tmp_path / "tmp"
    assert "ZeroDivisionError" in crash.log_path.read_text() and str(crash.log_path) in crash.text()
