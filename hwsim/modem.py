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
from dataclasses import replace

from codec.errors import ChecksumError, FieldError, NmeaError
from codec.nmea import Checksum, LineFramer, Sentence, build, encode_line, interpret, parse

from .clock import ModemClock
from .nvram import Nvram, NvramError
from .receiver import Outcome
from .scenario import ModemSpec, NodeSpec
from .modem_receive import ModemReceiving
from .packets import BROADCAST, MINI_KINDS, UTC, Packet, _iso

ERR_CHECKSUM, ERR_MALFORMED, ERR_UNKNOWN, ERR_FIELD, ERR_QUEUE = 10, 11, 12, 13, 15


class MicroModem(ModemReceiving):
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
