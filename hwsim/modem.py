"""A sans-I/O WHOI Micro-Modem 2: host sentences in, host sentences and acoustic packets out.

The modem never touches a port or reads a clock. Its `env` gives it the simulation time (`env.now()`), a timer
(`env.schedule(at, callback)`), the acoustic channel (`env.transmit(packet)`), the host port (`env.host_write(bytes)`)
and the truth file (`env.event(what)`). The simulator calls `host_bytes` with what the host wrote; its receiver
(receiver.py) asks `receive_state` whether the modem can take a packet, then calls `packet_detected` at the timed
arrival and `packet_decoded` when the packet has passed.

What is emulated (sentences from codec/nmea/sentences.toml, flows from ../shared/docs/micromodem-protocol.md §4):
- power: the banner `$CAREV` INIT then AUV at power-up and after each reboot, `$CAREV` after each cycle when NVRAM
  `REV=1`. `$CCMSC,id,id,ARG` -> `$CAMSC` echo, then ARG 0 reboots (`boot_s`, then the banner), -1 sleeps until any
  host input (standing in for EXTWAKE), 1-1524 sleeps that many minutes (6-minute steps) and then reboots. Asleep
  or booting, the modem ignores its host and hears nothing. NVRAM and the RTC survive a reboot; the command queue,
  a cycle in progress, a pre-loaded frame, pending replies and timers, and the host's clock set do not.
- configuration: `$CCCFG` / `$CCCFQ` -> `$CACFG` over the MM1 names and the MM2 dotted names (nvram.py): one
  name, `ALL`, `TOP` (the MM1 names) or a group (`info`, `timing`, `uart1`, `psk.packet`) as a burst; `info.*` is
  read-only; `$CCCFG,ALL,0` restores the factory values.
- clock: `$CCCLK` -> `$CACLK`, `$CCTMS` (mode 0 now / mode 1 on the next PPS edge, 2 s timeout) -> `$CATMS` (+ `$CATMG`
  when the clock source changes), `$CCTMQ` -> `$CATMQ`.
- data cycles for rates 0-6 with the rate table's frame sizes and counts. `$CCCYC` -> `$CACYC`, then
  - rate 0 (FH-FSK), as the firmware does it: the cycle-init mini-packet first (`$CATXP`, `$CATXF`, `$CAXST` packet
    type 2; on the PPS edge when `SNV=1`), then `$CADRQ` -> `$CCTXD` -> `$CATXD` (no request if a `$CCTXD` before the
    `$CCCYC` pre-loaded the frame) and the data packet (`$CATXP`, `$CATXF`, `$CAXST` type 1) at least `fsk_gap_s`
    after the cycle init. A receiver prints `$CARXP,0`, `$CACYC`, `$CACST` (the cycle init's: its TOA is the
    PPS-synchronous one) and then `$CARXP,0`, `$CARXD` or `$CAMSG,BAD_CRC,1`, `$CACST` (the data's). If the data
    does not come within `fsk_data_timeout_s` of the cycle init: `$CAMSG,PACKET_TIMEOUT,1` and `$CACST` mode 2.
    Data without a cycle init heard before it is not received at all.
  - rates 1-6 (PSK): `$CADRQ` -> `$CCTXD` -> `$CATXD` per frame, then one packet (on the PPS edge when `SNV=1`); a
    receiver prints `$CARXP,1`, `$CACYC`, `$CARXD` per good frame or `$CAMSG,BAD_CRC,3`, `$CACST`. A PSK packet whose
    header fails gives a bare `$CARXP,1` and nothing more.
  - polls (ADR1 = remote): the poller sends a cycle-init mini-packet; the remote prints `$CACYC`, `$CACST`, and
    collects its data from its host; `$CAACK` for acknowledged frames.
- `$CCMPC` two-way ping -> `$CAMPC`, `$CAMPA` at every hearer, `$CAMPR` with the one-way time at the originator
  (empty at third parties); `$CCMUC` -> `$CAMUC`, `$CAMUA`, `$CAMUR`. A mini-packet that fails its CRC gives
  `$CAMSG,BAD_CRC,2` and `$CACST` mode 1.
- REMUS transponder interrogation `$CCPDT` -> `$SNPDT` -> `$SNTTA` (nodes with a `transponder_channel` answer).
- host input is checked as it arrives, so noise never takes a command-queue place: `$CAERR,<time>,NMEA,<n>,<text>`
  with n = 10 bad checksum, 11 malformed or too long, 12 unknown command (the firmware's number), 13 bad field
  (also an oversized `$CCTXD`), 15 command buffer full (10, 11, 13 and 15 are hwsim's numbering), plus
  `$CAERR,<time>,DATA_TIMEOUT,<frame>,...` when the host does not answer a `$CADRQ` within `DTO` s (at
  high speed factors at least `host_floor_wall_s` of wall time: sim.py's docstring).
- busy: a command that needs the acoustic channel (`$CCCYC`, `$CCMPC`, `$CCMUC`, `$CCPDT`) while a cycle is open, a
  packet is on the air or transponder replies are awaited is not echoed (an echo means the command was taken) and
  gets `$CAERR,<time>,<CYC|MPC|MUC|PDT>,1,Modem busy`.
Commands are handled one at a time (`command_time_s` each) from a bounded queue, so a host that does not wait for
echoes sees its commands handled in order and, past the queue, refused.

Deliberately not emulated: FDP (`$CCTDP`/`$CARDP`), `$CCPNT` narrowband pings, remote `$CCMSC` (acoustic sleep),
`$CATOA` timing beyond its TOA, `$CABBD`, firmware updates, CRC-32 checksums (`uart1.crc32`); unknown commands get
`$CAERR ... Unknown command`. After a rate-0 poll the poller waits `fsk_data_timeout_s` plus a round trip (8 s) for the
remote's data before its PACKET_TIMEOUT.
"""

