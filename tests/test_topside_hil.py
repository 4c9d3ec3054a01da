"""`vo topside --script` through hwsim: the console sends from the camp's pty; on the vehicle's pty a small test
receiver (pyserial, the codec, the modem's data cycle) answers with an Ack. Also: no receiver -> a clear timeout and
exactly one transmission."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from codec.bits import Authenticator, Codec
from codec.messages import load_project_messages
from codec.nmea import Checksum, build, encode_line, parse_typed
from hil import Client, running
from test_topside_console import typed

ROOT = Path(__file__).resolve().parents[1]
KEY = bytes(range(32))


class VehicleReceiver(threading.Thread):
    """Decodes each environment message that reaches the vehicle's modem and answers one Ack (through the modem)."""

    def __init__(self, sim, key: bytes | None, result: str = "ACCEPTED", ack_key: bytes | None = ...):
        super().__init__(daemon=True)
        self.sim = sim
        self.client = Client(sim, "vehicle")
        self.codec = Codec(load_project_messages(), Authenticator(key) if key else None)
        # The vehicle signs its Acks and VehicleStatus with the shared key (ack_key=None: a forger without it).
        ack_key = key if ack_key is ... else ack_key
        self.acker = Codec(load_project_messages(), Authenticator(ack_key) if ack_key else None)
        self.result = result
        self.received: list = []
        self.stop = threading.Event()
        self.pending_ack: bytes | None = None

    def run(self) -> None:
        seen = 0
        while not self.stop.is_set():
            self.client.poll()
            for line in self.client.lines[seen:]:
                self.handle(line)
            seen = len(self.client.lines)

    def handle(self, line: str) -> None:
        typed = parse_typed(line, Checksum.REQUIRE)
        name = getattr(typed, "sentence_name", "")
        if name == "CARXD" and typed.dest == 1:
            now = self.sim.now()  # the vehicle's modem clock: the tag binds the full issue time, day included
            message = self.codec.decode(typed.data, now_s=now)
            self.received.append(message)
            ack = {"acked_id": self.codec.schema(message.name).id, "acked_sequence": message.values["sequence"],
                   "result": self.result, "time": now}
            self.pending_ack = self.acker.encode("Ack", ack)
            self.client.send(encode_line(build("CCCYC", None, "xor", cmd=0, src=1, dest=typed.src, rate=0, ack=0,
                                               num_frames=1)).decode().strip())
        elif name == "CADRQ" and typed.src == 1 and self.pending_ack is not None:
            data, self.pending_ack = self.pending_ack, None
            self.client.send(encode_line(build("CCTXD", None, "xor", src=1, dest=typed.dest, ack=0, data=data)).decode().strip())

    def broadcast(self, name: str, values: dict) -> None:
        """Send one message to everyone (dest 0) through the vehicle's modem, e.g. a VehicleStatus."""
        self.pending_ack = self.acker.encode(name, values)
        self.client.send(encode_line(build("CCCYC", None, "xor", cmd=0, src=1, dest=0, rate=0, ack=0,
                                           num_frames=1)).decode().strip())

    def close(self) -> None:
        self.stop.set()
        self.join(2.0)
        self.client.close()


def run_console(tmp_path: Path, port: str, script: str, *extra: str, json_mode: bool = True, timeout_s: float = 60.0):
    script_file = tmp_path / "session.vo"
    script_file.write_text(script)
    key_file = tmp_path / "key.hex"
    key_file.write_text(KEY.hex())
    key_file.chmod(0o600)
    env = dict(os.environ, VO_STATE_DIR=str(tmp_path / "state"))
    command = [sys.executable, "-m", "vocli", "topside", "--port", port, "--key", str(key_file), "--script",
               str(script_file), *(["--json"] if json_mode else []), *extra]
    return subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout_s)


def records(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.startswith("{")]


@pytest.fixture
def sim():
    with running("topside.toml", speed=10.0) as simulator:
        yield simulator


