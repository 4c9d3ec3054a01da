"""The vehicle daemon's configuration: one TOML file (firmware_configs/vehicles/*.toml) into frozen dataclasses.

Relative paths in the file are taken relative to the file itself, except `environment.vo_dir`, which may also be
the word "data": the ICEX20 field data folder (`onboard.default_data_dir()`: $VO_DATA_DIR, else the packaged copy).
Every problem raises `ConfigError` naming the file and the key: every number must be finite and inside a physical
range (TOML allows nan and inf; a NaN epoch or an infinite depth would only fail later, at the first send or range).

Positions are metres east (x) and north (y) in the camp's local frame; depths are metres, positive down; times in
seconds. Beacon slot times: beacon b transmits at every instant t (POSIX seconds, UTC) with
(t - epoch_s - slot_b * slot_s) mod cycle_s == 0, on a PPS edge.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

from ..acoustics.errors import AcousticsError

__all__ = ["ConfigError", "DaemonConfig", "ModemConfig", "EnvironmentConfig", "RangingConfig", "ScheduleConfig",
           "BeaconSpec", "NavigationConfig", "PathsConfig", "SecurityConfig", "load_config"]

CRITERIA = ("nbc", "mbc")
DEPTH_SOURCES = ("fixed", "socket")
VELOCITY_SOURCES = ("none", "socket")
AUTHENTICATION = ("hmac", "off")
BAD_STATE = ("refuse", "previous", "config")  # onboard.daemon.state.BAD_STATE_POLICIES
MAX_DEPTH_M = 11000.0  # the deepest ocean
MAX_OFFSET_M = 1.0e6  # positions: within 1000 km of the camp (the frame is a local tangent plane)


class ConfigError(AcousticsError):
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


@dataclass(frozen=True)
class BeaconSpec:
    beacon_id: int
    name: str
    x_m: float
    y_m: float
    depth_m: float  # transmit element depth
    slot: int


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
    config = DaemonConfig(
        path=path,
        modem=_modem(top.sub("modem", required=True)),
        environment=_environment(top.sub("environment", required=True)),
        ranging=_ranging(top.sub("ranging")),
        schedule=_schedule(top.sub("schedule")),
        beacons=_beacons(path, raw.get("beacon", [])),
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
    r.unknown({"cycle_s", "slot_s", "epoch_s", "own_slot"})
    s = ScheduleConfig(
        cycle_s=r.get("cycle_s", float, 30.0, *_within(0.0, 3600.0)),
        slot_s=r.get("slot_s", float, 6.0, _positive, "must be > 0 s"),
        epoch_s=r.get("epoch_s", float, 0.0, *_within(-1e10, 1e10, low_open=False)),
        own_slot=r.get("own_slot", int, None, lambda v: v >= 0, "must be >= 0"),
    )
    if s.slot_s > s.cycle_s:
        r.fail("slot_s", f"must not exceed cycle_s ({s.cycle_s} s)")
    if s.own_slot is not None and (s.own_slot + 1) * s.slot_s > s.cycle_s:
        r.fail("own_slot", f"slot {s.own_slot} does not fit a {s.cycle_s:g} s cycle of {s.slot_s:g} s slots")
    return s


def _beacons(path: Path, raw) -> tuple:
    if not isinstance(raw, list) or not raw:
        raise ConfigError(path, "beacon", "at least one [[beacon]] table is required")
    beacons, seen = [], set()
    for i, table in enumerate(raw):
        r = _Reader(path, table, f"beacon[{i}]")
        r.unknown({"id", "name", "position", "depth_m", "slot"})
        position = _numbers(r, "position", r.get("position", list), 2, MAX_OFFSET_M, "[x_m, y_m]")
        b = BeaconSpec(
            beacon_id=r.get("id", int, ..., lambda v: 0 <= v <= 127, "must be 0..127"),
            name=r.get("name", str, f"beacon{i}"),
            x_m=position[0], y_m=position[1],
            depth_m=r.get("depth_m", float, ..., *_within(0.0, MAX_DEPTH_M, low_open=False)),
            slot=r.get("slot", int, ..., lambda v: v >= 0, "must be >= 0"),
        )
        if b.beacon_id in seen:
            r.fail("id", f"beacon id {b.beacon_id} appears twice")
        seen.add(b.beacon_id)
        beacons.append(b)
    return tuple(beacons)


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