from __future__ import annotations

import collections
import datetime as dt
import math
from dataclasses import dataclass, replace

from codec.errors import ChecksumError, FieldError, NmeaError
from codec.nmea import Checksum, LineFramer, Sentence, build, encode_line, interpret, parse

from .clock import ModemClock
from .nvram import Nvram, NvramError
from .receiver import DecodeSpec, Outcome
from .scenario import ModemSpec, NodeSpec

UTC = dt.timezone.utc
BROADCAST = 0
ERR_CHECKSUM, ERR_MALFORMED, ERR_UNKNOWN, ERR_FIELD, ERR_QUEUE = 10, 11, 12, 13, 15
MINI_KINDS = ("cycle_init", "ack", "ping", "ping_reply", "mini", "mini_reply")  # FSK mini-packets (13 bits)


@dataclass
class Packet:
    """One acoustic transmission. Times are true (simulation) time. For a cycle init, `src`/`dest` are the cycle's
    ADR1/ADR2 (a poll's `src` is the remote modem, not the sender)."""

    kind: str  # data, cycle_init, ack, ping, ping_reply, mini, mini_reply, pdt, pdt_reply
    src: int
    dest: int
    rate: int = 0
    frames: tuple = ()
    ack: bool = False
    value: int = 0
    frames_requested: int = 0
    num_bytes: int = 0
    duration_s: float = 0.4
    tx_time: float = 0.0
    origin: str = ""  # the sending node's name
    sender_id: int = -1  # the sending modem's id

    @property
    def psk(self) -> bool:
        return self.kind == "data" and self.rate > 0


def _iso(modem_s: float) -> dt.datetime:
    return dt.datetime.fromtimestamp(modem_s, UTC)


