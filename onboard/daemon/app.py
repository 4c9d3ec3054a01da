"""The vehicle daemon: configuration, the event loop, and the walk from a modem line to a range and a position.

Two paths run through here (../shared/docs/architecture.md):
1. a beacon's travel time becomes a position: modem bytes -> `ModemSession` -> `Reception` with a `BeaconPing` ->
   OWTT from the beacon's PPS slot (`traveltime`) -> `Ranger` (group velocity on the Virtual Ocean's cached ray
   tables, off the loop, inside the budget) -> `Navigator` -> recorder, navigation socket, VehicleStatus;
2. an operator's choice becomes the vehicle's sound speed: a `Reception` with an Environment* command ->
   `EnvironmentKeeper` (validate, persist) -> a new `VirtualOcean` -> the `Ack` goes out.

The loop is single-threaded; only the ray-traced group velocity runs on the ranger's worker. Time: `mission time` is
the modem's UTC (from receptions' TOA and clock reports), advanced by the monotonic clock in between, so the
daemon behaves the same under hwsim's speed factor as in the field; budgets and timeouts use the monotonic clock.
Nothing a modem, a socket client or an operator sends can stop the loop: every handler's failure is logged, counted
and survived.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import select
import signal
import time
from pathlib import Path

from codec.bits import Authenticator, Codec, read_key
from codec.messages import load_project_messages

from ..modem import (Connected, Disconnected, Link, MalformedLine, ModemSession, Priority, RawLine, Ready, Reception,
                     SendDone, SendFailed, SerialLink, SessionConfig, TxWindow, UndecodableFrame, UnknownSentence)
from ..ocean import VirtualOcean, ray_tables
from .config import ConfigError, DaemonConfig
from .counters import DaemonCounters
from .instance import InstanceError, StateDirLock
from .jsonlog import log_event
from .pipeline import BeaconReception, Refused, SocketLineRefused, VehiclePipeline
from .ranging import Ranger
from .recorder import Recorder, RecorderError
from .sockets import JsonLineServer, StatusServer
from .keeper import EnvironmentKeeper
from .state import EnvironmentState, StateStore, load_eof_sets, ocean_of, weight_bounds

__all__ = ["OnboardDaemon", "run_daemon"]

log = logging.getLogger("vo.onboard")

ENVIRONMENT_COMMANDS = ("EnvironmentSelect", "EnvironmentUpdate", "EnvironmentBaseOffset")
MAX_ACK_ATTEMPTS = 3


RECORDER_RETRY_S = 60.0  # while the log cannot be created (a full or read-only disk), try again this often
DEVICE_REPORT_S = 60.0  # while the modem's device cannot be opened, say so this often (the first failure at once)


def _configured_key(config: DaemonConfig) -> bytes | None:
    """The shared HMAC key; None only when the configuration says ``authentication = "off"``. A configured key file
    that cannot be read (missing, open to others, too short) is fatal: authentication never lapses by accident."""
    if config.security.authentication == "off":
        return None
    return read_key(config.paths.key_file)


class OnboardDaemon:
    def __init__(self, config: DaemonConfig, clock=time.monotonic):
        self.config, self.clock = config, clock
        self.counters = DaemonCounters()
        self.refusals: dict[str, int] = {}
        self.started_mono = clock()
        # First, before anything is read or written: one daemon per state folder.
        self.instance_lock = StateDirLock(config.paths.state_dir)
        try:
            self._start(config)
        except BaseException:
            self._release()  # a start that fails (a held device, a bad key, ...) leaves nothing held behind
            raise

    def _start(self, config: DaemonConfig) -> None:
        clock = self.clock
        key = _configured_key(config)
        self.authentication = "hmac" if key is not None else "off"
        self.codec = Codec(load_project_messages())  # decodes what the modem hears (beacons do not sign)
        # The vehicle's own Acks and VehicleStatus carry the tag too, so the console can trust them.
        self.signing_codec = Codec(load_project_messages(), Authenticator(key)) if key else self.codec
        env = config.environment
        self.eof_sets = load_eof_sets(env.vo_dir)
        initial = self._initial_state()
        self.keeper = EnvironmentKeeper(self.eof_sets, StateStore(config.paths.state_dir, key),
                                        Authenticator(key) if key else None, env.kde_margin, initial,
                                        bad_state=env.bad_state, command_window_s=config.security.command_window_s)
        self.ocean = self._ocean_for(self.keeper.state)
        self.pipeline = VehiclePipeline(config)  # the vehicle's logic; everything here around it is I/O
        self._mission_time_known = False
        self._last_socket_read_utc_s: float | None = None  # mission time of the last socket service
        self.recorder: Recorder | None = None
        self.recorder_problem = ""
        self._next_recorder_try = clock()
        self._open_recorder()
        schedule = config.schedule
        window = (TxWindow(schedule.cycle_s, schedule.slot_s, schedule.own_slot, schedule.epoch_s)
                  if schedule.own_slot is not None else None)
        self.session = ModemSession(SessionConfig(modem_id=config.modem.modem_id, nvram=tuple(config.modem.nvram.items()),
                                                  tx_window=window), codec=self.codec, emit_lines=True)
        self.link = SerialLink(config.modem.device, config.modem.baud, self.session, clock=clock)
        self._deferred_events = self._first_open()
        # The worker wakes the loop the moment a range is ready, so a range never waits for the next poll.
        self.ranger = Ranger(budget_s=config.ranging.budget_s, criterion=config.ranging.criterion, clock=clock,
                             on_ready=self.link.wake)
        self._prebuild_tables()
        self.nav_socket = (JsonLineServer(config.paths.socket, on_bad_line=self._on_socket_bad_line)
                           if config.paths.socket else None)
        self.status_socket = StatusServer(config.paths.status_socket, self.health) if config.paths.status_socket else None
        self.next_status_utc_s: float | None = None
        self.pending: dict[int, dict] = {}  # ranging request id -> the inputs (for the record and navigation)
        self.acks_in_flight: dict[int, tuple] = {}  # request id -> (dest, frame, attempt)
        self.stopping = False
        self._usr1 = False
        self._device_report = {"failures_seen": 0, "next_report_mono": 0.0}
        self._record("event", what="start", config=str(config.path), environment=self.keeper.state.to_json(),
                     profile_hash=self.ocean.profile_hash, authenticated=key is not None,
                     authentication=self.authentication, state_source=self.keeper.state_source,
                     resume_problem=self.keeper.resume_problem or None)
        log_event(log, logging.INFO, "start", "daemon started", device=config.modem.device,
                  set_id=f"0x{self.ocean.set_id:08x}", profile_hash=self.ocean.profile_hash,
                  authenticated=key is not None, eof_sets=[f"0x{i:08x}" for i in sorted(self.eof_sets)],
                  state_source=self.keeper.state_source, resume_problem=self.keeper.resume_problem or None)
        if key is None:
            log_event(log, logging.WARNING, "authentication_off", "AUTHENTICATION IS OFF ([security] authentication ="
                      ' "off"): anyone with a modem can change this vehicle\'s sound speed', config=str(config.path),
                      ignored_key_file=str(config.paths.key_file) if config.paths.key_file else None)

    def _first_open(self) -> list:
        """Open the modem's port now: a device another process holds is fatal at start (a second daemon, or a
        terminal program left on the port), not a silent retry loop. A missing device is waited for (the loop
        reports it, see `_watch_device`). The events are handled by the first `step`."""
        events = self.link.poll(0.0)
        if self.link.device_busy:
            self.link.close()
            raise InstanceError(self.config.modem.device, "the modem's device is held by another process",
                                self.link.busy_holder)
        return events

    def _open_recorder(self) -> None:
        """Create the log; a disk that refuses (full, read-only) degrades to not recording, loudly, and is tried again
        every RECORDER_RETRY_S rather than stopping the vehicle's navigation."""
        try:
            self.recorder = Recorder.create(self.config.paths.log_dir, prefix="vo-onboard")
        except (RecorderError, OSError) as exc:
            self.recorder_problem = str(exc)
            self._next_recorder_try = self.clock() + RECORDER_RETRY_S
            log_event(log, logging.ERROR, "not_recording", "NOT RECORDING: the log cannot be created; retrying every"
                      f" {RECORDER_RETRY_S:g} s", log_dir=str(self.config.paths.log_dir), error=str(exc))
            return
        if self.recorder_problem:
            log_event(log, logging.WARNING, "recording", "recording again", path=str(self.recorder.path),
                      after=self.recorder_problem)
        self.recorder_problem = ""

    def _record(self, record_kind: str, /, **fields) -> None:
        """Append to the binary log; a full disk is logged and counted, never fatal."""
        if self.recorder is None:
            self.counters.record_errors += 1
            return
        try:
            self.recorder.write(record_kind, fields)
        except RecorderError as exc:
            self.counters.record_errors += 1
            log_event(log, logging.ERROR, "record_error", "cannot record", kind=record_kind, error=str(exc))

    # -- environment

    def _initial_state(self) -> EnvironmentState:
        env = self.config.environment
        for set_id, eof_set in self.eof_sets.items():
            named = eof_set.name == Path(env.initial_set).stem  # the reader names a set by its file
            if named or env.initial_set.lower() in (f"0x{set_id:08x}", str(set_id)):
                weights = env.initial_weights or (0.0,) * eof_set.num_eofs
                if len(weights) != eof_set.num_eofs:
                    raise ConfigError(self.config.path, "environment.initial_weights",
                                      f"has {len(weights)} values, the set has {eof_set.num_eofs} EOFs")
                for index, (weight, (low, high)) in enumerate(zip(weights, weight_bounds(eof_set, env.kde_margin)), 1):
                    if not low <= weight <= high:
                        raise ConfigError(self.config.path, "environment.initial_weights",
                                          f"EOF {index} weight {weight:g} m/s is outside {low:.3f}..{high:.3f}"
                                          f" (the set's KDE support + kde_margin {env.kde_margin:g})")
                return EnvironmentState(set_id, tuple(weights))
        raise ConfigError(self.config.path, "environment.initial_set", f"{env.initial_set!r} is not among the EOF sets"
                          f" loaded from {env.vo_dir}")

    def _ocean_for(self, state: EnvironmentState) -> VirtualOcean:
        env = self.config.environment
        ocean = ocean_of(state, self.eof_sets[state.eof_set_id], env.bottom_depth_m, env.interpolation)
        # Its medium now, not inside the first OWTT's budget: the first one made also loads numba's cached kernels
        # and typing machinery (about 0.3 s); later ones take a millisecond.
        ocean.medium
        return ocean

    def _prebuild_tables(self) -> None:
        """The ray tables of every configured beacon depth, built in the background now rather than inside the
        budget of the first OWTT from each depth (see `Ranger.prebuild`)."""
        self.ranger.prebuild(self.ocean, {beacon.depth_m for beacon in self.config.beacons})

    # -- time

    def mission_time(self) -> float | None:
        """Modem UTC now (POSIX s), or None before the modem has told the time (see `ModemClock`)."""
        now = self.session.utc_now(self.clock())
        if now is not None and not self._mission_time_known:
            self._mission_time_known = True
            self._on_mission_time_known(now)
        return now

    def _on_mission_time_known(self, now: float) -> None:
        """The modem has told the time for the first time: the replay guard learns when this daemon started (while
        no replay mark survives, older commands are refused), and a configured start position starts the filter."""
        self.keeper.set_not_before(now - (self.clock() - self.started_mono))
        started = self.pipeline.start_at(now)
        if started is not None:
            self._record("event", what="nav_initialised", **started)
            log_event(log, logging.INFO, "nav_initialised", "navigation started from the configured position", **started)

    # -- session events

    def on_event(self, event) -> None:
        try:
            self._dispatch(event)
        except Exception as exc:  # a bug in one handler must not take the vehicle's navigation down
            self.counters.handler_errors += 1
            log.exception("handler failed", extra={"event": "handler_error", "kind": type(event).__name__, "error": str(exc)})

    def _dispatch(self, event) -> None:
        if isinstance(event, RawLine):
            self._record("line_rx" if event.direction == "in" else "line_tx", line=event.line)
        elif isinstance(event, Reception):
            self._on_reception(event)
        elif isinstance(event, UndecodableFrame):
            self._on_undecodable(event)
        elif isinstance(event, (SendDone, SendFailed)):
            self._on_send_result(event)
        elif isinstance(event, (MalformedLine, UnknownSentence)):
            self._record("event", what="bad_line", kind=type(event).__name__, line=event.line, reason=getattr(event, "reason", ""))
            log_event(log, logging.WARNING, "bad_line", "bad line from modem", line=event.line[:200],
                                                       reason=getattr(event, "reason", "unknown sentence"))
        elif isinstance(event, (Connected, Disconnected, Ready)):
            self._record("event", what="link", kind=type(event).__name__, detail=repr(event))
            # A lost modem is worth a warning: ranging stops until the port is back.
            level = logging.WARNING if isinstance(event, Disconnected) else logging.INFO
            log_event(log, level, "link_" + type(event).__name__.lower(), type(event).__name__.lower(), detail=repr(event))
            if isinstance(event, Ready) and self.next_status_utc_s is None and self.mission_time() is not None:
                self.next_status_utc_s = self.mission_time() + self.config.navigation.status_interval_s
        else:
            self._record("event", what="modem", kind=type(event).__name__, detail=repr(event))

    @property
    def nav(self):
        return self.pipeline.nav

    @property
    def depth_m(self) -> float:
        return self.pipeline.depth_m



    def _on_reception(self, rx: Reception) -> None:
        self.counters.receptions += 1
        for frame in rx.frames:
            for message in frame.messages:
                self._record("message_rx", name=message.name, values=message.values, src=rx.src,
                             toa_utc_s=rx.toa_utc_s, synced=rx.synced)
                if message.name == "BeaconPing":
                    self._on_beacon_ping(rx, message.values)
                elif message.name in ENVIRONMENT_COMMANDS:
                    self._on_command(rx, message.name, message.values, frame.data)

    def _on_undecodable(self, event: UndecodableFrame) -> None:
        self._record("event", what="undecodable", src=event.src, data=event.data, reason=event.reason)
        command_ids = {self.codec.schema(name).id for name in ENVIRONMENT_COMMANDS}
        if event.data and not event.data[0] & 1 and event.data[0] >> 1 in command_ids:
            # A damaged environment command still gets an answer, so the operator knows to resend.
            decision = self.keeper.handle_frame(event.data, self._command_time())
            self._answer(decision, event.src)

    def _command_time(self) -> float:
        now = self.mission_time()
        return now if now is not None else time.time()

    # -- ranging and navigation

    def _on_beacon_ping(self, rx: Reception, ping: dict) -> None:
        self.counters.beacon_pings += 1
        beacon_id = int(ping.get("beacon_id", rx.src if rx.src is not None else -1))
        # rate 0: the cycle-init packet left on the PPS edge, not the data packet
        reception = BeaconReception(beacon_id, rx.cycle_toa_utc_s, rx.synced, rx.unsynced_reason, ping)
        outcome = self.pipeline.on_reception(reception, self.ocean)
        if isinstance(outcome, Refused):
            self._refuse(outcome, rx)
            return
        request_id = self.ranger.submit(outcome.request)
        self.pending[request_id] = outcome.inputs
        self._record("owtt", request=request_id, **outcome.inputs, snr_in_db=rx.snr_in_db)

    def _refuse(self, refused: Refused, rx: Reception) -> None:
        self.counters.add(refused.counter)
        if refused.counter == "owtt_refused":
            self.refusals[refused.reason] = self.refusals.get(refused.reason, 0) + 1
        self._record("event", what="owtt_refused", beacon=refused.beacon_id, reason=refused.reason,
                     detail=refused.detail, toa_utc_s=rx.cycle_toa_utc_s, clock=repr(rx.clock))
        message = {"unsynced": "reception not PPS-synchronised: no range",
                   "no_cacst": "the reception's $CACST never came (lost or timed out): no TOA, no range"}
        log_event(log, logging.WARNING, "owtt_unsynced" if refused.reason == "unsynced" else "owtt_refused",
                  message.get(refused.reason, "travel time refused"), beacon=refused.beacon_id, reason=refused.reason,
                  detail=refused.detail)

    def _on_range(self, record) -> None:
        inputs = self.pending.pop(record.sequence, None)
        if inputs is None:
            return
        self.counters.ranges_out += 1
        if record.fallback:
            self.counters.fallbacks += 1
        step = self.pipeline.navigate(record, inputs)
        self.counters.add(step.counter)
        fields = {"request": record.sequence, "beacon": inputs["beacon"], "t_s": inputs["t_s"],
                  "tx_utc_s": inputs["tx_utc_s"], "owtt_s": record.owtt_s, "range_m": record.range_m,
                  "group_velocity_mps": record.group_velocity_mps, "criterion": record.criterion,
                  "bounces": record.bounces, "fallback": record.fallback, "reason": record.reason,
                  "latency_s": record.latency_s, "profile_hash": record.profile_hash, "nav_outcome": step.outcome,
                  "sigma_m": step.sigma_m, "ambiguity_m": record.ambiguity_m,
                  "class_probability": record.class_probability}
        self._record("range", **fields)
        log_event(log, logging.INFO, "range", "range", **fields)
        if step.estimate is not None:
            estimate = step.estimate
            nav = {"t_s": inputs["t_s"], "x_m": estimate.x_m, "y_m": estimate.y_m, "vx_mps": estimate.vx_mps,
                   "vy_mps": estimate.vy_mps, "depth_m": self.depth_m, "sigma_h_m": estimate.sigma_h_m,
                   "covariance": estimate.covariance, "outcome": step.outcome, "beacon": inputs["beacon"]}
            self._record("nav", **nav)
            if self.nav_socket:
                self.nav_socket.broadcast({"type": "nav", **nav})
        if self.nav_socket:
            self.nav_socket.broadcast({"type": "range", **fields})

    # -- commands and answers

    def _on_command(self, rx: Reception, name: str, values: dict, raw_frame: bytes) -> None:
        self.counters.commands += 1
        decision = self.keeper.handle(name, values, raw_frame, self._command_time())
        self._answer(decision, rx.src)

    def _answer(self, decision, dest: int | None) -> None:
        """Switch the ocean if the state changed (it is already on disk), queue the Ack, then log it."""
        self.counters.add("commands_accepted" if decision.accepted else "commands_rejected")
        if decision.changed:
            self.ocean = self._ocean_for(decision.state)
            # The old ocean's tables (one per beacon depth, about 11 MiB each for ICEX20) are of no more use: free them
            # now rather than when the cache's budget fills. A range of the old ocean still in flight rebuilds its own.
            ray_tables.discard_other_profiles(self.ocean.profile_hash)
            self._prebuild_tables()
        dest = self.config.modem.topside_id if dest is None else dest
        self._send_ack(dest, self.signing_codec.encode("Ack", decision.ack_values), attempt=1)
        fields = {"t_s": self.mission_time(), "command": decision.message_name, "result": decision.result,
                  "reason": decision.reason, "changed": decision.changed, "state": decision.state.to_json(),
                  "profile_hash": self.ocean.profile_hash}
        self._record("environment", **fields)
        log_event(log, logging.INFO if decision.accepted else logging.WARNING,
                  "environment_" + ("applied" if decision.changed else "answered"), "environment command", **fields)

    def _send_ack(self, dest: int, frame: bytes, attempt: int) -> None:
        request_id = self.link.send(dest, [frame], rate=self.config.modem.rate, priority=Priority.ACK)
        self.acks_in_flight[request_id] = (dest, frame, attempt)

    def _on_send_result(self, event) -> None:
        ack = self.acks_in_flight.pop(event.request_id, None)
        ok = isinstance(event, SendDone)
        kind = "acks" if ack is not None else "status"
        self.counters.add(f"{kind}_{'sent' if ok else 'failed'}")
        if ack is not None and not ok and not event.transmitted and ack[2] < MAX_ACK_ATTEMPTS:
            # An Ack that never went on the air is owed to the operator: try again in our next slot. One that did go
            # is not repeated (the operator's console resends the command if it was lost, and gets the same answer).
            self._send_ack(ack[0], ack[1], ack[2] + 1)
        self._record("event", what="send_result", request=event.request_id, ok=ok, sent=kind,
                     reason=getattr(event, "reason", ""))
        if not ok:
            log_event(log, logging.WARNING, "send_failed", "transmission failed", what=kind, reason=event.reason)

    # -- status

    def _maybe_send_status(self) -> None:
        now = self.mission_time()
        if now is None or self.session.link is not Link.READY:
            return
        if self.next_status_utc_s is None:
            self.next_status_utc_s = now + self.config.navigation.status_interval_s
        if now < self.next_status_utc_s:
            return
        self.next_status_utc_s = now + self.config.navigation.status_interval_s
        estimate = self.nav.estimate(now) if self.nav.initialised else None
        state = self.keeper.state
        values = {
            "time": now, "x": _clip(estimate.x_m if estimate else 0.0, 10000), "y": _clip(estimate.y_m if estimate else 0.0, 10000),
            "depth": min(max(self.depth_m, 0.0), 1000.0),
            "position_uncertainty": min(estimate.sigma_h_m if estimate else 511.5, 511.5),
            "eof_set_id": state.eof_set_id, "weights_hash": state.weights_hash,
            "last_sequence": state.sequence if state.sequence is not None else 0,
            "modem_ok": True, "navigation_ok": estimate is not None, "environment_loaded": True,
            "clock_synced": bool(self.session.clock and self.session.clock.pps_synced), "low_battery": False, "leak": False,
            "fault": self.counters.handler_errors > 0, "spare": False,
        }
        frame = self.signing_codec.encode("VehicleStatus", values, policy="clamp")
        self.link.send(self.config.modem.topside_id, [frame], rate=self.config.modem.rate, priority=Priority.STATUS)
        self._record("message_tx", name="VehicleStatus", values=values)

    def health(self) -> dict:
        estimate = self.nav.estimate(self.mission_time()) if self.nav.initialised else None
        return {
            "uptime_s": self.clock() - self.started_mono, "mission_utc_s": self.mission_time(),
            "device": self.config.modem.device, "link": dict(self.link.counters), "session": self.session.health(),
            "daemon": self.counters.as_dict(), "owtt_refusals": dict(self.refusals), "ranger": dataclasses.asdict(self.ranger.stats),
            "environment": self.keeper.state.to_json(), "profile_hash": self.ocean.profile_hash,
            "depth_m": self.depth_m, "depth_source": self.config.navigation.depth_source,
            "nav_socket": self.nav_socket.stats() if self.nav_socket else None,
            "navigation": None if estimate is None else {"x_m": estimate.x_m, "y_m": estimate.y_m, "sigma_h_m": estimate.sigma_h_m},
            "navigation_counters": dataclasses.asdict(self.nav.counters),
            "recorder": str(self.recorder.path) if self.recorder else None,
            "recording": self.recorder is not None, "recorder_problem": self.recorder_problem or None,
            "authentication": self.authentication,
            "warnings": (["authentication is off"] if self.authentication == "off" else [])
                        + ([f"not recording: {self.recorder_problem}"] if self.recorder is None else []),
            "state_source": self.keeper.state_source, "resume_problem": self.keeper.resume_problem or None,
            "device_problem": None if self.link.is_open else (self.link.last_error or "not opened yet"),
        }

    # -- the loop

    def _on_socket_message(self, message: dict, read_gap_s: float = 0.0) -> None:
        """One JSON object from a navigation-socket client: a depth, a velocity and/or a position fix. `read_gap_s`
        is how long the loop did not read the socket before this (a starved or stopped daemon): lines queued
        meanwhile are that much older, and are not refused for it."""
        self.counters.socket_messages += 1
        cfg = self.config.navigation
        if cfg.depth_source == "socket" and "depth_m" in message:
            self._socket_outcome(self.pipeline.depth(message), "socket_bad_depths")
        now = self.mission_time()
        if cfg.velocity_source == "socket" and ("vx_mps" in message or "vy_mps" in message):
            values = self.pipeline.velocity(message, now, read_gap_s)
            if self._socket_outcome(values, "velocities_refused"):
                self._record("velocity", **values)
                self.counters.velocities_in += 1
        if {"x_m", "y_m", "lat", "lon"} & set(message):
            outcome = self.pipeline.fix(message, now, read_gap_s)
            if self._socket_outcome(outcome, "fixes_refused"):
                values, update = outcome
                self._record("fix", **values, outcome=update.outcome, nis=update.nis)
                self.counters.fixes_in += 1
                log_event(log, logging.INFO if update.outcome == "fused" else logging.WARNING, "fix",
                          f"position fix {update.outcome}", **values, nis=update.nis)

    def _socket_outcome(self, outcome, refused_counter: str) -> bool:
        """True if a socket line was used; a refusal is counted and logged with its reason."""
        if not isinstance(outcome, SocketLineRefused):
            return True
        self.counters.add(refused_counter)
        log_event(log, logging.WARNING, f"bad_{outcome.kind}", f"{outcome.kind} line refused", reason=outcome.problem)
        return False

    def _on_socket_bad_line(self, reason: str, line: bytes) -> None:
        """A line a socket client sent that is no JSON object: skipped (the server counts it), logged with its start."""
        log_event(log, logging.WARNING, "socket_bad_line", "bad line from a navigation socket client", reason=reason,
                  line=line[:200].decode("utf-8", "replace"))

    def _service_sockets(self) -> None:
        readers, writers = [], []
        if self.nav_socket:
            readers += self.nav_socket.readers()
            writers += self.nav_socket.writers()
        if self.status_socket:
            readers.append(self.status_socket)
        if not readers:
            return
        readable, writable, _ = select.select(readers, writers, [], 0)
        # In mission time: under hwsim's speed factor a wall-clock gap is that many times longer in modem seconds.
        now = self.mission_time()
        last, self._last_socket_read_utc_s = self._last_socket_read_utc_s, now
        read_gap_s = max(0.0, now - last) if now is not None and last is not None else 0.0
        for sock in readable:
            # As for modem events: nothing a socket client sends may stop the loop (logged, counted, survived).
            try:
                if sock is self.status_socket:
                    self.status_socket.on_readable()
                else:
                    for message in self.nav_socket.on_readable(sock):
                        self._on_socket_message(message, read_gap_s)
            except Exception as exc:
                self.counters.handler_errors += 1
                log.exception("socket handler failed", extra={"event": "handler_error", "kind": "socket",
                                                              "error": str(exc)})
        for sock in writable:
            self.nav_socket.on_writable(sock)

    def step(self, timeout_s: float = 0.05) -> None:
        """One turn of the loop: modem I/O, finished ranges, sockets, timers."""
        deadline = self.ranger.next_deadline()
        wait = timeout_s if deadline is None else max(0.0, min(timeout_s, deadline - self.clock()))
        events, self._deferred_events = self._deferred_events + self.link.poll(wait), []
        for event in events:
            self.on_event(event)
        self._watch_device()
        if self.recorder is None and self.clock() >= self._next_recorder_try:
            self._open_recorder()
        for record in self.ranger.poll():
            self._on_range(record)
        self._service_sockets()
        self._maybe_send_status()
        if self._usr1:
            self._usr1 = False
            log_event(log, logging.INFO, "health", "health", **self.health())

    def _watch_device(self) -> None:
        """A modem device that cannot be opened: WARNING at the first failure, then one line every DEVICE_REPORT_S
        with the number of attempts since, until it opens (the link retries every few tenths of a second)."""
        failures = self.link.counters["open_failures"]
        report = self._device_report
        if self.link.is_open or failures == report["failures_seen"] or self.clock() < report["next_report_mono"]:
            return
        first = report["next_report_mono"] == 0.0
        log_event(log, logging.WARNING, "device_unavailable",
                  "modem device cannot be opened" + ("" if first else " (still)"), device=self.config.modem.device,
                  error=self.link.last_error, attempts=failures - report["failures_seen"],
                  busy_pid=self.link.busy_holder)
        report["failures_seen"], report["next_report_mono"] = failures, self.clock() + DEVICE_REPORT_S

    def run(self) -> int:
        """The loop until SIGTERM, SIGINT or SIGHUP, each of which stops it cleanly (stop record, sockets removed).
        SIGHUP does not reload: the configuration is read once, so a changed file takes a restart."""
        signal.signal(signal.SIGTERM, lambda *_: self.stop())
        signal.signal(signal.SIGINT, lambda *_: self.stop())
        signal.signal(signal.SIGHUP, lambda *_: self.stop())
        signal.signal(signal.SIGUSR1, lambda *_: setattr(self, "_usr1", True))
        try:
            while not self.stopping:
                self.step()
        finally:
            self.close()
        return 0

    def stop(self) -> None:
        self.stopping = True

    def close(self) -> None:
        log_event(log, logging.INFO, "stop", "daemon stopping", **self.health())
        self._record("event", what="stop", health=self.health())
        self._release()

    def _release(self) -> None:
        """Close whatever was opened (also after a start that failed half-way), the state folder's lock last."""
        for name in ("link", "ranger", "recorder", "nav_socket", "status_socket", "instance_lock"):
            closer = getattr(getattr(self, name, None), "release" if name == "instance_lock" else "close", None)
            if closer is not None:
                try:
                    closer()
                except Exception:
                    log.exception("close failed", extra={"event": "close_error"})


def _clip(value: float, bound: float) -> float:
    return min(max(value, -bound), bound)


def run_daemon(config: DaemonConfig) -> int:
    os.makedirs(config.paths.state_dir, exist_ok=True)
    return OnboardDaemon(config).run()
