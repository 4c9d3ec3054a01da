"""The vehicle daemon's configuration: one TOML file (firmware_configs/vehicles/*.toml) into frozen dataclasses.

Relative paths in the file are taken relative to the file itself, except `environment.vo_dir`, which may also be
the word "data": the ICEX20 field data folder (`onboard.default_data_dir()`: $VO_DATA_DIR, else the packaged copy).
Every problem raises `ConfigError` naming the file and the key: every number must be finite and inside a physical
range (TOML allows nan and inf; a NaN epoch or an infinite depth would only fail later, at the first send or range).

Positions are metres east (x) and north (y) in the camp's local frame; depths are metres, positive down; times in
seconds. Beacon transmit times (`[[beacon]]`, exactly one of three keys; `traveltime.py` uses them):
- `slot = N`: every instant t (POSIX seconds, UTC) with (t - epoch_s - N * slot_s) mod cycle_s == 0, on a PPS edge;
- `slot = "pps"`: any PPS edge (whole UTC second), the BeaconPing's own transmit time choosing which;
- `phases_s = [1.0, 16.0]`: every epoch_s + phase + k * cycle_s, for each phase (seconds into the cycle);
- `slots = [{from = 2020-03-10T16:00:00Z, phases_s = [1.0]}, {from = ..., slot = "pps"}, ...]`: one of the above per
  time range, each from its `from` (a TOML date-time with its offset, or the same as a string; optional on the first
  entry: from the beginning of time) until the next entry's. A beacon whose phase changed between experiments (ICEX20's
  West went from 1 s to 16 s) is one beacon with two entries.
"""

from __future__ import annotations

import datetime as dt
import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

from .errors import DaemonError

__all__ = ["ConfigError", "DaemonConfig", "ModemConfig", "EnvironmentConfig", "RangingConfig", "ScheduleConfig",
           "BeaconSpec", "BeaconTiming", "TimingRule", "PPS", "NavigationConfig", "PathsConfig", "SecurityConfig", "load_config"]

CRITERIA = ("nbc", "mbc")
DEPTH_SOURCES = ("fixed", "socket")
VELOCITY_SOURCES = ("none", "socket")
AUTHENTICATION = ("hmac", "off")
BAD_STATE = ("refuse", "previous", "config")  # onboard.daemon.state.BAD_STATE_POLICIES
MAX_DEPTH_M = 11000.0  # the deepest ocean
MAX_OFFSET_M = 1.0e6  # positions: within 1000 km of the camp (the frame is a local tangent plane)
PPS = "pps"  # `slot = "pps"`: any PPS edge, the BeaconPing's own time choosing which


class ConfigError(DaemonError):
    """The daemon's configuration file is missing, unreadable or has a bad value."""

    def __init__(self, path: str | Path, key: str, problem: str):
        super().__init__(f"{path}: {key}: {problem}")
        self.path, self.key, self.problem = str(path), key, problem


@dataclass(frozen=True)
class ModemConfig:
    device: str
    baud: int = 19200
    modem_id: int = 1
    nvram: dict = field(default_factory=dict)  # the configuration burst ($CCCFG name=value), sent in this order
    rate: int = 0  # data rate of the vehicle's own transmissions (Ack, VehicleStatus)
    topside_id: int = 16  # where Acks and VehicleStatus go


@dataclass(frozen=True)
class EnvironmentConfig:
    vo_dir: Path
    initial_set: str  # a file name in vo_dir, or a set id such as "0xf822094b"
    initial_weights: tuple = ()  # empty: all zero (the set's baseline, its mean profile)
    bottom_depth_m: float = 2680.0
    interpolation: str = "spline"
    kde_margin: float = 0.25  # accepted weights: KDE support widened by this fraction of its width on each side
    bad_state: str = "refuse"  # a saved state that fails its check: refuse to start, or start from "previous" / "config"


@dataclass(frozen=True)
class RangingConfig:
    budget_s: float = 1.0
    criterion: str = "nbc"
    max_owtt_s: float = 4.0
    range_sigma_m: float = 3.0  # 1-sigma of a ray-traced range, for navigation
    fallback_sigma_m: float = 15.0  # 1-sigma of a fallback (last link / harmonic mean) range


