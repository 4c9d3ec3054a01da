"""What the simulator writes to its truth file (truth.py has the format): the header, every reception with its fate
and geometry, the tracks of moving nodes, the end. The recording half of `Simulator` (its state lives there)."""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
from pathlib import Path

from .deadreckoning import DeadReckoningSpec
from .receiver import Outcome
from .scenario import NodeSpec
from .truth import FORMAT as TRUTH_FORMAT, VERSION as TRUTH_VERSION


class TruthRecording:
    """Writes the truth file as the simulation runs."""

    def _record(self, tx_id, packet, tx_name, rx_name, fate, reason, tx_xy, rx_xy, source: NodeSpec, rx: NodeSpec, multipath=None,
                travel_time_s=None, toa_error_s=None, outcome: Outcome | None = None, doppler_mps=None) -> None:
        self.stats.fates[fate] += 1
        range_m = math.dist(tx_xy, rx_xy)
        values = dict(tx_id=tx_id, tx_node=tx_name, rx_node=rx_name, kind=packet.kind, fate=fate, reason=reason, t_s=self.now(),
                      range_m=round(range_m, 3), slant_range_m=round(math.hypot(range_m, rx.rx_depth_m - source.tx_depth_m), 3),
                      travel_time_s=travel_time_s, first_arrival_s=multipath.first_delay_s if multipath is not None else None,
                      toa_error_s=toa_error_s, rx_x_m=round(rx_xy[0], 3), rx_y_m=round(rx_xy[1], 3), rx_depth_m=rx.rx_depth_m,
                      tx_x_m=round(tx_xy[0], 3), tx_y_m=round(tx_xy[1], 3), tx_depth_m=source.tx_depth_m)
        if outcome is not None:
            values |= dict(snr_db=_round(outcome.snr_db), sinr_db=_round(outcome.sinr_db), noise_db=_round(outcome.noise_db),
                           level_db=_round(outcome.level_db), frames=len(outcome.frames_ok),
                           bad_frames=sum(not ok for ok in outcome.frames_ok))
        if doppler_mps is not None:
            values["doppler_mps"] = round(doppler_mps, 4)
        self.truth.write("reception", **values)

    def _write_header(self) -> None:
        nodes = []
        for node in self.nodes.values():
            spec = node.spec
            entry = dict(name=spec.name, modem_id=spec.modem_id, role=spec.role, tx_depth_m=spec.tx_depth_m, rx_depth_m=spec.rx_depth_m,
                         fixed=not node.moving, slot=spec.slot, transponder_channel=spec.transponder_channel)
            if not node.moving or spec.role != "vehicle":  # a drifting buoy: where it was at the start
                entry |= dict(x_m=spec.track_x_m[0], y_m=spec.track_y_m[0])
            if spec.name in self.dead_reckoning_sockets:
                entry["dead_reckoning"] = dataclasses.asdict(spec.dead_reckoning or DeadReckoningSpec())
            nodes.append(entry)
        start = dt.datetime.fromtimestamp(self.clock.start, dt.timezone.utc)
        self.truth.write("header", format=TRUTH_FORMAT, version=TRUTH_VERSION, scenario=self.scenario.name,
                         scenario_path=str(Path(self.scenario.path).resolve()), mode="replay" if self.replay_events is not None else "channel",
                         perfect_channel=self.perfect_channel, seed=self.seed, speed=self.speed,
                         start_utc=start.isoformat().replace("+00:00", "Z"), start_s=self.clock.start, track_interval_s=self.track_interval_s,
                         channel=dataclasses.asdict(self.scenario.channel), nodes=nodes, truth_ocean=self.truth_ocean())

    def truth_ocean(self) -> dict:
        """What the truth ocean is (the truth header's `truth_ocean`): the twin's description, or the frozen profile."""
        if self.twin is not None:
            return self.twin.describe()
        ocean = self.scenario.ocean
        if ocean.ctd_cast is not None:
            return {"kind": "ctd_cast", "cast": ocean.ctd_cast, "frozen": True}
        return {"kind": "vo_file" if ocean.vo_file else "profile_csv", "file": ocean.vo_file or ocean.profile_csv,
                "weights": list(ocean.weights) if ocean.weights else None, "frozen": True}

    def reported_position(self, name: str, t_s: float, xy: tuple[float, float]) -> tuple[float, float]:
        """Where a node's GPS says it is at `t_s` (its true position `xy` plus the twin's GPS error; exact without a
        twin): what a beacon broadcasts in its BeaconPing."""
        if self.twin is None:
            return xy
        east, north = self.twin.gps.error_m(name, t_s)
        return xy[0] + east, xy[1] + north

    def _track(self) -> None:
        now = self.now()
        for node in self.nodes.values():
            if node.moving:
                x, y = node.spec.position(self._elapsed(now))
                self.truth.write("track", t_s=now, node=node.spec.name, x_m=round(x, 3), y_m=round(y, 3))
        self.schedule(now + self.track_interval_s, self._track)


    def _finish_truth(self) -> None:
        if not self.truth.closed and self.truth.records:
            self.truth.write("end", t_s=self.ended_at if self.ended_at is not None else self.now(), transmissions=self.stats.transmissions, receptions=self.stats.receptions)
            self.truth.close()


def _round(value, digits: int = 2):
    return None if value is None else round(float(value), digits)
