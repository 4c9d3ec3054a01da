"""The vehicle's logic, sans I/O: a beacon's reception -> OWTT -> seed -> range request -> navigation update.

One `VehiclePipeline` holds the navigator and the depth in use, and turns what the modem and the navigation socket
deliver into what the daemon records, sends and broadcasts. It reads no clock, opens no port and writes no log:
`app.py` feeds it and does the I/O, and `vo log replay` (logreplay.py) feeds it the logged inputs, so a replay
navigates exactly as the daemon did, by construction.

Steps, each a method returning a plain value:
- `travel_time(ping)`: the OWTT from the TOA and the beacon's schedule (`traveltime.py`), or a `Refused`;
- `measure(...)`: the seed q-hat (the horizontal range from the predicted position; OWTT x the harmonic-mean
  speed before the filter has a position) and its 1-sigma along the line of sight, as a `RangeRequest` for the ranger
  and the `owtt` record's fields;
- `navigate(record, inputs)`: the range into the filter with its sigma (the configured one, widened by the
  bounce-class ambiguity the seed leaves; the fallback sigma for a fallback), as a `NavStep`;
- `velocity(message, now)`, `fix(message, now)`, `depth(message)`: navigation-socket lines, checked, then used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..ocean import VirtualOcean
from .config import DaemonConfig
from .navigation import FixUpdate, NavEstimate, Navigator, NavigatorConfig
from .ranging import RangeRecord, RangeRequest
from .traveltime import TravelTime, TravelTimeRefused, owtt_from_toa

__all__ = ["VehiclePipeline", "BeaconReception", "Refused", "Measured", "NavStep", "SocketLineRefused",
           "navigator_config", "finite_number"]

# Before the filter has a position, the seed is OWTT x the harmonic-mean speed, which the group velocity of a
# bounce class differs from by up to about half a percent at ICEX20's ranges: that is its 1-sigma.
UNINITIALISED_SEED_SIGMA_FRACTION = 0.005
EARTH_RADIUS_M = 6_371_000.0  # spherical Earth: a local tangent plane within the network's few km


def navigator_config(config: DaemonConfig) -> NavigatorConfig:
    """The filter's settings from the vehicle file (the one place the names are translated)."""
    nav = config.navigation
    return NavigatorConfig(accel_psd_m2ps3=nav.process_noise_mps2, gate_chi2=nav.gate_chi2)


def finite_number(value) -> float | None:
    """A JSON number as a finite float, else None. JSON true/false arrive as bool, a subclass of int (`true` is no
    depth of 1 m), and a JSON integer may have hundreds of digits: float() of it overflows rather than giving inf."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


@dataclass(frozen=True)
class BeaconReception:
    """One BeaconPing as the modem delivered it: who, the cycle's TOA (modem UTC, s), its clock, the payload."""

    beacon_id: int
    toa_utc_s: float | None
    synced: bool
    unsynced_reason: str | None  # "no_cacst", "clock_not_pps", ... (events.Reception)
    payload: dict  # the BeaconPing's values: x, y, depth (the beacon's own word), time (its transmit time)


@dataclass(frozen=True)
class Refused:
    """A reception that gives no range: `counter` is the daemon counter it counts in, `reason` its refusal key."""

    beacon_id: int
    counter: str  # "owtt_unsynced" or "owtt_refused"
    reason: str
    detail: str = ""


@dataclass(frozen=True)
class Measured:
    """An OWTT ready for the ranger: the request, and the fields of its `owtt` record (the inputs a replay needs)."""

    request: RangeRequest
    inputs: dict


@dataclass(frozen=True)
class NavStep:
    """A range through the filter: what happened (`outcome`, the daemon counter it counts in), the sigma it was
    given, and the estimate after it (None before the filter has a position)."""

    outcome: str
    counter: str  # "nav_updates", "nav_gated" or "nav_unused"
    sigma_m: float
    estimate: NavEstimate | None


@dataclass(frozen=True)
class SocketLineRefused:
    """A navigation-socket line that was not used, and why."""

    kind: str  # "velocity", "fix" or "depth"
    problem: str


