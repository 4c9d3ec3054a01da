"""`vo hwsim --replay`: the real ICEX20 receptions delivered at their recorded times, with the channel model's
figures at each recorded geometry. The replay half of `Simulator` (its state lives there)."""

from __future__ import annotations

import collections
import datetime as dt
import math
from typing import TYPE_CHECKING

import numpy as np

from .channel import Multipath
from .packets import BROADCAST, Packet
from .receiver import Arrival, Outcome

if TYPE_CHECKING:  # annotations only: sim.py imports this module
    from .sim import Node


class RecordReplay:
    """Schedules and delivers the receptions of the record (`Simulator(replay_csv=...)`)."""

    def _schedule_replay(self) -> None:
        by_name = {name.lower(): node for name, node in self.nodes.items()}
        events = sorted(self.replay_events, key=lambda e: _epoch(e.utc_time))
        closing = _closing_speeds(events)
        for event in events:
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
            self.schedule(tx_time + event.owtt_s, lambda r=rx, p=packet, e=event: self._replay_one(r, p, e, closing[id(e)]))

    def _replay_arrival(self, node: Node, packet: Packet, event, tx_id: int, doppler_mps: float) -> Arrival:
        """The recorded reception as the channel model sees it at the recorded geometry (depths and GPS positions of
        the event, the link's excess loss, no fading: it was received)."""
        tx_xy, rx_xy = (event.tx_x_m, event.tx_y_m), (event.rx_x_m, event.rx_y_m)
        multipath = self.replay_channel.trace(tx_xy, event.tx_depth_m, rx_xy, event.rx_depth_m)
        if multipath is None:  # the model has a shadow where the field had a path: spherical spreading stands in
            slant = math.hypot(math.dist(tx_xy, rx_xy), event.rx_depth_m - event.tx_depth_m)
            def one(value):
                return np.array([value], dtype=float)

            multipath = Multipath(one(event.owtt_s), one(20.0 * math.log10(slant)), one(1.0 / slant), one(0), one(0.0),
                                  math.dist(tx_xy, rx_xy), slant)
        start = packet.tx_time + multipath.first_delay_s
        gain = 0.0 if self.perfect_channel else -self.scenario.excess_loss_db(packet.origin, node.spec.name)
        arrival = Arrival(tx_id, packet, packet.origin, node.spec.name, multipath, tx_xy, rx_xy, self.scenario.channel.source_level_db,
                          gain, doppler_mps, packet.duration_s, start, start + packet.duration_s, start + packet.duration_s + multipath.spread_s)
        arrival.timed = int(np.argmin(np.abs(multipath.delay_s - event.owtt_s)))  # the arrival the field modem timed
        return arrival

    def _replay_one(self, node: Node, packet: Packet, event, doppler_mps: float) -> None:
        """A recorded reception: the receiver reports it now, with the SNR, matched-filter and Doppler figures of the
        channel model at the recorded geometry; the truth file gets its transmission and its geometry."""
        self.stats.replayed += 1
        tx_id = next(self._tx_ids)
        arrival = self._replay_arrival(node, packet, event, tx_id, doppler_mps)
        spec = node.modem.decode_spec(packet)
        snr_db, sinr_db, noise_db = node.receiver.effective_sinr_db(arrival, spec)
        outcome = Outcome("detected", "replay", (True,) * len(packet.frames), True, snr_db, sinr_db, noise_db, arrival.level_db,
                          float(arrival.levels_db[arrival.timed]) - noise_db, doppler_mps)
        node.modem.replay_reception(packet, event.owtt_s, outcome)
        source = self.nodes[packet.origin].spec
        self.truth.write("transmission", id=tx_id, t_s=packet.tx_time, node=source.name, modem_id=source.modem_id, kind=packet.kind,
                         rate=packet.rate, src=packet.src, dest=packet.dest, num_bytes=packet.num_bytes, frames=len(packet.frames),
                         duration_s=packet.duration_s, x_m=arrival.tx_xy[0], y_m=arrival.tx_xy[1], depth_m=event.tx_depth_m)
        self._record(tx_id, packet, source.name, node.spec.name, "detected", "replay", arrival.tx_xy, arrival.rx_xy, source, node.spec,
                     multipath=arrival.multipath, travel_time_s=event.owtt_s, toa_error_s=0.0, outcome=outcome, doppler_mps=doppler_mps)


def _closing_speeds(events, window_s: float = 600.0) -> dict:
    """Radial speed (m/s, positive closing) of each recorded event's link, from the GPS ranges of the link's
    neighbouring events (central difference, neighbours within `window_s`); 0 when the link has no neighbour."""
    by_link: dict = collections.defaultdict(list)
    for event in events:
        by_link[(event.tx_node, event.rx_node)].append((_epoch(event.utc_time), event.gps_range_m, event))
    speeds = {}
    for series in by_link.values():
        for i, (t, _, event) in enumerate(series):
            before = series[i - 1] if i > 0 and t - series[i - 1][0] <= window_s else series[i]
            after = series[i + 1] if i + 1 < len(series) and series[i + 1][0] - t <= window_s else series[i]
            span = after[0] - before[0]
            speeds[id(event)] = -(after[1] - before[1]) / span if span > 0 else 0.0
    return speeds


def _epoch(utc_text: str) -> float:
    return dt.datetime.fromisoformat(utc_text.replace("Z", "+00:00")).timestamp()