@dataclass(frozen=True)
class ScheduleConfig:
    cycle_s: float = 30.0
    slot_s: float = 6.0
    epoch_s: float = 0.0
    own_slot: int | None = None  # the vehicle's TDMA slot for its Acks and status; None: transmit at once
    # A BeaconPing's own transmit time must lie within this of the PPS edge chosen for it: the beacon's host stamps the
    # edge it scheduled (1 ms resolution on the wire) from a GPS-disciplined clock; more than this apart, the ping and
    # the schedule disagree on when it left, and the OWTT cannot be trusted.
    ping_tolerance_s: float = 0.1
    # Where the vehicle can be: (x_min, y_min, x_max, y_max), m east/north in the camp frame; None: anywhere. A beacon
    # outside it cannot be heard sooner than its distance to the nearest point of the area over max_sound_speed_mps.
    vehicle_area_m: tuple | None = None
    max_sound_speed_mps: float = 1600.0  # above any sea water's (about 1560 m/s at full ocean depth)


@dataclass(frozen=True)
class TimingRule:
    """From `from_s` (POSIX s, UTC; -inf: always) until the next rule, the beacon transmits at epoch_s + phase +
    k * cycle_s for each phase in `phases_s`, or, with `phases_s` None, on any PPS edge (whole UTC second)."""

    from_s: float
    phases_s: tuple | None


@dataclass(frozen=True)
class BeaconTiming:
    """When a beacon transmits (its rules, in time order) and the shortest OWTT the geometry allows from it."""

    rules: tuple  # TimingRule, from_s strictly increasing
    min_owtt_s: float = 0.0

    @classmethod
    def single_slot(cls, slot: int, schedule: ScheduleConfig, min_owtt_s: float = 0.0) -> "BeaconTiming":
        """`slot = N`: one instant per cycle, N slots into it."""
        return cls((TimingRule(-math.inf, (slot * schedule.slot_s,)),), min_owtt_s)

    @classmethod
    def any_pps_edge(cls, min_owtt_s: float = 0.0) -> "BeaconTiming":
        """`slot = "pps"` (and a beacon not in the table): the ping's own time chooses the edge."""
        return cls((TimingRule(-math.inf, None),), min_owtt_s)

    def describe(self) -> str:
        """For logs and refusal details: '1 s, 16 s of the cycle from 2020-...' or 'any PPS edge'."""
        parts = []
        for rule in self.rules:
            what = "any PPS edge" if rule.phases_s is None else ", ".join(f"{p:g} s" for p in rule.phases_s) + " into the cycle"
            since = "" if rule.from_s == -math.inf else f" from {_utc_text(rule.from_s)}"
            parts.append(what + since)
        return "; ".join(parts)


@dataclass(frozen=True)
class BeaconSpec:
    beacon_id: int
    name: str
    x_m: float
    y_m: float
    depth_m: float  # transmit element depth
    timing: BeaconTiming

    @property
    def slot(self) -> BeaconTiming:
        """The beacon's transmit timing, under the name the daemon has always passed to `owtt_from_toa`."""
        return self.timing


@dataclass(frozen=True)
class NavigationConfig:
    depth_source: str = "fixed"  # "fixed": depth_m below; "socket": {"depth_m": ...} lines on the navigation socket
    depth_m: float = 50.0
    status_interval_s: float = 60.0  # VehicleStatus through the modem, in modem (mission) time
    initial_position_m: tuple | None = None  # (x, y) m east and north of the camp; None: from the first ranges
    initial_sigma_m: float = 10.0  # 1-sigma per axis of initial_position_m
    process_noise_mps2: float = 0.01
    gate_chi2: float = 9.0
    # "socket": {"vx_mps", "vy_mps"[, "sigma_mps"][, "t_s"]} lines from the vehicle's dead reckoning (DVL/INS)
    velocity_source: str = "socket"
    velocity_sigma_mps: float = 0.05  # 1-sigma per axis of a velocity line that carries no sigma_mps
    velocity_max_skew_s: float = 5.0  # a velocity line's t_s may differ from mission time by this much
    fix_max_age_s: float = 60.0  # a position fix may be this old when it is read (a USBL fix relayed acoustically)
    origin_deg: tuple | None = None  # (lat, lon) of the camp frame's origin, for {"lat", "lon"} fixes


