"""A console used for a while: quitting with a prepared, unsent message asks first (a script refuses without
--yes); `port DEVICE` with a bad device keeps the console (and any link) as it was; help lists `port`."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import pytest
from prompt_toolkit.input import create_pipe_input
from prompt_toolkit.output import DummyOutput

from topside.console import Console, Options
from topside.console.app import PromptUI, ScriptUI, run_interactive
from topside.console.commands import help_text
from topside.console.completion import Names, suggest
from test_topside_console import typed

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def options(tmp_path, data_dir):
    return Options(data_dir=data_dir, vo_dir=data_dir, state_dir=tmp_path / "state", out_dir=tmp_path / "out")


def run_vo(tmp_path, script: str, *args: str):
    path = tmp_path / "s.vo"
    path.write_text(script)
    return subprocess.run([sys.executable, "-m", "vocli", "topside", "--state-dir", str(tmp_path / "state"),
                           "--script", str(path), *args], cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_a_scripts_quit_refuses_to_drop_a_prepared_message_without_yes(tmp_path):
    refused = run_vo(tmp_path, "select-set eeof_itp_2013\nquit\nhelp\n")
    assert refused.returncode == 1
    text = " ".join(refused.stderr.split())
    assert "not quitting: EnvironmentSelect (switch to set eeof_itp_2013) is prepared and was never sent" in text
    assert "a script drops it only with --yes" in text and "stopped at `quit`" in text
    allowed = run_vo(tmp_path, "select-set eeof_itp_2013\nquit\nhelp\n", "--yes", "--json")
    assert allowed.returncode == 0 and "help" not in allowed.stdout  # `help` after quit never ran
    records = [json.loads(line) for line in allowed.stderr.splitlines()]
    assert {"confirm", "answer"} <= set(records[-1]) and records[-1]["answer"] is True
    assert run_vo(tmp_path, "select-set eeof_itp_2013\n").returncode == 0  # the end of a script is not `quit`
    assert run_vo(tmp_path, "help\nquit\n").returncode == 0  # nothing prepared: nothing to ask


def test_interactive_quit_asks_and_the_session_goes_on_when_declined(tmp_path, options):
    out, err = io.StringIO(), io.StringIO()
    with create_pipe_input() as pipe:
        console = Console(options, PromptUI(pipe, DummyOutput()), out=out, err=err)
        # quit -> asked, Enter declines; the session goes on; Ctrl-D -> asked again, y leaves
        typed(pipe, "select-set eeof_itp_2013\r", "quit\r", "\r", "mode thesis\r", "\x04", "y\r", pause_s=0.3)
        assert run_interactive(console, tmp_path / "history", input=pipe, output=DummyOutput()) == 0
    text = out.getvalue()
    assert "not quitting: `send` transmits EnvironmentSelect" in text
    assert console.mode == "thesis"


def test_a_second_ctrl_d_leaves_even_with_a_prepared_message(tmp_path, options):
    out, err = io.StringIO(), io.StringIO()
    with create_pipe_input() as pipe:
        console = Console(options, PromptUI(pipe, DummyOutput()), out=out, err=err)
        # Ctrl-D asks; Ctrl-D at the question declines; Ctrl-D again at the prompt leaves, saying what was dropped
        typed(pipe, "select-set eeof_itp_2013\r", "\x04", "\x04", "\x04", pause_s=0.3)
        assert run_interactive(console, tmp_path / "history", input=pipe, output=DummyOutput()) == 0
    assert "leaving: EnvironmentSelect (switch to set eeof_itp_2013) was not sent" in err.getvalue()


@pytest.mark.parametrize("modem_id", [16, None])  # told the id, or to learn it in the handshake: the open fails first
def test_port_with_a_bad_device_keeps_the_console_as_it_was(tmp_path, options, modem_id):
    options.modem_id = modem_id
    options.json = True
    out, err = io.StringIO(), io.StringIO()
    console = Console(options, ScriptUI(False, err, json_lines=True), out=out, err=err)
    assert console.execute("cast 2") and console.execute("select-set eeof_itp_2013")
    cast, prepared = console.cast, console.prepared
    assert not console.execute(f"port {tmp_path / 'no-such-tty'}")
    record = json.loads(err.getvalue().splitlines()[-1])
    assert record["kind"] == "LinkError" and record["error"].startswith(f"port {tmp_path / 'no-such-tty'} not attached")
    assert "cannot open the topside modem port" in record["error"] and "no-such-tty" in record["error"]
    assert console.link is None and console.cast is cast and console.prepared is prepared
    assert not console.execute("port")  # usage
    assert "usage: port DEVICE" in json.loads(err.getvalue().splitlines()[-1])["error"]


def test_help_and_completion_know_port_and_show_pages():
    assert "port DEVICE" in help_text() and help_text("port").startswith("usage: port DEVICE")
    assert help_text("show").startswith("usage: show N [sketch]")
    names = Names(ranks=lambda: ["1", "2"])
    assert suggest("show 1 ", names) == ("page", ["sketch"])
    assert suggest("port ", names)[0] == "file"
