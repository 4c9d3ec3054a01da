"""Crash stress of the whole vehicle daemon: `kill -9` the `vo onboard` process at random moments, restart, check.

`vo hwsim` runs a scenario (default tests/scenarios/daemon_tdma.toml: the north beacon in slot 0, the camp in slot 2
and the vehicle in slot 4 of a 20 s cycle) on a perfect channel, and `vo onboard` runs as a process of its own on the
vehicle's pty, its state folder on the worktree's disk (so fsync does real work). This process is the camp's topside
host, as in tests/test_daemon_hil.py: it sends authenticated commands, one at a time, each with the next sequence
number: mostly EnvironmentUpdate (every weight, drawn uniformly in its EOF's KDE support), now and then
EnvironmentSelect (the other of two sets) or EnvironmentBaseOffset (one to four levels, -2..2 m/s), and waits for
the Ack (1.5 cycles after its transmission; then it sends the next, also while the daemon is down). Each daemon
life ends in SIGKILL at a moment picked by one of four plans:

    startup   a random moment of start-up (VO files, resuming the state, the modem handshake);
    random    a random moment of the running daemon (ready + U(0, --max-life));
    arrival   the topside modem has just sent a command (its $CATXF) + U(0, 0.25 s): the command reaches the vehicle,
              is decoded, checked, persisted and its Ack queued inside that window (the lag is printed);
    applied   the daemon has logged a command applied (persisted, Ack queued; the Ack waits for the vehicle's slot,
              up to 8 simulated seconds) + U(0, 1.5 s): before, while or after the Ack goes out.

The daemon is then started again on the same folders. What it resumed is read from outside three ways, which must
agree: its `state_resumed` log line (written before it touches the modem), the state file (read by this process
between the kill and the restart) and its status socket once the modem is ready (`environment`; skipped when a
command was applied before the query). The resumed set id, weights, base offsets and sequence are compared with
the Acks the camp heard:

    == the state after the last acked command                                       -> "last acked"
    == that state with exactly one later command applied, whose Ack the camp had not
       heard (the state is persisted before the Ack by design)                      -> "persisted, unacked"

Anything else is a mismatch, and so is an Ack heard later for a command the resumed state lacks, a rejected
command, a resume from the previous copy, or a daemon that dies on its own. Exit status 1 on any of them.

Run: nice .venv/bin/python bench/stress_daemon_crash.py [--kills 100] [--speed 10] [--seed 1] [--plans arrival,applied]
(about 4.6 s a kill at --speed 10 on the 2-core development machine; --keep keeps the logs, state and truth)
"""

from __future__ import annotations

import argparse
import json
import queue
import random
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from codec.bits import Authenticator, Codec  # noqa: E402
from codec.messages import load_project_messages  # noqa: E402
from onboard.acoustics.vofile import EofSet, read_vo_file, write_vo_file  # noqa: E402
from onboard.daemon import StateFileError, StateStore, load_eof_sets, weight_bounds  # noqa: E402
from onboard.modem import ModemSession, Priority, Reception, SendDone, SerialLink, SessionConfig, TxWindow  # noqa: E402
from onboard.daemon.sockets import query_status  # noqa: E402
from onboard.fielddata import PACKAGED_DATA_DIR  # noqa: E402

KEY = bytes(range(32))
PLANS = {"startup": 0.10, "random": 0.25, "arrival": 0.35, "applied": 0.30}
ARRIVAL_WINDOW_S = 0.25
APPLIED_WINDOW_S = 1.5
SAMPLE = ROOT / "firmware_configs" / "vehicles" / "icex20.toml"


# ------------------------------------------------------------------------------------------------ states and commands

