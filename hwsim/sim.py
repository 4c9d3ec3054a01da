"""The simulator: virtual modems on ptys, joined by the ray-traced acoustic channel, on one simulation clock.

One thread runs everything: a selector on the pty masters and a heap of timed events in simulation time. The
modems are sans-I/O (`modem.py`); this module gives each its environment (time, timers, channel, port), runs the
beacon autopilots of the scenario's schedule, replays recorded receptions, and injects faults.
"""

from __future__ import annotations

import heapq
import itertools
import json
import math
import os
import random
import selectors
import sys
import tempfile
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from codec.bits import Codec
from codec.messages import load_project_messages
from codec.nmea import LineFramer, encode_line, build, parse
from onboard.acoustics.raytrace import Medium
from onboard.fielddata import default_data_dir, read_ctd_casts, read_modem_events, read_profile_csv

from .channel import AcousticChannel
from .clock import SimClock
from .modem import BROADCAST, MicroModem, Packet
from .ptys import PtyPort
from .scenario import NodeSpec, Scenario, beacon_offsets


def truth_medium(scenario: Scenario, data_dir: Path) -> Medium:
    """The truth ocean of a scenario as a layered medium."""
    ocean = scenario.ocean

    def locate(name: str) -> Path:
        # Beside the scenario file first, then in the field data folder.
        beside = Path(scenario.path).parent / name
        return beside if beside.exists() else data_dir / name

    if ocean.vo_file is not None:
        from onboard.acoustics.vofile import read_vo_file

        profile = read_vo_file(locate(ocean.vo_file)).profile(ocean.weights, "truth")
    elif ocean.profile_csv is not None:
        profile = read_profile_csv(locate(ocean.profile_csv), "truth")
    else:
        profile = _cast_profile(read_ctd_casts(data_dir / "ctd_casts.csv")[ocean.ctd_cast])
    return Medium.from_profile(profile, ocean.bottom_depth_m, ocean.interpolation)


def _cast_profile(cast):
    """A CTD cast as a profile: 1 m bins of the instrument sound speed, continued by its deepest gradient."""
    import numpy as np

    from onboard.acoustics.profile import SoundSpeedProfile

    bins = np.round(cast.depth_m).astype(int)
    depths = np.unique(bins)
    speeds = np.array([cast.sound_speed_mps[bins == d].mean() for d in depths])
    if depths[0] > 0:
        depths, speeds = np.insert(depths, 0, 0), np.insert(speeds, 0, speeds[0])
    return SoundSpeedProfile(depths.astype(float), speeds, f"ctd cast {cast.cast}")


@dataclass
class Node:
    spec: NodeSpec
    modem: MicroModem
    port: PtyPort
    autopilot: "BeaconAutopilot | None" = None
    faulty: bool = False


class NodeEnvironment:
    """What a modem may see of the world."""

    def __init__(self, sim: "Simulator", name: str):
        self.sim, self.name = sim, name

    def now(self) -> float:
        return self.sim.now()

    def schedule(self, at_s: float, callback) -> None:
        self.sim.schedule(at_s, callback)

    def transmit(self, packet: Packet) -> None:
        self.sim.transmit(self.name, packet)

    def host_write(self, data: bytes) -> None:
        self.sim.host_write(self.name, data)

    def random(self) -> random.Random:
        return self.sim.rng

    def source_level_db(self) -> float:
        return self.sim.scenario.channel.source_level_db

    def noise_db(self) -> float:
        channel = self.sim.scenario.channel
        return channel.noise_spectrum_level_db + 10.0 * math.log10(channel.bandwidth_hz)


class BeaconAutopilot:
    """The host of a beacon buoy: sets SNV and its clock, then transmits a BeaconPing in its slot every cycle.

    It talks to its modem exactly as a host would (sentences in, sentences out)."""

    HOST_LATENCY_S = 0.01

    def __init__(self, sim: "Simulator", node: Node, offset_s: float):
        self.sim, self.node, self.offset_s = sim, node, offset_s
        self.framer = LineFramer()
        self.pending_time: float | None = None
        self.sent = 0

    def start(self) -> None:
        self._send(build("CCCFG", None, "xor", name="SNV", value="1"))
        cycle = self.sim.scenario.schedule.cycle_s
        first = self.sim.scenario.start_epoch_s + self.offset_s
        while first < self.sim.now() + 1.0:
            first += cycle
        self.sim.schedule(first - 0.5, lambda: self._cycle(first))

    def _send(self, sentence) -> None:
        self.node.modem.host_bytes(encode_line(sentence))

    def _cycle(self, tx_time: float) -> None:
        self.pending_time = tx_time
        rate = self.sim.scenario.schedule.rate
        self._send(build("CCCYC", None, "xor", cmd=0, src=self.node.spec.modem_id, dest=BROADCAST, rate=rate, ack=0, num_frames=1))
        nxt = tx_time + self.sim.scenario.schedule.cycle_s
        self.sim.schedule(nxt - 0.5, lambda: self._cycle(nxt))

    def observe(self, data: bytes) -> None:
        for line in self.framer.feed(data):
            if line.startswith("$CADRQ") and self.pending_time is not None:
                request = parse(line)
                frame = int(request.fields[5])
                payload = self._ping_payload(self.pending_time) if frame == 1 else b""
                sentence = build("CCTXD", None, "xor", src=self.node.spec.modem_id, dest=BROADCAST, ack=0, data=payload or None)
                self.sim.schedule(self.sim.now() + self.HOST_LATENCY_S, lambda s=sentence: self._send(s))
                self.sent += frame == 1

    def _ping_payload(self, tx_time: float) -> bytes:
        x, y = self.node.spec.position(tx_time - self.sim.scenario.start_epoch_s)
        return self.sim.codec.encode("BeaconPing", {"beacon_id": self.node.spec.modem_id, "x": round(x, 1), "y": round(y, 1),
                                                    "depth": self.node.spec.tx_depth_m, "time": tx_time})


