"""The applied environment: validation of each command, atomic persistence, resume after a restart."""

from __future__ import annotations

import logging
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from codec.bits import Authenticator, Codec
from codec.messages import load_project_messages
from onboard.acoustics.vofile import EofSet, read_vo_file, write_vo_file
from onboard.daemon import (
    EnvironmentKeeper,
    EnvironmentState,
    EofSetDirectoryError,
    StateError,
    StateFileError,
    StateResumeError,
    StateStore,
    load_eof_sets,
    sequence_is_newer,
    weight_bounds,
    weights_hash16,
)
from onboard.daemon import state as state_module
from onboard.ocean import VirtualOcean

KEY = b"virtual-ocean-test-key-0123456789"
NOW_S = 1_583_858_280.0  # 2020-03-10T16:38:00Z
FIELD_WEIGHTS = [-6.112, 15.368, -1.441, 2.219, 0.138, -0.322, -1.994]


@pytest.fixture(scope="module")
def icex_set(data_dir) -> EofSet:
    return read_vo_file(data_dir / "eeof_itp_2013.nc")


@pytest.fixture()
def vo_dir(tmp_path, data_dir, icex_set) -> Path:
    """The ICEX20 set and a second, synthetic one (baseval + 1 m/s) as real NetCDF files."""
    directory = tmp_path / "vo"
    directory.mkdir()
    shutil.copy(data_dir / "eeof_itp_2013.nc", directory / "eeof_itp_2013.nc")
    other = EofSet(icex_set.depth_m, icex_set.baseval_mps + 1.0, icex_set.eofs, icex_set.kde_weight_mps,
                   icex_set.kde_density, name="shifted")
    write_vo_file(other, directory / "shifted.nc")
    return directory


@pytest.fixture()
def sets(vo_dir):
    return load_eof_sets(vo_dir)


@pytest.fixture()
def ids(sets, icex_set):
    other = next(i for i in sets if i != icex_set.set_id)
    return icex_set.set_id, other


@pytest.fixture()
def signer():
    """The topside's codec: signs with the key (encoding never touches the replay guard)."""
    return Codec(load_project_messages(), authenticator=Authenticator(KEY))


def make_keeper(sets, directory, ids, authenticated=True, **kwargs):
    initial = EnvironmentState(ids[0], (0.0,) * 7)
    auth = Authenticator(KEY) if authenticated else None
    return EnvironmentKeeper(sets, StateStore(directory, KEY if authenticated else None), auth, initial=initial, **kwargs)


def update(set_id, sequence, weights=None, time=NOW_S):
    """An EnvironmentUpdate: `weights` a full vector of floats (default: the ICEX20 field weights) or pairs."""
    weights = FIELD_WEIGHTS if weights is None else weights
    if all(isinstance(w, float) for w in weights):
        weights = [{"index": i + 1, "weight": w} for i, w in enumerate(weights)]
    return {"eof_set_id": set_id, "sequence": sequence, "time": time, "weights": weights}


def send(keeper, codec, name, values, now_s=NOW_S):
    return keeper.handle_frame(codec.encode(name, values), now_s)


def snapshot(directory: Path) -> dict:
    return {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(directory.iterdir())} if directory.exists() else {}


# ---------------------------------------------------------------------------------------------- acceptance

def test_update_is_applied_persisted_and_acked(sets, ids, tmp_path, signer):
    keeper = make_keeper(sets, tmp_path / "state", ids)
    decision = send(keeper, signer, "EnvironmentUpdate", update(ids[0], 1))
    assert decision.result == "ACCEPTED" and decision.changed, decision.reason
    assert decision.state.weights == tuple(FIELD_WEIGHTS)
    assert decision.state.sequence == 1 and decision.state.changed_by == "EnvironmentUpdate"
    assert keeper.state == decision.state
    # On disk before the decision came back: a fresh store reads exactly it.
    assert StateStore(tmp_path / "state", KEY).load() == decision.state
    ack = Codec(load_project_messages()).encode("Ack", decision.ack_values)
    back = Codec(load_project_messages()).decode(ack, now_s=NOW_S).values
    assert back["result"] == "ACCEPTED" and back["acked_id"] == 100 and back["acked_sequence"] == 1
    assert back["time"] == pytest.approx(NOW_S)