@dataclass(frozen=True)
class State:
    """The part of the daemon's EnvironmentState the operator controls, rounded to the wire's resolutions."""

    set_id: int
    weights: tuple
    offsets: tuple  # ((level, offset m/s), ...) sorted by level
    sequence: int | None

    @classmethod
    def from_json(cls, data: dict) -> "State":
        return cls(int(data["eof_set_id"]), tuple(round(float(w), 3) for w in data["weights"]),
                   tuple(sorted((int(level), round(float(off), 2)) for level, off in data["base_offsets"])),
                   None if data["sequence"] is None else int(data["sequence"]))

    def short(self) -> str:
        seq = "-" if self.sequence is None else self.sequence
        offsets = f" +{len(self.offsets)} offsets" if self.offsets else ""
        return f"seq {seq} set 0x{self.set_id:08x} w[0]={self.weights[0]:+.3f}{offsets}"


@dataclass(frozen=True)
class Command:
    index: int  # the order in which the topside sent it (sequences wrap at 256)
    name: str
    values: dict

    @property
    def sequence(self) -> int:
        return self.values["sequence"]

    def applied_to(self, prior: State, num_eofs: dict[int, int]) -> State:
        """The state the daemon makes of `prior` with this command (state.py, `EnvironmentKeeper._apply`)."""
        set_id = self.values["eof_set_id"]
        zeros = (0.0,) * num_eofs[set_id]
        if self.name == "EnvironmentSelect":
            return State(set_id, zeros, (), self.sequence)
        if self.name == "EnvironmentBaseOffset":
            offsets = tuple(sorted((o["level"], round(o["offset"], 2)) for o in self.values["offsets"]))
            return State(set_id, zeros, offsets, self.sequence)
        weights = tuple(round(w["weight"], 3) for w in sorted(self.values["weights"], key=lambda w: w["index"]))
        return State(set_id, weights, prior.offsets if set_id == prior.set_id else (), self.sequence)


def make_vo_dir(directory: Path) -> None:
    """The ICEX20 set and a copy 1 m/s faster (another set id), so EnvironmentSelect has somewhere to go."""
    directory.mkdir(parents=True, exist_ok=True)
    shutil.copy(PACKAGED_DATA_DIR / "eeof_itp_2013.nc", directory / "eeof_itp_2013.nc")
    base = read_vo_file(directory / "eeof_itp_2013.nc")
    write_vo_file(EofSet(base.depth_m, base.baseval_mps + 1.0, base.eofs, base.kde_weight_mps, base.kde_density,
                         name="shifted"), directory / "shifted.nc")


# ------------------------------------------------------------------------------------------------ the programs

def _vo(*args) -> list[str]:
    return [sys.executable, "-m", "vocli", *map(str, args)]


@dataclass
class Network:
    """What the bench needs of the scenario: its schedule, its beacons and the hwsim port map."""

    cycle_s: float
    slot_s: float
    beacons: list  # (modem id, name, (x, y), transmit depth m, slot)
    ports: dict

    def sim_now(self) -> float:
        return self.ports["start_s"] + self.ports["speed"] * (time.time() - self.ports["wall_start_s"])


