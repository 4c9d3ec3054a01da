"""Scenario and modem configuration files (TOML, in firmware_configs/), loaded into frozen dataclasses."""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from onboard import icex20

from .deadreckoning import DeadReckoningSpec
from .errors import ScenarioError
from .nvram import load_mm2_names
from .twinspec import TwinSpec, parse_twin_spec

ROLES = ("beacon", "vehicle", "camp", "listener", "transponder")


@dataclass(frozen=True)
class RateSpec:
    rate: int
    frame_bytes: int
    max_frames: int
    bps: float
    snr50_db: float


@dataclass(frozen=True)
class ModemSpec:
    revision: str
    nvram: dict
    rates: dict  # rate -> RateSpec
    probe_s: float
    mini_packet_s: float
    frame_success_width_db: float
    command_time_s: float
    command_queue: int
    clock_query_latency_s: float
    mini_snr50_db: float = -3.0  # an FSK mini-packet (cycle init, ping, ack) decodes half the time at this SNR
    header_snr50_db: float = 0.0  # a PSK packet's header
    boot_s: float = 2.0  # from a reboot to the banner
    fsk_gap_s: float = 0.1  # rate 0: cycle-init end to data start, at least
    fsk_data_timeout_s: float = 3.0  # rate 0: a receiver waits this long after a cycle init for its data
    mm2: tuple = ()  # nvram.Mm2Name: the MM2 dotted names

    def packet_duration_s(self, rate: int, num_bytes: int) -> float:
        return self.probe_s + 8.0 * num_bytes / self.rates[rate].bps


@dataclass(frozen=True)
class ClockSpec:
    pps: bool = True  # disciplined to an external PPS (GPS/CSAC): modem clock = true time
    offset_s: float = 0.0  # initial clock error (before any set)
    drift_ppm: float = 0.0  # drift while not disciplined


@dataclass(frozen=True)
class NodeSpec:
    name: str
    modem_id: int
    role: str
    tx_depth_m: float
    rx_depth_m: float
    track_t_s: tuple  # track times relative to the scenario start (one point for a fixed node)
    track_x_m: tuple
    track_y_m: tuple
    track_repeat: bool
    slot: int | None
    clock: ClockSpec
    nvram: dict = field(default_factory=dict)  # overrides of the modem defaults
    transponder_channel: int | None = None  # 1-4 (A-D): answers $CCPDT interrogations on that channel
    dead_reckoning: DeadReckoningSpec | None = None  # a moving node's velocity sensor ([node.dead_reckoning])

    def position(self, t_s: float) -> tuple[float, float]:
        """(x, y) in the camp frame at `t_s` seconds after the scenario start (linear between track points)."""
        times = self.track_t_s
        if len(times) == 1:
            return self.track_x_m[0], self.track_y_m[0]
        if self.track_repeat:
            t_s = times[0] + (t_s - times[0]) % (times[-1] - times[0])
        x = float(np.interp(t_s, times, self.track_x_m))
        y = float(np.interp(t_s, times, self.track_y_m))
        return x, y