def test_partial_update_keeps_other_weights(sets, ids, tmp_path, signer):
    keeper = make_keeper(sets, tmp_path / "state", ids)
    send(keeper, signer, "EnvironmentUpdate", update(ids[0], 1))
    decision = send(keeper, signer, "EnvironmentUpdate", update(ids[0], 2, [{"index": 3, "weight": 4.5}]))
    assert decision.result == "ACCEPTED"
    expected = list(FIELD_WEIGHTS)
    expected[2] = 4.5
    assert decision.state.weights == tuple(expected)


def test_select_and_base_offset(sets, ids, tmp_path, signer):
    keeper = make_keeper(sets, tmp_path / "state", ids)
    send(keeper, signer, "EnvironmentUpdate", update(ids[0], 1))
    selected = send(keeper, signer, "EnvironmentSelect", {"eof_set_id": ids[1], "sequence": 2, "time": NOW_S})
    assert selected.result == "ACCEPTED" and selected.state.eof_set_id == ids[1]
    assert selected.state.weights == (0.0,) * 7 and not selected.state.base_offsets
    offsets = [{"level": 0, "offset": 1.25}, {"level": 10, "offset": -0.5}]
    based = send(keeper, signer, "EnvironmentBaseOffset", {"eof_set_id": ids[1], "sequence": 3, "time": NOW_S,
                                                          "offsets": offsets})
    assert based.result == "ACCEPTED"
    assert dict(based.state.base_offsets) == {0: 1.25, 10: -0.5} and based.state.weights == (0.0,) * 7
    # An update of the same set keeps the new base; an empty offset list restores the file's baseval.
    kept = send(keeper, signer, "EnvironmentUpdate", update(ids[1], 4, [{"index": 1, "weight": 2.0}]))
    assert dict(kept.state.base_offsets) == {0: 1.25, 10: -0.5} and kept.state.weights[0] == 2.0
    restored = send(keeper, signer, "EnvironmentBaseOffset", {"eof_set_id": ids[1], "sequence": 5, "time": NOW_S})
    assert restored.result == "ACCEPTED" and not restored.state.base_offsets


def test_every_state_the_keeper_makes_has_an_ocean_and_a_daemon_starts_on_it(sets, ids, tmp_path, signer, data_dir):
    # A base offset, then weights on top of it: the daemon switches to (and after a restart resumes) each state's
    # ocean through ocean_of. It once refused a state with base offsets, so such a state persisted before the Ack
    # could neither be acknowledged nor resumed: the daemon exited at every start.
    from onboard.daemon.app import OnboardDaemon
    from onboard.daemon.config import load_config
    from onboard.daemon.state import ocean_of

    keeper = make_keeper(sets, tmp_path / "state", ids)
    offsets = [{"level": 0, "offset": 1.25}, {"level": 10, "offset": -0.5}]
    based = send(keeper, signer, "EnvironmentBaseOffset", {"eof_set_id": ids[0], "sequence": 1, "time": NOW_S,
                                                          "offsets": offsets})
    weighted = send(keeper, signer, "EnvironmentUpdate", update(ids[0], 2, [{"index": 1, "weight": 2.0}]))
    # The ocean's own commands, as the operator's messages read: offsets first, then weights on that base.
    offset_ocean = VirtualOcean.from_eof_set(sets[ids[0]]).with_base_offset({0: 1.25, 10: -0.5})
    for decision, expected in ((based, offset_ocean), (weighted, offset_ocean.with_weights({1: 2.0}))):
        ocean = ocean_of(decision.state, sets[ids[0]], 2680.0, "spline")
        assert ocean.profile_hash == expected.profile_hash
        assert ocean.weights_hash16 == decision.state.weights_hash  # what VehicleStatus reports to topside
    config = tmp_path / "vehicle.toml"
    (tmp_path / "key").write_bytes(KEY)
    (tmp_path / "key").chmod(0o600)
    config.write_text(f"""base = "{Path(__file__).resolve().parents[1] / 'firmware_configs' / 'vehicles' / 'icex20.toml'}"
[modem]
device = "{tmp_path / 'no-modem'}"
[environment]
vo_dir = "{tmp_path / 'vo'}"
[paths]
state_dir = "{tmp_path / 'state'}"
log_dir = "{tmp_path / 'log'}"
key_file = "{tmp_path / 'key'}"
socket = "{tmp_path / 'nav.sock'}"
status_socket = "{tmp_path / 'status.sock'}"
""")
    daemon = OnboardDaemon(load_config(config))  # resumes the saved state; the port is opened only by the loop
    try:
        assert daemon.keeper.state == weighted.state and daemon.ocean.profile_hash == ocean.profile_hash
    finally:
        daemon.close()