def test_weights_of_rank_1_are_sent_signed_and_accepted(tmp_path, sim, data_dir):
    receiver = VehicleReceiver(sim, KEY)
    receiver.start()
    try:
        done = run_console(tmp_path, sim.port_map()["camp"]["link"], "cast 2\nmode thesis\nrank\nchoose 1\nsend\n",
                           "--yes", "--ack-timeout", "20", "--data", str(data_dir))
    finally:
        receiver.close()
    assert done.returncode == 0, done.stderr
    out = records(done.stdout)
    ranking = [r for r in out if "rank" in r and "combo" in r]
    chosen = next(r for r in out if r.get("message") == "EnvironmentUpdate")
    assert ranking[0]["rank"] == 1 and ranking[0]["eofs"] == [1, 2, 4, 6, 7]
    assert out[-1] == {"sent": True, "message": "EnvironmentUpdate", "sequence": 1, "attempts": 1, "result": "ACCEPTED",
                       "authenticated_ack": True, "bytes": 30}
    [update] = receiver.received  # the receiver's codec verified the tag
    assert update.name == "EnvironmentUpdate" and update.values["sequence"] == 1
    assert update.values["weights"] == chosen["quantised"]["weights"]  # what `choose` showed is what arrived
    assert [w["weight"] for w in update.values["weights"]] == pytest.approx(ranking[0]["weights"], abs=5e-4)


def test_an_ack_without_a_valid_tag_is_not_taken_as_the_vehicles_answer(tmp_path, sim, data_dir):
    receiver = VehicleReceiver(sim, KEY, ack_key=None)  # the command arrives; the "Ack" that answers is unsigned
    receiver.start()
    try:
        done = run_console(tmp_path, sim.port_map()["camp"]["link"], "select-set eeof_itp_2013\nsend\n", "--yes",
                           "--ack-timeout", "8")
    finally:
        receiver.close()
    assert done.returncode != 0 and len(receiver.received) == 1
    assert "1 Ack(s) without a valid tag were ignored" in done.stdout + done.stderr


def test_select_set_is_sent_signed_and_accepted(tmp_path, sim, data_dir):
    receiver = VehicleReceiver(sim, KEY)
    receiver.start()
    try:
        done = run_console(tmp_path, sim.port_map()["camp"]["link"], "select-set eeof_itp_2013\nsend\n", "--yes",
                           "--ack-timeout", "20")
    finally:
        receiver.close()
    assert done.returncode == 0, done.stderr
    out = records(done.stdout)
    assert out[-1]["result"] == "ACCEPTED" and out[-1]["sent"] is True
    assert [m.name for m in receiver.received] == ["EnvironmentSelect"]
    assert receiver.received[0].values["sequence"] == out[-1]["sequence"]


def test_rejection_reason_is_reported(tmp_path, sim, data_dir):
    receiver = VehicleReceiver(sim, KEY, result="UNKNOWN_SET")
    receiver.start()
    try:
        done = run_console(tmp_path, sim.port_map()["camp"]["link"], "base-offset 3=0.5 10=-0.25\nsend\n", "--yes",
                           "--ack-timeout", "20")
    finally:
        receiver.close()
    assert done.returncode == 1
    *_, error, stopped = records(done.stderr)  # the error, then where the script stopped (JSON too)
    assert error["kind"] == "Rejected" and error["result"] == "UNKNOWN_SET"
    assert stopped["exit"] == 1 and stopped["line"] == "send"
    offsets = receiver.received[0].values["offsets"]
    assert offsets == [{"level": 3, "offset": 0.5}, {"level": 10, "offset": -0.25}]


def test_no_ack_is_a_clear_timeout_and_nothing_is_resent(tmp_path, sim, data_dir):
    listener = Client(sim, "vehicle")  # hears the frame but never answers
    try:
        done = run_console(tmp_path, sim.port_map()["camp"]["link"], "select-set eeof_itp_2013\nsend\n", "--yes",
                           "--ack-timeout", "2", json_mode=False)
        time.sleep(0.5)
        listener.poll()
    finally:
        listener.close()
    assert done.returncode == 1
    assert "error: no Ack from vehicle 1 for EnvironmentSelect sequence 1 within 2 s." in done.stderr
    assert "transmitted once and NOT resent" in done.stderr
    assert len([line for line in listener.lines if line.startswith("$CARXD")]) == 1
    # One data cycle, never repeated: at rate 0 it puts two packets on the air (the cycle-init, then the data).
    assert sim.nodes["camp"].modem.counters["CACYC"] == 1 and sim.nodes["camp"].modem.counters["CATXF"] == 2