@dataclass(frozen=True)
class PathsConfig:
    state_dir: Path
    log_dir: Path
    key_file: Path | None = None
    socket: Path | None = None  # the local Unix socket for the autonomy software (JSON lines)
    status_socket: Path | None = None  # answers one JSON health report per connection


@dataclass(frozen=True)
class SecurityConfig:
    """Authentication of environment commands (and signing of the vehicle's Acks and VehicleStatus)."""

    authentication: str = "hmac"  # "hmac": paths.key_file is required and must be readable; "off": explicit, warned
    command_window_s: float = 600.0  # a command's issue time must be within this of the modem's clock


@dataclass(frozen=True)
class DaemonConfig:
    path: Path
    modem: ModemConfig
    environment: EnvironmentConfig
    ranging: RangingConfig
    schedule: ScheduleConfig
    beacons: tuple  # BeaconSpec, by beacon id
    navigation: NavigationConfig
    paths: PathsConfig
    security: SecurityConfig = SecurityConfig()

    def beacon(self, beacon_id: int) -> BeaconSpec | None:
        return next((b for b in self.beacons if b.beacon_id == beacon_id), None)

    def with_overrides(self, device: str | None = None, state_dir: Path | None = None, log_dir: Path | None = None,
                       socket: Path | None = None, status_socket: Path | None = None) -> "DaemonConfig":
        """The same configuration with command-line overrides applied."""
        modem = replace(self.modem, device=device) if device else self.modem
        paths = self.paths
        for name, value in (("state_dir", state_dir), ("log_dir", log_dir), ("socket", socket), ("status_socket", status_socket)):
            if value is not None:
                paths = replace(paths, **{name: Path(value)})
        return replace(self, modem=modem, paths=paths)


class _Reader:
    """Typed access to one TOML table, raising ConfigError with the dotted key."""

    def __init__(self, path: Path, table: dict, where: str):
        self.path, self.table, self.where = path, table, where

    def _key(self, name: str) -> str:
        return f"{self.where}.{name}" if self.where else name

    def fail(self, name: str, problem: str):
        raise ConfigError(self.path, self._key(name), problem)

    def get(self, name: str, kind, default=..., check=None, problem: str = ""):
        if name not in self.table:
            if default is ...:
                self.fail(name, "is required")
            return default
        value = self.table[name]
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, kind) or (kind in (int, float) and isinstance(value, bool)):
            self.fail(name, f"must be {getattr(kind, '__name__', kind)}, got {value!r}")
        if kind is float and not math.isfinite(value):
            self.fail(name, f"must be a finite number, got {value!r}")
        if check is not None and not check(value):
            self.fail(name, f"{problem}, got {value!r}")
        return value

    def sub(self, name: str, required: bool = False) -> "_Reader":
        table = self.table.get(name, None)
        if table is None:
            if required:
                self.fail(name, "table is required")
            table = {}
        if not isinstance(table, dict):
            self.fail(name, "must be a table")
        return _Reader(self.path, table, self._key(name))

    def path_value(self, name: str, default=...) -> Path | None:
        value = self.get(name, str, default)
        if value is None:
            return None
        p = Path(value).expanduser()
        return p if p.is_absolute() else (self.path.parent / p)

    def unknown(self, allowed: set) -> None:
        extra = set(self.table) - allowed
        if extra:
            self.fail(sorted(extra)[0], f"unknown key (known: {', '.join(sorted(allowed))})")


def _positive(v) -> bool:
    return v > 0


def _within(low: float, high: float, low_open: bool = True):
    """A check for a number in (low, high] (or [low, high] with low_open=False), and the problem it reports."""
    check = (lambda v: low < v <= high) if low_open else (lambda v: low <= v <= high)
    return check, f"must be in {'(' if low_open else '['}{low:g}, {high:g}]"


def _numbers(r: "_Reader", name: str, value, count: int | None, bound: float, what: str) -> tuple:
    """A list of finite numbers, each within +-bound (and `count` of them if given)."""
    if not isinstance(value, list) or (count is not None and len(value) != count) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        r.fail(name, f"must be {what}, got {value!r}")
    bad = [v for v in value if not (math.isfinite(v) and abs(v) <= bound)]
    if bad:
        r.fail(name, f"values must be finite and within +-{bound:g}, got {bad[0]!r}")
    return tuple(float(v) for v in value)


