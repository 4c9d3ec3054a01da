"""The simulator: virtual modems on ptys, joined by the ray-traced acoustic channel, on one simulation clock.

One thread runs everything: a selector on the pty masters and a heap of timed events in simulation time. The
modems are sans-I/O (`modem.py`); this module gives each its environment (time, timers, channel, port), runs the
beacon autopilots of the scenario's schedule, replays recorded receptions, and injects faults.

Host deadlines at high speed factors: a real host answers its modem within wall-clock milliseconds, and so does a host
on a pty here, but at x200 the modem's 2 s `DTO` is only 10 ms of wall time, and a host that is a few milliseconds
late (a busy daemon on a shared core) would miss it although it is as quick as a field one. A deadline for a host
answer is therefore the simulated deadline or `host_floor_wall_s` of wall time (x speed), whichever is longer: at x1
the firmware's timing is unchanged (0.5 s < DTO), at x200 the host has 0.5 wall seconds (100 simulated s).

Start gate (`start_gate`, `vo hwsim --wait-for NODES`): the clock starts only after a client has opened the port of
every named node (a pyserial open flushes the pty, which the master sees), so a client that starts late, such as a
daemon still loading its ray tables, misses nothing of a replay. The port map is written at once with
`wall_start_s` null and `waiting_for` the nodes, and again when the clock starts; what a client writes while the
gate is closed reaches its modem at the clock's start.
"""

from __future__ import annotations

import collections
import datetime as dt
import heapq
import itertools
import json
import math
import os
import random
import selectors
import shutil
import sys
import tempfile
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from codec.bits import Codec
from codec.messages import load_project_messages
from onboard.acoustics import Medium
from onboard import default_data_dir, read_ctd_casts, read_modem_events, read_profile_csv

from .autopilot import BeaconAutopilot
from .channel import AcousticChannel, band_noise_db
from .clock import SimClock
from .deadreckoning import DeadReckoningSensor, DeadReckoningSpec, SocketLineSender
from .errors import ScenarioError
from .fading import LinkFading, Noise, stream
from .modem import MicroModem
from .packets import Packet
from .ptys import PtyPort
from .receiver import Arrival, Outcome, Receiver
from .scenario import NodeSpec, Scenario, beacon_offsets
from .truth import TruthWriter
from .faults import FaultInjection
from .recording import TruthRecording
from .replay import RecordReplay, _epoch


#: How much of a twin run's truth tables are built before its clock starts (s of simulation): an hour's worth is ~40
#: tables (~13 CPU s) on the demo network; longer runs build later states when first asked.
PREBUILD_HORIZON_S = 3600.0


def truth_medium(scenario: Scenario, data_dir: Path) -> Medium:
    """The truth ocean of a scenario as a layered medium."""
    ocean = scenario.ocean

    def locate(name: str) -> Path:
        # Beside the scenario file first, then in the field data folder.
        beside = Path(scenario.path).parent / name
        return beside if beside.exists() else data_dir / name

    if ocean.vo_file is not None:
        from onboard.acoustics import read_vo_file

        profile = read_vo_file(locate(ocean.vo_file)).profile(ocean.weights, "truth")
    elif ocean.profile_csv is not None:
        profile = read_profile_csv(locate(ocean.profile_csv), "truth")
    else:
        profile = _cast_profile(read_ctd_casts(data_dir / "ctd_casts.csv")[ocean.ctd_cast])
    return Medium.from_profile(profile, ocean.bottom_depth_m, ocean.interpolation)


def _cast_profile(cast):
    """A CTD cast as a profile: 1 m bins of the instrument sound speed, continued by its deepest gradient."""

    from onboard.acoustics import SoundSpeedProfile

    bins = np.round(cast.depth_m).astype(int)
    depths = np.unique(bins)
    speeds = np.array([cast.sound_speed_mps[bins == d].mean() for d in depths])
    if depths[0] > 0:
        depths, speeds = np.insert(depths, 0, 0), np.insert(speeds, 0, speeds[0])
    return SoundSpeedProfile(depths.astype(float), speeds, f"ctd cast {cast.cast}")


