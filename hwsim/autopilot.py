"""The host of a beacon buoy, inside the simulator: it talks to its modem exactly as a host would (sentences in,
sentences out). It sets SNV and then, every cycle of the scenario's schedule, starts a broadcast data cycle in its
slot and answers the data request with a `BeaconPing` (its position and the slot's transmit time)."""

from __future__ import annotations

from codec.nmea import LineFramer, build, encode_line, interpret, parse

from .packets import BROADCAST


class BeaconAutopilot:
    HOST_LATENCY_S = 0.01  # the host answers a $CADRQ this long after it
    LEAD_S = 0.5  # the cycle is started this long before the slot's PPS edge

    def __init__(self, sim, node, offset_s: float):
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
        self.sim.schedule(first - self.LEAD_S, lambda: self._cycle(first))

    def _send(self, sentence) -> None:
        self.node.modem.host_bytes(encode_line(sentence))

    def _cycle(self, tx_time: float) -> None:
        self.pending_time = tx_time
        rate = self.sim.scenario.schedule.rate
        self._send(build("CCCYC", None, "xor", cmd=0, src=self.node.spec.modem_id, dest=BROADCAST, rate=rate, ack=0, num_frames=1))
        nxt = tx_time + self.sim.scenario.schedule.cycle_s
        self.sim.schedule(nxt - self.LEAD_S, lambda: self._cycle(nxt))

    def observe(self, data: bytes) -> None:
        """What the modem wrote to this host."""
        for line in self.framer.feed(data):
            if line.startswith("$CADRQ") and self.pending_time is not None:
                frame = interpret(parse(line), line).frame
                payload = self._ping_payload(self.pending_time) if frame == 1 else b""
                sentence = build("CCTXD", None, "xor", src=self.node.spec.modem_id, dest=BROADCAST, ack=0, data=payload or None)
                self.sim.schedule(self.sim.now() + self.HOST_LATENCY_S, lambda s=sentence: self._send(s))
                self.sent += frame == 1

    def _ping_payload(self, tx_time: float) -> bytes:
        # Its GPS position (with the twin's GPS error, if the scenario has a twin), as a buoy's host broadcasts it.
        x, y = self.sim.reported_position(self.node.spec.name, tx_time,
                                          self.node.spec.position(tx_time - self.sim.scenario.start_epoch_s))
        return self.sim.codec.encode("BeaconPing", {"beacon_id": self.node.spec.modem_id, "x": round(x, 1), "y": round(y, 1),
                                                    "depth": self.node.spec.tx_depth_m, "time": tx_time})