def _read_toml(path: Path, depth: int = 0) -> dict:
    """The file's tables, laid over those of its `base` file if it names one (tables merge, other values replace)."""
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(path, "(file)", "not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(path, "(file)", f"unreadable: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, "(file)", f"not valid TOML: {exc}") from None
    base = raw.pop("base", None)
    if base is None:
        return raw
    if not isinstance(base, str) or depth >= 4:
        raise ConfigError(path, "base", "must be the path of another vehicle file (at most 4 levels deep)")
    base_path = Path(base) if Path(base).is_absolute() else path.parent / base
    return _merged(_read_toml(base_path, depth + 1), raw)


def _merged(base: dict, over: dict) -> dict:
    out = dict(base)
    for key, value in over.items():
        out[key] = _merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def load_config(path: str | Path) -> DaemonConfig:
    """Read and validate a vehicle configuration file (see `_read_toml` for `base = "other.toml"`)."""
    path = Path(path)
    raw = _read_toml(path)
    top = _Reader(path, raw, "")
    top.unknown({"modem", "environment", "ranging", "schedule", "beacon", "navigation", "paths", "security"})
    schedule = _schedule(top.sub("schedule"))  # the beacons' slots and phases are counted in its cycle
    config = DaemonConfig(
        path=path,
        modem=_modem(top.sub("modem", required=True)),
        environment=_environment(top.sub("environment", required=True)),
        ranging=_ranging(top.sub("ranging")),
        schedule=schedule,
        beacons=_beacons(path, raw.get("beacon", []), schedule),
        navigation=_navigation(top.sub("navigation")),
        paths=_paths(top.sub("paths", required=True)),
        security=_security(top.sub("security")),
    )
    _check_across_tables(config)
    return config


def _check_across_tables(config: DaemonConfig) -> None:
    """What no single table can check: depths above the bottom, a key file when authentication is on (with it off, a
    key file a base file names is ignored, and the daemon's start warning says so)."""
    bottom = config.environment.bottom_depth_m
    for i, beacon in enumerate(config.beacons):
        if beacon.depth_m > bottom:
            raise ConfigError(config.path, f"beacon[{i}].depth_m", f"{beacon.depth_m:g} m is below the bottom"
                                                                  f" (environment.bottom_depth_m = {bottom:g} m)")
    if config.navigation.depth_m > bottom:
        raise ConfigError(config.path, "navigation.depth_m", f"{config.navigation.depth_m:g} m is below the bottom"
                                                             f" (environment.bottom_depth_m = {bottom:g} m)")
    if config.security.authentication == "hmac" and config.paths.key_file is None:
        raise ConfigError(config.path, "paths.key_file", 'is required while security.authentication = "hmac" (the'
                                                         ' default); set authentication = "off" to run without one')


def _modem(r: _Reader) -> ModemConfig:
    r.unknown({"device", "baud", "modem_id", "nvram", "rate", "topside_id"})
    nvram = r.get("nvram", dict, {})
    for name, value in nvram.items():
        if not isinstance(value, (int, str)) or isinstance(value, bool):
            r.fail(f"nvram.{name}", f"must be an integer or a string, got {value!r}")
    return ModemConfig(
        device=r.get("device", str),
        baud=r.get("baud", int, 19200, lambda v: v in (2400, 4800, 9600, 19200, 38400, 57600, 115200), "must be a standard baud rate"),
        modem_id=r.get("modem_id", int, 1, lambda v: 0 <= v <= 127, "must be 0..127"),
        nvram={k: str(v) for k, v in nvram.items()},
        rate=r.get("rate", int, 0, lambda v: 0 <= v <= 6, "must be a Micro-Modem rate 0..6"),
        topside_id=r.get("topside_id", int, 16, lambda v: 0 <= v <= 127, "must be 0..127"),
    )