HOST_FLOOR_WALL_S = 0.5  # a host answer's deadline is never shorter than this much wall time
REPLAY_LEAD_S = 5.0  # a replay's clock starts this long before the first recorded reception


@dataclass
class Node:
    spec: NodeSpec
    modem: MicroModem
    port: PtyPort
    receiver: Receiver
    toa_rng: random.Random
    autopilot: BeaconAutopilot | None = None
    faulty: bool = False

    @property
    def moving(self) -> bool:
        return len(self.spec.track_t_s) > 1


class NodeEnvironment:
    """What a modem may see of the world."""

    def __init__(self, sim: "Simulator", name: str):
        self.sim, self.name = sim, name

    def now(self) -> float:
        return self.sim.now()

    def schedule(self, at_s: float, callback) -> None:
        self.sim.schedule(at_s, callback)

    def host_deadline(self, delay_s: float) -> float:
        """When a host answer to a line written now is due. A simulator that is behind its clock (busy tracing at a
        high speed) runs an event after its instant, so the host sees the line late: the host's time counts from the
        later of the event's instant and the clock, as it would on a real modem. The host is given at least
        `host_floor_wall_s` of wall time (see the module's docstring)."""
        return max(self.sim.now(), self.sim.clock.now()) + max(delay_s, self.sim.host_floor_wall_s * self.sim.speed)

    def transmit(self, packet: Packet) -> None:
        self.sim.transmit(self.name, packet)

    def host_write(self, data: bytes) -> None:
        self.sim.host_write(self.name, data)

    def event(self, what: str, detail=None) -> None:
        """Something the truth file should know (a reboot, a sleep)."""
        self.sim._event([self.sim.nodes[self.name]], what, detail)


@dataclass
class Stats:
    transmissions: int = 0
    receptions: int = 0  # packets that reached a receiver with at least one eigenray
    fates: collections.Counter = field(default_factory=collections.Counter)
    replayed: int = 0
    replay_skipped: int = 0
    bytes_to_hosts: int = 0
    errors: int = 0
    started_cpu: float = field(default_factory=time.process_time)


