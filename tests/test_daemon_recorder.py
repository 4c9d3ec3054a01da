"""The binary log: records round-trip, a cut tail is tolerated and reported, kill -9 loses nothing written."""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from types import MappingProxyType

import numpy as np
import pytest

import vocli
from onboard.daemon.recorder import KINDS, LogFormatError, LogReader, Recorder, RecorderError

SAMPLE = {
    "line_rx": {"line": "$CACST,6,0,20200310163800.123456,3,11385*00"},
    "line_tx": {"line": "$CCCYC,0,1,16,0,0,1"},
    "message_rx": {"name": "BeaconPing", "values": {"beacon_id": 11, "x": 490.0, "y": 1372.0, "depth": 30.0,
                                                    "time": 1583858286.0}, "src": 11, "frame": b"\xd2\x01\x02"},
    "message_tx": {"name": "Ack", "values": {"acked_id": 100, "acked_sequence": 3, "result": "ACCEPTED", "time": 1.0}},
    "owtt": {"beacon": 11, "t_s": 1583858288.4, "owtt_s": np.float64(2.19598), "source_depth_m": 30.0},
    "range": {"beacon": 11, "t_s": 1583858288.4, "owtt_s": 2.19598, "range_m": 3139.7, "fallback": False,
              "group_velocity_mps": np.float32(1429.7)},
    "nav": {"t_s": 1583858288.4, "x_m": -12.5, "y_m": 7.25, "vx_mps": 1.5, "vy_mps": 0.0, "sigma_h_m": 4.2,
            "outcome": "accepted", "covariance": np.eye(4)},
    "velocity": {"t_s": 1583858289.0, "vx_mps": 1.49, "vy_mps": 0.013, "sigma_mps": 0.05},
    "fix": {"t_s": 1583858290.0, "x_m": -11.0, "y_m": 6.5, "sigma_m": 3.0, "outcome": "fused", "nis": 0.4},
    "environment": {"result": "ACCEPTED", "state": MappingProxyType({"eof_set_id": 4162980171, "sequence": 3})},
    "event": {"what": "reconnected", "after_s": 1.2},
}


def write_sample(path, repeat: int = 1) -> list[str]:
    clock = iter(range(10_000))
    kinds = []
    with Recorder(path, mono=lambda: float(next(clock)), utc=lambda: 1583858280.0) as recorder:
        kinds.append("version")
        for _ in range(repeat):
            for kind, data in SAMPLE.items():
                recorder.write(kind, data)
                kinds.append(kind)
    return kinds


def test_every_kind_in_the_table_has_a_sample():
    assert set(SAMPLE) | {"version"} == set(KINDS)


def test_records_round_trip_in_order(tmp_path):
    path = tmp_path / "run.volog"
    kinds = write_sample(path)
    reader = LogReader(path)
    assert reader.header["format"] == "virtual-ocean-log" and reader.header["kinds"]["range"][2] == "owtt_s"
    records = list(reader.records())
    assert [r.kind for r in records] == kinds
    assert [r.mono_s for r in records] == sorted(r.mono_s for r in records)
    assert reader.tail.state == "complete"
    by_kind = {r.kind: r.data for r in records}
    assert by_kind["message_rx"]["frame"] == b"\xd2\x01\x02"
    assert by_kind["nav"]["covariance"] == np.eye(4).tolist()
    assert by_kind["range"]["group_velocity_mps"] == pytest.approx(1429.7, abs=1e-3)
    assert by_kind["environment"]["state"] == {"eof_set_id": 4162980171, "sequence": 3}
    assert records[1].utc_s == 1583858280.0


def test_records_of_given_kinds_only(tmp_path):
    path = tmp_path / "run.volog"
    write_sample(path, repeat=3)
    got = [r.kind for r in LogReader(path).records(kinds={"owtt", "range"})]
    assert got == ["owtt", "range"] * 3
    with pytest.raises(RecorderError, match="unknown record kind"):
        list(LogReader(path).records(kinds=["rnage"]))


def test_bad_records_are_refused_and_the_log_stays_readable(tmp_path):
    path = tmp_path / "run.volog"
    with Recorder(path) as recorder:
        with pytest.raises(RecorderError, match="unknown record kind 'ranges'"):
            recorder.write("ranges", {"range_m": 1.0})
        with pytest.raises(RecorderError, match=r"lacks field\(s\) \['fallback'\]"):
            recorder.write("range", {"beacon": 1, "t_s": 0.0, "owtt_s": 1.0, "range_m": 1.0})
        with pytest.raises(RecorderError, match="cannot be packed"):
            recorder.write("event", {"what": "oops", "thing": object()})
        recorder.write("event", what="after the errors")
    records = list(LogReader(path).records())
    assert [r.kind for r in records] == ["version", "event"] and records[1].data["what"] == "after the errors"


def test_a_log_is_never_overwritten(tmp_path):
    path = tmp_path / "run.volog"
    write_sample(path)
    with pytest.raises(RecorderError, match="cannot create"):
        Recorder(path)
    assert len(list(LogReader(path).records())) == len(SAMPLE) + 1