def _environment(r: _Reader) -> EnvironmentConfig:
    r.unknown({"vo_dir", "initial_set", "initial_weights", "bottom_depth_m", "interpolation", "kde_margin", "bad_state"})
    vo_dir_text = r.get("vo_dir", str)
    if vo_dir_text == "data":
        from ..fielddata import default_data_dir

        vo_dir = default_data_dir()
    else:
        vo_dir = r.path_value("vo_dir")
    # Finite here; inside the set's KDE support is checked when the set is loaded (the daemon's start).
    weights = _numbers(r, "initial_weights", r.get("initial_weights", list, []), None, 1000.0, "a list of numbers (m/s)")
    return EnvironmentConfig(
        vo_dir=vo_dir,
        initial_set=r.get("initial_set", str),
        initial_weights=weights,
        bottom_depth_m=r.get("bottom_depth_m", float, 2680.0, *_within(0.0, MAX_DEPTH_M)),
        interpolation=r.get("interpolation", str, "spline", lambda v: v in ("linear", "pchip", "spline"), "must be linear, pchip or spline"),
        kde_margin=r.get("kde_margin", float, 0.25, lambda v: 0 <= v <= 10, "must be 0..10"),
        bad_state=r.get("bad_state", str, "refuse", lambda v: v in BAD_STATE, f"must be one of {BAD_STATE}"),
    )


def _ranging(r: _Reader) -> RangingConfig:
    r.unknown({"budget_s", "criterion", "max_owtt_s", "range_sigma_m", "fallback_sigma_m"})
    return RangingConfig(
        budget_s=r.get("budget_s", float, 1.0, lambda v: 0 < v <= 60, "must be in (0, 60] s"),
        criterion=r.get("criterion", str, "nbc", lambda v: v in CRITERIA, f"must be one of {CRITERIA}"),
        max_owtt_s=r.get("max_owtt_s", float, 4.0, *_within(0.0, 60.0)),
        range_sigma_m=r.get("range_sigma_m", float, 3.0, *_within(0.0, 1000.0)),
        fallback_sigma_m=r.get("fallback_sigma_m", float, 15.0, *_within(0.0, 10000.0)),
    )


def _schedule(r: _Reader) -> ScheduleConfig:
    r.unknown({"cycle_s", "slot_s", "epoch_s", "own_slot", "ping_tolerance_s", "vehicle_area_m", "max_sound_speed_mps"})
    area = r.get("vehicle_area_m", list, None)
    if area is not None:
        area = _numbers(r, "vehicle_area_m", area, 4, MAX_OFFSET_M, "[x_min_m, y_min_m, x_max_m, y_max_m]")
        if not (area[0] < area[2] and area[1] < area[3]):
            r.fail("vehicle_area_m", f"must have x_min < x_max and y_min < y_max, got {list(area)!r}")
    s = ScheduleConfig(
        cycle_s=r.get("cycle_s", float, 30.0, *_within(0.0, 3600.0)),
        slot_s=r.get("slot_s", float, 6.0, _positive, "must be > 0 s"),
        epoch_s=r.get("epoch_s", float, 0.0, *_within(-1e10, 1e10, low_open=False)),
        own_slot=r.get("own_slot", int, None, lambda v: v >= 0, "must be >= 0"),
        ping_tolerance_s=r.get("ping_tolerance_s", float, 0.1, *_within(0.0, 0.5)),  # 0.5: beyond, edges are ambiguous
        vehicle_area_m=area,
        max_sound_speed_mps=r.get("max_sound_speed_mps", float, 1600.0, *_within(1400.0, 2000.0)),
    )
    if s.slot_s > s.cycle_s:
        r.fail("slot_s", f"must not exceed cycle_s ({s.cycle_s} s)")
    if s.own_slot is not None and (s.own_slot + 1) * s.slot_s > s.cycle_s:
        r.fail("own_slot", f"slot {s.own_slot} does not fit a {s.cycle_s:g} s cycle of {s.slot_s:g} s slots")
    return s