@dataclass(frozen=True)
class ChannelSpec:
    """The acoustic channel (see channel.py, fading.py, receiver.py). Levels in dB: source re 1 uPa at 1 m, noise
    spectrum re 1 uPa^2/Hz at `frequency_hz`. The defaults are a steady channel: no noise wander, bursts or fading."""

    frequency_hz: float = 10_000.0  # carrier (reported in $CACST/$CAXST)
    bandwidth_hz: float = 5_000.0
    source_level_db: float = 185.0
    noise_spectrum_level_db: float = 50.0
    noise_slope_db_per_decade: float = 0.0  # spectrum slope across the band
    noise_sigma_db: float = 0.0  # slow log-normal wander of the noise
    noise_correlation_s: float = 600.0
    burst_rate_per_h: float = 0.0  # noise bursts (ice cracking) per hour at each receiver
    burst_duration_s: float = 2.0  # mean burst length
    burst_level_db: float = 10.0  # mean burst level above the background
    fading_sigma_db: float = 0.0  # slow fading of each link
    fading_correlation_s: float = 300.0
    rician_k_db: float = math.inf  # fast fading per packet (inf: none)
    ice_reflection_loss_db: float = 0.0  # lost at each surface (ice) bounce
    excess_loss_db: float = 0.0  # loss beyond the ray model on links without a [[link]] entry
    detection_threshold_db: float = 0.0  # in-band SNR of an arrival needed to detect the packet
    detection: str = "first"
    fsk_multipath_window_s: float = 0.08  # multipath the FH-FSK demodulator gathers after the timed arrival
    psk_multipath_window_s: float = 0.025  # what the PSK equalizer gathers
    fsk_doppler_tolerance_mps: float = 10.0  # radial speed that costs 3 dB
    psk_doppler_tolerance_mps: float = 3.0
    toa_error_mean_us: float = 84.0
    toa_error_std_us: float = 42.0
    range_bin_m: float = 5.0
    rays: int = icex20.NUM_RAYS


@dataclass(frozen=True)
class LinkSpec:
    """Calibration of one directed link: loss beyond the ray model (ice scattering, element tilt, local noise)."""

    tx: str
    rx: str
    excess_loss_db: float


@dataclass(frozen=True)
class OceanSpec:
    vo_file: str | None = None
    weights: tuple | None = None
    ctd_cast: int | None = None
    profile_csv: str | None = None
    bottom_depth_m: float = icex20.BOTTOM_DEPTH_M
    interpolation: str = "spline"


@dataclass(frozen=True)
class ScheduleSpec:
    cycle_s: float = 30.0
    slot_s: float = 6.0
    rate: int = 0


@dataclass(frozen=True)
class FaultSpec:
    """Reliability switches. Probabilities are per byte (serial) or per frame (acoustic)."""

    drop_byte_probability: float = 0.0
    corrupt_byte_probability: float = 0.0
    garbage_line_interval_s: float = 0.0
    frame_corruption_probability: float = 0.0
    reopen_pty_at_s: tuple = ()
    stall: tuple = ()  # (start_s, duration_s)
    lose_pps_at_s: float | None = None
    clock_skew_ppm: float = 0.0
    nodes: tuple = ()  # node names the faults apply to (empty: all)


@dataclass(frozen=True)
class Scenario:
    """A scenario file, checked and resolved: the modem model, ocean, channel, schedule, the nodes with their
    roles, depths and tracks, the faults and the twin's settings (firmware_configs/scenarios/*.toml)."""

    name: str
    path: str
    start_utc: dt.datetime
    modem: ModemSpec
    ocean: OceanSpec
    channel: ChannelSpec
    schedule: ScheduleSpec
    nodes: tuple
    faults: FaultSpec
    links: tuple = ()  # LinkSpec
    twin: TwinSpec | None = None  # the truth ocean and the field's errors ([twin]); None: the [ocean] profile, frozen

    def excess_loss_db(self, tx: str, rx: str) -> float:
        for link in self.links:
            if link.tx == tx and link.rx == rx:
                return link.excess_loss_db
        return self.channel.excess_loss_db

    @property
    def start_epoch_s(self) -> float:
        return self.start_utc.timestamp()

    def node(self, name: str) -> NodeSpec:
        for node in self.nodes:
            if node.name.lower() == name.lower():
                return node
        raise KeyError(name)


def _require(table: dict, key: str, path: str, where: str, kind=None):
    if key not in table:
        raise ScenarioError(path, f"{where}.{key}" if where else key, "missing")
    value = table[key]
    if kind is not None and not isinstance(value, kind):
        raise ScenarioError(path, f"{where}.{key}" if where else key, f"expected {kind}, got {value!r}")
    return value