@dataclass
class Stats:
    transmissions: int = 0
    receptions: int = 0
    replayed: int = 0
    replay_skipped: int = 0
    bytes_to_hosts: int = 0
    errors: int = 0
    started_cpu: float = field(default_factory=time.process_time)


class Simulator:
    def __init__(self, scenario: Scenario, speed: float = 1.0, data_dir: Path | None = None, replay_csv: Path | None = None,
                 seed: int = 0, run_dir: Path | None = None, start_epoch_s: float | None = None):
        self.scenario = scenario
        self.data_dir = Path(data_dir) if data_dir else default_data_dir()
        self.rng = random.Random(seed)
        self.codec = Codec(load_project_messages())
        self.replay_events = read_modem_events(replay_csv) if replay_csv else None
        if self.replay_events is not None and start_epoch_s is None:
            start_epoch_s = min(_epoch(e.utc_time) for e in self.replay_events) - 5.0
        self.clock = SimClock(start_epoch_s if start_epoch_s is not None else scenario.start_epoch_s, speed)
        self.channel = None if self.replay_events is not None else AcousticChannel(truth_medium(scenario, self.data_dir), scenario.channel)
        self.run_dir = Path(run_dir) if run_dir else Path(tempfile.mkdtemp(prefix="vo-hwsim-"))
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.heap: list = []
        self._sequence = itertools.count()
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
        for spec in scenario.nodes:
            port = PtyPort(spec.name, self.run_dir)
            faulty = not faults.nodes or spec.name in faults.nodes
            modem = MicroModem(spec, scenario.modem, NodeEnvironment(self, spec.name),
                               faults.frame_corruption_probability if faulty else 0.0)
            self.nodes[spec.name] = Node(spec, modem, port, faulty=faulty)
            self.selector.register(port.master, selectors.EVENT_READ, spec.name)

    # --- the environment the modems see --------------------------------------------------------------------------------

    def now(self) -> float:
        return self._now if self._frozen else self.clock.now()

    def schedule(self, at_s: float, callback) -> None:
        heapq.heappush(self.heap, (at_s, next(self._sequence), callback))

    def transmit(self, origin: str, packet: Packet) -> None:
        self.stats.transmissions += 1
        if self.channel is None:  # replay: the recorded receptions are the only acoustics
            return
        source = self.nodes[origin].spec
        t = packet.tx_time - self.scenario.start_epoch_s
        tx_xy = source.position(t)
        for name, node in self.nodes.items():
            if name == origin:
                continue
            reception = self.channel.propagate(tx_xy, source.tx_depth_m, node.spec.position(t), node.spec.rx_depth_m)
            if reception is None:
                continue
            error = self.channel.toa_error_s(self.rng)
            self.stats.receptions += 1
            self.schedule(packet.tx_time + reception.delay_s,
                          lambda n=node, r=reception, e=error: n.modem.acoustic_arrival(packet, r, e))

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

    # --- set-up --------------------------------------------------------------------------------------------------------

    def port_map(self) -> dict:
        return {name: {"device": node.port.device, "link": str(node.port.link), "modem_id": node.spec.modem_id, "role": node.spec.role}
                for name, node in self.nodes.items()}

    def write_port_map(self, path: Path | None = None) -> Path:
        path = Path(path) if path else self.run_dir / "ports.json"
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"scenario": self.scenario.name, "nodes": self.port_map()}, indent=2))
        tmp.replace(path)
        self.map_path = path
        return path

    def _boot(self) -> None:
        for node in self.nodes.values():
            node.modem.boot()
        if self.replay_events is not None:
            self._schedule_replay()
        else:
            for spec, offset in beacon_offsets(self.scenario):
                node = self.nodes[spec.name]
                node.autopilot = BeaconAutopilot(self, node, offset)
                node.autopilot.start()
        self._schedule_faults()

    def _schedule_replay(self) -> None:
        by_name = {name.lower(): node for name, node in self.nodes.items()}
        for event in sorted(self.replay_events, key=lambda e: _epoch(e.utc_time)):
            rx = by_name.get(event.rx_node.lower())
            tx = by_name.get(event.tx_node.lower())
            if rx is None or tx is None:
                self.stats.replay_skipped += 1
                continue
            received = _epoch(event.utc_time)
            tx_time = round(received - event.owtt_s)  # beacons transmitted on whole-second PPS edges
            payload = self.codec.encode("BeaconPing", {"beacon_id": tx.spec.modem_id, "x": round(event.tx_x_m, 1),
                                                       "y": round(event.tx_y_m, 1), "depth": event.tx_depth_m, "time": float(tx_time)})
            packet = Packet("data", tx.spec.modem_id, BROADCAST, 0, (payload,), num_bytes=len(payload),
                            duration_s=self.scenario.modem.packet_duration_s(0, len(payload)), tx_time=float(tx_time), origin=tx.spec.name)
            self.schedule(tx_time + event.owtt_s, lambda r=rx, p=packet, o=event.owtt_s: self._replay_one(r, p, o))

    def _replay_one(self, node: Node, packet: Packet, owtt_s: float) -> None:
        self.stats.replayed += 1
        node.modem.replay_reception(packet, owtt_s)

    def _schedule_faults(self) -> None:
        faults, start = self.scenario.faults, self.clock.start
        chosen = [n for n in self.nodes.values() if n.faulty]
        for at in faults.reopen_pty_at_s:
            self.schedule(start + at, lambda: self._reopen(chosen))
        if faults.stall:
            begin, length = faults.stall
            self.schedule(start + begin, lambda: self._set_stalled(chosen, True))
            self.schedule(start + begin + length, lambda: self._set_stalled(chosen, False))
        if faults.lose_pps_at_s is not None:
            self.schedule(start + faults.lose_pps_at_s,
                          lambda: [n.modem.clock.lose_pps(self.now(), faults.clock_skew_ppm) for n in chosen])
        elif faults.clock_skew_ppm:
            for node in chosen:
                node.modem.clock.lose_pps(self.now(), faults.clock_skew_ppm)
        if faults.garbage_line_interval_s > 0:
            self.schedule(start + faults.garbage_line_interval_s, lambda: self._garbage(chosen))

    def _reopen(self, nodes) -> None:
        for node in nodes:
            self.selector.unregister(node.port.master)
            node.port.reopen()
            self.selector.register(node.port.master, selectors.EVENT_READ, node.spec.name)
        self.write_port_map(self.map_path)

    def _set_stalled(self, nodes, stalled: bool) -> None:
        for node in nodes:
            node.port.stalled = stalled
            if not stalled:
                node.port.flush()

    def _garbage(self, nodes) -> None:
        for node in nodes:
            junk = bytes(self.rng.getrandbits(8) for _ in range(self.rng.randint(1, 40)))
            node.port.write(junk + b"$CAGAR,not a real sentence*00\r\n")
        self.schedule(self.now() + self.scenario.faults.garbage_line_interval_s, lambda: self._garbage(nodes))

    # --- running -----------------------------------------------------------------------------------------------------------

    def _run_due(self) -> None:
        while self.heap and self.heap[0][0] <= self.clock.now():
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

    def run(self, duration_s: float | None = None) -> None:
        """Run until `stop()` (or until `duration_s` of simulation time)."""
        self.clock.restart()
        self._boot()
        end = self.clock.start + duration_s if duration_s is not None else None
        while not self._stop.is_set():
            if end is not None and self.clock.now() >= end:
                break
            wait = 0.05
            if self.heap:
                wait = min(wait, max(0.0, self.clock.wall_delay(self.heap[0][0])))
            for key, _ in self.selector.select(wait):
                if key.data is None:
                    try:
                        os.read(self._wake_r, 64)
                    except BlockingIOError:
                        pass
                    continue
                node = self.nodes[key.data]
                data = node.port.read()
                if data:
                    self._frozen, self._now = True, self.clock.now()
                    try:
                        node.modem.host_bytes(data)
                    finally:
                        self._frozen = False
            self._run_due()
            for node in self.nodes.values():
                node.port.flush()

    def start(self, duration_s: float | None = None) -> "Simulator":
        self.write_port_map(self.map_path)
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

    def close(self) -> None:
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

    def cpu_seconds_per_sim_hour(self) -> float:
        cpu = time.process_time() - self.stats.started_cpu
        simulated = self.clock.now() - self.clock.start
        return cpu / simulated * 3600.0 if simulated > 0 else float("nan")


def _epoch(utc_text: str) -> float:
    import datetime as dt

    return dt.datetime.fromisoformat(utc_text.replace("Z", "+00:00")).timestamp()