def _beacons(path: Path, raw, schedule: ScheduleConfig) -> tuple:
    if not isinstance(raw, list) or not raw:
        raise ConfigError(path, "beacon", "at least one [[beacon]] table is required")
    beacons, seen = [], set()
    for i, table in enumerate(raw):
        if not isinstance(table, dict):
            raise ConfigError(path, f"beacon[{i}]", "must be a table")
        r = _Reader(path, table, f"beacon[{i}]")
        r.unknown({"id", "name", "position", "depth_m", "slot", "phases_s", "slots"})
        position = _numbers(r, "position", r.get("position", list), 2, MAX_OFFSET_M, "[x_m, y_m]")
        b = BeaconSpec(
            beacon_id=r.get("id", int, ..., lambda v: 0 <= v <= 127, "must be 0..127"),
            name=r.get("name", str, f"beacon{i}"),
            x_m=position[0], y_m=position[1],
            depth_m=r.get("depth_m", float, ..., *_within(0.0, MAX_DEPTH_M, low_open=False)),
            timing=BeaconTiming(_timing_rules(r, schedule), _min_owtt_s(position, schedule)),
        )
        if b.beacon_id in seen:
            r.fail("id", f"beacon id {b.beacon_id} appears twice")
        seen.add(b.beacon_id)
        beacons.append(b)
    return tuple(beacons)


def _min_owtt_s(position: tuple, schedule: ScheduleConfig) -> float:
    """The shortest travel time from a beacon at `position` to anywhere in the vehicle's area: the horizontal distance
    to the area's nearest point (0 inside it) at the fastest sound speed (a lower bound: the slant range is longer)."""
    if schedule.vehicle_area_m is None:
        return 0.0
    x_min, y_min, x_max, y_max = schedule.vehicle_area_m
    dx = max(x_min - position[0], 0.0, position[0] - x_max)
    dy = max(y_min - position[1], 0.0, position[1] - y_max)
    return math.hypot(dx, dy) / schedule.max_sound_speed_mps


_TIMING_KEYS = ("slot", "phases_s", "slots")


def _timing_rules(r: _Reader, schedule: ScheduleConfig) -> tuple:
    """The beacon's `slot`, `phases_s` or `slots` (exactly one of them) as timing rules in time order."""
    given = [k for k in _TIMING_KEYS if k in r.table]
    if len(given) != 1:
        r.fail(given[1] if given else "slot", "give exactly one of slot, phases_s or slots" if given else
               "is required (or phases_s, or slots per time range)")
    if given[0] != "slots":
        return (TimingRule(-math.inf, _phases(r, schedule)),)
    entries = r.get("slots", list, ..., lambda v: len(v) > 0, "must be a non-empty list of tables")
    rules = []
    for j, entry in enumerate(entries):
        if not isinstance(entry, dict):
            r.fail(f"slots[{j}]", f"must be a table such as {{from = 2020-03-10T16:00:00Z, slot = 1}}, got {entry!r}")
        e = _Reader(r.path, entry, r._key(f"slots[{j}]"))
        e.unknown({"from", "slot", "phases_s"})
        if ("slot" in entry) == ("phases_s" in entry):
            e.fail("slot", "give exactly one of slot or phases_s")
        from_s = _utc_seconds(e, "from", required=j > 0)
        if rules and from_s <= rules[-1].from_s:
            e.fail("from", f"must be after the previous entry's ({_utc_text(rules[-1].from_s)})")
        rules.append(TimingRule(from_s, _phases(e, schedule)))
    return tuple(rules)


def _phases(r: _Reader, schedule: ScheduleConfig) -> tuple | None:
    """`slot = N` or `slot = "pps"` or `phases_s = [...]` in this table: the phases in the cycle (None: any PPS edge)."""
    if "slot" in r.table:
        slot = r.table["slot"]
        if slot == PPS:
            return None
        if isinstance(slot, str):
            r.fail("slot", f'must be a slot number >= 0 or "{PPS}", got {slot!r}')
        slot = r.get("slot", int, ..., lambda v: v >= 0, f'must be a slot number >= 0 or "{PPS}"')
        if slot * schedule.slot_s >= schedule.cycle_s:
            r.fail("slot", f"slot {slot} starts at {slot * schedule.slot_s:g} s, beyond the {schedule.cycle_s:g} s cycle")
        return (slot * schedule.slot_s,)
    phases = _numbers(r, "phases_s", r.get("phases_s", list), None, schedule.cycle_s, "a list of seconds into the cycle")
    if not phases or len(set(phases)) != len(phases) or not all(0.0 <= p < schedule.cycle_s for p in phases):
        r.fail("phases_s", f"must be distinct seconds in [0, {schedule.cycle_s:g}) (the cycle), got {list(phases)!r}")
    return tuple(sorted(phases))