def load_modem(path: str | Path) -> ModemSpec:
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ScenarioError(str(path), "", f"cannot read modem config ({exc})") from None
    rates = {}
    for entry in raw.get("rate", []):
        spec = RateSpec(int(entry["rate"]), int(entry["frame_bytes"]), int(entry["max_frames"]), float(entry["bps"]), float(entry["snr50_db"]))
        rates[spec.rate] = spec
    if sorted(rates) != list(range(7)):
        raise ScenarioError(str(path), "rate", f"need rates 0..6, got {sorted(rates)}")
    nvram = {k: int(v) for k, v in raw.get("nvram", {}).items()}
    timing = raw.get("timing", {})
    mm2 = load_mm2_names(raw.get("mm2", {}), str(path))
    for entry in mm2:
        if entry.alias is not None and entry.alias not in nvram:
            raise ScenarioError(str(path), f"mm2.alias.{entry.name}", f"names no MM1 parameter: {entry.alias!r}")
    return ModemSpec(
        str(raw.get("revision", "0.0.0")), nvram, rates, float(timing.get("probe_s", 0.3)), float(timing.get("mini_packet_s", 0.4)),
        float(timing.get("frame_success_width_db", 1.5)), float(raw.get("command_time_s", 0.05)), int(raw.get("command_queue", 4)),
        float(raw.get("clock_query_latency_s", 0.5)), float(timing.get("mini_snr50_db", -3.0)), float(timing.get("header_snr50_db", 0.0)),
        float(timing.get("boot_s", 2.0)), float(timing.get("fsk_gap_s", 0.1)), float(timing.get("fsk_data_timeout_s", 3.0)), mm2,
    )


def _node(raw: dict, path: str, index: int, modem: ModemSpec) -> NodeSpec:
    where = f"node[{index}]"
    name = _require(raw, "name", path, where, str)
    where = f"node[{name}]"
    role = raw.get("role", "beacon")
    if role not in ROLES:
        raise ScenarioError(path, f"{where}.role", f"must be one of {ROLES}, got {role!r}")
    if "track" in raw:
        track = raw["track"]
        try:
            points = np.asarray(track, dtype=float)
        except (TypeError, ValueError):
            raise ScenarioError(path, f"{where}.track", "must be a list of [time_s, x_m, y_m]") from None
        if points.ndim != 2 or points.shape[1] != 3 or len(points) < 2 or np.any(np.diff(points[:, 0]) <= 0):
            raise ScenarioError(path, f"{where}.track", "needs >= 2 points [time_s, x_m, y_m] with increasing times")
        t, x, y = tuple(points[:, 0]), tuple(points[:, 1]), tuple(points[:, 2])
    else:
        position = _require(raw, "position", path, where, list)
        if len(position) != 2:
            raise ScenarioError(path, f"{where}.position", "must be [x_m, y_m]")
        t, x, y = (0.0,), (float(position[0]),), (float(position[1]),)
    clock_raw = raw.get("clock", {})
    clock = ClockSpec(bool(clock_raw.get("pps", True)), float(clock_raw.get("offset_s", 0.0)), float(clock_raw.get("drift_ppm", 0.0)))
    modem_id = _require(raw, "modem_id", path, where, int)
    if not 0 <= modem_id <= 127:
        raise ScenarioError(path, f"{where}.modem_id", f"must be 0..127, got {modem_id}")
    nvram = {k: int(v) for k, v in raw.get("nvram", {}).items()}
    unknown = set(nvram) - set(modem.nvram)
    if unknown:
        raise ScenarioError(path, f"{where}.nvram", f"unknown parameter(s) {sorted(unknown)}")
    depths = []
    for key in ("tx_depth_m", "rx_depth_m"):
        value = float(_require(raw, key, path, where))
        if not 0 < value < 11000:
            raise ScenarioError(path, f"{where}.{key}", f"must be a depth in m, got {value}")
        depths.append(value)
    channel = raw.get("transponder_channel")
    if channel is not None and channel not in (1, 2, 3, 4):
        raise ScenarioError(path, f"{where}.transponder_channel", f"must be 1-4, got {channel!r}")
    dead_reckoning = _dead_reckoning(raw["dead_reckoning"], path, f"{where}.dead_reckoning", len(t) > 1) if "dead_reckoning" in raw else None
    return NodeSpec(name, modem_id, role, depths[0], depths[1], t, x, y, bool(raw.get("track_repeat", False)), raw.get("slot"),
                    clock, nvram, channel, dead_reckoning)