def test_script_mode_sends_nothing_without_yes(tmp_path, sim, data_dir):
    listener = Client(sim, "vehicle")
    try:
        done = run_console(tmp_path, sim.port_map()["camp"]["link"], "select-set eeof_itp_2013\nsend\n")
        time.sleep(0.5)
        listener.poll()
    finally:
        listener.close()
    assert done.returncode == 1
    assert "only with --yes" in done.stderr
    assert sim.nodes["camp"].modem.counters["CATXP"] == 0
    assert not [line for line in listener.lines if line.startswith("$CARXD")]


def test_sequence_survives_a_restart(tmp_path, sim, data_dir):
    receiver = VehicleReceiver(sim, KEY)
    receiver.start()
    try:
        port = sim.port_map()["camp"]["link"]
        first = run_console(tmp_path, port, "select-set eeof_itp_2013\nsend\n", "--yes", "--ack-timeout", "20")
        second = run_console(tmp_path, port, "select-set eeof_itp_2013\nsend\n", "--yes", "--ack-timeout", "20")
    finally:
        receiver.close()
    assert first.returncode == 0 and second.returncode == 0, second.stderr
    sequences = [m.values["sequence"] for m in receiver.received]
    assert sequences[1] == (sequences[0] + 1) % 256


def test_interactive_send_asks_and_reports_accepted(tmp_path, sim, data_dir):
    """The prompt_toolkit front end on the camp's port: `send` asks, Enter alone declines, `y` sends."""
    from prompt_toolkit.input import create_pipe_input
    from prompt_toolkit.output import DummyOutput

    from topside.console import Console, Options
    from topside.console.app import PromptUI, run_interactive
    from topside.console.link import ModemLink

    receiver = VehicleReceiver(sim, None)
    receiver.start()
    out, err = io.StringIO(), io.StringIO()
    options = Options(data_dir=data_dir, vo_dir=data_dir, state_dir=tmp_path / "state", ack_timeout_s=20.0)
    try:
        with create_pipe_input() as pipe:
            console = Console(options, PromptUI(pipe, DummyOutput()), out=out, err=err)
            console.link = ModemLink(sim.port_map()["camp"]["link"], console.builder)
            console.link.open()
            typed(pipe, "select-set eeof_itp_2013\r", "send\r", "\r", "send\r", "y\r", "link\r", "quit\r", pause_s=0.3)
            run_interactive(console, tmp_path / "history", input=pipe, output=DummyOutput())
            console.close()
    finally:
        receiver.close()
    text = out.getvalue()
    assert "not sent" in text
    assert "accepted: vehicle 1 applied EnvironmentSelect sequence 1" in text
    assert "port " in text and ": ready, modem id 16" in text
    assert [m.name for m in receiver.received] == ["EnvironmentSelect"]  # declined once, sent once