class MicroModem:
    def __init__(self, node: NodeSpec, spec: ModemSpec, env, carrier_hz: float = 25_000.0, bandwidth_hz: float = 5_000.0):
        self.node, self.spec, self.env = node, spec, env
        self.carrier_hz, self.bandwidth_hz = carrier_hz, bandwidth_hz  # the band it transmits and receives in
        # Non-volatile: NVRAM survives a reboot (and the RTC keeps counting on its battery).
        self.nvram = Nvram(dict(spec.nvram) | dict(node.nvram) | {"SRC": node.modem_id}, spec.mm2, self._fact)
        self.clock = ModemClock(node.clock.pps, node.clock.offset_s, node.clock.drift_ppm, env.now())
        self.counters = collections.Counter()
        self.transmitting_until = 0.0  # a packet already on the air stays there whatever the modem does next
        self.transmissions: collections.deque[tuple[float, float]] = collections.deque(maxlen=16)  # (start, end), true time
        self.power = "off"  # "off" (before power-up), "booting", "on", "asleep"
        self.generation = 0  # bumped at each reboot: timers of an earlier life do nothing
        self.booted_at = env.now()
        self._volatile()

    def _volatile(self) -> None:
        """The state a reboot loses."""
        self.framer = LineFramer()
        self.queue: collections.deque = collections.deque()
        self.handling = False
        self.preloaded: bytes | None = None
        self.cycle: dict | None = None  # the data cycle being collected from the host and sent
        self.expecting: dict | None = None  # rate-0 data announced by a cycle init we heard
        self.ping_sent_at: float | None = None  # modem time of our last ping / mini / pdt
        self.pdt_replies: dict = {}
        self.listening_until = 0.0  # transponder replies are awaited until then
        self.wake_on_host = False

    def _at(self, at_s: float, callback) -> None:
        """Schedule `callback` at true time `at_s`, unless the modem reboots first."""
        generation = self.generation
        self.env.schedule(at_s, lambda: callback() if self.generation == generation else None)

    @property
    def src(self) -> int:
        return self.nvram["SRC"]

    def modem_time(self, true_s: float | None = None) -> float:
        return self.clock.time(self.env.now() if true_s is None else true_s)

    def _hhmmss(self, true_s: float | None = None) -> dt.time:
        return _iso(self.modem_time(true_s)).time().replace(microsecond=0)

    def emit(self, sentence: str, version: int | None = None, /, **values) -> None:
        self._write(build(sentence, version, "xor", **values))

    def _write(self, sentence: Sentence) -> None:
        self.env.host_write(encode_line(sentence))
        self.counters[sentence.address] += 1

    def error(self, module: str, number, message: str) -> None:
        self.emit("CAERR", time=self._hhmmss(), module=module, number=str(number), message=message)

    # --- power ---------------------------------------------------------------------------------------------------------

    def boot(self) -> None:
        """Power-up: the revision banner, and the modem listens."""
        self.power = "on"
        self.booted_at = self.env.now()
        self.banner()

    def banner(self) -> None:
        """What the firmware prints when it starts: `$CAREV` with INIT, then with AUV (the main DSP firmware)."""
        self.emit("CAREV", time=self._hhmmss(), ident="INIT", revision=self.spec.revision)
        self.emit("CAREV", time=self._hhmmss(), ident="AUV", revision=self.spec.revision)

    def reboot(self) -> None:
        """Restart the firmware: volatile state and pending work are lost, NVRAM is kept; the banner follows when the
        boot is done (`boot_s`)."""
        self.generation += 1
        self._volatile()
        self.clock.reboot(self.env.now())
        self.power = "booting"
        self.env.event("reboot")
        self._at(self.env.now() + self.spec.boot_s, self.boot)

    def sleep(self, minutes: int | None) -> None:
        """Sleep for `minutes` (None: until the host wakes it), then reboot."""
        self.generation += 1
        self._volatile()
        self.power = "asleep"
        self.env.event("sleep", {"minutes": minutes})
        if minutes is None:
            self.wake_on_host = True
        else:
            self._at(self.env.now() + 60.0 * minutes, self.reboot)

    def _fact(self, name: str):
        """The read-only `info.*` values."""
        return {"info.firmware_version": self.spec.revision, "info.hardware": "Micro-Modem 2", "info.modem_id": self.src,
                "info.uptime_s": int(self.env.now() - self.booted_at)}[name]

    # --- host input ----------------------------------------------------------------------------------------------------

    def host_bytes(self, data: bytes) -> None:
        if self.power != "on":
            self.counters["host_bytes_ignored"] += len(data)
            if self.power == "asleep" and self.wake_on_host:
                self.env.event("wake")
                self.reboot()  # EXTWAKE: hwsim takes any host input as the wake-up line
            return
        for line in self.framer.feed(data):
            command = self._accept(line)
            if command is None:
                continue
            if len(self.queue) >= self.spec.command_queue:
                self.counters["refused"] += 1
                self.error("NMEA", ERR_QUEUE, "Command buffer full")
                continue
            self.queue.append(command)
            self._next_command()
        for _ in self.framer.pop_errors():
            self.error("NMEA", ERR_MALFORMED, "Line too long")

    def _accept(self, line: str):
        """Check a host line as it arrives: (handler, typed command) for a valid command, else None with the
        `$CAERR` already printed, so that noise never takes a place in the command queue."""
        try:
            sentence = parse(line, Checksum.ALLOW_MISSING)
        except ChecksumError:
            self.error("NMEA", ERR_CHECKSUM, "Bad checksum")
            return None
        except NmeaError:
            self.error("NMEA", ERR_MALFORMED, "Malformed sentence")
            return None
        handler = getattr(self, "_cmd_" + sentence.address, None)
        if handler is None or sentence.talker != "CC":
            self.error("NMEA", ERR_UNKNOWN, "Unknown command")
            return None
        try:
            typed = interpret(sentence, line)
        except FieldError as exc:
            self.error("NMEA", ERR_FIELD, f"Bad field {exc.field or ''}".strip())
            return None
        return handler, sentence if typed is None else typed  # sentences the codec table lacks come as the generic Sentence

    def _next_command(self) -> None:
        if self.handling or not self.queue:
            return
        self.handling = True
        handler, command = self.queue.popleft()
        self._at(self.env.now() + self.spec.command_time_s, lambda: self._handle(handler, command))

    def _handle(self, handler, command) -> None:
        self.handling = False
        try:
            handler(command)
        finally:
            self._next_command()

    def _busy(self) -> bool:
        """A cycle is being collected or sent, a packet is on the air, or transponder replies are awaited."""
        now = self.env.now()
        return self.cycle is not None or now < self.transmitting_until or now < self.listening_until

    def _refuse_busy(self, module: str) -> bool:
        """The busy rule, the same for every command that needs the acoustic channel: a busy modem does not echo the
        command (an echo means it was taken) and says `$CAERR,<time>,<module>,1,Modem busy`."""
        if not self._busy():
            return False
        self.counters["busy"] += 1
        self.error(module, 1, "Modem busy")
        return True

    def _cmd_CCMSC(self, cmd) -> None:
        """Sleep / reboot (UG p.38): `$CCMSC,SRC,DEST,ARG[,DELAY]`; SRC = DEST is this modem: ARG 0 reboots, -1 sleeps
        until woken (hwsim: by any host input), 1-1524 sleeps that many minutes in 6-minute steps, then reboots.
        The codec has checked the count and the integers; the ARG range is the firmware's rule, checked here."""
        if not -1 <= cmd.arg <= 1524:
            self.error("NMEA", ERR_FIELD, "Bad field arg")
            return
        echo = build("CAMSC", None, "xor", src=cmd.src, dest=cmd.dest, arg=cmd.arg, delay=cmd.delay)
        if cmd.delay is None:  # the echo repeats the command as given: no empty DELAY field after a 3-field command
            echo = replace(echo, fields=echo.fields[:3])
        self._write(echo)
        if cmd.src != cmd.dest:
            self.error("MSC", 2, "Remote sleep not emulated")
            return
        if cmd.arg == 0:
            self.reboot()
        else:
            self.sleep(None if cmd.arg == -1 else 6 * math.ceil(cmd.arg / 6))

    # --- configuration and clock ---------------------------------------------------------------------------------------

    def _cmd_CCCFG(self, cmd) -> None:
        if cmd.name == "ALL" and cmd.value == "0":
            self.nvram.reset()
            self.emit("CACFG", name=cmd.name, value=cmd.value)
            return
        try:
            value = self.nvram.set(cmd.name, cmd.value)
        except NvramError as exc:
            self.error("CFG", exc.number, exc.message)
            return
        self.emit("CACFG", name=cmd.name, value=str(value))

    def _cmd_CCCFQ(self, cmd) -> None:
        """One name, or a burst for ALL, TOP or a group (10 ms apart: the firmware prints them as it walks its table)."""
        pairs = self.nvram.query(cmd.name)
        if not pairs:
            self.error("CFG", 1, f"Unknown parameter {cmd.name}")
            return
        self.emit("CACFG", name=pairs[0][0], value=str(pairs[0][1]))
        for i, (name, value) in enumerate(pairs[1:], start=1):
            self._at(self.env.now() + 0.01 * i, lambda n=name, v=value: self.emit("CACFG", name=n, value=str(v)))

    def _cmd_CCCLK(self, cmd) -> None:
        try:
            when = dt.datetime(cmd.year, cmd.month, cmd.day, cmd.hour, cmd.minute, cmd.second, tzinfo=UTC)
        except ValueError:
            self.error("NMEA", ERR_FIELD, "Bad field date")
            return
        self.clock.set(self.env.now(), when.timestamp())
        self.emit("CACLK", year=cmd.year, month=cmd.month, day=cmd.day, hour=cmd.hour, minute=cmd.minute, second=cmd.second)

    def _cmd_CCTMS(self, cmd) -> None:
        target = cmd.time.timestamp()
        if cmd.mode == 0:
            at = self.clock.last_second_edge(self.env.now()) if self.clock.pps else self.env.now()
            self._set_clock(at, target)
        elif not self.clock.pps:
            self._at(self.env.now() + 2.0, lambda: self.emit("CATMS", timed_out=1, time=None))
        else:
            edge = math.floor(self.env.now()) + 1.0  # the next external PPS edge (true seconds)
            self._at(edge, lambda: self._set_clock(edge, target))

    def _set_clock(self, true_s: float, modem_s: float) -> None:
        before = self.clock.clock_source
        self.clock.set(true_s, modem_s)
        self.emit("CATMS", timed_out=0, time=_iso(modem_s).replace(microsecond=0))
        if before != self.clock.clock_source:
            self._clock_status("CATMG")

    def _clock_status(self, name: str) -> None:
        self.emit(name, time=_iso(self.modem_time()).replace(microsecond=0), clock_source=self.clock.clock_source,
                  pps_source=self.clock.pps_source)

    def _cmd_CCTMQ(self, cmd) -> None:
        self._at(self.env.now() + self.spec.clock_query_latency_s, lambda: self._clock_status("CATMQ"))

    def clock_mode(self) -> int:
        return self.clock.mode_bits() if self.nvram.get("TMB", 1) else self.clock.mode_enum()

    # --- data cycles ---------------------------------------------------------------------------------------------------

    def _cmd_CCCYC(self, cmd) -> None:
        if cmd.rate not in self.spec.rates:
            self.error("NMEA", ERR_FIELD, "Bad field rate")
            return
        if cmd.src != self.src and cmd.dest != self.src:
            self.error("CYC", 2, "Cycle neither from nor to this modem")
            return
        if self._refuse_busy("CYC"):
            return
        frames = max(1, min(cmd.num_frames, self.spec.rates[cmd.rate].max_frames))
        self.emit("CACYC", cmd=cmd.cmd, src=cmd.src, dest=cmd.dest, rate=cmd.rate, ack=cmd.ack, num_frames=frames)
        if cmd.src == self.src:
            self._open_cycle(cmd.dest, cmd.rate, bool(cmd.ack), frames)
        else:  # a poll: ask the remote (ADR1) to send to us
            self.cycle = {"poll": True}
            self._transmit(self._cycle_init(cmd.src, cmd.dest, cmd.rate, bool(cmd.ack), frames), sync=False)

    def _cycle_init(self, src: int, dest: int, rate: int, ack: bool, frames: int) -> Packet:
        return Packet("cycle_init", src, dest, rate, ack=ack, frames_requested=frames, duration_s=self.spec.mini_packet_s)

    def _open_cycle(self, dest: int, rate: int, ack: bool, frames: int, announced: bool = False) -> None:
        """This modem sends a cycle. At rate 0 the cycle init goes first (unless a poll already announced it)."""
        self.cycle = {"dest": dest, "rate": rate, "ack": ack, "frames": frames, "data": [], "token": object(), "not_before": 0.0}
        if self.preloaded is not None:
            self.cycle["data"].append(self.preloaded)
            self.preloaded = None
        if rate == 0 and not announced:
            self._transmit(self._cycle_init(self.src, dest, rate, ack, frames), sync=bool(self.nvram.get("SNV", 0)))
        else:
            self._request_frame()

    def _request_frame(self) -> None:
        cycle = self.cycle
        number = len(cycle["data"]) + 1
        if number > cycle["frames"]:
            self._send_cycle()
            return
        size = self.spec.rates[cycle["rate"]].frame_bytes
        self.emit("CADRQ", time=self._hhmmss(), src=self.src, dest=cycle["dest"], ack=int(cycle["ack"]), num_bytes=size, frame=number)
        token = cycle["token"] = object()
        self._at(self.env.host_deadline(self.nvram["DTO"]), lambda: self._data_timeout(token, number))

    def _data_timeout(self, token, number: int) -> None:
        if self.cycle is not None and self.cycle.get("token") is token:
            self.cycle = None
            self.emit("CAERR", time=self._hhmmss(), module="DATA_TIMEOUT", number=str(number), message="Data timeout")

    def _cmd_CCTXD(self, cmd) -> None:
        """Data for the requested frame, or (outside a cycle) a pre-loaded frame for the next rate-0 cycle. More bytes
        than the frame holds are refused with `$CAERR` (no `$CATXD`): the request stays open until `DTO`."""
        data = cmd.data or b""
        collecting = self.cycle is not None and "data" in self.cycle
        size = self.spec.rates[self.cycle["rate"] if collecting else 0].frame_bytes
        if len(data) > size:
            self.error("NMEA", ERR_FIELD, f"Bad field data: {len(data)} bytes > {size}")
            return
        if not collecting:
            self.preloaded = data
            self.emit("CATXD", src=cmd.src, dest=cmd.dest, ack=cmd.ack, num_bytes=len(self.preloaded))
            return
        self.cycle["token"] = object()  # the pending request is answered
        self.emit("CATXD", src=cmd.src, dest=cmd.dest, ack=cmd.ack, num_bytes=len(data))
        if not data:
            self._send_cycle()
            return
        self.cycle["data"].append(data)
        self._request_frame()

    def _send_cycle(self) -> None:
        cycle, self.cycle = self.cycle, None
        frames = tuple(cycle["data"])
        if not frames:
            return
        rate = cycle["rate"]
        num_bytes = sum(len(f) for f in frames)
        packet = Packet("data", self.src, cycle["dest"], rate, frames, cycle["ack"], frames_requested=cycle["frames"],
                        num_bytes=num_bytes, duration_s=self.spec.packet_duration_s(rate, max(num_bytes, 1)))
        # PSK data is the cycle's first packet (PPS edge with SNV); rate-0 data follows its cycle init.
        sync = rate > 0 and bool(self.nvram.get("SNV", 0))
        self._transmit(packet, sync=sync, not_before=cycle["not_before"])

    def _transmit(self, packet: Packet, sync: bool, not_before: float = 0.0) -> None:
        start = max(self.env.now(), not_before)
        if sync:
            start = self.clock.next_second_edge(start)
        self.transmitting_until = start + packet.duration_s
        self._at(start, lambda: self._transmit_now(packet))

    def _transmit_now(self, packet: Packet) -> None:
        now = self.env.now()
        packet = replace(packet, tx_time=now, origin=self.node.name, sender_id=self.src)
        self.transmitting_until = now + packet.duration_s
        self.transmissions.append((now, now + packet.duration_s))
        if packet.kind in ("ping", "mini"):
            self.ping_sent_at = self.modem_time(now)
        self.emit("CATXP", num_bytes=packet.num_bytes)
        self.env.transmit(packet)
        self._at(now + packet.duration_s, lambda: self._transmit_done(packet))

    def _transmit_done(self, packet: Packet) -> None:
        self.emit("CATXF", num_bytes=packet.num_bytes)
        version = self.nvram.get("XST", 6)
        sent = _iso(self.modem_time(packet.tx_time))
        values = dict(date=sent.date(), time=sent.time(), clock_mode=self.clock_mode(), mode=0, probe_length=200,
                      bandwidth=int(round(self.bandwidth_hz)), carrier=int(round(self.carrier_hz)), rate=packet.rate,
                      src=packet.src, dest=packet.dest, ack=int(packet.ack), num_frames_expected=packet.frames_requested,
                      num_frames_sent=len(packet.frames), packet_type=self._packet_type(packet), num_bytes=packet.num_bytes)
        if version >= 7:
            values["carrier_actual"] = int(round(self.carrier_hz))
        self.emit("CAXST", version, **values)
        if packet.kind == "cycle_init":
            self._cycle_init_sent(packet)
        elif packet.kind == "data":
            self._cycle_done()

    def _cycle_init_sent(self, packet: Packet) -> None:
        cycle = self.cycle
        if cycle is not None and cycle.get("poll"):  # our poll is out: the remote's data may come
            self.cycle = None
            if packet.rate == 0:
                self._expect(packet, poll=True)
            return
        if cycle is None:
            return
        cycle["not_before"] = self.env.now() + self.spec.fsk_gap_s
        self._request_frame()

    def _cycle_done(self) -> None:
        if self.nvram.get("REV", 0):
            self.emit("CAREV", time=self._hhmmss(), ident="AUV", revision=self.spec.revision)

    @staticmethod
    def _packet_type(packet: Packet) -> int:
        if packet.kind == "data":
            return 3 if packet.rate > 0 else 1
        return 2  # FSK mini-packet

    # --- pings, mini-packets, transponders ------------------------------------------------------------------------------

    def _cmd_CCMPC(self, cmd) -> None:
        if cmd.src != self.src:
            self.error("MPC", 2, "Ping source is not this modem")
            return
        if self._refuse_busy("MPC"):
            return
        self.emit("CAMPC", src=cmd.src, dest=cmd.dest)
        self._transmit(Packet("ping", self.src, cmd.dest, duration_s=self.spec.mini_packet_s), sync=False)

    def _cmd_CCMUC(self, cmd) -> None:
        if not 0 <= cmd.data <= 0x1FFF:
            self.error("NMEA", ERR_FIELD, "Bad field data")
            return
        if self._refuse_busy("MUC"):
            return
        self.emit("CAMUC", src=cmd.src, dest=cmd.dest, data=cmd.data)
        self._transmit(Packet("mini", self.src, cmd.dest, value=cmd.data, duration_s=self.spec.mini_packet_s), sync=False)

    def _cmd_CCPDT(self, cmd) -> None:
        if self._refuse_busy("PDT"):
            return
        self.emit("SNPDT", group=cmd.group, channel=cmd.channel, sync=cmd.sync, sync_timeout=cmd.sync_timeout, timeout=cmd.timeout,
                  enable_a=cmd.enable_a, enable_b=cmd.enable_b, enable_c=cmd.enable_c, enable_d=cmd.enable_d)
        enabled = [cmd.enable_a, cmd.enable_b, cmd.enable_c, cmd.enable_d]
        mask = sum(1 << i for i, on in enumerate(enabled) if on)
        self.pdt_replies = {"mask": mask, "times": {}}
        packet = Packet("pdt", self.src, BROADCAST, value=mask, duration_s=0.01)
        start = self.clock.next_second_edge(self.env.now()) if cmd.sync else self.env.now()
        self.listening_until = start + cmd.timeout / 1000.0
        self._at(start, lambda: self._pdt_start(packet, cmd.timeout / 1000.0))

    def _pdt_start(self, packet: Packet, timeout_s: float) -> None:
        self.ping_sent_at = self.modem_time()
        self._transmit_now(packet)
        sent = self.ping_sent_at
        self._at(self.env.now() + timeout_s, lambda: self._pdt_report(sent))

    def _pdt_report(self, sent_modem_s: float) -> None:
        times = self.pdt_replies.get("times", {})
        values = {}
        for channel, letter in enumerate("abcd", start=1):
            arrival = times.get(channel)
            values[f"travel_time_{letter}"] = None if arrival is None else round(arrival, 4)
        sent = _iso(sent_modem_s).time()
        self.emit("SNTTA", **values, time=sent.replace(microsecond=sent.microsecond // 10000 * 10000))  # hhmmss.ss

    def _answer_pdt(self, packet: Packet) -> None:
        channel = self.node.transponder_channel
        if channel is None or not packet.value >> (channel - 1) & 1:
            return
        reply = Packet("pdt_reply", self.src, packet.src, value=channel, duration_s=0.01)
        self._at(self.env.now() + self.nvram["TAT"] / 1000.0, lambda: self._transmit_now(reply))

    def _pdt_reply(self, packet: Packet, toa: float) -> None:
        if self.ping_sent_at is None or "times" not in self.pdt_replies:
            return
        # The transponder's turn-around (TAT, ms) is subtracted, as the modem does (UG p.54).
        self.pdt_replies["times"][packet.value] = (toa - self.ping_sent_at - self.nvram["TAT"] / 1000.0) / 2.0

    # --- receiving -----------------------------------------------------------------------------------------------------

    def receive_state(self, packet: Packet, now: float) -> str | None:
        """Why this modem cannot take a packet arriving now (None: it can): "transmitting" (half duplex),
        "receiver_off" (booting or asleep) or "no_cycle_init" (rate-0 data it was not told of)."""
        if now < self.transmitting_until:
            return "transmitting"
        if self.power != "on":
            return "receiver_off"
        if packet.kind == "data" and packet.rate == 0 and (self.expecting is None or self.expecting["src"] != packet.src):
            return "no_cycle_init"
        return None

    def transmitted_between(self, start_s: float, end_s: float) -> bool:
        return any(s < end_s and e > start_s for s, e in self.transmissions)

    def decode_spec(self, packet: Packet) -> DecodeSpec:
        """How the receiver demodulates `packet` (see receiver.DecodeSpec)."""
        width = self.spec.frame_success_width_db
        if packet.kind in ("pdt", "pdt_reply"):
            return DecodeSpec("nav", 0, 0.0, width)
        if packet.kind == "data":
            rate = self.spec.rates[packet.rate]
            if packet.psk:
                return DecodeSpec("psk", len(packet.frames), rate.snr50_db, width, self.spec.header_snr50_db)
            return DecodeSpec("fsk", len(packet.frames), rate.snr50_db, width)
        return DecodeSpec("fsk", 1, self.spec.mini_snr50_db, width)

    def packet_detected(self, packet: Packet, toa_true_s: float, toa_error_s: float) -> None:
        """The receiver detected `packet` now (its timed arrival, true time `toa_true_s`)."""
        toa = self.modem_time(toa_true_s + toa_error_s)
        if packet.kind == "pdt_reply":
            self._pdt_reply(packet, toa)
            return
        if packet.kind == "pdt":
            self._answer_pdt(packet)
            return
        if packet.kind == "data" and packet.rate == 0:
            self.expecting = None  # the announced data has come
        if self.nvram.get("RXP", 1):
            self.emit("CARXP", type=1 if packet.psk else 0)

    def packet_decoded(self, packet: Packet, outcome: Outcome, toa_true_s: float, toa_error_s: float) -> None:
        """The packet has passed the receiver and was demodulated with `outcome` (frames good or bad)."""
        if not outcome.header_ok:
            return  # a PSK header that fails: the bare $CARXP is all the host gets
        toa = self.modem_time(toa_true_s + toa_error_s)
        if packet.kind in MINI_KINDS and not all(outcome.frames_ok):
            self.emit("CAMSG", type="BAD_CRC", number=self._packet_type(packet))
            self._report_cst(packet, outcome, toa, 1)
            return
        handler = getattr(self, "_rx_" + packet.kind)
        bad = handler(packet, outcome, toa)
        self._report_cst(packet, outcome, toa, bad)
        if packet.kind == "data":
            self._cycle_done()

    def _rx_data(self, packet, outcome, toa) -> int:
        if packet.psk:  # rate 0 printed its $CACYC with the cycle init
            self.emit("CACYC", cmd=0, src=packet.src, dest=packet.dest, rate=packet.rate, ack=int(packet.ack), num_frames=len(packet.frames))
        bad, good_frames = 0, []
        for number, (frame, ok) in enumerate(zip(packet.frames, outcome.frames_ok), start=1):
            if not ok:
                bad += 1
                self.emit("CAMSG", type="BAD_CRC", number=self._packet_type(packet))
                continue
            good_frames.append(number)
            if packet.dest in (self.src, BROADCAST) and self.nvram.get("RXD", 1):
                self.emit("CARXD", src=packet.src, dest=packet.dest, ack=int(packet.ack), frame=number, data=frame)
        if packet.ack and packet.dest == self.src and good_frames:
            reply = Packet("ack", self.src, packet.src, value=sum(1 << (n - 1) for n in good_frames), duration_s=self.spec.mini_packet_s)
            self._at(self.env.now() + self.nvram["TAT"] / 1000.0, lambda: self._transmit_now(reply))
        return bad

    def _rx_cycle_init(self, packet, outcome, toa) -> int:
        self.emit("CACYC", cmd=0, src=packet.src, dest=packet.dest, rate=packet.rate, ack=int(packet.ack), num_frames=packet.frames_requested)
        if packet.src == self.src:  # polled: collect from our host and send (the poll was the cycle init)
            if not self._busy():
                self._open_cycle(packet.dest, packet.rate, packet.ack, packet.frames_requested, announced=True)
        elif packet.rate == 0:
            self._expect(packet, poll=packet.src != packet.sender_id)
        return 0

    POLL_ROUND_TRIP_S = 8.0  # a polled modem's data comes back over two travel times (4 s each at most) and its host

    def _expect(self, cycle_init: Packet, poll: bool = False) -> None:
        """Rate-0 data from the cycle's ADR1 should follow within `fsk_data_timeout_s` (plus a round trip after a
        poll); if it does not: PACKET_TIMEOUT."""
        if self.expecting is not None:
            self._packet_timeout(self.expecting)  # a new cycle init ends the wait for the previous data
        token = object()
        self.expecting = {"src": cycle_init.src, "packet": cycle_init, "token": token}
        wait = self.spec.fsk_data_timeout_s + (self.POLL_ROUND_TRIP_S if poll else 0.0)
        self._at(self.env.now() + wait, lambda: self._expect_timeout(token))

    def _expect_timeout(self, token) -> None:
        if self.expecting is not None and self.expecting["token"] is token:
            self._packet_timeout(self.expecting)

    def _packet_timeout(self, expecting: dict) -> None:
        self.expecting = None
        cycle_init = expecting["packet"]
        data = Packet("data", cycle_init.src, cycle_init.dest, cycle_init.rate, ack=cycle_init.ack)
        self.emit("CAMSG", type="PACKET_TIMEOUT", number=self._packet_type(data))
        nothing = Outcome("missed", "packet_timeout", (), True, 0.0, 0.0, 0.0, 0.0)
        self._report_cst(data, nothing, self.modem_time(), 0, mode=2)

    def _rx_ack(self, packet, outcome, toa) -> int:
        if packet.dest == self.src:
            for bit in range(8):
                if packet.value >> bit & 1:
                    self.emit("CAACK", src=packet.src, dest=packet.dest, frame=bit + 1, ack=1)
        return 0

    def _rx_ping(self, packet, outcome, toa) -> int:
        self.emit("CAMPA", src=packet.src, dest=packet.dest)
        if packet.dest == self.src:
            reply = Packet("ping_reply", self.src, packet.src, duration_s=self.spec.mini_packet_s)
            # The reply leaves TAT after the end of the ping; the originator subtracts both (see _rx_ping_reply).
            self._at(self.env.now() + self.nvram["TAT"] / 1000.0, lambda: self._transmit_now(reply))
        return 0

    def _rx_ping_reply(self, packet, outcome, toa) -> int:
        travel = None
        if packet.dest == self.src and self.ping_sent_at is not None:
            turnaround = self.nvram["TAT"] / 1000.0 + self.spec.mini_packet_s
            travel = (toa - self.ping_sent_at - turnaround) / 2.0
        self.emit("CAMPR", src=packet.src, dest=packet.dest, travel_time=travel)
        return 0

    def _rx_mini(self, packet, outcome, toa) -> int:
        self.emit("CAMUA", src=packet.src, dest=packet.dest, data=packet.value)
        if packet.dest == self.src:
            reply = Packet("mini_reply", self.src, packet.src, duration_s=self.spec.mini_packet_s)
            self._at(self.env.now() + self.nvram["TAT"] / 1000.0, lambda: self._transmit_now(reply))
        return 0

    def _rx_mini_reply(self, packet, outcome, toa) -> int:
        if packet.dest == self.src:
            self.emit("CAMUR", src=packet.src, dest=packet.dest)
        return 0

    def _report_cst(self, packet: Packet, outcome: Outcome, toa: float, bad_frames: int, mode: int | None = None) -> None:
        """$CACST. Modelled: TOA, clock mode, SPL (received level), SNR in (the multipath against the noise), SNR out
        and symbol SNR (what the demodulator had: noise, other packets, delay spread, Doppler), the matched-filter
        power (SNR of the timed arrival), Doppler (radial speed, m/s, positive closing), carrier, bandwidth, frame
        counts. The MFD peak/ratio, shift, MSE and DQF fields are derived from those SNRs (no demodulator is run)."""
        version = self.nvram.get("CST", 6)
        snr_in, snr_out = round(outcome.snr_db, 1), round(outcome.sinr_db, 1)
        detect = outcome.detect_snr_db if outcome.detect_snr_db is not None else outcome.snr_db
        toa_dt = _iso(toa)
        values = dict(
            mode=(1 if bad_frames else 0) if mode is None else mode, clock_mode=self.clock_mode(),
            mfd_peak=min(32767, int(100 * max(detect, 0.0))), mfd_power=int(round(detect)),
            mfd_ratio=min(32767, int(10 ** (max(min(detect, 40.0), 0.0) / 20.0) * 10)),
            spl=int(round(outcome.level_db)), shf_agn=250, shf_ainpshift=0, shf_ainshift=0, shf_mfdshift=0, shf_p2bshift=0,
            rate=packet.rate, src=packet.src, dest=packet.dest, psk_error=3 if bad_frames else 0, packet_type=self._packet_type(packet),
            num_frames=len(packet.frames) if packet.kind == "data" else 1, num_bad_frames=bad_frames, snr_rss=int(round(snr_in)),
            snr_in=snr_in, snr_out=snr_out, snr_symbols=snr_out, mse=round(-snr_out, 1), dqf=255 if not bad_frames else 128,
            doppler=round(outcome.doppler_mps, 2), noise_stddev=int(round(outcome.noise_db)), carrier=int(round(self.carrier_hz)),
            bandwidth=int(round(self.bandwidth_hz)),
        )
        if version == 0:
            values["toa"] = toa_dt.time().replace(microsecond=toa_dt.microsecond // 100 * 100)
        else:
            values["toa"] = toa_dt
        if version >= 8:
            values |= dict(sequence_number=self.counters["CACST"] % 32768, data_rate=packet.rate, num_data_frames=len(packet.frames),
                           num_bad_data_frames=bad_frames)
        self.emit("CACST", version, **values)
        if self.nvram.get("TOA", 0):
            self.emit("CATOA", toa=values["toa"] if version == 0 else toa_dt.time().replace(microsecond=toa_dt.microsecond // 100 * 100),
                      clock_mode=self.clock.mode_enum())

    # --- replay ----------------------------------------------------------------------------------------------------------

    def replay_reception(self, packet: Packet, owtt_s: float, outcome: Outcome) -> None:
        """Report a recorded reception now, as the firmware would have: a rate-0 packet left at `packet.tx_time` as its
        cycle init (`$CACYC` and the PPS-synchronous `$CACST`), followed by the data; both arrived `owtt_s` later."""
        if packet.kind == "data" and packet.rate == 0:
            init = self._cycle_init(packet.src, packet.dest, 0, packet.ack, 1)
            init = replace(init, tx_time=packet.tx_time, origin=packet.origin)
            mini = replace(outcome, frames_ok=(True,))
            self.packet_detected(init, init.tx_time + owtt_s, 0.0)
            self.packet_decoded(init, mini, init.tx_time + owtt_s, 0.0)
            packet = replace(packet, tx_time=packet.tx_time + self.spec.mini_packet_s + self.spec.fsk_gap_s)
        self.packet_detected(packet, packet.tx_time + owtt_s, 0.0)
        self.packet_decoded(packet, outcome, packet.tx_time + owtt_s, 0.0)


__all__ = ["MicroModem", "Packet", "BROADCAST", "MINI_KINDS"]