def _dead_reckoning(raw, path: str, where: str, moving: bool) -> DeadReckoningSpec:
    if not moving:
        raise ScenarioError(path, where, "only a node with a track moves: a fixed node has no velocity to sense")
    if not isinstance(raw, dict):
        raise ScenarioError(path, where, f"must be a table, got {raw!r}")
    known = {f.name for f in dataclasses.fields(DeadReckoningSpec)}
    unknown = set(raw) - known
    if unknown:
        raise ScenarioError(path, where, f"unknown key(s) {sorted(unknown)}; known: {sorted(known)}")
    values = {}
    for key, value in raw.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ScenarioError(path, f"{where}.{key}", f"must be a finite number, got {value!r}")
        values[key] = float(value)
    spec = DeadReckoningSpec(**values)
    for key in ("interval_s", "sigma_mps"):
        if not getattr(spec, key) > 0:
            raise ScenarioError(path, f"{where}.{key}", f"must be > 0, got {getattr(spec, key)}")
    if spec.noise_mps < 0 or not -1 < spec.scale_error < 1:
        raise ScenarioError(path, where, "noise_mps must be >= 0 and scale_error in (-1, 1)")
    return spec


def _read_scenario_toml(path: Path, depth: int = 0) -> dict:
    """The file's keys over those of its `base` scenario, if it names one: a top-level key replaces the base's whole
    value, except `node`, whose entries are appended (an entry with a base node's name replaces that node). So a
    variant states only what differs (e.g. firmware_configs/scenarios/icex20_demo.toml)."""
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ScenarioError(str(path), "", "no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(path), "", f"not valid TOML ({exc})") from None
    base = raw.pop("base", None)
    if base is None:
        raw.setdefault("modem", "../modems/micromodem2.toml")
    if "modem" in raw:
        raw["modem"] = str(path.parent / raw["modem"])  # relative to the file that names it
    if base is None:
        return raw
    if not isinstance(base, str) or depth >= 4:
        raise ScenarioError(str(path), "base", "must be the path of another scenario file (at most 4 levels deep)")
    merged = _read_scenario_toml(path.parent / base, depth + 1)
    nodes = {n.get("name", str(i)): n for i, n in enumerate(merged.get("node", []))}
    for node in raw.pop("node", []):
        nodes[node.get("name", str(len(nodes)))] = node
    merged.update(raw)
    merged["node"] = list(nodes.values())
    return merged


def load_scenario(path: str | Path, faults_override: dict | None = None) -> Scenario:
    """Read and check a scenario file (`ScenarioError` naming file and key); `faults_override` replaces its
    `[faults]` table (the command line's fault options)."""
    path = Path(path)
    raw = _read_scenario_toml(path)
    modem = load_modem(Path(raw["modem"]))
    try:
        start = dt.datetime.fromisoformat(str(raw.get("start_utc", "2020-03-10T16:38:00Z")).replace("Z", "+00:00"))
    except ValueError:
        raise ScenarioError(str(path), "start_utc", f"not an ISO 8601 time: {raw.get('start_utc')!r}") from None
    nodes = tuple(_node(n, str(path), i, modem) for i, n in enumerate(raw.get("node", [])))
    if not nodes:
        raise ScenarioError(str(path), "node", "a scenario needs at least one [[node]]")
    for key, values in (("name", [n.name.lower() for n in nodes]), ("modem_id", [n.modem_id for n in nodes])):
        if len(set(values)) != len(values):
            raise ScenarioError(str(path), f"node.{key}", "must be unique")
    ocean_raw = raw.get("ocean", {})
    ocean = OceanSpec(ocean_raw.get("vo_file"), tuple(ocean_raw["weights"]) if "weights" in ocean_raw else None,
                      ocean_raw.get("ctd_cast"), ocean_raw.get("profile_csv"), float(ocean_raw.get("bottom_depth_m", icex20.BOTTOM_DEPTH_M)),
                      ocean_raw.get("interpolation", "spline"))
    if sum(x is not None for x in (ocean.vo_file, ocean.ctd_cast, ocean.profile_csv)) != 1:
        raise ScenarioError(str(path), "ocean", "give exactly one of vo_file (+ weights), ctd_cast or profile_csv")
    channel = _dataclass_from(ChannelSpec, raw.get("channel", {}), str(path), "channel")
    if channel.detection not in ("first", "strongest"):
        raise ScenarioError(str(path), "channel.detection", "must be 'first' or 'strongest'")
    schedule = _dataclass_from(ScheduleSpec, raw.get("schedule", {}), str(path), "schedule")
    fault_raw = dict(raw.get("faults", {}))
    fault_raw.update(faults_override or {})
    faults = _dataclass_from(FaultSpec, fault_raw, str(path), "faults")
    _check_faults(faults, nodes, str(path))
    links = tuple(_link(entry, i, nodes, str(path)) for i, entry in enumerate(raw.get("link", [])))

    twin = parse_twin_spec(raw.get("twin"), str(path))
    return Scenario(str(raw.get("name", path.stem)), str(path), start, modem, ocean, channel, schedule, nodes, faults, links, twin)


def _check_faults(faults: FaultSpec, nodes: tuple, path: str) -> None:
    names = {n.name for n in nodes}
    unknown = sorted(set(faults.nodes) - names)
    if unknown:
        raise ScenarioError(path, "faults.nodes", f"unknown node(s) {unknown}; the scenario has {', '.join(sorted(names))}")
    for key in ("drop_byte_probability", "corrupt_byte_probability", "frame_corruption_probability"):
        value = getattr(faults, key)
        if not 0.0 <= value <= 1.0:
            raise ScenarioError(path, f"faults.{key}", f"must be a probability in [0, 1], got {value}")
    if faults.drop_byte_probability + faults.corrupt_byte_probability > 1.0:
        raise ScenarioError(path, "faults", "drop_byte_probability + corrupt_byte_probability must not exceed 1")


def _link(raw: dict, index: int, nodes: tuple, path: str) -> LinkSpec:
    where = f"link[{index}]"
    names = {n.name for n in nodes}
    tx, rx = _require(raw, "tx", path, where, str), _require(raw, "rx", path, where, str)
    for key, name in (("tx", tx), ("rx", rx)):
        if name not in names:
            raise ScenarioError(path, f"{where}.{key}", f"unknown node {name!r}")
    unknown = set(raw) - {"tx", "rx", "excess_loss_db", "field_received", "field_transmitted"}
    if unknown:
        raise ScenarioError(path, where, f"unknown key(s) {sorted(unknown)}")
    return LinkSpec(tx, rx, float(_require(raw, "excess_loss_db", path, where)))


def _dataclass_from(cls, raw: dict, path: str, where: str):
    fields = cls.__dataclass_fields__
    unknown = set(raw) - set(fields)
    if unknown:
        raise ScenarioError(path, where, f"unknown key(s) {sorted(unknown)}")
    values = {}
    for key, value in raw.items():
        default = fields[key].default
        if isinstance(default, tuple):
            value = tuple(value)
        elif isinstance(default, float) and isinstance(value, int):
            value = float(value)
        values[key] = value
    return cls(**values)


def beacon_offsets(scenario: Scenario) -> list[tuple[NodeSpec, float]]:
    """Beacons and their transmit offsets within the cycle (slot x slot length), in slot order."""
    beacons = [n for n in scenario.nodes if n.role == "beacon" and n.slot is not None]
    return sorted(((n, n.slot * scenario.schedule.slot_s) for n in beacons), key=lambda pair: pair[1])


__all__ = ["Scenario", "NodeSpec", "ModemSpec", "ChannelSpec", "LinkSpec", "ClockSpec", "FaultSpec", "OceanSpec", "ScheduleSpec",
           "load_scenario", "load_modem", "beacon_offsets"]
