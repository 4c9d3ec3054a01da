"""`vo topside` in a real 80 x 24 terminal (tmux), read back with capture-pane: help, Tab completion, the bottom
toolbar, history across restarts and a ranking. Skipped, with the reason, where tmux is not installed."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(shutil.which("tmux") is None,
                                reason="tmux is not installed (apt-get install -y tmux); the pipe-input tests still run")


class Screen:
    def __init__(self, tmp_path: Path):
        self.name = f"vo-{uuid.uuid4().hex[:8]}"
        self.state = tmp_path / "state"
        self.tmp_path = tmp_path

    def start(self) -> None:
        command = (f"cd {ROOT} && VO_STATE_DIR={self.state} {sys.executable} -m vocli topside --out {self.tmp_path / 'out'}")
        subprocess.run(["tmux", "new-session", "-d", "-s", self.name, "-x", "80", "-y", "24", command], check=True,
                       env=dict(os.environ, TERM="xterm-256color"))
        self.wait_for("vo>")

    def keys(self, *keys: str) -> None:
        for key in keys:
            subprocess.run(["tmux", "send-keys", "-t", self.name, key], check=True)
            time.sleep(0.2)  # completion runs in the background: a person's pace

    def text(self, history: int = 0) -> str:
        """The visible 80 x 24 screen, or with `history` lines of scrollback above it."""
        start = ["-S", str(-history)] if history else []
        return subprocess.run(["tmux", "capture-pane", "-p", "-t", self.name, *start], capture_output=True,
                              text=True).stdout

    def wait_for(self, needle: str, timeout_s: float = 30.0, history: int = 0, bottom: str | None = None) -> str:
        """The screen once `needle` is on it (and, with `bottom`, once its last line shows that: the toolbar is redrawn
        after the output, so a capture between the two would miss it)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            screen = self.text(history)
            lines = screen.rstrip("\n").splitlines()
            if needle in screen and (bottom is None or (lines and bottom in lines[-1])):
                return screen
            time.sleep(0.2)
        raise AssertionError(f"{needle!r} not on the screen after {timeout_s} s:\n{self.text()}")

    def alive(self) -> bool:
        return subprocess.run(["tmux", "has-session", "-t", self.name], capture_output=True).returncode == 0

    def stop(self) -> None:
        subprocess.run(["tmux", "kill-session", "-t", self.name], capture_output=True)


@pytest.fixture
def screen(tmp_path):
    s = Screen(tmp_path)
    yield s
    s.stop()


def test_help_completion_toolbar_and_history_at_80x24(screen, data_dir):
    screen.start()
    # The prompt is drawn before the toolbar under load: wait for the last line, then read the screen.
    first = screen.wait_for("vo>", bottom="link: none")
    assert "link: none" in first.rstrip("\n").splitlines()[-1] and "vehicle: not heard" in first  # the bottom toolbar
    screen.keys("hel", "Tab", "Enter")
    shown = screen.wait_for("`help CMD` explains one; CMD --json prints JSON.")
    assert "base-offset [LEVEL=OFFSET ...]" in shown
    assert all(len(line.rstrip()) <= 80 for line in shown.splitlines())
    screen.keys("sel", "Tab")  # the completion menu: select-set and its one-line summary
    screen.wait_for("vo> select-set")
    screen.keys("C-u", "mode th", "Tab", "Enter")
    screen.wait_for("mode thesis\n")
    screen.keys("quit", "Enter")
    end = time.monotonic() + 10
    while screen.alive() and time.monotonic() < end:
        time.sleep(0.1)
    assert not screen.alive()

    screen.start()  # history survives: Up Up recalls "mode thesis", the line before "quit"
    screen.keys("Up", "Up")
    time.sleep(0.3)
    prompts = [line for line in screen.text().splitlines() if line.startswith("vo>")]
    assert prompts[-1].rstrip() == "vo> mode thesis"


def test_a_ranking_fits_the_screen_and_ranks_complete(screen, data_dir):
    screen.start()
    screen.keys("cast 2", "Enter")
    screen.wait_for("25 of 39 levels")
    screen.keys("mode thesis", "Enter", "rank", "Enter")
    shown = screen.wait_for("more: `rank --all`", timeout_s=60.0, bottom="link: none")
    lines = shown.splitlines()
    assert any(line.startswith("cast 2, thesis mode") for line in lines)  # the title did not scroll away
    assert any(line.split()[:3] == ["1", "1,2,4,6,7", "107"] for line in lines)
    assert "link: none" in lines[-1]  # the toolbar is still at the bottom
    assert all(len(line.rstrip()) <= 80 for line in lines)
    screen.keys("show ", "Tab", "Tab", "Enter")  # Tab shows the ranks, Tab again takes the first (1)
    # Each page of `show` fits the 80 x 24 screen: its command line, its first and last lines and the toolbar are
    # all visible at once, nothing scrolled away.
    for command, first, last in (("show 1", "rank 1: EOFs 1 2 - 4 - 6 7 (combo 107)", "`show 1 sketch`: cast vs"),
                                 ("show 1 sketch", "rank 1: EOFs 1 2 - 4 - 6 7 (combo 107)", "o cast (1 m bins)")):
        if command != "show 1":
            screen.keys("C-l", command, "Enter")  # a clear screen, as the operator's Ctrl-L
        shown = screen.wait_for(last, bottom="link: none")
        lines = shown.rstrip("\n").splitlines()
        start = next(i for i, line in enumerate(lines) if line.rstrip() == f"vo> {command}")
        assert lines[start + 1].startswith(first), shown
        assert any(last in line for line in lines[start:]) and "link: none" in lines[-1]
        assert all(len(line.rstrip()) <= 80 for line in lines)
