"""The emulated Micro-Modem's receive side: what it reports to its host for each packet the channel delivered or
failed ($CARXP, $CACYC, $CARXD, $CAACK, $CAMPR, $CAMUA, $CACST, $CAMSG timeouts), and whether it was deaf (its own
transmission, half duplex). The receive half of `MicroModem` (modem.py; its state lives there)."""

from __future__ import annotations



from .receiver import DecodeSpec, Outcome
from .packets import BROADCAST, MINI_KINDS, Packet, _iso


class ModemReceiving:
    """Receptions as the firmware reports them."""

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