def _utc_seconds(r: _Reader, name: str, required: bool) -> float:
    """A TOML offset date-time (or an ISO 8601 string with its offset, e.g. "2020-03-10T16:00:00Z") as POSIX seconds."""
    if name not in r.table:
        if required:
            r.fail(name, "is required on every entry but the first")
        return -math.inf
    value = r.table[name]
    if isinstance(value, str):
        try:
            value = dt.datetime.fromisoformat(value.replace("Z", "+00:00"))
        except ValueError:
            r.fail(name, f"must be a UTC date-time such as 2020-03-10T16:00:00Z, got {value!r}")
    if not isinstance(value, dt.datetime) or value.tzinfo is None:
        r.fail(name, f"must be a date-time with its UTC offset (e.g. 2020-03-10T16:00:00Z), got {value!r}")
    return value.timestamp()


def _utc_text(t_s: float) -> str:
    return dt.datetime.fromtimestamp(t_s, dt.timezone.utc).isoformat().replace("+00:00", "Z")


def _navigation(r: _Reader) -> NavigationConfig:
    r.unknown({"depth_source", "depth_m", "status_interval_s", "initial_position", "initial_sigma_m", "process_noise_mps2", "gate_chi2",
               "velocity_source", "velocity_sigma_mps", "velocity_max_skew_s", "fix_max_age_s", "origin"})
    initial = r.get("initial_position", list, None)
    if initial is not None:
        initial = _numbers(r, "initial_position", initial, 2, MAX_OFFSET_M, "[x_m, y_m]")
    origin = r.get("origin", list, None)
    if origin is not None:
        origin = _numbers(r, "origin", origin, 2, 180.0, "[lat, lon] in degrees")
        if abs(origin[0]) > 89.0:
            r.fail("origin", f"latitude {origin[0]:g} is too near a pole for a local tangent plane")
    return NavigationConfig(
        depth_source=r.get("depth_source", str, "fixed", lambda v: v in DEPTH_SOURCES, f"must be one of {DEPTH_SOURCES}"),
        depth_m=r.get("depth_m", float, 50.0, *_within(0.0, MAX_DEPTH_M, low_open=False)),
        status_interval_s=r.get("status_interval_s", float, 60.0, *_within(0.0, 86400.0)),
        initial_position_m=initial,
        initial_sigma_m=r.get("initial_sigma_m", float, 10.0, *_within(0.0, 1e5)),
        process_noise_mps2=r.get("process_noise_mps2", float, 0.01, *_within(0.0, 10.0)),
        gate_chi2=r.get("gate_chi2", float, 9.0, *_within(0.0, 1e4)),
        velocity_source=r.get("velocity_source", str, "socket", lambda v: v in VELOCITY_SOURCES,
                              f"must be one of {VELOCITY_SOURCES}"),
        velocity_sigma_mps=r.get("velocity_sigma_mps", float, 0.05, *_within(0.0, 10.0)),
        velocity_max_skew_s=r.get("velocity_max_skew_s", float, 5.0, *_within(0.0, 3600.0)),
        fix_max_age_s=r.get("fix_max_age_s", float, 60.0, *_within(0.0, 3600.0)),
        origin_deg=origin,
    )


def _paths(r: _Reader) -> PathsConfig:
    r.unknown({"state_dir", "log_dir", "key_file", "socket", "status_socket"})
    return PathsConfig(
        state_dir=r.path_value("state_dir"),
        log_dir=r.path_value("log_dir"),
        key_file=r.path_value("key_file", None),
        socket=r.path_value("socket", None),
        status_socket=r.path_value("status_socket", None),
    )


def _security(r: _Reader) -> SecurityConfig:
    r.unknown({"authentication", "command_window_s"})
    return SecurityConfig(
        authentication=r.get("authentication", str, "hmac", lambda v: v in AUTHENTICATION,
                             f"must be one of {AUTHENTICATION}"),
        # Under half a day: the wire carries the time of day, resolved to the day nearest the vehicle's clock.
        command_window_s=r.get("command_window_s", float, 600.0, *_within(0.0, 43200.0)),
    )
