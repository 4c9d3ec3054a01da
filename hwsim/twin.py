"""An honest twin of the ICEX20 ocean and network: a truth that is not the vehicle's model.

Why: with one CTD cast as the truth, traced by the vehicle's own exact-ray tracer and fitted by the operator from
that very cast, `vo demo` scored the vehicle against itself (an inverse crime): 0.10 m median range error, 20 times
smaller than the field's ~2 m. The twin gives the truth its own ocean, its own arrival model and the field's own
error sources, each taken from the ICEX20 record where the record says something (`[twin]` in the scenario file,
every number with its source):

- **Time.** The truth profile at the camp is the ten CTD casts (9-12 March 2020, `ctd_casts.csv`) interpolated
  linearly in time, 1 m bins, not the 39 EOF levels: the Beaufort Lens weakens between casts 5 and 6 as it did.
  Below a cast's deepest sample the column continues as the mean of the XCTD casts and then HYCOM, offset to meet
  the cast and tapered back over `deep_taper_m`.
- **Range.** The water moves under the ice (the record's buoys hardly move over ground: ~1 mm/s, so the relative
  motion is the ocean's current). The truth is a frozen field carried by that current (Taylor's hypothesis): the water
  at position r at time t is the camp's water of time t - (r . u) / U. A link sees the profile of its chord's
  midpoint (to first order a travel time depends on the path-averaged profile, and a field linear in range averages
  to its midpoint value), so links across the network run through different water.
- **Small scales.** Internal waves: a sum of plane waves in sound speed with the rms and the vertical scale of the
  casts' own fine structure (1 m bins minus their 25 m running mean, 20-300 m: `cast_finestructure`), horizontal
  wavelengths of 1-10 km and periods between 1 h and the inertial period at 71.2 N. They enter each packet as the
  first-order travel-time change -L/c^2 <dc> along the source-receiver chord, common to all its arrivals.
- **Arrivals.** The truth's arrivals are BELLHOP's geometric Gaussian beams (`TraceConfig.bellhop_compatible`,
  `onboard/acoustics/_bellhop.py`: another ray integrator, another beam and merging rule than the vehicle's exact
  rays) stepped through the truth profile's 1 m samples with linear interpolation (the vehicle splines 39 levels).
  Cost: a BELLHOP pass costs ~1 s with the published 3501 beams over +-60 deg. Beams steeper than ~13 deg reach the
  2680 m bottom and come back as bottom bounces beyond ~11 km, or inside the network only after > 3.7 s (the field
  analysis discards OWTT > 4 s), so the truth's fan is +-20 deg with BELLHOP's beam density (`truth_beams`), and one
  pass per (truth state, source depth) fills a table of every 10 m range bin out to `truth_max_range_m` at every
  node's receiver depth (~0.2 s). A truth state is the profile of one `state_step_s` step of water age; a delay inside
  a range bin is moved by the horizontal slowness of its beam. The internal waves are not in the states (they change
  every packet): they are the first-order delay above.
- **Errors of the field** (`GpsErrorModel`, `depth_offsets_m`, the channel's TOA error): the buoys' and the camp's GPS
  error as a Gauss-Markov process with the record's own standard deviation and correlation time (positions minus a
  2 h local-linear fit of their own track), the record's smoothed tracks as the buoys' drift, a hydrophone depth
  offset per buoy element (cable tilt: an assumption, the record has no depth sensor), and the modem's TOA error with
  the record's jitter (`toa_error_std_us`).

What still comes from a self-consistent loop: the channel's detection (which arrival is timed) uses hwsim's own
sonar equation and calibrated link losses, and both the truth and the vehicle take the bottom as the same flat 2680 m
fluid half-space; the truth's deep column is the mean of the same casts. A slow GPS error (hours) cannot be told
from drift in the record and is left in the drift.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import hashlib
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from onboard import icex20
from onboard.acoustics import SoundSpeedProfile
from onboard.acoustics import Medium, TraceConfig, trace_arrivals_batch
from onboard import CtdCast, ModemEvent, read_ctd_casts, read_profile_csv

from .channel import AcousticChannel, Multipath
from .scenario import ChannelSpec
from .twinspec import TwinSpec, parse_twin_spec

#: ICEX20 camp logs are in AKDT (UTC-8) on 8-12 March 2020 (topside/tda/readers/table.py says the same).
AKDT_UTC_OFFSET_S = -8 * 3600.0
#: Camp Seadragon's latitude (data README): the inertial period 2 pi / (2 Omega sin phi) = 12.65 h.
CAMP_LATITUDE_DEG = 71.18
EARTH_ROTATION_RAD_S = 7.2921e-5
#: A prebuilt table reaches this far beyond the longest range its links were sampled at (drift between 5 s samples is
#: millimetres; a vehicle moves ~8 m; the rest is two range bins of slack for the neighbour search).
PREBUILD_RANGE_MARGIN_M = 100.0
ELEMENT_ROLES = ("beacon", "camp")  # nodes whose elements hang on a cable from the ice (depth uncertain)


def inertial_period_s(latitude_deg: float = CAMP_LATITUDE_DEG) -> float:
    return 2.0 * math.pi / (2.0 * EARTH_ROTATION_RAD_S * math.sin(math.radians(latitude_deg)))


def _rng(seed: int, *names) -> np.random.Generator:
    """A numpy generator of its own for one process, from the seed and its name (stable across runs and machines)."""
    digest = hashlib.sha256(":".join(str(p) for p in (seed, *names)).encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))


def cast_utc_s(cast: CtdCast) -> float:
    """A cast's time as POSIX seconds (the CSV's local time is AKDT, UTC-8)."""
    local = dt.datetime.fromisoformat(cast.local_time_akt).replace(tzinfo=dt.timezone.utc)
    return local.timestamp() - AKDT_UTC_OFFSET_S


def binned_cast(cast: CtdCast) -> tuple[np.ndarray, np.ndarray]:
    """The cast's instrument sound speed in 1 m bins (down and up samples averaged), gaps filled linearly, the top
    held to the surface: (depth_m from 0, c_mps)."""
    bins = np.round(cast.depth_m).astype(int)
    depths = np.unique(bins)
    sums = np.bincount(bins, weights=cast.sound_speed_mps)
    counts = np.bincount(bins)
    grid = np.arange(0, depths[-1] + 1)
    speeds = np.interp(grid, depths, sums[depths] / counts[depths])
    return grid.astype(float), speeds


def cast_finestructure(casts: dict[int, CtdCast], numbers, top_m: float = 20.0, bottom_m: float = 300.0,
                       window_m: int = 25) -> dict:
    """The casts' sound speed fine structure: 1 m bins minus their `window_m` running mean over [top_m, bottom_m];
    its rms (m/s) and its vertical wavelength (4 x the first zero crossing of its autocorrelation, m). The internal
    wave amplitude and vertical scale of the twin come from here (the scenario's comments quote these figures)."""
    residuals, zero_lags = [], []
    for number in numbers:
        z, c = binned_cast(casts[number])
        if z[-1] < bottom_m + window_m:
            continue
        kernel = np.ones(window_m) / window_m
        smooth = np.convolve(c, kernel, mode="same")
        keep = (z >= top_m) & (z <= bottom_m)
        r = c[keep] - smooth[keep]
        residuals.append(r)
        r0 = r - r.mean()
        acf = np.correlate(r0, r0, mode="full")[r0.size - 1:] / (r0 @ r0)
        crossing = np.flatnonzero(acf <= 0.0)
        zero_lags.append(float(crossing[0]) if crossing.size else float("nan"))
    if not residuals:
        raise ValueError(f"no cast of {list(numbers)} reaches {bottom_m + window_m:g} m")
    allr = np.concatenate(residuals)
    return {"rms_mps": float(np.sqrt(np.mean(allr**2))), "vertical_wavelength_m": 4.0 * float(np.nanmedian(zero_lags)),
            "casts": len(residuals)}


class TruthOcean:
    """The truth's sound speed c(x, y, z, t): casts interpolated in time, carried by the current (see the module)."""

    def __init__(self, spec: TwinSpec, data_dir: Path, bottom_depth_m: float = icex20.BOTTOM_DEPTH_M):
        self.spec = spec
        self.bottom_depth_m = float(bottom_depth_m)
        casts = read_ctd_casts(Path(data_dir) / icex20.CTD_CASTS_FILE)
        missing = [n for n in spec.casts if n not in casts]
        if missing:
            raise ValueError(f"twin.casts names cast(s) {missing} not in {icex20.CTD_CASTS_FILE}")
        self.depth_m = np.arange(0.0, math.floor(self.bottom_depth_m) + 1.0)
        if self.depth_m[-1] < self.bottom_depth_m:
            self.depth_m = np.append(self.depth_m, self.bottom_depth_m)
        deep = self._deep_reference(casts, read_profile_csv(Path(data_dir) / icex20.HYCOM_FILE, "hycom"))
        self.cast_numbers = tuple(spec.casts)
        self.cast_times_s = np.array([cast_utc_s(casts[n]) for n in self.cast_numbers])
        order = np.argsort(self.cast_times_s, kind="stable")
        self.cast_numbers = tuple(self.cast_numbers[i] for i in order)
        self.cast_times_s = self.cast_times_s[order]
        self.columns = np.array([self._column(casts[n], deep) for n in self.cast_numbers])
        theta = math.radians(spec.advection_toward_deg)
        self._toward = np.array([math.sin(theta), math.cos(theta)])  # unit vector (east, north)
        self._media: dict[int, Medium] = {}

    def _deep_reference(self, casts: dict[int, CtdCast], hycom: SoundSpeedProfile) -> np.ndarray:
        """Below the casts: the mean of the XCTD casts (to ~1 km) continued by HYCOM, offset to meet it."""
        stack = np.full((0, self.depth_m.size), np.nan)
        for cast in casts.values():
            if cast.instrument.upper() != "XCTD":
                continue
            z, c = binned_cast(cast)
            row = np.full(self.depth_m.size, np.nan)
            n = min(z.size, self.depth_m.size)
            row[:n] = c[:n]
            stack = np.vstack([stack, row])
        covered = np.sum(np.isfinite(stack), axis=0) >= max(1, stack.shape[0] // 2)
        counts = np.sum(np.isfinite(stack), axis=0)
        mean = np.where(covered, np.nansum(stack, axis=0) / np.maximum(counts, 1), np.nan)
        model = hycom.evaluate(self.depth_m, "linear")
        last = int(np.flatnonzero(covered)[-1]) if covered.any() else -1
        out = model.copy()
        if last >= 0:
            out[: last + 1] = mean[: last + 1]
            out[last + 1:] = model[last + 1:] + (mean[last] - model[last])
        return out

    def _column(self, cast: CtdCast, deep: np.ndarray) -> np.ndarray:
        z, c = binned_cast(cast)
        n = min(z.size, self.depth_m.size)
        out = deep.copy()
        out[:n] = c[:n]
        offset = c[n - 1] - deep[n - 1]
        below = self.depth_m[n:] - self.depth_m[n - 1]
        out[n:] = deep[n:] + offset * np.exp(-below / self.spec.deep_taper_m)
        return out

    def age_s(self, x_m: float, y_m: float, t_s: float) -> float:
        """The time at which the water now at (x, y) was under the camp (frozen field carried by the current)."""
        if self.spec.advection_speed_mps <= 0:
            return t_s
        return t_s - float(self._toward @ (x_m, y_m)) / self.spec.advection_speed_mps

    def state(self, age_s: float) -> int:
        """The truth state of a water age: its `state_step_s` step (the profile is taken at the step's middle)."""
        return int(math.floor(age_s / self.spec.state_step_s))

    def state_age_s(self, state: int) -> float:
        return (state + 0.5) * self.spec.state_step_s

    def column(self, age_s: float) -> np.ndarray:
        """Sound speed on `depth_m` at the camp at time `age_s`: the casts interpolated linearly in time (held before
        the first and after the last)."""
        times = self.cast_times_s
        if age_s <= times[0]:
            return self.columns[0]
        if age_s >= times[-1]:
            return self.columns[-1]
        i = int(np.searchsorted(times, age_s)) - 1
        w = (age_s - times[i]) / (times[i + 1] - times[i])
        return (1.0 - w) * self.columns[i] + w * self.columns[i + 1]

    def profile(self, age_s: float, name: str = "truth") -> SoundSpeedProfile:
        return SoundSpeedProfile(self.depth_m, self.column(age_s), name)

    def medium(self, state: int) -> Medium:
        medium = self._media.get(state)
        if medium is None:
            age = self.state_age_s(state)
            label = dt.datetime.fromtimestamp(age, dt.timezone.utc).strftime("%Y-%m-%dT%H:%MZ")
            medium = self._media[state] = Medium.from_profile(self.profile(age, f"twin {label}"), self.bottom_depth_m, "linear")
        return medium

    def bracketing_casts(self, age_s: float) -> tuple[int, int, float]:
        """(earlier cast, later cast, weight of the later) at a water age."""
        times = self.cast_times_s
        if age_s <= times[0]:
            return self.cast_numbers[0], self.cast_numbers[0], 0.0
        if age_s >= times[-1]:
            return self.cast_numbers[-1], self.cast_numbers[-1], 0.0
        i = int(np.searchsorted(times, age_s)) - 1
        return self.cast_numbers[i], self.cast_numbers[i + 1], float((age_s - times[i]) / (times[i + 1] - times[i]))


class InternalWaves:
    """Sound speed perturbation of internal waves: a sum of plane waves (random headings, wavelengths log-uniform in
    [min, max], periods log-uniform between `internal_wave_min_period_s` and the inertial period, vertical
    wavelengths within a factor 2 of the casts' fine structure), total rms `internal_wave_rms_mps` above
    `internal_wave_max_depth_m`, decaying below it."""

    def __init__(self, spec: TwinSpec, seed: int):
        self.spec = spec
        n = spec.internal_wave_count
        rng = _rng(seed, "internal-waves")
        heading = rng.uniform(0.0, 2.0 * math.pi, n)
        wavelength = np.exp(rng.uniform(math.log(spec.internal_wave_min_wavelength_m), math.log(spec.internal_wave_max_wavelength_m), n))
        period = np.exp(rng.uniform(math.log(spec.internal_wave_min_period_s), math.log(max(inertial_period_s(), spec.internal_wave_min_period_s * 1.001)), n))
        vertical = spec.internal_wave_vertical_wavelength_m * np.exp(rng.uniform(math.log(0.5), math.log(2.0), n))
        self.kx = 2.0 * math.pi / wavelength * np.sin(heading)
        self.ky = 2.0 * math.pi / wavelength * np.cos(heading)
        self.omega = 2.0 * math.pi / period
        self.m = 2.0 * math.pi / vertical
        self.phase = rng.uniform(0.0, 2.0 * math.pi, n)
        self.amplitude = spec.internal_wave_rms_mps * math.sqrt(2.0 / n)

    def delta_c_mps(self, x_m, y_m, z_m, t_s) -> np.ndarray:
        x, y, z = (np.asarray(v, dtype=float)[..., None] for v in (x_m, y_m, z_m))
        waves = np.cos(self.kx * x + self.ky * y + self.m * z - self.omega * t_s + self.phase)
        taper = np.exp(-np.maximum(np.asarray(z_m, dtype=float) - self.spec.internal_wave_max_depth_m, 0.0) / 100.0)
        return self.amplitude * waves.sum(axis=-1) * taper

    def delay_s(self, tx_xyz, rx_xyz, t_s: float, c_mps: float, samples: int = 33) -> float:
        """First-order travel-time change -L / c^2 <dc> along the source-receiver chord. A chord above
        `internal_wave_max_depth_m` (every ICEX20 element) sees no taper, and the mean of cos(phi0 + s dphi) over
        s in [0, 1] is (sin(phi0 + dphi) - sin(phi0)) / dphi exactly: done so, as this runs for every packet and
        receiver (the 33-sample mean cost hwsim ~1 CPU s per simulated hour); a deeper chord is sampled."""
        if self.amplitude == 0.0:
            return 0.0
        tx, rx = np.asarray(tx_xyz, dtype=float), np.asarray(rx_xyz, dtype=float)
        if max(tx[2], rx[2]) <= self.spec.internal_wave_max_depth_m:
            phase0 = self.kx * tx[0] + self.ky * tx[1] + self.m * tx[2] - self.omega * t_s + self.phase
            dphase = self.kx * (rx[0] - tx[0]) + self.ky * (rx[1] - tx[1]) + self.m * (rx[2] - tx[2])
            small = np.abs(dphase) < 1e-9
            safe = np.where(small, 1.0, dphase)
            means = np.where(small, np.cos(phase0), (np.sin(phase0 + dphase) - np.sin(phase0)) / safe)
            length = math.dist(tx, rx)
            return -length / (c_mps * c_mps) * self.amplitude * float(np.sum(means))
        s = np.linspace(0.0, 1.0, samples)
        p = np.asarray(tx_xyz, dtype=float)[None, :] + s[:, None] * (np.asarray(rx_xyz, dtype=float) - np.asarray(tx_xyz, dtype=float))[None, :]
        length = float(np.linalg.norm(np.subtract(rx_xyz, tx_xyz)))
        return -length / (c_mps * c_mps) * float(np.mean(self.delta_c_mps(p[:, 0], p[:, 1], p[:, 2], t_s)))


@dataclass(frozen=True)
class TruthArrivals:
    """The truth's multipath at one geometry (true quantities, no timing error), sorted by delay."""

    delay_s: np.ndarray
    amplitude: np.ndarray
    surface_bounces: np.ndarray
    bounces: np.ndarray
    arrival_angle_deg: np.ndarray
    state: int
    internal_wave_delay_s: float

    def __len__(self) -> int:
        return int(self.delay_s.size)


class _Table:
    """BELLHOP-compatible arrivals from one source depth in one truth state, on every range bin x receiver depth."""

    def __init__(self, medium: Medium, source_depth_m: float, ranges_m: np.ndarray, depths_m: np.ndarray, config: TraceConfig):
        a = trace_arrivals_batch(medium, source_depth_m, [(ranges_m, depths_m)], config)[0]
        cell = a.range_index * depths_m.size + a.depth_index
        order = np.argsort(cell, kind="stable")
        self.cell = cell[order]
        self.delay_s = a.delay_s[order]
        self.amplitude = np.abs(a.amplitude[order])
        self.surface_bounces = a.surface_bounces[order]
        self.bounces = a.bounces[order]
        self.arrival_angle_deg = a.arrival_angle_deg[order]
        c_source = float(medium.sound_speed(source_depth_m))
        self.slowness_s_per_m = np.cos(np.radians(a.launch_angle_deg[order])) / c_source
        self.starts = np.searchsorted(self.cell, np.arange(ranges_m.size * depths_m.size + 1))
        self.n_depths = depths_m.size
        self.n_ranges = ranges_m.size
        self.max_range_m = float(ranges_m[-1])

    def cell_slice(self, range_index: int, depth_index: int) -> slice:
        k = range_index * self.n_depths + depth_index
        return slice(int(self.starts[k]), int(self.starts[k + 1]))


class Twin:
    """The truth side of a scenario: ocean, internal waves, arrival tables, GPS error and element depth offsets."""

    def __init__(self, spec: TwinSpec, data_dir: Path, seed: int, elements, bottom_depth_m: float = icex20.BOTTOM_DEPTH_M):
        """`elements`: (node name, role, nominal depth) of every transducer element the run uses; each element of a
        buoy or the camp gets its own depth offset, and the arrival tables hold every element's true depth."""
        self.spec, self.seed = spec, seed
        self.ocean = TruthOcean(spec, data_dir, bottom_depth_m)
        self.waves = InternalWaves(spec, seed)
        self.config = TraceConfig.bellhop_compatible(min_angle_deg=-spec.truth_max_angle_deg, max_angle_deg=spec.truth_max_angle_deg,
                                                     num_rays=spec.truth_beams)
        self.ranges_m = np.arange(spec.truth_range_step_m, spec.truth_max_range_m + 0.5 * spec.truth_range_step_m, spec.truth_range_step_m)
        self.depth_offsets_m: dict[tuple[str, float], float] = {}
        for name, role, nominal in elements:
            key = (name.lower(), round(float(nominal), 1))
            if key in self.depth_offsets_m:
                continue
            sigma = spec.depth_error_sigma_m if role in ELEMENT_ROLES else 0.0
            self.depth_offsets_m[key] = float(_rng(seed, "element-depth", *key).normal(0.0, sigma)) if sigma else 0.0
        depths = {round(self.true_depth_m(name, nominal), 3) for name, _, nominal in elements}
        self.receiver_depths_m = np.array(sorted(d for d in depths if 0 < d < bottom_depth_m))
        self._tables: dict[tuple[int, float], _Table] = {}
        self.table_builds = 0
        self.table_cpu_s = 0.0
        self.lookups = 0
        self.gps = GpsErrorModel(spec, seed)

    def true_depth_m(self, node: str | None, nominal_m: float) -> float:
        """An element's true depth: nominal plus its offset (0 for the vehicle, whose depth sensor is good, and for
        elements the twin was not told about)."""
        if node is None:
            return nominal_m
        return max(0.5, nominal_m + self.depth_offsets_m.get((node.lower(), round(float(nominal_m), 1)), 0.0))

    def table(self, state: int, source_depth_m: float, range_m: float | None = None) -> _Table:
        """The arrival table of a state and source depth, reaching at least `range_m` (None: `truth_max_range_m`).
        A BELLHOP pass costs in proportion to the range its beams are stepped to, so a table built ahead of need
        (`prebuild`) reaches only as far as its links do; asked beyond that, it is built again to the full range."""
        key = (state, round(source_depth_m, 3))
        table = self._tables.get(key)
        reach = self.spec.truth_max_range_m if range_m is None else min(range_m, self.spec.truth_max_range_m)
        if table is None or (table.max_range_m < reach and table.n_ranges < self.ranges_m.size):
            started = time.process_time()
            ranges = self.ranges_m[: max(1, int(np.searchsorted(self.ranges_m, reach, side="left")) + 1)]
            table = self._tables[key] = _Table(self.ocean.medium(state), source_depth_m, ranges, self.receiver_depths_m, self.config)
            self.table_builds += 1
            self.table_cpu_s += time.process_time() - started
        return table

    def tables_needed(self, nodes, scenario_start_epoch_s: float, from_epoch_s: float, horizon_s: float,
                      step_s: float = 5.0) -> dict[tuple[int, float], float]:
        """Every (truth state, true source depth) any link of `nodes` (NodeSpec: tracks relative to the scenario's
        start) will ask for in [from_epoch_s, from_epoch_s + horizon_s], sampled every `step_s` (a state lasts
        `state_step_s` of water age, hours; a link's age moves at most ~15 s per s under a moving vehicle, so a 5 s
        sample misses none but a boundary grazed between two samples, which is then built when asked), with the
        longest range each is asked at (m, plus a margin of `PREBUILD_RANGE_MARGIN_M` for drift between samples)."""
        keys: dict[tuple[int, float], float] = {}
        for t_s in np.arange(from_epoch_s, from_epoch_s + horizon_s + step_s, step_s):
            rel = t_s - scenario_start_epoch_s
            where = [(node, node.position(rel)) for node in nodes]
            for tx, tx_xy in where:
                depth = round(self.true_depth_m(tx.name, tx.tx_depth_m), 3)
                for rx, rx_xy in where:
                    if rx is not tx:
                        key = (self.link_state(tx_xy, rx_xy, float(t_s)), depth)
                        keys[key] = max(keys.get(key, 0.0), math.dist(tx_xy, rx_xy) + PREBUILD_RANGE_MARGIN_M)
        return {key: reach for key, reach in sorted(keys.items()) if key not in self._tables}

    def prebuild(self, keys) -> float:
        """Build the arrival tables of `keys` now; returns the CPU seconds spent. Why: one table is a BELLHOP pass
        (~0.3 s of CPU); built on a packet's first use it stops hwsim's event loop while its clock runs on, so at x15
        a burst of new tables near the start left the modems minutes late (the demo's environment update got no Ack)."""
        started = time.process_time()
        for (state, depth), reach in dict(keys).items():
            self.table(state, depth, reach)
        return time.process_time() - started

    def link_state(self, tx_xy, rx_xy, t_s: float) -> int:
        mid = 0.5 * (tx_xy[0] + rx_xy[0]), 0.5 * (tx_xy[1] + rx_xy[1])
        return self.ocean.state(self.ocean.age_s(mid[0], mid[1], t_s))

    def arrivals(self, tx_xy, tx_depth_m: float, rx_xy, rx_depth_m: float, t_s: float) -> TruthArrivals | None:
        """The truth's multipath for a packet sent at `t_s` between true positions and true depths; None in a shadow
        (no beam in the range bin or its two neighbours on either side)."""
        self.lookups += 1
        range_m = max(math.dist(tx_xy, rx_xy), 1.0)
        state = self.link_state(tx_xy, rx_xy, t_s)
        table = self._tables.get((state, round(tx_depth_m, 3)))
        if table is None or range_m + 2.5 * self.spec.truth_range_step_m > table.max_range_m:
            table = self.table(state, tx_depth_m)  # not built ahead, or asked beyond its reach: the full range
        depth_index = int(np.argmin(np.abs(self.receiver_depths_m - rx_depth_m)))
        if abs(self.receiver_depths_m[depth_index] - rx_depth_m) > 0.01:
            raise ValueError(f"receiver depth {rx_depth_m:g} m is not on the twin's table depths {self.receiver_depths_m.tolist()}")
        step = self.spec.truth_range_step_m
        nearest = int(round(range_m / step)) - 1
        for offset in (0, -1, 1, -2, 2):
            index = nearest + offset
            if not 0 <= index < table.n_ranges:
                continue
            cut = table.cell_slice(index, depth_index)
            if cut.stop > cut.start:
                break
        else:
            return None
        delays = table.delay_s[cut] + table.slowness_s_per_m[cut] * (range_m - self.ranges_m[index])
        c_mean = float(np.mean(self.ocean.medium(state).sound_speed([tx_depth_m, rx_depth_m])))
        wave = self.waves.delay_s((tx_xy[0], tx_xy[1], tx_depth_m), (rx_xy[0], rx_xy[1], rx_depth_m), t_s, c_mean)
        delays = delays + wave
        order = np.argsort(delays)
        return TruthArrivals(delays[order], table.amplitude[cut][order], table.surface_bounces[cut][order], table.bounces[cut][order],
                             table.arrival_angle_deg[cut][order], state, wave)

    def describe(self) -> dict:
        """What the truth is, for the truth file's header and the demo's summary."""
        s = self.spec
        return {"kind": "twin", "casts": list(self.ocean.cast_numbers), "advection_speed_mps": s.advection_speed_mps,
                "advection_toward_deg": s.advection_toward_deg, "state_step_s": s.state_step_s,
                "internal_wave_rms_mps": s.internal_wave_rms_mps, "arrivals": f"bellhop-compatible, {s.truth_beams} beams"
                f" over +-{s.truth_max_angle_deg:g} deg", "gps_sigma_m": [s.gps_sigma_east_m, s.gps_sigma_north_m],
                "camp_gps_sigma_m": [s.camp_gps_sigma_east_m, s.camp_gps_sigma_north_m],
                "depth_error_sigma_m": s.depth_error_sigma_m,
                "element_depth_offsets_m": {f"{name}@{depth:g}": round(off, 2) for (name, depth), off in sorted(self.depth_offsets_m.items())}}


@dataclass
class _GaussMarkov:
    sigma: float
    tau_s: float
    rng: np.random.Generator
    step_s: float = 10.0
    t0_s: float | None = None
    values: list = field(default_factory=list)

    def value(self, t_s: float) -> float:
        if self.sigma == 0.0:
            return 0.0
        if self.t0_s is None:
            self.t0_s = t_s - 3600.0  # an hour of history before the first question, so earlier queries work too
            self.values.append(float(self.rng.normal(0.0, self.sigma)))
        position = max(0.0, (t_s - self.t0_s) / self.step_s)
        index = int(position)
        rho = math.exp(-self.step_s / self.tau_s)
        innovation = self.sigma * math.sqrt(1.0 - rho * rho)
        while index + 1 >= len(self.values):
            self.values.append(rho * self.values[-1] + float(self.rng.normal(0.0, innovation)))
        frac = position - index
        return (1.0 - frac) * self.values[index] + frac * self.values[index + 1]


class GpsErrorModel:
    """Each node's GPS error, east and north: a Gauss-Markov process with the record's sigma and correlation time
    (the camp's own, larger, sigma for a node called camp or topside: the same hydrohole GPS). The value depends only
    on the seed, the node and the time asked for, as long as times are asked in increasing order from the first."""

    def __init__(self, spec: TwinSpec, seed: int):
        self.spec, self.seed = spec, seed
        self._processes: dict[str, tuple[_GaussMarkov, _GaussMarkov]] = {}

    def error_m(self, node: str, t_s: float) -> tuple[float, float]:
        key = node.lower()
        processes = self._processes.get(key)
        if processes is None:
            camp = key in ("camp", "topside")
            se = self.spec.camp_gps_sigma_east_m if camp else self.spec.gps_sigma_east_m
            sn = self.spec.camp_gps_sigma_north_m if camp else self.spec.gps_sigma_north_m
            processes = self._processes[key] = (_GaussMarkov(se, self.spec.gps_correlation_s, _rng(self.seed, "gps", key, "east")),
                                                _GaussMarkov(sn, self.spec.gps_correlation_s, _rng(self.seed, "gps", key, "north")))
        return processes[0].value(t_s), processes[1].value(t_s)


class TwinChannel(AcousticChannel):
    """hwsim's channel on the twin: `trace` asks the twin for the truth's multipath of a packet sent at `t_s` on the
    link `link` (tx node, rx node), at the elements' true depths; reception, noise and fading are the channel's."""

    def __init__(self, twin: "Twin", spec: ChannelSpec):
        super().__init__(twin.ocean.medium(0), spec)  # the base class's medium is not used by `trace`
        self.twin = twin

    @property
    def traces(self) -> int:  # arrival tables built (one BELLHOP pass each)
        return self.twin.table_builds

    @traces.setter
    def traces(self, value) -> None:
        pass

    @property
    def cache_hits(self) -> int:
        return max(0, self.twin.lookups - self.twin.table_builds)

    @cache_hits.setter
    def cache_hits(self, value) -> None:
        pass

    def trace(self, tx_xy, tx_depth_m: float, rx_xy, rx_depth_m: float, t_s: float | None = None, link=None) -> Multipath | None:
        if t_s is None:
            raise ValueError("the twin's channel needs the packet's transmit time t_s")
        tx_name, rx_name = link if link is not None else (None, None)
        tx_true = self.twin.true_depth_m(tx_name, tx_depth_m)
        rx_true = self.twin.true_depth_m(rx_name, rx_depth_m)
        arrivals = self.twin.arrivals(tx_xy, tx_true, rx_xy, rx_true, t_s)
        if arrivals is None or len(arrivals) == 0:
            return None
        ice_db = self.spec.ice_reflection_loss_db * arrivals.surface_bounces
        amplitude = np.maximum(arrivals.amplitude * 10.0 ** (-ice_db / 20.0), 1e-300)
        range_m = max(math.dist(tx_xy, rx_xy), 1.0)
        return Multipath(arrivals.delay_s, -20.0 * np.log10(amplitude), amplitude, arrivals.bounces, arrivals.arrival_angle_deg,
                         range_m, math.hypot(range_m, rx_true - tx_true))


def make_twin(scenario, data_dir: Path, seed: int) -> Twin:
    """The twin of a scenario with a `[twin]` table: every node's elements (nominal depths, roles)."""
    elements = [(n.name, n.role, n.tx_depth_m) for n in scenario.nodes] + [(n.name, n.role, n.rx_depth_m) for n in scenario.nodes]
    return Twin(scenario.twin, data_dir, seed, elements, scenario.ocean.bottom_depth_m)


def with_record_drift(scenario, tracks: dict, step_s: float = 300.0):
    """The scenario with its fixed buoys and camp moving on the record's smoothed tracks (same UTC as the scenario's
    start; held at the ends). A node named in the record (camp, north, ...) takes its own track; `topside`, in the
    camp's hydrohole, takes the camp's. The vehicle and nodes not in the record keep their own."""
    start = scenario.start_epoch_s
    nodes = []
    for node in scenario.nodes:
        name = "camp" if node.name.lower() == "topside" else node.name.lower()
        track = tracks.get(name)
        if track is None or len(node.track_t_s) > 1 or node.role not in ELEMENT_ROLES:
            nodes.append(node)
            continue
        t_rel = np.arange(0.0, max(24 * 3600.0, track[0][-1] - start) + step_s, step_s)
        xy = [track_position(track, start + t) for t in t_rel]
        nodes.append(dataclasses.replace(node, track_t_s=tuple(t_rel), track_x_m=tuple(p[0] for p in xy),
                                         track_y_m=tuple(p[1] for p in xy), track_repeat=False))
    return dataclasses.replace(scenario, nodes=tuple(nodes))


def _epoch(text: str) -> float:
    return dt.datetime.fromisoformat(text.replace("Z", "+00:00")).timestamp()


def record_tracks(events: list[ModemEvent], window_s: float) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Each node's drift in the record: its GPS positions smoothed by a local-linear fit over `window_s` (the part of
    the record's position that is motion, not GPS noise), as (t_s, x_m, y_m) per lower-case node name."""
    samples: dict[str, dict[float, tuple[float, float]]] = {}
    for e in events:
        t = _epoch(e.utc_time)
        samples.setdefault(e.tx_node.lower(), {})[t] = (e.tx_x_m, e.tx_y_m)
        samples.setdefault(e.rx_node.lower(), {})[t] = (e.rx_x_m, e.rx_y_m)
    tracks = {}
    for node, by_time in samples.items():
        t = np.array(sorted(by_time))
        xy = np.array([by_time[k] for k in t])
        smooth = np.empty_like(xy)
        for i, ti in enumerate(t):
            near = np.abs(t - ti) <= window_s / 2.0
            if near.sum() < 3:
                smooth[i] = xy[near].mean(axis=0)
                continue
            design = np.column_stack([np.ones(near.sum()), t[near] - ti])
            smooth[i] = np.linalg.lstsq(design, xy[near], rcond=None)[0][0]
        tracks[node] = (t, smooth[:, 0].copy(), smooth[:, 1].copy())
    return tracks


def track_position(track, t_s: float) -> tuple[float, float]:
    t, x, y = track
    return float(np.interp(t_s, t, x)), float(np.interp(t_s, t, y))


__all__ = ["TwinChannel", "make_twin", "with_record_drift", "TwinSpec", "parse_twin_spec", "TruthOcean", "InternalWaves", "Twin", "TruthArrivals", "GpsErrorModel", "cast_finestructure",
           "cast_utc_s", "binned_cast", "record_tracks", "track_position", "inertial_period_s"]