def start_hwsim(scenario: Path, speed: float, seed: int, work: Path, extra=("--perfect-channel",)) -> tuple[subprocess.Popen, Network]:
    """`vo hwsim` on `scenario` with `extra` arguments (faults, --duration, --truth...), once its port map is written."""
    log = open(work / "hwsim.log", "w")
    process = subprocess.Popen(_vo("hwsim", "--scenario", scenario, "--speed", speed, *extra, "--seed", seed,
                                   "--run-dir", work / "hwsim", "--map", work / "ports.json"),
                               cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 120
    while not (work / "ports.json").exists():
        if process.poll() is not None or time.monotonic() > deadline:
            raise SystemExit(f"hwsim did not start (exit {process.poll()}); see {work / 'hwsim.log'}")
        time.sleep(0.05)
    time.sleep(0.2)  # the map is written whole, but give the ptys a moment
    ports = json.loads((work / "ports.json").read_text())
    raw = tomllib.loads(scenario.read_text())
    merged = dict(raw)
    if "base" in raw:  # the schedule and beacons may come from the base scenario (daemon_tdma.toml does this)
        base = tomllib.loads((scenario.parent / raw["base"]).read_text())
        merged = {**base, **raw, "node": base.get("node", []) + raw.get("node", [])}
    beacons = [(n["modem_id"], n["name"], tuple(n["position"]), n["tx_depth_m"], n["slot"])
               for n in merged["node"] if n.get("role") == "beacon"]
    return process, Network(float(merged["schedule"]["cycle_s"]), float(merged["schedule"]["slot_s"]), beacons, ports)


def write_vehicle_config(work: Path, network: Network, vehicle_slot: int) -> Path:
    (work / "key").write_text(KEY.hex())
    (work / "key").chmod(0o600)  # the daemon refuses a key file others can read
    text = f"""base = "{SAMPLE}"
[modem]
device = "{network.ports['nodes']['vehicle']['link']}"
topside_id = {network.ports['nodes']['camp']['modem_id']}
[environment]
vo_dir = "{work / 'vo'}"
initial_set = "eeof_itp_2013.nc"
[schedule]
cycle_s = {network.cycle_s}
slot_s = {network.slot_s}
epoch_s = 0.0
own_slot = {vehicle_slot}
[paths]
state_dir = "{work / 'state'}"
log_dir = "{work / 'log'}"
key_file = "{work / 'key'}"
socket = "{work / 'nav.sock'}"
status_socket = "{work / 'status.sock'}"
"""
    for modem_id, name, (x_m, y_m), depth_m, slot in network.beacons:
        text += f'[[beacon]]\nid = {modem_id}\nname = "{name}"\nposition = [{x_m}, {y_m}]\ndepth_m = {depth_m}\nslot = {slot}\n'
    path = work / "vehicle.toml"
    path.write_text(text)
    return path


class DaemonProcess:
    """One life of `vo onboard`: its JSON log lines arrive on `events` as (monotonic time, record)."""

    def __init__(self, config: Path, log_path: Path):
        self.started = time.monotonic()
        self.process = subprocess.Popen(_vo("onboard", "--config", config), cwd=ROOT, stdout=subprocess.DEVNULL,
                                        stderr=subprocess.PIPE, text=True)
        self.events: queue.Queue = queue.Queue()
        self._log = open(log_path, "a")
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.process.stderr:
            self._log.write(line)
            if line.startswith("{"):
                try:
                    self.events.put((time.monotonic(), json.loads(line)))
                except ValueError:
                    pass
        self._log.close()

    def kill(self) -> None:
        self.process.kill()  # SIGKILL
        self.process.wait()
        self._reader.join(5)


class Topside:
    """The camp's modem driver: sends signed commands in the camp's slot and collects the Acks it hears."""

    def __init__(self, url: str, network: Network, camp_slot: int, node: str = "camp", epoch_s: float = 0.0):
        self.signer = Codec(load_project_messages(), authenticator=Authenticator(KEY))
        modem_id = network.ports["nodes"][node]["modem_id"]
        self.session = ModemSession(SessionConfig(modem_id=modem_id,
                                                  tx_window=TxWindow(network.cycle_s, network.slot_s, camp_slot, epoch_s)))
        self.link = SerialLink(url, 19200, self.session)
        self.vehicle_id = network.ports["nodes"]["vehicle"]["modem_id"]

    def send(self, name: str, values: dict) -> int:
        return self.link.send(self.vehicle_id, [self.signer.encode(name, values)], rate=0, priority=Priority.ENVIRONMENT)

    def poll(self, timeout_s: float) -> tuple[list[dict], list[int]]:
        """(Acks heard, request ids whose transmission finished) in the next `timeout_s`; a failed send is left to its
        Ack timeout."""
        acks, sent = [], []
        for event in self.link.poll(timeout_s):
            if isinstance(event, Reception):
                acks += [m.values for m in event.messages if m.name == "Ack"]
            elif isinstance(event, SendDone):
                sent.append(event.request_id)
        return acks, sent


# ------------------------------------------------------------------------------------------------ the run

@dataclass
class Figures:
    counts: dict = field(default_factory=lambda: {
        "kills": 0, "verified": 0, "last_acked": 0, "persisted_unacked": 0, "mismatches": 0, "commands_sent": 0,
        "acks_accepted": 0, "acks_late": 0, "ack_timeouts": 0, "rejected": 0, "status_checked": 0,
        "status_skipped": 0, "resume_problems": 0, "died_alone": 0, "plan_fallbacks": 0})
    plans: dict = field(default_factory=lambda: {name: 0 for name in PLANS})
    ready_s: list = field(default_factory=list)  # process start -> modem Ready
    resumed_s: list = field(default_factory=list)  # process start -> state resumed (log line)
    apply_lag_s: list = field(default_factory=list)  # topside transmission done -> daemon logged the command applied
    problems: list = field(default_factory=list)


class Stress:
    def __init__(self, args, work: Path):
        self.args, self.work = args, work
        self.rng = random.Random(args.seed)
        self.figures = Figures()
        make_vo_dir(work / "vo")
        self.sets = load_eof_sets(work / "vo")
        self.num_eofs = {set_id: s.num_eofs for set_id, s in self.sets.items()}
        first = min(self.sets, key=lambda set_id: self.sets[set_id].name != "eeof_itp_2013")
        # The vehicle's state as far as the camp can tell: the last acked command's, or the last verified resume.
        self.chain = State(first, (0.0,) * self.num_eofs[first], (), None)
        self.chain_index = -1  # the index of the command that made `chain` (-1: none)
        self.commands: list[Command] = []
        self.acked: set[int] = set()  # indices of the commands whose ACCEPTED Ack was heard
        self.in_flight: tuple[Command, int, float] | None = None  # (command, topside request id, Ack deadline)
        self.live = None  # the daemon life the topside can be talking to: {"applied": sequences, "verified": bool}
        self.sent_at: dict[int, float] = {}  # topside request id -> monotonic time its transmission finished
        self.hwsim, self.network = start_hwsim(Path(args.scenario), args.speed, args.seed, work)
        self.config = write_vehicle_config(work, self.network, args.vehicle_slot)
        self.topside = Topside(self.network.ports["nodes"]["camp"]["link"], self.network, args.camp_slot)
        # Until the command is on the air it waits for the camp's slot (up to a cycle); after that its Ack comes in
        # the vehicle's slot of the same cycle. The timeouts leave half a cycle of margin on each.
        self.ack_timeout_s = 2.5 * self.network.cycle_s / args.speed
        self.ack_after_send_s = 1.5 * self.network.cycle_s / args.speed

    # -- the topside

    def _new_command(self) -> Command:
        index = len(self.commands)
        set_id = self.chain.set_id
        base = {"eof_set_id": set_id, "sequence": index % 256, "time": self.network.sim_now()}
        draw = self.rng.random()
        if draw < 0.1:
            other = [s for s in self.sets if s != set_id]
            return Command(index, "EnvironmentSelect", base | {"eof_set_id": self.rng.choice(other)})
        if draw < 0.2:
            levels = sorted(self.rng.sample(range(self.sets[set_id].num_depth), self.rng.randint(1, 4)))
            offsets = [{"level": level, "offset": round(self.rng.uniform(-2.0, 2.0), 2)} for level in levels]
            return Command(index, "EnvironmentBaseOffset", base | {"offsets": offsets})
        weights = [round(self.rng.uniform(low, high), 3) for low, high in weight_bounds(self.sets[set_id], 0.0)]
        return Command(index, "EnvironmentUpdate",
                       base | {"weights": [{"index": i + 1, "weight": w} for i, w in enumerate(weights)]})

    def _topside_turn(self, now: float) -> list[int]:
        """Send the next command when none is in flight; take in Acks. Returns the request ids whose transmission
        finished in this turn."""
        if self.in_flight is not None and now > self.in_flight[2]:
            self.figures.counts["ack_timeouts"] += 1
            self.in_flight = None
        if self.in_flight is None:
            command = self._new_command()
            self.commands.append(command)
            self.in_flight = (command, self.topside.send(command.name, command.values), now + self.ack_timeout_s)
            self.figures.counts["commands_sent"] += 1
        acks, done = self.topside.poll(0.02)
        for ack in acks:
            self._on_ack(ack)
        for request_id in done:
            self.sent_at[request_id] = time.monotonic()
            if self.in_flight is not None and self.in_flight[1] == request_id:
                # On the air: the vehicle answers in its own slot of this cycle, so give it one more cycle.
                self.in_flight = (self.in_flight[0], request_id, time.monotonic() + self.ack_after_send_s)
        return done

    def _command_of(self, sequence: int) -> Command | None:
        """The newest command sent with this sequence (the topside never has 256 in flight)."""
        return next((c for c in reversed(self.commands[-256:]) if c.values["sequence"] == sequence), None)

    def _on_ack(self, ack: dict) -> None:
        command = self._command_of(ack["acked_sequence"])
        if ack["result"] != "ACCEPTED" or command is None:
            self.figures.counts["rejected"] += 1
            self._problem(f"Ack {ack} for {command.name if command else 'no command of ours'}")
            return
        if self.in_flight is not None and self.in_flight[0].index == command.index:
            self.in_flight = None
        self.figures.counts["acks_accepted"] += 1
        self.acked.add(command.index)
        from_live = self.live is not None and command.sequence in self.live["applied"]
        if not from_live:
            self.figures.counts["acks_late"] += 1  # sent by the vehicle's modem after its daemon was killed
        if command.index == self.chain_index:
            return  # its state is the one the daemon resumed (found persisted, unacked, at the restart)
        if not from_live and self.live is not None and self.live["verified"]:
            self._problem(f"an Ack for sequence {command.sequence} (killed daemon) arrived, but the daemon resumed"
                          f" {self.chain.short()} without it")
            return
        if command.index < self.chain_index:
            self._problem(f"an Ack for sequence {command.sequence} arrived after a newer state {self.chain.short()}")
            return
        self.chain, self.chain_index = command.applied_to(self.chain, self.num_eofs), command.index

    def _problem(self, text: str) -> None:
        self.figures.counts["mismatches"] += 1
        self.figures.problems.append(text)
        print(f"  MISMATCH: {text}", flush=True)

    # -- verification

    def _verify(self, resumed: State, on_disk, round_number: int) -> str:
        """Classify the resumed state against the Acks heard; the resumed state becomes the chain."""
        later = [c for c in self.commands[self.chain_index + 1:] if c.index not in self.acked]
        candidates = {c.applied_to(self.chain, self.num_eofs): c for c in later}
        if on_disk != resumed:
            self._problem(f"round {round_number}: the state file holds {on_disk}, the daemon resumed {resumed.short()}")
            verdict = "mismatch"
        elif resumed == self.chain:
            verdict = "last_acked"
        elif resumed in candidates:
            verdict = "persisted_unacked"
            self.chain_index = candidates[resumed].index
        else:
            self._problem(f"round {round_number}: resumed {resumed.short()}; last acked {self.chain.short()};"
                          f" later unacked sequences {[c.sequence for c in later]}")
            verdict = "mismatch"
        if verdict != "mismatch" and round_number > 0:  # the first start has nothing to resume
            self.figures.counts["verified"] += 1
            self.figures.counts[verdict] += 1
        self.chain = resumed
        return verdict

    # -- one life

    def life(self, round_number: int, on_disk, last: bool) -> None:
        args, figures = self.args, self.figures
        daemon = DaemonProcess(self.config, self.work / "onboard.log")
        plans = self.args.plans
        plan = "end" if last else self.rng.choices(plans, weights=[PLANS[name] for name in plans])[0]
        startup_guess_s = statistics.median(figures.ready_s) if figures.ready_s else 3.5
        kill_at = daemon.started + self.rng.uniform(0.0, startup_guess_s) if plan == "startup" else None
        give_up = daemon.started + args.max_wait
        verdict, ready_at, applied_logged = "unverified", None, False
        self.live = {"applied": set(), "verified": False}
        self.status_ahead = None  # a status-socket state newer than the log's, until a logged command explains it
        while True:
            now = time.monotonic()
            # The daemon's log first: an Ack is heard a few tenths of a second after the line saying it was queued.
            while True:
                try:
                    stamp, record = daemon.events.get_nowait()
                except queue.Empty:
                    break
                event = record.get("event")
                if event in ("state_resumed", "state_initial"):
                    figures.resumed_s.append(stamp - daemon.started)
                    resumed = State.from_json(record)
                    # No file yet (nothing ever persisted): the daemon starts from its configuration.
                    disk = resumed if on_disk is None and event == "state_initial" else on_disk
                    verdict = self._verify(resumed, disk, round_number)
                    self.live["verified"] = True
                elif event in ("state_recovered", "state_resume_failed") or (event == "start" and record.get("resume_problem")):
                    figures.counts["resume_problems"] += 1
                    self._problem(f"round {round_number}: {event}: {record.get('msg')} {record.get('resume_problem') or ''}")
                elif event == "environment_applied":
                    applied_logged = True
                    if self.status_ahead is not None and State.from_json(record["state"]) == self.status_ahead:
                        self.status_ahead = None  # the status was read just after this command: no mismatch
                        figures.counts["status_checked"] -= 1
                        figures.counts["status_skipped"] += 1
                    self.live["applied"].add(record["state"]["sequence"])
                    lag = [stamp - t for t in self.sent_at.values() if 0 <= stamp - t < 2.0]
                    if lag:
                        figures.apply_lag_s.append(min(lag))
                    if plan == "applied" and kill_at is None:
                        kill_at = stamp + self.rng.uniform(0.0, APPLIED_WINDOW_S)
                elif event == "link_ready" and ready_at is None:
                    ready_at = stamp
                    figures.ready_s.append(stamp - daemon.started)
                    self._check_status(applied_logged)
                    if plan == "random":
                        kill_at = now + self.rng.uniform(0.0, args.max_life)
                    if last:
                        kill_at = now
            done = self._topside_turn(now)
            if plan == "arrival" and kill_at is None and ready_at is not None and self.in_flight is not None:
                if self.in_flight[1] in done:
                    kill_at = time.monotonic() + self.rng.uniform(0.0, ARRIVAL_WINDOW_S)
            if kill_at is None and now > give_up:
                figures.counts["plan_fallbacks"] += 1
                kill_at = now
            if daemon.process.poll() is not None:
                figures.counts["died_alone"] += 1
                self._problem(f"round {round_number}: the daemon exited on its own ({daemon.process.returncode});"
                              f" see {self.work / 'onboard.log'}")
                break
            if kill_at is not None and time.monotonic() >= kill_at:
                break
        if self.status_ahead is not None:
            self._problem(f"round {round_number}: status socket said {self.status_ahead.short()}, the log line"
                          f" {self.chain.short()}, and no command applied in between explains it")
            self.status_ahead = None
        lived = time.monotonic() - daemon.started
        alive = daemon.process.poll() is None
        daemon.kill()
        self.live = None
        if alive and not last:
            figures.counts["kills"] += 1
            figures.plans[plan] += 1
        # Acks the vehicle's modem still sends (its $CCTXD was written before the kill) arrive from now on, also
        # while the next life starts; they are checked against what that life resumes.
        linger_end = time.monotonic() + args.restart_pause
        while time.monotonic() < linger_end:
            self._topside_turn(time.monotonic())
        ready = f"ready {ready_at - daemon.started:.2f} s" if ready_at else "killed before ready"
        print(f"round {round_number:3d}: resumed {verdict:<17} {self.chain.short():<42} {ready:<19}"
              f" plan {plan:<7} killed after {lived:5.2f} s", flush=True)

    def _check_status(self, applied_logged: bool) -> None:
        if applied_logged:
            self.figures.counts["status_skipped"] += 1  # the state moved on since the resume
            return
        try:
            status = State.from_json(query_status(self.work / "status.sock")["environment"])
        except OSError as exc:
            self._problem(f"status socket: {exc}")
            return
        self.figures.counts["status_checked"] += 1
        if status != self.chain:
            # A command may have been applied between our last read of the log and the query: then the log's
            # environment_applied line for exactly that state follows (checked as the events come in).
            self.status_ahead = status

    def on_disk(self):
        try:
            loaded = StateStore(self.work / "state", KEY).load()
        except StateFileError as exc:
            return f"unreadable: {exc}"
        return None if loaded is None else State.from_json(loaded.to_json())

    def run(self) -> None:
        # The topside's handshake first; commands then flow from the first daemon life on.
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            self.topside.poll(0.05)
        for round_number in range(self.args.kills + 1):
            if self.hwsim.poll() is not None:
                raise SystemExit(f"hwsim exited ({self.hwsim.returncode}); see {self.work / 'hwsim.log'}")
            self.life(round_number, self.on_disk() if round_number else None, last=round_number == self.args.kills)

    def close(self) -> None:
        self.topside.link.close()
        self.hwsim.terminate()
        try:
            self.hwsim.wait(10)
        except subprocess.TimeoutExpired:
            self.hwsim.kill()


def _summary(figures: Figures, wall_s: float) -> str:
    c = figures.counts

    def spread(values: list) -> str:
        return f"median {statistics.median(values):.2f} s, max {max(values):.2f} s (n={len(values)})" if values else "none"

    plans = ", ".join(f"{name} {n}" for name, n in figures.plans.items())
    return "\n".join([
        f"kill -9 of the daemon: {c['kills']} ({plans}); plan fallbacks {c['plan_fallbacks']}",
        f"restarts verified: {c['verified']} (resumed the last acked state: {c['last_acked']}; one later state,"
        f" persisted but not yet acked: {c['persisted_unacked']}); mismatches: {c['mismatches']}",
        f"views: status socket checked {c['status_checked']}, skipped {c['status_skipped']} (a command applied first);"
        f" resume problems {c['resume_problems']}; daemon died on its own {c['died_alone']}",
        f"commands sent {c['commands_sent']}, ACCEPTED Acks heard {c['acks_accepted']} (after the kill: {c['acks_late']}),"
        f" rejected {c['rejected']}, Ack timeouts {c['ack_timeouts']}",
        f"restart -> modem ready: {spread(figures.ready_s)}; -> state resumed: {spread(figures.resumed_s)}",
        f"topside transmission done -> daemon applied: {spread(figures.apply_lag_s)}",
        f"wall time {wall_s:.0f} s",
    ])


def _plans(text: str) -> list[str]:
    names = [name for name in text.split(",") if name]
    unknown = [name for name in names if name not in PLANS]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f"unknown plan(s) {unknown or text!r}; choose from {', '.join(PLANS)}")
    return names


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=100)
    parser.add_argument("--speed", type=float, default=10.0, help="hwsim's speed-up factor")
    parser.add_argument("--scenario", default=str(ROOT / "tests" / "scenarios" / "daemon_tdma.toml"))
    parser.add_argument("--camp-slot", type=int, default=2)
    parser.add_argument("--vehicle-slot", type=int, default=4)
    parser.add_argument("--max-life", type=float, default=6.0, help="plan random: kill within this many s of ready")
    parser.add_argument("--max-wait", type=float, default=40.0, help="kill anyway after this many s of a life")
    parser.add_argument("--restart-pause", type=float, default=0.3, help="s between the kill and the restart")
    parser.add_argument("--plans", type=_plans, default=list(PLANS),
                        help=f"comma-separated kill plans to draw from (default: all, weighted {PLANS})")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--keep", action="store_true", help="keep the work folder (logs, state, hwsim truth)")
    args = parser.parse_args()
    started = time.monotonic()
    work = Path(tempfile.mkdtemp(prefix="vo-stress-daemon-"))
    stress = None
    try:
        stress = Stress(args, work)
        stress.run()
    finally:
        if stress is not None:
            stress.close()
        if args.keep:
            print(f"work folder kept: {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)
    figures = stress.figures
    print(_summary(figures, time.monotonic() - started))
    failed = figures.counts["mismatches"] or figures.counts["resume_problems"] or figures.counts["died_alone"]
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
