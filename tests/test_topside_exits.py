"""`vo topside` as a program: its documented exit statuses (0 ok, 1 a command failed, 2 usage, 3 internal error),
`--help` naming them, and with --json nothing but JSON objects on stderr (usage errors, notices, warnings,
Python warnings and log records included)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CASTS = Path(__file__).parent / "data" / "casts"


def vo(tmp_path: Path, *args: str, script: str | None = None, env: dict | None = None) -> subprocess.CompletedProcess:
    words = [sys.executable, "-m", "vocli", "topside", "--state-dir", str(tmp_path / "state"), *args]
    if script is not None:
        path = tmp_path / "session.vo"
        path.write_text(script)
        words += ["--script", str(path)]
    return subprocess.run(words, cwd=ROOT, capture_output=True, text=True, timeout=300,
                          env=dict(os.environ, **(env or {})))


def json_lines(text: str) -> list[dict]:
    """Every line parsed as JSON: a line that is not one fails the test."""
    return [json.loads(line) for line in text.splitlines()]


def test_help_documents_the_exit_statuses_and_no_shared_folder(tmp_path):
    done = vo(tmp_path, "--help")
    assert done.returncode == 0
    text = " ".join(done.stdout.split())
    for status in ("0 every command succeeded", "1 a script command failed", "2 usage", "3 internal error"):
        assert status in text
    assert "../shared" not in done.stdout and "packaged in onboard/data/icex20" in text


@pytest.mark.parametrize("args, script, status", [
    ((), "help\n", 0),
    ((), "show 1\n", 1),  # a command failed
    (("--vehicle", "x"), None, 2),  # argparse
    (("--tx-slot", "1,2"), None, 2),  # was SystemExit's 1
    (("--kde-margin", "-1"), None, 2),
    (("--key", "/nonexistent/key"), "help\n", 2),
])
def test_exit_statuses_and_json_only_stderr(tmp_path, args, script, status):
    done = vo(tmp_path, *args, "--json", script=script)
    assert done.returncode == status, done.stderr
    records = json_lines(done.stderr)
    if status:
        assert any("error" in r for r in records)
        assert records[-1].get("exit", status) == status


def test_an_unreadable_script_is_a_usage_error(tmp_path):
    done = vo(tmp_path, "--json", "--script", str(tmp_path / "missing.vo"))
    assert done.returncode == 2 and json_lines(done.stderr)[0]["kind"] == "UsageError"


def test_python_warnings_and_log_records_reach_stderr_as_json(tmp_path, data_dir, monkeypatch, capfd):
    # A library below a command may warn (warnings.warn: e.g. sound speed inputs outside the equation's range) or
    # log: with --json, each must be a JSON object too. Here the cast's preprocessing does both.
    import logging
    import warnings

    import topside.console as console_package
    from topside import tda
    from topside.console import Options

    monkeypatch.setattr(warnings, "showwarning", warnings.showwarning)  # main() replaces them: restore after
    monkeypatch.setattr(logging.getLogger(), "handlers", list(logging.getLogger().handlers))
    original = tda.preprocess

    def chatty(cast, depths):
        warnings.warn("temperature 41 degC outside UNESCO's range; computing anyway", UserWarning)
        logging.getLogger("onboard.acoustics").warning("a log record from below")
        return original(cast, depths)

    monkeypatch.setattr(tda, "preprocess", chatty)
    script = tmp_path / "s.vo"
    script.write_text("cast 2\n")
    options = Options(data_dir=data_dir, vo_dir=data_dir, state_dir=tmp_path / "state", json=True)
    assert console_package.main(options, script=str(script)) == 0
    records = json_lines(capfd.readouterr().err)
    assert {"warning": "temperature 41 degC outside UNESCO's range; computing anyway", "kind": "UserWarning"} in records
    assert {"warning": "a log record from below", "logger": "onboard.acoustics"} in records
    assert any(r.get("cast") == "cast 2" for r in records)