def test_update_naming_another_loaded_set_switches_to_it(sets, ids, tmp_path, signer):
    keeper = make_keeper(sets, tmp_path / "state", ids)
    send(keeper, signer, "EnvironmentUpdate", update(ids[0], 1))
    decision = send(keeper, signer, "EnvironmentUpdate", update(ids[1], 2, [{"index": 2, "weight": 3.0}]))
    assert decision.result == "ACCEPTED" and decision.state.eof_set_id == ids[1]
    assert decision.state.weights == (0.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_sequence_wraps_around(sets, ids, tmp_path, signer):
    keeper = make_keeper(sets, tmp_path / "state", ids)
    assert send(keeper, signer, "EnvironmentUpdate", update(ids[0], 250)).result == "ACCEPTED"
    assert send(keeper, signer, "EnvironmentUpdate", update(ids[0], 5, [{"index": 1, "weight": 1.0}])).result == "ACCEPTED"
    assert keeper.state.sequence == 5


def test_retransmission_of_the_applied_command_is_acked_again_without_change(sets, ids, tmp_path, signer):
    directory = tmp_path / "state"
    keeper = make_keeper(sets, directory, ids)
    frame = signer.encode("EnvironmentUpdate", update(ids[0], 7))
    assert keeper.handle_frame(frame, NOW_S).changed
    before = snapshot(directory)
    again = keeper.handle_frame(frame, NOW_S + 40.0)
    assert again.result == "ACCEPTED" and not again.changed and "again" in again.reason
    assert snapshot(directory) == before


def test_unauthenticated_keeper_accepts_plain_frames(sets, ids, tmp_path):
    keeper = make_keeper(sets, tmp_path / "state", ids, authenticated=False)
    plain = Codec(load_project_messages())
    decision = send(keeper, plain, "EnvironmentUpdate", update(ids[0], 1))
    assert decision.result == "ACCEPTED", decision.reason
    # And through `handle` with values only (no frame): the session may pass what it decoded.
    values = plain.decode(plain.encode("EnvironmentSelect", {"eof_set_id": ids[1], "sequence": 2, "time": NOW_S}),
                          now_s=NOW_S).values
    assert keeper.handle("EnvironmentSelect", values, None, NOW_S).result == "ACCEPTED"


# ---------------------------------------------------------------------------------------------- rejections

def _flip_last(frame: bytes) -> bytes:
    return frame[:-1] + bytes([frame[-1] ^ 0x01])


REJECTIONS = {
    # name: (expected result, a function (ids, signer) -> frame)
    "tag_flipped": ("BAD_AUTHENTICATION", lambda ids, c: _flip_last(c.encode("EnvironmentUpdate", update(ids[0], 2)))),
    "wrong_key": ("BAD_AUTHENTICATION", lambda ids, c: Codec(load_project_messages(), Authenticator(b"x" * 32)).encode(
        "EnvironmentUpdate", update(ids[0], 2))),
    "no_tag": ("BAD_AUTHENTICATION", lambda ids, c: Codec(load_project_messages()).encode("EnvironmentUpdate",
                                                                                          update(ids[0], 2))),
    "unknown_set": ("UNKNOWN_SET", lambda ids, c: c.encode("EnvironmentSelect", {"eof_set_id": 12345, "sequence": 2,
                                                                                 "time": NOW_S})),
    "same_sequence_other_content": ("STALE_SEQUENCE", lambda ids, c: c.encode(
        "EnvironmentUpdate", update(ids[0], 1, [{"index": 1, "weight": 0.5}]))),
    "older_sequence": ("STALE_SEQUENCE", lambda ids, c: c.encode("EnvironmentUpdate", update(ids[0], 0))),
    "half_a_circle_ahead": ("STALE_SEQUENCE", lambda ids, c: c.encode("EnvironmentUpdate", update(ids[0], 129))),
    "weight_beyond_kde": ("OUT_OF_BOUNDS", lambda ids, c: c.encode("EnvironmentUpdate", update(
        ids[0], 2, [{"index": 2, "weight": 25.0}]))),
    "eof_not_in_set": ("OUT_OF_BOUNDS", lambda ids, c: c.encode("EnvironmentUpdate", update(
        ids[0], 2, [{"index": 8, "weight": 0.0}]))),
    "level_not_in_set": ("OUT_OF_BOUNDS", lambda ids, c: c.encode("EnvironmentBaseOffset", {
        "eof_set_id": ids[0], "sequence": 2, "time": NOW_S, "offsets": [{"level": 39, "offset": 1.0}]})),
    "eof_listed_twice": ("MALFORMED", lambda ids, c: c.encode("EnvironmentUpdate", update(
        ids[0], 2, [{"index": 2, "weight": 1.0}, {"index": 2, "weight": 2.0}]))),
    "garbage_frame": ("MALFORMED", lambda ids, c: bytes([0xC8, 0xFF, 0xFF])),
    "not_a_command": ("UNSUPPORTED", lambda ids, c: c.encode("Ack", {"acked_id": 100, "acked_sequence": 1,
                                                                      "result": "ACCEPTED", "time": NOW_S})),
}


@pytest.mark.parametrize("case", sorted(REJECTIONS))
def test_each_rejection_leaves_state_and_file_untouched(case, sets, ids, tmp_path, signer):
    expected, make_frame = REJECTIONS[case]
    directory = tmp_path / "state"
    keeper = make_keeper(sets, directory, ids)
    assert send(keeper, signer, "EnvironmentUpdate", update(ids[0], 1)).result == "ACCEPTED"
    before_state, before_files = keeper.state, snapshot(directory)
    decision = keeper.handle_frame(make_frame(ids, signer), NOW_S + 10.0)
    assert decision.result == expected, decision.reason
    assert not decision.changed and decision.state == before_state and keeper.state == before_state
    assert snapshot(directory) == before_files
    assert decision.reason and decision.ack_values["result"] == expected
    Codec(load_project_messages()).encode("Ack", decision.ack_values)  # every Ack is sendable


def test_rejection_reasons_name_the_problem(sets, ids, tmp_path, signer):
    keeper = make_keeper(sets, tmp_path / "state", ids)
    send(keeper, signer, "EnvironmentUpdate", update(ids[0], 1))
    far = send(keeper, signer, "EnvironmentUpdate", update(ids[0], 2, [{"index": 2, "weight": 25.0}]))
    assert "EOF 2" in far.reason and "25.000" in far.reason
    unknown = send(keeper, signer, "EnvironmentSelect", {"eof_set_id": 12345, "sequence": 2, "time": NOW_S})
    assert "0x00003039" in unknown.reason
    stale = send(keeper, signer, "EnvironmentUpdate", update(ids[0], 0))
    assert "0" in stale.reason and "1" in stale.reason and stale.ack_values["acked_sequence"] == 0


def test_values_that_disagree_with_the_frame_are_malformed(sets, ids, tmp_path, signer):
    keeper = make_keeper(sets, tmp_path / "state", ids)
    frame = signer.encode("EnvironmentUpdate", update(ids[0], 1))
    forged = update(ids[0], 1, [{"index": 1, "weight": 9.0}])
    decision = keeper.handle("EnvironmentUpdate", forged, frame, NOW_S)
    assert decision.result == "MALFORMED" and keeper.state.sequence is None


def test_hand_given_values_of_the_wrong_shape_are_malformed(sets, ids, tmp_path):
    keeper = make_keeper(sets, tmp_path / "state", ids, authenticated=False)
    values = {"eof_set_id": ids[0], "sequence": 1, "time": NOW_S, "weights": [1.0, 2.0]}
    decision = keeper.handle("EnvironmentUpdate", values, None, NOW_S)
    assert decision.result == "MALFORMED" and "index" in decision.reason


def test_disk_failure_is_busy_and_changes_nothing(sets, ids, tmp_path, signer, monkeypatch):
    directory = tmp_path / "state"
    keeper = make_keeper(sets, directory, ids)
    send(keeper, signer, "EnvironmentUpdate", update(ids[0], 1))
    before_state, before_files = keeper.state, snapshot(directory)

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(state_module.os, "fsync", full_disk)
    decision = send(keeper, signer, "EnvironmentUpdate", update(ids[0], 2, [{"index": 1, "weight": 1.0}]))
    assert decision.result == "BUSY" and "No space left" in decision.reason
    assert keeper.state == before_state
    monkeypatch.undo()
    assert StateStore(directory, KEY).load() == before_state
    assert {k: v for k, v in snapshot(directory).items() if not k.endswith(".tmp")} == before_files


# ---------------------------------------------------------------------------------------------- restart and files

def test_resume_after_restart_keeps_state_and_refuses_replays(sets, ids, tmp_path, signer):
    directory = tmp_path / "state"
    keeper = make_keeper(sets, directory, ids)
    frame = signer.encode("EnvironmentUpdate", update(ids[0], 1))
    keeper.handle_frame(frame, NOW_S)
    applied = send(keeper, signer, "EnvironmentUpdate", update(ids[0], 2, [{"index": 4, "weight": -1.0}])).state
    restarted = make_keeper(load_eof_sets(directory.parent / "vo"), directory, ids)
    assert restarted.state == applied and restarted.resume_problem == ""
    assert restarted.handle_frame(frame, NOW_S + 60).result == "STALE_SEQUENCE"


def test_saved_state_of_a_vanished_set_is_refused_unless_told_what_to_start_from(sets, ids, tmp_path, signer):
    directory = tmp_path / "state"
    keeper = make_keeper(sets, directory, ids)
    send(keeper, signer, "EnvironmentSelect", {"eof_set_id": ids[1], "sequence": 9, "time": NOW_S})
    only_icex = {ids[0]: sets[ids[0]]}
    with pytest.raises(StateResumeError, match=f"0x{ids[1]:08x} is not loaded") as info:
        make_keeper(only_icex, directory, ids)
    assert 'bad_state = "previous"' in str(info.value) and str(directory / StateStore.FILE_NAME) in str(info.value)
    restarted = make_keeper(only_icex, directory, ids, bad_state="config")
    assert restarted.state.eof_set_id == ids[0] and restarted.state.sequence is None
    assert restarted.state_source.startswith("configuration, because") and f"0x{ids[1]:08x}" in restarted.resume_problem


def test_crash_between_write_and_rename_leaves_the_old_state(sets, ids, tmp_path, signer, monkeypatch):
    directory = tmp_path / "state"
    keeper = make_keeper(sets, directory, ids)
    old = send(keeper, signer, "EnvironmentUpdate", update(ids[0], 1)).state
    real_replace = os.replace

    class Crash(BaseException):  # not an OSError: the process "dies" here, nobody handles it
        pass

    def replace_then_die(src, dst):
        if Path(dst).name == StateStore.FILE_NAME:
            raise Crash()
        return real_replace(src, dst)

    monkeypatch.setattr(state_module.os, "replace", replace_then_die)
    with pytest.raises(Crash):
        send(keeper, signer, "EnvironmentUpdate", update(ids[0], 2, [{"index": 1, "weight": 1.0}]))
    monkeypatch.undo()
    # The new state is complete in the temp file, but the file that counts is the old one.
    assert (directory / (StateStore.FILE_NAME + ".tmp")).exists()
    assert StateStore(directory, KEY).load() == old
    assert make_keeper(sets, directory, ids).state == old


def _two_updates(sets, ids, directory, signer):
    keeper = make_keeper(sets, directory, ids)
    first = send(keeper, signer, "EnvironmentUpdate", update(ids[0], 1)).state
    second = send(keeper, signer, "EnvironmentUpdate", update(ids[0], 2, [{"index": 1, "weight": 1.0}])).state
    return first, second


@pytest.mark.parametrize("damage", ["flipped digit", "truncated", "deleted"])
def test_a_damaged_current_file_is_never_silently_replaced_by_the_previous_copy(damage, sets, ids, tmp_path, signer):
    directory = tmp_path / "state"
    first, _ = _two_updates(sets, ids, directory, signer)
    path = directory / StateStore.FILE_NAME
    data = bytearray(path.read_bytes())
    if damage == "flipped digit":
        data[data.index(b'"sequence": 2') + 12] = ord("3")  # valid JSON, wrong MAC
        path.write_bytes(bytes(data))
    elif damage == "truncated":
        path.write_bytes(bytes(data[: len(data) // 2]))
    else:
        path.unlink()
    with pytest.raises(StateFileError) as info:
        StateStore(directory, KEY).load()
    assert info.value.path == path
    with pytest.raises(StateResumeError, match="Nothing was started from it"):
        make_keeper(sets, directory, ids)
    chosen = make_keeper(sets, directory, ids, bad_state="previous")
    assert chosen.state == first  # the latest Ack is undone, and the keeper says so
    assert chosen.state_source.startswith(f"previous copy {directory / StateStore.PREVIOUS_NAME}, because")
    assert str(path) in chosen.state_source


def test_a_planted_state_is_refused_however_it_is_planted(sets, ids, tmp_path, signer, icex_set):
    """Write access to the state disk without the key: an unkeyed checksum, a forged MAC, or (with the key, e.g. a
    bug) weights and offsets no command could have set — none is resumed."""
    directory = tmp_path / "state"
    _two_updates(sets, ids, directory, signer)
    planted = EnvironmentState(ids[0], (30.0,) + (0.0,) * 6, sequence=100)
    StateStore(directory, None).save(planted)  # a valid SHA-256, no HMAC
    with pytest.raises(StateResumeError, match="only an unkeyed SHA-256"):
        make_keeper(sets, directory, ids)
    StateStore(directory, b"another-key-of-sixteen-bytes").save(planted)
    with pytest.raises(StateResumeError, match="HMAC does not match"):
        make_keeper(sets, directory, ids)
    StateStore(directory, KEY).save(planted)
    with pytest.raises(StateResumeError, match="EOF 1 weight 30.000 m/s outside"):
        make_keeper(sets, directory, ids)
    StateStore(directory, KEY).save(EnvironmentState(ids[0], (0.0,) * 7, {0: 500.0}, sequence=100))
    with pytest.raises(StateResumeError, match="base offset 500.00 m/s at level 0 outside -10.24..10.23"):
        make_keeper(sets, directory, ids)


# ---------------------------------------------------------------------------------------------- replay protection

def test_old_signed_frames_stay_refused_after_the_sequence_wraps(sets, ids, tmp_path, signer):
    """The probe: after legitimate updates 129 and 200, old signed updates 1 and 2 put the vehicle back."""
    keeper = make_keeper(sets, tmp_path / "state", ids, command_window_s=600.0)
    old = [signer.encode("EnvironmentUpdate", update(ids[0], n, time=NOW_S + n)) for n in (1, 2)]
    for frame, n in zip(old, (1, 2)):
        assert keeper.handle_frame(frame, NOW_S + n).result == "ACCEPTED"
    for n in (129, 200):
        values = update(ids[0], n, [{"index": 1, "weight": n / 100}], time=NOW_S + n)
        assert send(keeper, signer, "EnvironmentUpdate", values, NOW_S + n).result == "ACCEPTED"
    applied = keeper.state
    for frame in old:
        decision = keeper.handle_frame(frame, NOW_S + 201)
        assert decision.result == "STALE_SEQUENCE" and "is not after the last accepted" in decision.reason
    assert keeper.state == applied


def test_lost_state_files_do_not_reopen_old_frames(sets, ids, tmp_path, signer):
    directory = tmp_path / "state"
    keeper = make_keeper(sets, directory, ids)
    frame = signer.encode("EnvironmentUpdate", update(ids[0], 1, time=NOW_S))
    assert keeper.handle_frame(frame, NOW_S).result == "ACCEPTED"
    shutil.rmtree(directory)
    restarted = make_keeper(sets, directory, ids)
    restarted.set_not_before(NOW_S + 100)
    decision = restarted.handle_frame(frame, NOW_S + 120)
    assert decision.result == "STALE_SEQUENCE" and "before this daemon started" in decision.reason
    fresh = signer.encode("EnvironmentUpdate", update(ids[0], 1, time=NOW_S + 110))
    assert restarted.handle_frame(fresh, NOW_S + 120).result == "ACCEPTED"


def test_the_first_starts_mark_holds_across_restarts_before_any_command(sets, ids, tmp_path, signer):
    """A command issued while a restarted daemon was down (after its first start) still counts; one recorded before
    the first start never does."""
    directory = tmp_path / "state"
    make_keeper(sets, directory, ids).set_not_before(NOW_S)
    restarted = make_keeper(sets, directory, ids)
    restarted.set_not_before(NOW_S + 300)
    assert restarted.state.command_time_s == NOW_S and restarted.state.sequence is None
    old = send(restarted, signer, "EnvironmentUpdate", update(ids[0], 1, time=NOW_S - 10), NOW_S + 310)
    assert old.result == "STALE_SEQUENCE" and "before this daemon started" in old.reason
    between = send(restarted, signer, "EnvironmentUpdate", update(ids[0], 2, time=NOW_S + 100), NOW_S + 310)
    assert between.result == "ACCEPTED", between.reason


def test_a_command_outside_the_time_window_is_refused(sets, ids, tmp_path, signer):
    keeper = make_keeper(sets, tmp_path / "state", ids, command_window_s=300.0)
    decision = send(keeper, signer, "EnvironmentUpdate", update(ids[0], 1, time=NOW_S - 3600), NOW_S)
    assert decision.result == "STALE_SEQUENCE" and "-3600 s from the vehicle's clock" in decision.reason
    assert send(keeper, signer, "EnvironmentUpdate", update(ids[0], 1, time=NOW_S - 200), NOW_S).result == "ACCEPTED"


def test_a_recording_replayed_a_day_later_at_the_same_time_of_day_fails_its_tag(sets, ids, tmp_path, signer):
    """The wire carries the time of day only; the tag binds the whole time, so the replay cannot pass as new."""
    keeper = make_keeper(sets, tmp_path / "state", ids, command_window_s=300.0)
    frame = signer.encode("EnvironmentUpdate", update(ids[0], 1, time=NOW_S))
    decision = keeper.handle_frame(frame, NOW_S + 86400.0)
    assert decision.result == "BAD_AUTHENTICATION" and "another day" in decision.reason
    assert keeper.handle_frame(frame, NOW_S + 1.0).result == "ACCEPTED"


def test_corrupt_file_without_a_good_copy_is_a_typed_error_naming_it(tmp_path):
    directory = tmp_path / "state"
    directory.mkdir()
    (directory / StateStore.FILE_NAME).write_bytes(b'{"format": "virtual-ocean environment st')
    with pytest.raises(StateFileError) as info:
        StateStore(directory, KEY).load()
    assert str(directory / StateStore.FILE_NAME) in str(info.value) and info.value.path.name == StateStore.FILE_NAME


def test_nothing_saved_loads_none_and_keeper_uses_initial(sets, ids, tmp_path):
    assert StateStore(tmp_path / "empty").load() is None
    keeper = make_keeper(sets, tmp_path / "empty", ids)
    assert keeper.state.eof_set_id == ids[0] and keeper.state.sequence is None
    with pytest.raises(StateError, match="cannot choose"):
        EnvironmentKeeper(sets, StateStore(tmp_path / "empty"), None)


def test_other_netcdf_data_in_the_vo_folder_is_no_error(data_dir, caplog):
    """The shipped folder holds the camp's bathymetry beside the EOF set: ignored quietly, not an ERROR each start."""
    with caplog.at_level(logging.INFO, logger="onboard.daemon.state"):
        sets = load_eof_sets(data_dir)
    assert len(sets) == 1
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert any("etopo1_camp_seadragon.nc is not a VO file" in r.getMessage() for r in caplog.records)


def test_load_eof_sets_skips_bad_files_and_refuses_duplicates(vo_dir, icex_set, caplog):
    (vo_dir / "broken.nc").write_bytes(b"not a netcdf file")
    with caplog.at_level(logging.ERROR, logger="onboard.daemon.state"):
        sets = load_eof_sets(vo_dir)
    assert len(sets) == 2 and icex_set.set_id in sets
    assert any("broken.nc" in record.getMessage() for record in caplog.records)
    shutil.copy(vo_dir / "eeof_itp_2013.nc", vo_dir / "copy.nc")
    with pytest.raises(EofSetDirectoryError) as info:
        load_eof_sets(vo_dir)
    assert "copy.nc" in str(info.value) and "eeof_itp_2013.nc" in str(info.value)
    with pytest.raises(EofSetDirectoryError, match="does not exist"):
        load_eof_sets(vo_dir / "nowhere")


# ---------------------------------------------------------------------------------------------- small functions

def test_weights_hash_is_stable_and_sensitive():
    base = weights_hash16(0xF822094B, FIELD_WEIGHTS)
    assert base == weights_hash16(0xF822094B, [w + 0.0002 for w in FIELD_WEIGHTS])  # below the 0.001 m/s quantum
    assert base != weights_hash16(0xF822094B, [FIELD_WEIGHTS[0] + 0.001] + FIELD_WEIGHTS[1:])
    assert base != weights_hash16(0xF822094C, FIELD_WEIGHTS)
    assert base != weights_hash16(0xF822094B, FIELD_WEIGHTS, {3: 0.5})
    assert weights_hash16(1, [0.0], {3: 0.5, 1: 0.2}) == weights_hash16(1, [0.0], {1: 0.2, 3: 0.5})
    assert 0 <= base < 65536


def test_weights_hash_of_sent_values_equals_hash_of_decoded_values(signer):
    codec = Codec(load_project_messages())
    fitted = [float(w) for w in np.random.default_rng(3).uniform(-10, 10, 7)]
    values = codec.decode_one(signer.encode("EnvironmentUpdate", update(7, 1, fitted)), now_s=NOW_S).values
    decoded = [item["weight"] for item in values["weights"]]
    assert weights_hash16(7, fitted) == weights_hash16(7, decoded)


def test_quantisation_matches_the_wire_schema():
    schemas = load_project_messages()
    weight = next(f for f in schemas["EofWeight"].fields if f.name == "weight")
    offset = next(f for f in schemas["LevelOffset"].fields if f.name == "offset")
    assert weight.codec.resolution == state_module.WEIGHT_RESOLUTION_MPS
    assert offset.codec.resolution == state_module.OFFSET_RESOLUTION_MPS
    result = next(f for f in schemas["Ack"].fields if f.name == "result")
    assert tuple(result.codec.names) == state_module.ACK_RESULTS


@pytest.mark.parametrize("new, last, newer", [(1, None, True), (2, 1, True), (1, 1, False), (0, 1, False),
                                              (5, 250, True), (250, 5, False), (128, 0, False), (127, 0, True)])
def test_sequence_is_newer(new, last, newer):
    assert sequence_is_newer(new, last) is newer


def test_weight_bounds_widen_the_kde_support(icex_set):
    bounds = weight_bounds(icex_set, 0.1)
    low, high = icex_set.kde_weight_mps[1, 0], icex_set.kde_weight_mps[1, -1]
    assert bounds[1] == pytest.approx((low - 0.1 * (high - low), high + 0.1 * (high - low)))
    assert all(lo <= w <= hi for w, (lo, hi) in zip(FIELD_WEIGHTS, bounds))
    assert weight_bounds(icex_set, 0.0)[1] == pytest.approx((low, high))