class Simulator(RecordReplay, FaultInjection, TruthRecording):
    """The hardware simulator: one virtual Micro-Modem per scenario node on a pty, joined by the acoustic channel on
    one simulation clock at `speed` simulated seconds per wall second (or replaying `replay_csv`); writes the
    port map and the truth file in `run_dir`."""

    def __init__(self, scenario: Scenario, speed: float = 1.0, data_dir: Path | None = None, replay_csv: Path | None = None,
                 seed: int = 0, run_dir: Path | None = None, start_epoch_s: float | None = None, truth_path: Path | None = None,
                 perfect_channel: bool = False, track_interval_s: float = 1.0, banner_on_open: bool = False,
                 dead_reckoning_sockets: dict[str, Path] | None = None, start_gate: tuple = (),
                 host_floor_wall_s: float = HOST_FLOOR_WALL_S, replay_lead_s: float = REPLAY_LEAD_S):
        self.scenario = scenario
        self.host_floor_wall_s = host_floor_wall_s
        unknown = sorted(set(start_gate) - {n.name for n in scenario.nodes})
        if unknown:
            raise ScenarioError(str(scenario.path), "start gate", f"no node {', '.join(unknown)} in the scenario"
                                                                  f" (nodes: {', '.join(n.name for n in scenario.nodes)})")
        self.start_gate = tuple(start_gate)
        self.gate_waiting: tuple = self.start_gate  # nodes whose port no client has opened yet
        self._gate_input: dict[str, bytes] = {}  # what clients wrote while the gate was closed
        self.seed = seed
        self.speed = speed
        self.perfect_channel = perfect_channel
        self.track_interval_s = track_interval_s
        self.banner_on_open = banner_on_open
        self.dead_reckoning_sockets = dict(dead_reckoning_sockets or {})
        self.dead_reckoning_senders: dict[str, SocketLineSender] = {}
        self.data_dir = Path(data_dir) if data_dir else default_data_dir()
        self.rng = random.Random(seed)  # serial faults only; the channel has its own streams (fading.stream)
        self.codec = Codec(load_project_messages())
        self.replay_events = read_modem_events(replay_csv) if replay_csv else None
        if self.replay_events is not None and start_epoch_s is None:
            start_epoch_s = min(_epoch(e.utc_time) for e in self.replay_events) - replay_lead_s
        self.clock = SimClock(start_epoch_s if start_epoch_s is not None else scenario.start_epoch_s, speed)
        medium = truth_medium(scenario, self.data_dir)
        # The twin (scenario [twin], hwsim/twin.py): a truth ocean that varies, BELLHOP-compatible arrivals, GPS error
        # and drift, element depth offsets. Replay mode keeps the recorded acoustics and the frozen profile.
        self.twin = None
        self.prebuild_cpu_s = 0.0
        if scenario.twin is not None and self.replay_events is None:
            from .twin import make_twin, record_tracks, with_record_drift

            if scenario.twin.drift_from_record:
                events = read_modem_events(self.data_dir / "modem_events.csv")
                scenario = self.scenario = with_record_drift(scenario, record_tracks(events, scenario.twin.drift_window_s))
            self.twin = make_twin(scenario, self.data_dir, seed)
        # In replay the recorded receptions are the acoustics; the model only supplies their SNR (coarser range bins:
        # no delay is taken from it).
        self.channel = AcousticChannel(medium, scenario.channel) if self.replay_events is None else None
        if self.twin is not None:
            from .twin import TwinChannel

            self.channel = TwinChannel(self.twin, scenario.channel)
        self.replay_channel = AcousticChannel(medium, scenario.channel, range_bin_m=10.0) if self.replay_events is not None else None
        self.own_run_dir = run_dir is None  # a folder of our own is removed on close, truth file and all
        self.run_dir = Path(run_dir) if run_dir else Path(tempfile.mkdtemp(prefix="vo-hwsim-"))
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.wall_start_s: float | None = None
        self.ended_at: float | None = None  # simulation time at which the run loop ended
        self.truth_path = Path(truth_path) if truth_path else self.run_dir / "truth.jsonl"
        self.truth = TruthWriter(self.truth_path)
        self.heap: list = []
        self._sequence = itertools.count()
        self._tx_ids = itertools.count(1)
        self._fading: dict[tuple[str, str], LinkFading] = {}
        self.selector = selectors.DefaultSelector()
        self.stats = Stats()
        self.nodes: dict[str, Node] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        # While an event runs, time stands at its scheduled instant (see _run_due).
        self._frozen, self._now = False, 0.0
        self.map_path: Path | None = None
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        self.selector.register(self._wake_r, selectors.EVENT_READ, None)
        faults = scenario.faults
        channel = scenario.channel
        for spec in scenario.nodes:
            port = PtyPort(spec.name, self.run_dir)
            faulty = not faults.nodes or spec.name in faults.nodes
            modem = MicroModem(spec, scenario.modem, NodeEnvironment(self, spec.name), channel.frequency_hz, channel.bandwidth_hz)
            noise = Noise(band_noise_db(channel), channel, self.clock.start, seed, spec.name)
            receiver = Receiver(spec.name, noise, channel.detection_threshold_db, channel.detection, channel.fsk_multipath_window_s,
                                channel.psk_multipath_window_s, channel.fsk_doppler_tolerance_mps, channel.psk_doppler_tolerance_mps,
                                stream(seed, "decode", spec.name), perfect=perfect_channel)
            self.nodes[spec.name] = Node(spec, modem, port, receiver, stream(seed, "toa", spec.name), faulty=faulty)
            self.selector.register(port.master, selectors.EVENT_READ, spec.name)

    # --- the environment the modems see --------------------------------------------------------------------------------

    def now(self) -> float:
        return self._now if self._frozen else self.clock.now()

    def schedule(self, at_s: float, callback) -> None:
        heapq.heappush(self.heap, (at_s, next(self._sequence), callback))

    def host_write(self, name: str, data: bytes) -> None:
        node = self.nodes[name]
        if node.autopilot is not None:
            node.autopilot.observe(data)
        faults = self.scenario.faults
        if node.faulty and (faults.drop_byte_probability or faults.corrupt_byte_probability):
            data = self._damaged(data, faults.drop_byte_probability, faults.corrupt_byte_probability)
        self.stats.bytes_to_hosts += len(data)
        node.port.write(data)

    def _damaged(self, data: bytes, drop: float, corrupt: float) -> bytes:
        out = bytearray()
        for byte in data:
            roll = self.rng.random()
            if roll < drop:
                continue
            out.append(self.rng.getrandbits(8) if roll < drop + corrupt else byte)
        return bytes(out)

    # --- the acoustic channel ------------------------------------------------------------------------------------------

    def _elapsed(self, t_s: float) -> float:
        """Scenario time (tracks are relative to the scenario start)."""
        return t_s - self.scenario.start_epoch_s

    def transmit(self, origin: str, packet: Packet) -> None:
        """A modem puts `packet` on the air now (`packet.tx_time`); it reaches every other node through the channel."""
        self.stats.transmissions += 1
        tx_id = next(self._tx_ids)
        source = self.nodes[origin].spec
        tx_xy = source.position(self._elapsed(packet.tx_time))
        self.truth.write("transmission", id=tx_id, t_s=packet.tx_time, node=origin, modem_id=source.modem_id, kind=packet.kind,
                         rate=packet.rate, src=packet.src, dest=packet.dest, num_bytes=packet.num_bytes, frames=len(packet.frames),
                         duration_s=packet.duration_s, x_m=round(tx_xy[0], 3), y_m=round(tx_xy[1], 3), depth_m=source.tx_depth_m)
        if self.channel is None:  # replay: the recorded receptions are the only acoustics
            return
        for name, node in self.nodes.items():
            if name != origin:
                self._propagate(tx_id, packet, source, tx_xy, node)

    def _propagate(self, tx_id: int, packet: Packet, source: NodeSpec, tx_xy, node: Node) -> None:
        t = self._elapsed(packet.tx_time)
        rx = node.spec
        rx_xy = rx.position(t)
        link = (source.name, rx.name)
        multipath = self.channel.trace(tx_xy, source.tx_depth_m, rx_xy, rx.rx_depth_m, t_s=packet.tx_time, link=link)
        if multipath is not None and node.moving:  # where the receiver is when the packet reaches it
            rx_xy = rx.position(t + multipath.first_delay_s)
            multipath = self.channel.trace(tx_xy, source.tx_depth_m, rx_xy, rx.rx_depth_m, t_s=packet.tx_time, link=link)
        if multipath is None:
            self._record(tx_id, packet, source.name, rx.name, "missed", "no_path", tx_xy, rx_xy, source, rx)
            return
        self.stats.receptions += 1
        start = packet.tx_time + multipath.first_delay_s
        arrival = Arrival(tx_id, packet, source.name, rx.name, multipath, tx_xy, rx_xy, self.scenario.channel.source_level_db,
                          self._gain_db(source.name, rx.name, start), self._closing_speed(source, rx, t), packet.duration_s, start,
                          start + packet.duration_s, start + packet.duration_s + multipath.spread_s)
        self.schedule(start, lambda: self._arrival_begins(node, arrival))

    def _gain_db(self, tx: str, rx: str, t_s: float) -> float:
        """Fading of this packet on the link, less the link's excess loss (0 on a perfect channel)."""
        if self.perfect_channel:
            return 0.0
        fading = self._fading.get((tx, rx))
        if fading is None:
            fading = self._fading[(tx, rx)] = LinkFading(self.scenario.channel, self.clock.start, self.seed, tx, rx)
        return fading.gain_db(t_s) - self.scenario.excess_loss_db(tx, rx)

    @staticmethod
    def _closing_speed(source: NodeSpec, rx: NodeSpec, t: float, dt: float = 1.0) -> float:
        """Radial speed between the two nodes (m/s, positive when they close), by a central difference over `dt`."""
        before = math.dist(source.position(t - dt / 2), rx.position(t - dt / 2))
        after = math.dist(source.position(t + dt / 2), rx.position(t + dt / 2))
        return (before - after) / dt

    def _arrival_begins(self, node: Node, arrival: Arrival) -> None:
        now = self.now()
        packet = arrival.packet
        outcome = node.receiver.begin(arrival, now, node.modem.receive_state(packet, now))
        if outcome is not None:
            self._settle(node, arrival, outcome)
            return
        spec = node.modem.decode_spec(packet)
        toa_error = self.channel.toa_error_s(node.toa_rng)
        self.schedule(arrival.toa_true_s, lambda: node.modem.packet_detected(packet, arrival.toa_true_s, toa_error))
        self.schedule(arrival.end_s, lambda: self._arrival_ends(node, arrival, spec, toa_error))

    def _arrival_ends(self, node: Node, arrival: Arrival, spec, toa_error_s: float) -> None:
        interrupted = node.modem.transmitted_between(arrival.start_s, arrival.end_s)
        # The fault corrupts data frames (not the mini-packets around them).
        corrupt = self.scenario.faults.frame_corruption_probability if node.faulty and arrival.packet.kind == "data" else 0.0
        outcome = node.receiver.finish(arrival, spec, interrupted, corrupt)
        if spec.modulation != "nav" and outcome.fate != "half_duplex":
            node.modem.packet_decoded(arrival.packet, outcome, arrival.toa_true_s, toa_error_s)
        self._settle(node, arrival, outcome, toa_error_s)

    def _settle(self, node: Node, arrival: Arrival, outcome: Outcome, toa_error_s: float | None = None) -> None:
        multipath = arrival.multipath
        if outcome.snr_db is None:
            outcome.noise_db = node.receiver.noise_db(arrival.start_s)
            outcome.level_db = arrival.level_db
            outcome.snr_db = outcome.level_db - outcome.noise_db
        timed = arrival.timed if arrival.timed is not None else 0
        source = self.nodes[arrival.tx_node].spec
        self._record(arrival.tx_id, arrival.packet, arrival.tx_node, arrival.rx_node, outcome.fate, outcome.reason, arrival.tx_xy,
                     arrival.rx_xy, source, node.spec, multipath=multipath, travel_time_s=float(multipath.delay_s[timed]),
                     toa_error_s=toa_error_s, outcome=outcome, doppler_mps=arrival.doppler_mps)

    def _start_dead_reckoning(self) -> None:
        """Each node given a socket sends its dead-reckoning velocity there (hwsim/deadreckoning.py)."""
        for name, path in self.dead_reckoning_sockets.items():
            node = self.nodes[name]
            spec = node.spec.dead_reckoning or DeadReckoningSpec()
            sensor = DeadReckoningSensor(spec, node.spec.position, random.Random(f"{self.seed}:dead-reckoning:{name}"))
            self.dead_reckoning_senders[name] = sender = SocketLineSender(path)
            self._dead_reckoning(sensor, sender, self.now() + spec.interval_s)

    def _dead_reckoning(self, sensor: DeadReckoningSensor, sender: SocketLineSender, t_s: float) -> None:
        def tick() -> None:
            sender.send(sensor.line(t_s, self._elapsed(t_s)))
            self._dead_reckoning(sensor, sender, t_s + sensor.spec.interval_s)
        self.schedule(t_s, tick)

    # --- set-up --------------------------------------------------------------------------------------------------------

    def port_map(self) -> dict:
        """Per node: the pty device, its stable link, modem id, role, and whether an internal host (a beacon's
        autopilot) drives the modem, so that what a client reads there includes that host's traffic."""
        return {name: {"device": node.port.device, "link": str(node.port.link), "modem_id": node.spec.modem_id, "role": node.spec.role,
                       "internal_host": self._has_internal_host(node)}
                for name, node in self.nodes.items()}

    def _has_internal_host(self, node: Node) -> bool:
        return self.replay_events is None and node.spec.role == "beacon" and node.spec.slot is not None

    def port_map_document(self) -> dict:
        """ports.json: the port map and what a client needs to relate wall time to simulation time
        (simulation time = start_s + speed * (wall - wall_start_s), POSIX seconds)."""
        start = dt.datetime.fromtimestamp(self.clock.start, dt.timezone.utc).isoformat().replace("+00:00", "Z")
        return {"format": "vo-hwsim-ports", "version": 2, "scenario": self.scenario.name,
                "scenario_path": str(Path(self.scenario.path).resolve()), "start_utc": start, "start_s": self.clock.start,
                "speed": self.speed, "wall_start_s": self.wall_start_s, "mode": "replay" if self.replay_events is not None else "channel",
                "perfect_channel": self.perfect_channel, "truth": str(self.truth_path.resolve()), "run_dir": str(self.run_dir.resolve()),
                "waiting_for": list(self.gate_waiting), "host_floor_wall_s": self.host_floor_wall_s, "nodes": self.port_map()}

    def write_port_map(self, path: Path | None = None) -> Path:
        path = Path(path) if path else self.run_dir / "ports.json"
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.port_map_document(), indent=2))
        tmp.replace(path)
        self.map_path = path
        return path

    def _boot(self) -> None:
        self._write_header()
        for node in self.nodes.values():
            node.modem.boot()
            self.truth.write("event", t_s=self.now(), node=node.spec.name, what="boot", detail=None)
        if self.replay_events is None and any(node.moving for node in self.nodes.values()):
            self._track()
        if self.replay_events is None:
            self._start_dead_reckoning()
        if self.replay_events is not None:
            self._schedule_replay()
        else:
            for spec, offset in beacon_offsets(self.scenario):
                node = self.nodes[spec.name]
                node.autopilot = BeaconAutopilot(self, node, offset)
                node.autopilot.start()
        self._schedule_faults()

    # --- running -----------------------------------------------------------------------------------------------------------

    def _run_due(self, end: float | None = None, drain: bool = False) -> None:
        """Run the events due now (and not after `end`; with `drain`, all up to `end`). The limit is taken once: a
        simulator that falls behind its clock (CPU-bound at a high speed) returns to its ports and its end check
        instead of chasing the clock."""
        limit = self.clock.now() if end is None else (end if drain else min(self.clock.now(), end))
        while self.heap and self.heap[0][0] <= limit:
            at, _, callback = heapq.heappop(self.heap)
            # Events run at their own time: a modem sees exactly the scheduled instant, not the loop's lateness.
            self._frozen, self._now = True, at
            try:
                callback()
            except Exception:  # a bug in one node's emulation must not take every port down
                self.stats.errors += 1
                traceback.print_exc(file=sys.stderr)
            finally:
                self._frozen = False

    def _wait_at_gate(self) -> bool:
        """Until a client has opened the port of every node of the start gate (False: stopped while waiting). What a
        client writes meanwhile is kept for its modem, which boots when the clock starts."""
        if self.map_path is not None:
            self.write_port_map(self.map_path)  # the devices now; wall_start_s once the gate opens
        waiting = set(self.start_gate)
        while waiting and not self._stop.is_set():
            for key, _ in self.selector.select(0.05):
                if key.data is None:
                    self._drain_wake()
                    continue
                port = self.nodes[key.data].port
                data = port.read()
                if data:
                    self._gate_input[key.data] = self._gate_input.get(key.data, b"") + data
                if port.take_opened() and key.data in waiting:
                    waiting.discard(key.data)
                    self.gate_waiting = tuple(n for n in self.start_gate if n in waiting)
                    if self.map_path is not None:
                        self.write_port_map(self.map_path)
        return not self._stop.is_set()

    def _drain_wake(self) -> None:
        try:
            os.read(self._wake_r, 64)
        except BlockingIOError:
            pass

    def _deliver_gate_input(self) -> None:
        """Host bytes written while the gate was closed, to the modems that have just booted."""
        for name, data in self._gate_input.items():
            self._frozen, self._now = True, self.clock.now()
            try:
                self.nodes[name].modem.host_bytes(data)
            finally:
                self._frozen = False
        self._gate_input.clear()

    def prebuild_truth_tables(self, duration_s: float | None = None) -> int:
        """The twin's arrival tables for the run's first `duration_s` (at most PREBUILD_HORIZON_S), built before the
        clock starts: a table built on first use stalls the event loop behind a running clock (see Twin.prebuild).
        Later states (a long run) are still built when first asked. Returns the number built."""
        if self.twin is None:
            return 0
        horizon = min(duration_s if duration_s is not None else PREBUILD_HORIZON_S, PREBUILD_HORIZON_S)
        keys = self.twin.tables_needed(self.scenario.nodes, self.scenario.start_epoch_s, self.clock.start, horizon)
        self.prebuild_cpu_s = self.twin.prebuild(keys)
        return len(keys)

    def run(self, duration_s: float | None = None) -> None:
        """Run until `stop()` (or until `duration_s` of simulation time): the twin's tables first, then the start gate
        (if any), then the clock."""
        self.prebuild_truth_tables(duration_s)
        if self.start_gate and not self._wait_at_gate():
            return
        self.clock.restart()
        self.wall_start_s = time.time()
        if self.map_path is not None:
            self.write_port_map(self.map_path)  # now with the wall time at which the simulation started
        self._boot()
        self._deliver_gate_input()
        end = self.clock.start + duration_s if duration_s is not None else None
        while not self._stop.is_set():
            if end is not None and self.clock.now() >= end:
                self._run_due(end, drain=True)  # whatever was due before the end, if the loop was behind
                break
            wait = 0.05
            if self.heap:
                wait = min(wait, max(0.0, self.clock.wall_delay(self.heap[0][0])))
            for key, _ in self.selector.select(wait):
                if key.data is None:
                    self._drain_wake()
                    continue
                node = self.nodes[key.data]
                data = node.port.read()
                opened = node.port.take_opened()
                if data or (opened and self.banner_on_open and node.modem.power == "on"):
                    self._frozen, self._now = True, self.clock.now()
                    try:
                        if opened and self.banner_on_open and node.modem.power == "on":
                            node.modem.banner()
                        if data:
                            node.modem.host_bytes(data)
                    finally:
                        self._frozen = False
            self._run_due(end)
            for node in self.nodes.values():
                node.port.flush()
        self.ended_at = min(self.clock.now(), end) if end is not None else self.clock.now()

    def start(self, duration_s: float | None = None) -> "Simulator":
        """Run in a thread. The port map is written when the simulation clock starts: to `map_path` if set, else to
        RUN_DIR/ports.json (a reader waits for the file and has wall_start_s at once)."""
        if self.map_path is None:
            self.map_path = self.run_dir / "ports.json"
        self._thread = threading.Thread(target=self.run, args=(duration_s,), name="hwsim", daemon=True)
        self._thread.start()
        return self

    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def join(self, timeout_s: float | None = None) -> None:
        if self._thread is not None:
            self._thread.join(timeout_s)

    def stop(self) -> None:
        self._stop.set()
        os.write(self._wake_w, b"x")
        if self._thread is not None:
            self._thread.join(timeout=10)
        if self._thread is None or not self._thread.is_alive():
            self._finish_truth()

    def close(self) -> None:
        for sender in self.dead_reckoning_senders.values():
            sender.close()
        for node in self.nodes.values():
            try:
                self.selector.unregister(node.port.master)
            except (KeyError, ValueError):
                pass
            node.port.remove()
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass
        if self.map_path is not None and self.map_path.exists():
            self.map_path.unlink()
        self._finish_truth()
        self.truth.close()
        if self.own_run_dir:
            shutil.rmtree(self.run_dir, ignore_errors=True)

    def cpu_seconds_per_sim_hour(self) -> float:
        cpu = time.process_time() - self.stats.started_cpu
        simulated = self.clock.now() - self.clock.start
        return cpu / simulated * 3600.0 if simulated > 0 else float("nan")