def test_status_is_shown_and_the_next_sequence_follows_the_vehicle(tmp_path, sim, data_dir):
    from topside.console import Console, Options
    from topside.console.app import ScriptUI
    from topside.console.link import ModemLink

    receiver = VehicleReceiver(sim, None)
    receiver.start()
    out = io.StringIO()
    options = Options(data_dir=data_dir, vo_dir=data_dir, state_dir=tmp_path / "state", ack_timeout_s=20.0, yes=True)
    console = Console(options, ScriptUI(True, io.StringIO()), out=out, err=out)
    try:
        console.link = ModemLink(sim.port_map()["camp"]["link"], console.builder)
        console.link.open()
        status = {"time": time.time(), "x": 1790.5, "y": 1271.0, "depth": 30.0, "position_uncertainty": 4.5,
                  "eof_set_id": 4162980171, "weights_hash": 0xBEEF, "last_sequence": 77, "modem_ok": True,
                  "navigation_ok": True, "environment_loaded": True, "clock_synced": True, "low_battery": False,
                  "leak": False, "fault": False, "spare": False}
        receiver.broadcast("VehicleStatus", status)
        deadline = time.monotonic() + 10
        while console.link.status_of(1) is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert console.execute("status")
        from topside.console.render import toolbar

        bar = toolbar(console)
        assert "link: ready" in bar and "(1790,1271) +-4 m" in bar and "seq 77" in bar and len(bar) < 80
        assert console.execute("select-set 0xf822094b") and console.execute("send"), out.getvalue()
    finally:
        console.close()
        receiver.close()
    text = out.getvalue()
    assert "position x 1790.5 m, y 1271.0 m, depth 30.0 m, +- 4.5 m (1 sigma)" in text
    assert "EOF set 0xf822094b, weights hash 0xbeef, last sequence 77" in text
    assert receiver.received[0].values["sequence"] == 78  # ahead of what the vehicle last applied
    assert "accepted: vehicle 1 applied EnvironmentSelect sequence 78" in text


def test_port_attaches_the_modem_at_runtime_keeping_the_ranking(tmp_path, sim, data_dir):
    """No --port at start: an hour of casts and rankings, then the modem is plugged in. `port DEVICE` attaches it and
    the ranking is still there to choose from; the first send warns that the vehicle was never heard (it asks
    anyway); once its Ack was heard, the next send does not."""
    from topside.console import Console, Options
    from topside.console.app import ScriptUI

    receiver = VehicleReceiver(sim, None)
    receiver.start()
    out, err = io.StringIO(), io.StringIO()
    options = Options(data_dir=data_dir, vo_dir=data_dir, state_dir=tmp_path / "state", ack_timeout_s=20.0, yes=True)
    console = Console(options, ScriptUI(True, err), out=out, err=err)
    try:
        for line in ("cast 2", "mode thesis", "rank"):
            assert console.execute(line), err.getvalue()
        ranking = console.ranking
        assert not console.execute("status")  # no modem yet: says how to attach one
        assert "`port DEVICE` attaches one" in err.getvalue()
        assert console.execute(f"port {sim.port_map()['camp']['link']}"), err.getvalue()
        assert console.link.state == "ready" and console.ranking is ranking and console.cast is not None
        assert "the cast, the ranking and any prepared message are kept" in out.getvalue()
        assert console.execute("choose 1") and console.execute("send"), err.getvalue()
        first_send = err.getvalue()
        assert "WARNING: vehicle 1 has never been heard on" in first_send
        assert "although it was never heard? yes (--yes)" in first_send
        assert console.execute("select-set eeof_itp_2013") and console.execute("send"), err.getvalue()
        assert "never been heard" not in err.getvalue()[len(first_send):]  # its Ack was heard
    finally:
        console.close()
        receiver.close()
    assert [m.name for m in receiver.received] == ["EnvironmentUpdate", "EnvironmentSelect"]
    assert "accepted: vehicle 1 applied EnvironmentUpdate sequence 1" in out.getvalue()


def test_script_mode_without_yes_refuses_a_send_to_a_vehicle_never_heard_with_the_warning(tmp_path, sim, data_dir):
    listener = Client(sim, "vehicle")
    try:
        done = run_console(tmp_path, sim.port_map()["camp"]["link"], "select-set eeof_itp_2013\nsend\n")
    finally:
        listener.close()
    assert done.returncode == 1
    records = [json.loads(line) for line in done.stderr.splitlines()]  # --json: stderr is JSON objects only
    warning = next(r for r in records if "warning" in r)
    assert warning["warning"].startswith("vehicle 1 has never been heard on")
    assert next(r for r in records if "confirm" in r)["answer"] is False
    assert sim.nodes["camp"].modem.counters["CATXP"] == 0