def test_a_cut_tail_is_read_up_to_the_cut_and_reported(tmp_path):
    path = tmp_path / "run.volog"
    write_sample(path)
    data = path.read_bytes()
    offsets = [r.offset for r in LogReader(path).records()]
    last = offsets[-1]
    for cut in range(last + 1, len(data)):  # every byte inside the last record
        cut_path = tmp_path / f"cut{cut}.volog"
        cut_path.write_bytes(data[:cut])
        reader = LogReader(cut_path)
        records = list(reader.records())
        assert len(records) == len(offsets) - 1, cut
        assert reader.tail.state == "truncated" and reader.tail.offset == last and reader.tail.bytes == cut - last
        assert "incomplete record" in reader.tail.message


def test_garbage_in_the_middle_is_reported_as_corrupt(tmp_path):
    path = tmp_path / "run.volog"
    write_sample(path)
    data = path.read_bytes()
    offsets = [r.offset for r in LogReader(path).records()]
    broken = tmp_path / "broken.volog"
    broken.write_bytes(data[:offsets[3]] + b"\xc1" + data[offsets[3]:])  # 0xc1: never used by msgpack
    reader = LogReader(broken)
    assert len(list(reader.records())) == 3
    assert reader.tail.state == "corrupt" and reader.tail.offset == offsets[3]


def test_not_a_log(tmp_path):
    other = tmp_path / "other.volog"
    other.write_bytes(b"\x81\xa1a\x01")  # msgpack {"a": 1}
    with pytest.raises(LogFormatError, match="not a Virtual Ocean log"):
        LogReader(other)
    (tmp_path / "empty.volog").write_bytes(b"")
    with pytest.raises(LogFormatError):
        LogReader(tmp_path / "empty.volog")


CHILD = textwrap.dedent("""
    import sys
    from onboard.daemon.recorder import Recorder
    recorder = Recorder(sys.argv[1], fsync_interval_s=None)
    n = 0
    while True:
        recorder.write("line_rx", line="$CAREV,163800,AUV,0.93.0.30*00" + "x" * (n % 200), n=n)
        n += 1
        if n % 50 == 0:
            print(n, flush=True)
""")


def test_kill_9_loses_nothing_that_was_written(tmp_path):
    path = tmp_path / "killed.volog"
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True)
    reported = 0
    deadline = time.monotonic() + 20
    while reported < 2000 and time.monotonic() < deadline:
        reported = int(child.stdout.readline())
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    reader = LogReader(path)
    numbers = [r.data["n"] for r in reader.records(kinds=["line_rx"])]
    assert reported >= 2000
    assert numbers == list(range(len(numbers))) and len(numbers) >= reported
    assert reader.tail.state in ("complete", "truncated")


def test_background_fsync_and_close(tmp_path):
    recorder = Recorder.create(tmp_path / "logs", fsync_interval_s=0.01)
    assert recorder.path.name.startswith("vo-") and recorder.path.suffix == ".volog"
    recorder.write("event", what="start")
    time.sleep(0.05)
    recorder.sync()
    recorder.close()
    recorder.close()  # twice is harmless
    with pytest.raises(RecorderError, match="closed"):
        recorder.write("event", what="late")
    assert [r.kind for r in LogReader(recorder.path).records()] == ["version", "event"]


# ---------------------------------------------------------------------------------------------- vo log

def test_vo_log_show_filters_by_kind(tmp_path, capsys):
    path = tmp_path / "run.volog"
    write_sample(path, repeat=2)
    assert vocli.main(["log", "show", str(path), "--kind", "range,nav"]) == 0
    out, err = capsys.readouterr()
    lines = out.splitlines()
    assert len(lines) == 4 and all((" range " in line) or (" nav " in line) for line in lines)
    assert "range_m=3139.7" in lines[0] and lines[0].startswith("2020-03-10T16:38:00.000Z")
    assert "4 records" in err


def test_vo_log_export_jsonl_and_csv(tmp_path, capsys):
    path = tmp_path / "run.volog"
    write_sample(path, repeat=2)
    assert vocli.main(["log", "export", str(path), "--format", "jsonl", "--kind", "message_rx"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(rows) == 2 and rows[0]["data"]["values"]["beacon_id"] == 11 and rows[0]["data"]["frame"] == "d20102"
    out_csv = tmp_path / "nav.csv"
    assert vocli.main(["log", "export", str(path), "--format", "csv", "--kind", "nav", "--out", str(out_csv)]) == 0
    table = list(csv.DictReader(io.StringIO(out_csv.read_text())))
    assert len(table) == 2 and float(table[0]["x_m"]) == -12.5 and json.loads(table[0]["covariance"])[0][0] == 1.0
    assert list(table[0])[:3] == ["kind", "mono_s", "utc_s"]


def test_vo_log_reports_a_cut_tail_and_refuses_other_files(tmp_path, capsys):
    path = tmp_path / "run.volog"
    write_sample(path)
    path.write_bytes(path.read_bytes()[:-3])
    assert vocli.main(["log", "show", str(path)]) == 0
    assert "incomplete record" in capsys.readouterr().err
    other = tmp_path / "other.volog"
    other.write_bytes(b"hello")
    assert vocli.main(["log", "show", str(other)]) == 2
    assert "not a Virtual Ocean log" in capsys.readouterr().err
    assert vocli.main(["log", "kinds"]) == 0
    assert "owtt" in capsys.readouterr().out