class VehiclePipeline:
    def __init__(self, config: DaemonConfig):
        self.config = config
        self.nav = Navigator(navigator_config(config))
        self.depth_m = config.navigation.depth_m

    # -- a beacon's reception to a range request

    def travel_time(self, ping: BeaconReception) -> tuple[TravelTime, float, float, float] | Refused:
        """(OWTT, beacon x, y, depth) of a reception, or why there is none."""
        if ping.unsynced_reason == "no_cacst":  # lost or timed out: no clock status was heard, so not "unsynced"
            return Refused(ping.beacon_id, "owtt_refused", "no_cacst", "the reception's $CACST never came")
        if not ping.synced or ping.toa_utc_s is None:
            return Refused(ping.beacon_id, "owtt_unsynced", "unsynced", ping.unsynced_reason or "no TOA")
        table = self.config.beacon(ping.beacon_id)
        # The payload is the beacon's own word on where it is; the table is the fallback.
        x = ping.payload.get("x", table.x_m if table else None)
        y = ping.payload.get("y", table.y_m if table else None)
        depth = ping.payload.get("depth", table.depth_m if table else None)
        travel = owtt_from_toa(ping.toa_utc_s, table.timing if table else None, self.config.schedule,
                               ping.payload.get("time"), self.config.ranging.max_owtt_s)
        if isinstance(travel, TravelTimeRefused):
            return Refused(ping.beacon_id, "owtt_refused", travel.reason, travel.detail)
        if x is None or y is None or depth is None:
            return Refused(ping.beacon_id, "owtt_refused", "unknown_beacon", "no position in the ping or the table")
        return travel, float(x), float(y), float(depth)

    def measure(self, beacon_id: int, toa_utc_s: float, owtt_s: float, tx_utc_s: float, x_m: float, y_m: float,
                source_depth_m: float, receiver_depth_m: float, ocean: VirtualOcean) -> Measured:
        """The range request of one OWTT, seeded from the filter's prediction at the TOA."""
        seed_m, seed_sigma_m = self.seed(x_m, y_m, owtt_s, source_depth_m, receiver_depth_m, toa_utc_s, ocean)
        request = RangeRequest(beacon_id=beacon_id, source_depth_m=source_depth_m, receiver_depth_m=receiver_depth_m,
                               owtt_s=owtt_s, ocean=ocean, seed_range_m=seed_m, toa_time_s=toa_utc_s,
                               seed_sigma_m=seed_sigma_m)
        inputs = {"beacon": beacon_id, "t_s": toa_utc_s, "owtt_s": owtt_s, "tx_utc_s": tx_utc_s, "beacon_x_m": x_m,
                  "beacon_y_m": y_m, "source_depth_m": source_depth_m, "receiver_depth_m": receiver_depth_m,
                  "seed_range_m": seed_m, "seed_sigma_m": seed_sigma_m, "profile_hash": ocean.profile_hash}
        return Measured(request, inputs)

    def on_reception(self, ping: BeaconReception, ocean: VirtualOcean) -> Measured | Refused:
        timed = self.travel_time(ping)
        if isinstance(timed, Refused):
            return timed
        travel, x_m, y_m, depth_m = timed
        return self.measure(ping.beacon_id, ping.toa_utc_s, travel.owtt_s, travel.transmit_time_s, x_m, y_m, depth_m,
                            self.depth_m, ocean)

    def seed(self, x_m: float, y_m: float, owtt_s: float, source_depth_m: float, receiver_depth_m: float,
             t_s: float, ocean: VirtualOcean) -> tuple[float, float]:
        """(q-hat, its 1-sigma) in m: see the module docstring."""
        if self.nav.initialised:
            estimate = self.nav.estimate(t_s)
            return max(1.0, estimate.range_to((x_m, y_m))), estimate.range_sigma_to((x_m, y_m))
        seed_m = max(1.0, owtt_s * ocean.harmonic_mean_speed(source_depth_m, receiver_depth_m))
        return seed_m, seed_m * UNINITIALISED_SEED_SIGMA_FRACTION

    # -- a range to the filter

    def range_sigma(self, record: RangeRecord) -> float:
        """The range's 1-sigma for the filter: the fallback's, or the ray-traced one widened by the ambiguity of its
        bounce class (a range whose class the seed cannot tell weighs little, so a wrong seed cannot lock itself in)."""
        ranging = self.config.ranging
        if record.fallback:
            return ranging.fallback_sigma_m
        return math.hypot(ranging.range_sigma_m, record.ambiguity_m)

    def navigate(self, record: RangeRecord, inputs: dict) -> NavStep:
        sigma_m = self.range_sigma(record)
        used = self.nav.update_range(inputs["t_s"], (inputs["beacon_x_m"], inputs["beacon_y_m"]), record.range_m, sigma_m,
                                     beacon_id=inputs["beacon"])
        outcome = self.nav.last_update.outcome if self.nav.last_update else "invalid"
        # Used (fused or part of a fix), refused by the gate, or not used for another reason (waiting for the
        # first fix, stale, invalid): the navigator's own counters break the last down.
        counter = "nav_updates" if used else "nav_gated" if outcome == "gated" else "nav_unused"
        estimate = self.nav.estimate(inputs["t_s"]) if self.nav.initialised else None
        return NavStep(outcome, counter, sigma_m, estimate)

    def start_at(self, t_s: float) -> dict | None:
        """The configured start position (a GPS fix before the dive), once, when the mission time is first known;
        returns the `nav_initialised` event's fields, or None."""
        cfg = self.config.navigation
        if cfg.initial_position_m is None or self.nav.initialised:
            return None
        x_m, y_m = cfg.initial_position_m
        self.nav.initialize(t_s, x_m, y_m, cfg.initial_sigma_m)
        return {"t_s": t_s, "x_m": x_m, "y_m": y_m, "sigma_m": cfg.initial_sigma_m}

    # -- navigation-socket lines

    def depth(self, message: dict) -> SocketLineRefused | None:
        """`{"depth_m": ...}`, used when the vehicle file says depth_source = "socket"; 0 m to the bottom."""
        depth_m = finite_number(message.get("depth_m"))
        bottom = self.config.environment.bottom_depth_m
        if depth_m is None or not 0 <= depth_m <= bottom:
            return SocketLineRefused("depth", f"depth_m must be a number in 0..{bottom:g} m, got {message.get('depth_m')!r}"[:200])
        self.depth_m = depth_m
        return None

    def velocity(self, message: dict, now_s: float | None, read_gap_s: float = 0.0) -> dict | SocketLineRefused:
        """A dead-reckoning velocity line `{"t_s", "vx_mps", "vy_mps"[, "sigma_mps"]}`: checked against the mission
        time `now_s` at which it was read, then fused; returns the values to record, or the refusal. `read_gap_s`:
        how long the socket went unread before (see `_line_problem`)."""
        cfg = self.config.navigation
        raw = {"t_s": message.get("t_s", now_s), "vx_mps": message.get("vx_mps"), "vy_mps": message.get("vy_mps"),
               "sigma_mps": message.get("sigma_mps", cfg.velocity_sigma_mps)}
        problem = self._line_problem(raw, now_s, cfg.velocity_max_skew_s, read_gap_s)
        values = {name: finite_number(value) for name, value in raw.items()}
        if problem is None and not values["sigma_mps"] > 0:
            problem = f"sigma_mps must be > 0, got {values['sigma_mps']!r}"
        if problem is not None:
            return SocketLineRefused("velocity", problem)
        if not self.nav.update_velocity(values["t_s"], values["vx_mps"], values["vy_mps"], values["sigma_mps"]):
            return SocketLineRefused("velocity", "out of time order (older than the previous velocity or than the filter)")
        return values

    def fix(self, message: dict, now_s: float | None, read_gap_s: float = 0.0) -> tuple[dict, FixUpdate] | SocketLineRefused:
        """A position fix `{"t_s", "x_m", "y_m", "sigma_m"}` (camp frame) or `{"t_s", "lat", "lon", "sigma_m"}`
        (degrees, converted about `[navigation] origin`): a GPS fix at the surface, a USBL fix relayed from topside,
        a buoy's own GPS. Returns the values to record (always in the camp frame) and what the filter did."""
        raw = {"t_s": message.get("t_s", now_s), "sigma_m": message.get("sigma_m")}
        if "lat" in message or "lon" in message:
            converted = self._camp_frame(message.get("lat"), message.get("lon"))
            if isinstance(converted, SocketLineRefused):
                return converted
            raw["x_m"], raw["y_m"] = converted
        else:
            raw["x_m"], raw["y_m"] = message.get("x_m"), message.get("y_m")
        problem = self._line_problem(raw, now_s, self.config.navigation.fix_max_age_s, read_gap_s)
        values = {name: finite_number(value) for name, value in raw.items()}
        if problem is None and not values["sigma_m"] > 0:
            problem = f"sigma_m must be > 0, got {values['sigma_m']!r}"
        if problem is None and max(abs(values["x_m"]), abs(values["y_m"])) > 1.0e6:
            problem = f"position ({values['x_m']:.0f}, {values['y_m']:.0f}) m is more than 1000 km from the camp"
        if problem is not None:
            return SocketLineRefused("fix", problem)
        update = self.nav.update_fix(values["t_s"], values["x_m"], values["y_m"], values["sigma_m"])
        if update.outcome == "refused":
            return SocketLineRefused("fix", update.reason)
        return values, update

    def _camp_frame(self, lat, lon) -> tuple[float, float] | SocketLineRefused:
        origin = self.config.navigation.origin_deg
        lat_deg, lon_deg = finite_number(lat), finite_number(lon)
        if origin is None:
            return SocketLineRefused("fix", "a lat/lon fix needs [navigation] origin = [lat, lon] in the vehicle file")
        if lat_deg is None or lon_deg is None or not (-90 <= lat_deg <= 90 and -180 <= lon_deg <= 180):
            return SocketLineRefused("fix", f"lat and lon must be degrees, got {lat!r}, {lon!r}"[:200])
        lat0, lon0 = origin
        x_m = math.radians(lon_deg - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
        y_m = math.radians(lat_deg - lat0) * EARTH_RADIUS_M
        return x_m, y_m

    @staticmethod
    def _line_problem(raw: dict, now_s: float | None, max_skew_s: float, read_gap_s: float) -> str | None:
        """Why a socket line's values cannot be used, or None. Its time may lead the mission time by `max_skew_s`
        and trail it by that plus `read_gap_s`: a line that waited in the socket while the daemon was starved or
        stopped is late through no fault of its sender (a burst must not cost the dead reckoning)."""
        if now_s is None:
            return "mission time is not known yet (no modem clock)"
        for name, value in raw.items():
            if finite_number(value) is None:
                return f"{name} must be a finite number, got {value!r}"[:200]
        skew = finite_number(raw["t_s"]) - now_s
        if skew > max_skew_s or skew < -(max_skew_s + read_gap_s):
            late = f" + {read_gap_s:.1f} s unread" if read_gap_s >= 0.05 else ""
            return f"t_s {raw['t_s']:.3f} is {skew:+.1f} s from mission time (max {max_skew_s:g} s{late})"
        return None
