"""Ray tracing in a range-independent ocean with a pressure-release surface and a flat reflecting bottom.

Public API (all depths in m positive down, ranges in m, times in s, angles in degrees from the horizontal,
**positive pointing down**, as in BELLHOP):

- `Medium.from_profile(profile, bottom_depth_m)`: the layered medium a profile becomes;
- `trace_arrivals(medium, source_depth_m, ranges_m, depths_m, config)`: eigenray arrivals on a receiver grid;
- `build_ray_table(medium, source_depth_m, config)`: the same rays kept, so that `RayTable.arrivals(ranges_m,
  depths_m)` answers any receiver grid without tracing again (the onboard ranging's fast path);
- `trace_arrivals_batch(medium, source_depth_m, grids, config)`: the arrivals of many receiver grids, each ray
  traced once for all of them;
- `trace_paths(medium, source_depth_m, angles_deg, max_range_m)`: ray paths for figures;
- `timefronts(medium, source_depth_m, angles_deg, times_s)`: where each ray is at given travel times.

Two ways to form arrivals (`TraceConfig.arrivals`): "exact" (below; the default) and "bellhop"
(`TraceConfig.bellhop_compatible()`: BELLHOP's own geometric Gaussian beams, stepped, spread and merged as BELLHOP
does it, on the profile's 1 m samples with 1/c^2 linear between them; see `_bellhop.py`). Every entry checks its
input and raises a typed error naming the argument (`_checks.py`) before any kernel runs.

Medium. The profile is sampled onto a 1 m grid from the surface to the bottom with its interpolant
(not-a-knot spline by default, as in the published BELLHOP runs) and treated as piecewise linear between
those samples, exactly as BELLHOP does with a 1 m SSP. Adjacent 1 m layers are then merged wherever the
merged layer stays within `layer_tolerance_mps` (default 0.002 m/s) of every 1 m sample: the deep ocean
needs a few dozen layers, not thousands, and the travel-time change is below a microsecond per second.

Rays. Inside a linear layer a ray is a circular arc with closed-form range, time and arc length, so rays
are exact (see `_kernels.py`); with a flat bottom each ray repeats one half-cycle, so its cost does not
grow with range and no ray is ever traced beyond the receivers. Any finite profile traces: a launch within
1e-5 rad of horizontal is the horizontal ray (`_kernels.launch_parameter` says why), which bends towards a lower
sound speed beside the source or, with none (the source on a local minimum, beside a flat layer, in constant c),
runs along the source depth at the source's speed, the analytic limit of the ducted rays (`_horizontal_ray`).

Amplitude model. Each ray is a Gaussian beam in depth (BELLHOP's "geometric Gaussian beam"): at range r it
carries the geometric spreading amplitude 1/sqrt(r |dz/dtheta0|) for a unit source at 1 m, where
dz/dtheta0 (the vertical ray-tube width per radian of launch angle) comes analytically from dr/dp of
each layer; its vertical half-width is |dz/dtheta0| d_theta0 (at least `min_beam_width_m`, default
pi * wavelength as in BELLHOP) and contributes to receivers within `beam_window_sigmas` of it, with a
delay corrected to the receiver depth by the vertical slowness. Losses: surface reflection |R| = 1
(pressure release, phase flip is irrelevant to power); bottom reflection |R| of a fluid half-space (default
1510 m/s, density ratio 1.0, 2 dB per wavelength, as in the ICEX20 BELLHOP runs); Thorp volume absorption
at the carrier frequency along the arc length. Consecutive rays with the same path topology at a receiver
form one arrival (an eigenray); its amplitude is their coherent sum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import icex20
from . import _checks as check
from . import _kernels as K
from .errors import GeometryError, ProfileError, RayTraceConfigError
from .profile import INTERPOLATIONS, Interpolation, SoundSpeedProfile

__all__ = [
    "TraceConfig",
    "Medium",
    "Arrivals",
    "RayPaths",
    "trace_arrivals",
    "RayTable",
    "build_ray_table",
    "trace_arrivals_batch",
    "ARRIVAL_MODES",
    "trace_paths",
    "timefronts",
    "thorp_db_per_km",
    "launch_fan_deg",
]


#: The two ways to form arrivals (`TraceConfig.arrivals`).
ARRIVAL_MODES = ("exact", "bellhop")


def thorp_db_per_km(frequency_hz: float) -> float:
    """Thorp (1967) volume absorption in dB/km at `frequency_hz` (includes the 0.003 dB/km low-frequency term)."""
    f = frequency_hz / 1000.0
    f2 = f * f
    return 0.11 * f2 / (1.0 + f2) + 44.0 * f2 / (4100.0 + f2) + 2.75e-4 * f2 + 0.003


def launch_fan_deg(min_deg: float, max_deg: float, num_rays: int) -> np.ndarray:
    """Evenly spaced launch angles (degrees, positive down), both ends included."""
    return np.linspace(min_deg, max_deg, num_rays)


@dataclass(frozen=True)
class TraceConfig:
    """Every knob of the tracer in one place (defaults reproduce the ICEX20 BELLHOP settings, `onboard.icex20`)."""

    min_angle_deg: float = icex20.LAUNCH_ANGLES_DEG[0]
    max_angle_deg: float = icex20.LAUNCH_ANGLES_DEG[1]
    num_rays: int = icex20.NUM_RAYS
    frequency_hz: float = icex20.FREQUENCY_HZ
    bottom_sound_speed_mps: float = icex20.BOTTOM_SOUND_SPEED_MPS
    bottom_density_ratio: float = icex20.BOTTOM_DENSITY_RATIO
    bottom_attenuation_db_per_wavelength: float = icex20.BOTTOM_ATTENUATION_DB_PER_WAVELENGTH
    absorption: bool = True  # Thorp volume absorption at frequency_hz
    beam_window_sigmas: float = 4.0
    min_beam_width_m: float | None = None  # None: pi * wavelength at the source
    beam_delay_order: int = 2  # 0: ray time; 1: + wavefront slope (as BELLHOP); 2: + wavefront curvature
    # Beams of one eigenray merge coherently while omega * |delay difference| stays below this; infinite = whole
    # eigenrays (the default); BELLHOP's arrivals use 0.05 rad (its PhaseTol).
    merge_phase_tolerance_rad: float = float("inf")
    # Skip a ray over the receiver ranges when a safe bound shows its beam reaches no receiver there (same arrivals,
    # a fraction of the work); False evaluates every ray at every range, the oracle the tests compare against.
    skip_unreachable_rays: bool = True

    arrival_capacity_per_receiver: int = 64
    # Which arrivals: "exact" (the exact rays above, whole eigenrays: the tracer's default) or "bellhop" (BELLHOP's
    # own geometric Gaussian beams, stepped and merged as it does them: `_bellhop.py`, `bellhop_compatible()`).
    arrivals: str = "exact"
    bellhop_step_m: float = 10.0  # "bellhop": BELLHOP's step `deltas` (the published runs: 10 m)

    @classmethod
    def exact(cls, **overrides) -> "TraceConfig":
        """The exact-ray arrivals (the default): exact rays in linear layers, whole eigenrays, Thorp absorption."""
        return cls(**({"arrivals": "exact"} | overrides))

    @classmethod
    def exact_first_order(cls, **overrides) -> "TraceConfig":
        """The exact rays with BELLHOP's beam-level simplifications: first-order beam delays (the ray's time plus
        the wavefront slope, no curvature) and arrivals merged only within 0.05 rad of phase (BELLHOP's PhaseTol),
        not whole eigenrays. These were the vehicle's settings before the exact() mode existed; they are kept by
        name so that both can be replayed on the field record (`vo replay --arrivals exact,exact1`) and the
        vehicle's choice made on that evidence (README, "Two ways to form arrivals")."""
        return cls(**({"arrivals": "exact", "beam_delay_order": 1, "merge_phase_tolerance_rad": 0.05} | overrides))

    @classmethod
    def bellhop_compatible(cls, **overrides) -> "TraceConfig":
        """Arrivals as BELLHOP forms them in the published runs ('AB' geometric Gaussian beams, 'NVWT', 3501 beams
        over the fan, 10 m steps): rays and the dynamic ray equations (p, q) stepped through the profile's
        N^2-linear samples with BELLHOP's step rules and interface conditions, its beam width (|q| / q0, at least
        min(0.2 f tau, pi lambda)), influence function and merging of arrivals (ArrMod). The beam knobs of the exact
        mode (beam_window_sigmas, min_beam_width_m, beam_delay_order, merge_phase_tolerance_rad,
        skip_unreachable_rays, absorption) do not apply: BELLHOP's own rules do."""
        return cls(**({"arrivals": "bellhop", "num_rays": icex20.BELLHOP_NUM_BEAMS, "absorption": False}
                      | overrides))

    def validate(self) -> None:
        """Raise `RayTraceConfigError` naming the first setting that is out of its meaningful range."""
        E = RayTraceConfigError
        low = check.number(self.min_angle_deg, "min_angle_deg", "deg", E)
        high = check.number(self.max_angle_deg, "max_angle_deg", "deg", E)
        if not (-89.9 <= low < high <= 89.9):
            raise E(f"launch angles must satisfy -89.9 <= min_angle_deg < max_angle_deg <= 89.9 deg, got {low}..{high}")
        check.integer(self.num_rays, "num_rays", 2, E)
        check.positive(self.frequency_hz, "frequency_hz", "Hz", E)
        check.positive(self.bottom_sound_speed_mps, "bottom_sound_speed_mps", "m/s", E)
        check.positive(self.bottom_density_ratio, "bottom_density_ratio", "", E)
        check.non_negative(self.bottom_attenuation_db_per_wavelength, "bottom_attenuation_db_per_wavelength", "dB", E)
        check.positive(self.beam_window_sigmas, "beam_window_sigmas", "", E)
        if self.min_beam_width_m is not None:
            check.positive(self.min_beam_width_m, "min_beam_width_m", "m", E)
        if self.beam_delay_order not in (0, 1, 2):
            raise E(f"beam_delay_order must be 0, 1 or 2, got {self.beam_delay_order!r}")
        if not (isinstance(self.merge_phase_tolerance_rad, (int, float)) and self.merge_phase_tolerance_rad >= 0):
            raise E(f"merge_phase_tolerance_rad must not be negative, got {self.merge_phase_tolerance_rad!r}")
        check.integer(self.arrival_capacity_per_receiver, "arrival_capacity_per_receiver", 1, E)
        if self.arrivals not in ARRIVAL_MODES:
            raise E(f"arrivals must be one of {ARRIVAL_MODES}, got {self.arrivals!r}")
        check.positive(self.bellhop_step_m, "bellhop_step_m", "m", E)

    def launch_angles_deg(self) -> np.ndarray:
        fan = launch_fan_deg(self.min_angle_deg, self.max_angle_deg, self.num_rays)
        # A perfectly horizontal ray sits on its own turning point; nudge it by a negligible angle to give it a side
        # (down) for the branch it starts on. The kernels trace it as the horizontal ray (`_kernels.launch_parameter`).
        return np.where(np.abs(fan) < 1e-9, 1e-9, fan)


@dataclass(frozen=True, eq=False)
class Medium:
    """A layered, range-independent water column from the surface (node 0 at 0 m) to a flat bottom."""

    depth_m: np.ndarray
    c_mps: np.ndarray
    name: str = "medium"
    # The profile's samples before layers were merged (`from_profile`): BELLHOP's nodes, between which the
    # "bellhop" arrivals take 1/c^2 linear. None: the nodes themselves.
    sample_depth_m: np.ndarray | None = None
    sample_c_mps: np.ndarray | None = None

    def __post_init__(self) -> None:
        # The kernels trust these arrays (node 0 is the surface, depth increases, c > 0, all finite): check them
        # once here, naming the depth of a bad node. A node repeated with its sound speed is merged (as in
        # SoundSpeedProfile, `_checks.profile_nodes`); a depth with two speeds is refused.
        depth = check.array(self.depth_m, "Medium depth_m", "m", low=0.0, error=ProfileError)
        c = np.atleast_1d(np.asarray(self.c_mps, dtype=np.float64))
        if c.shape == depth.shape:
            bad = np.flatnonzero(~np.isfinite(c))
            if bad.size:
                i = int(bad[0])
                raise ProfileError(f"Medium c_mps must be finite, got {float(c[i])!r} at {depth[i]:g} m (node {i})")
        c = check.array(c, "Medium c_mps", "m/s", low=0.0, strict_low=True, error=ProfileError)
        if depth.size < 2 or c.shape != depth.shape:
            raise ProfileError(f"Medium depth_m and c_mps must have the same length, at least 2, got {depth.size} and"
                               f" {c.size}")
        if depth[0] != 0.0:
            raise ProfileError(f"Medium depth_m must start at the surface (0 m), got {depth[0]:g} m")
        steps = np.diff(depth)
        if np.any(steps < 0.0) or np.any((steps == 0.0) & (c[:-1] != c[1:])):
            i = int(np.flatnonzero((steps < 0.0) | ((steps == 0.0) & (c[:-1] != c[1:])))[0])
            raise ProfileError(f"Medium depth_m must increase strictly, got {depth[i]:g} m then {depth[i + 1]:g} m at"
                               f" nodes {i} and {i + 1} ({c[i]:.6g} and {c[i + 1]:.6g} m/s)")
        depth, c = check.profile_nodes(depth, c, "Medium")
        if depth.size < 2:
            raise ProfileError(f"Medium needs at least 2 distinct depths, got only {depth[0]:g} m")
        object.__setattr__(self, "depth_m", depth)
        object.__setattr__(self, "c_mps", c)
        if (self.sample_depth_m is None) != (self.sample_c_mps is None):
            raise ProfileError("Medium sample_depth_m and sample_c_mps come together")
        if self.sample_depth_m is not None:
            samples = Medium(self.sample_depth_m, self.sample_c_mps, self.name)
            if samples.bottom_depth_m != self.bottom_depth_m:
                raise ProfileError(f"Medium samples end at {samples.bottom_depth_m:g} m, the nodes at"
                                   f" {self.bottom_depth_m:g} m")
            object.__setattr__(self, "sample_depth_m", samples.depth_m)
            object.__setattr__(self, "sample_c_mps", samples.c_mps)

    def samples(self) -> tuple[np.ndarray, np.ndarray]:
        """(depth_m, c_mps) of the profile's samples (the nodes if the medium was given as nodes)."""
        if self.sample_depth_m is None:
            return self.depth_m, self.c_mps
        return self.sample_depth_m, self.sample_c_mps

    @property
    def bottom_depth_m(self) -> float:
        return float(self.depth_m[-1])

    @classmethod
    def from_profile(
        cls,
        profile: SoundSpeedProfile,
        bottom_depth_m: float,
        method: Interpolation = "spline",
        grid_step_m: float = 1.0,
        layer_tolerance_mps: float = 0.002,
    ) -> "Medium":
        """Sample `profile` every `grid_step_m` to the bottom with `method`, then merge layers within tolerance."""
        if not isinstance(profile, SoundSpeedProfile):
            raise ProfileError(f"profile must be a SoundSpeedProfile, got {type(profile).__name__}")
        bottom_depth_m = check.positive(bottom_depth_m, "bottom_depth_m (the bottom depth)", "m")
        grid_step_m = check.positive(grid_step_m, "grid_step_m", "m")
        layer_tolerance_mps = check.non_negative(layer_tolerance_mps, "layer_tolerance_mps", "m/s")
        if method not in INTERPOLATIONS:
            raise ProfileError(f"method must be one of {INTERPOLATIONS}, got {method!r}")
        samples = math.floor(bottom_depth_m / grid_step_m) + 1
        if samples > check.MAX_PROFILE_SAMPLES:
            raise GeometryError(f"grid_step_m {grid_step_m:g} m to bottom_depth_m {bottom_depth_m:g} m is {samples:.3g}"
                                f" samples, more than the tracer takes ({check.MAX_PROFILE_SAMPLES}); use a coarser step")
        sampled = profile.on_uniform_grid(bottom_depth_m, grid_step_m, method)
        keep = K.simplify_polyline(sampled.depth_m, sampled.c_mps, float(layer_tolerance_mps))
        return cls(np.ascontiguousarray(sampled.depth_m[keep]), np.ascontiguousarray(sampled.c_mps[keep]), profile.name,
                   sampled.depth_m, sampled.c_mps)

    def sound_speed(self, depth_m) -> np.ndarray:
        return np.interp(depth_m, self.depth_m, self.c_mps)

    def with_source(self, source_depth_m: float) -> tuple[np.ndarray, np.ndarray, int]:
        """Node arrays with the source depth inserted as a node (the profile is unchanged), and its index."""
        zs = check.depth(source_depth_m, "source_depth_m", self.bottom_depth_m, open_interval=True)
        i = int(np.searchsorted(self.depth_m, zs))
        if i < self.depth_m.size and abs(self.depth_m[i] - zs) < 1e-9:
            return self.depth_m, self.c_mps, i
        z = np.insert(self.depth_m, i, zs)
        c = np.insert(self.c_mps, i, float(np.interp(zs, self.depth_m, self.c_mps)))
        return np.ascontiguousarray(z), np.ascontiguousarray(c), i


@dataclass(frozen=True, eq=False)
class Arrivals:
    """Arrivals at a receiver grid: one row per eigenray per receiver (arrays of equal length)."""

    ranges_m: np.ndarray  # the grid's ranges
    depths_m: np.ndarray  # the grid's depths
    range_index: np.ndarray
    depth_index: np.ndarray
    delay_s: np.ndarray
    amplitude: np.ndarray  # pressure amplitude re a unit source at 1 m
    launch_angle_deg: np.ndarray  # positive down
    arrival_angle_deg: np.ndarray  # positive down
    surface_bounces: np.ndarray
    bottom_bounces: np.ndarray
    upper_turning_points: np.ndarray
    lower_turning_points: np.ndarray

    def __len__(self) -> int:
        return int(self.delay_s.size)

    @property
    def bounces(self) -> np.ndarray:
        """Surface plus bottom bounces (the bounce count of the group velocity criteria)."""
        return self.surface_bounces + self.bottom_bounces


def _receiver_ranges(values) -> np.ndarray:
    return check.array(values, "ranges_m (receiver ranges)", "m", 0.0, check.MAX_RANGE_M, strict_low=True)


def _receiver_depths(values, bottom_depth_m: float) -> np.ndarray:
    return check.array(values, "depths_m (receiver depths)", "m", 0.0, bottom_depth_m)


@dataclass(frozen=True)
class _BeamSettings:
    """The tracer knobs the arrival kernels take as numbers, derived once from a TraceConfig and the source."""

    angles_rad: np.ndarray
    d_angle_rad: float
    sigma_min_m: float
    absorption_db_per_m: float
    merge_tolerance_s: float

    @classmethod
    def of(cls, config: TraceConfig, c_source_mps: float) -> "_BeamSettings":
        angles = np.radians(config.launch_angles_deg())
        wavelength = c_source_mps / config.frequency_hz
        sigma_min = config.min_beam_width_m if config.min_beam_width_m is not None else math.pi * wavelength
        absorption = thorp_db_per_km(config.frequency_hz) / 1000.0 if config.absorption else 0.0
        merge = config.merge_phase_tolerance_rad / (2.0 * math.pi * config.frequency_hz)
        return cls(angles, float(angles[1] - angles[0]), float(sigma_min), absorption, merge)


def _collect_arrivals(run, ranges: np.ndarray, depths: np.ndarray, config: TraceConfig) -> Arrivals:
    """Call an arrival kernel (`run(table, capacity) -> count`, -1 when full) with room to spare, as Arrivals."""
    capacity = config.arrival_capacity_per_receiver * ranges.size * depths.size
    while True:
        table = np.empty((capacity, 10))
        count = run(table, capacity)
        if count >= 0:
            break
        capacity *= 4
    table = table[:count]
    return Arrivals(
        ranges_m=ranges,
        depths_m=depths,
        range_index=table[:, 0].astype(np.int64),
        depth_index=table[:, 1].astype(np.int64),
        delay_s=table[:, 2].copy(),
        amplitude=table[:, 3].copy(),
        launch_angle_deg=np.degrees(table[:, 4]),
        arrival_angle_deg=np.degrees(table[:, 5]),
        surface_bounces=table[:, 6].astype(np.int64),
        bottom_bounces=table[:, 7].astype(np.int64),
        upper_turning_points=table[:, 8].astype(np.int64),
        lower_turning_points=table[:, 9].astype(np.int64),
    )


def _check_medium_and_config(medium, config) -> None:
    if not isinstance(medium, Medium):
        raise GeometryError(f"medium must be a Medium, got {type(medium).__name__}")
    if not isinstance(config, TraceConfig):
        raise RayTraceConfigError(f"config must be a TraceConfig, got {type(config).__name__}")
    config.validate()


def trace_arrivals(
    medium: Medium,
    source_depth_m: float,
    ranges_m,
    depths_m,
    config: TraceConfig = TraceConfig(),
) -> Arrivals:
    """Eigenray arrivals from a source at `source_depth_m` on the grid `ranges_m` x `depths_m`.

    Every ray is traced afresh; `build_ray_table` keeps the rays of a source depth for repeated use."""
    _check_medium_and_config(medium, config)
    z, c, source_index = medium.with_source(source_depth_m)
    ranges = _receiver_ranges(ranges_m)
    depths = _receiver_depths(depths_m, medium.bottom_depth_m)
    if config.arrivals == "bellhop":
        return _bellhop_arrivals(medium, float(z[source_index]), [(ranges, depths)], config)[0]
    beam = _BeamSettings.of(config, float(c[source_index]))

    def run(table, capacity):
        return K.trace_arrivals(
            z, c, source_index, beam.angles_rad, beam.d_angle_rad, ranges, depths, beam.sigma_min_m,
            beam.absorption_db_per_m, config.bottom_sound_speed_mps, config.bottom_attenuation_db_per_wavelength,
            config.bottom_density_ratio, config.beam_window_sigmas, config.beam_delay_order,
            beam.merge_tolerance_s, config.skip_unreachable_rays, table, capacity,
        )

    return _collect_arrivals(run, ranges, depths, config)


@dataclass(frozen=True, eq=False)
class RayTable:
    """Every ray of the launch fan from one source depth, each tabulated once as its descending half-cycle.

    A range-independent ray repeats its half-cycle, so the table answers `arrivals` at any receivers with the
    same values as `trace_arrivals` (to the bit) without tracing again. Build it with `build_ray_table`.
    """

    medium: Medium
    source_depth_m: float
    config: TraceConfig
    rows: np.ndarray  # (total rows, K.NUM_COLS): the stacked half-cycles
    rays: np.ndarray  # (num_rays, K.NUM_RAY): per-ray constants, offset and row count
    node_depth_m: np.ndarray  # the medium's nodes with the source depth inserted
    node_c_mps: np.ndarray
    c_source_mps: float
    _beam: _BeamSettings

    @property
    def nbytes(self) -> int:
        """Memory held by the table (bytes)."""
        return int(self.rows.nbytes + self.rays.nbytes + self.node_depth_m.nbytes + self.node_c_mps.nbytes)

    def arrivals(self, ranges_m, depths_m) -> Arrivals:
        """Eigenray arrivals on the grid `ranges_m` x `depths_m` (as `trace_arrivals` with this table's source)."""
        ranges = _receiver_ranges(ranges_m)
        depths = _receiver_depths(depths_m, self.medium.bottom_depth_m)
        beam, config = self._beam, self.config

        def run(table, capacity):
            return K.arrivals_from_tables(
                self.node_depth_m, self.node_c_mps, self.rows, self.rays, self.c_source_mps, beam.d_angle_rad, ranges, depths, beam.sigma_min_m,
                beam.absorption_db_per_m, config.beam_window_sigmas, config.beam_delay_order,
                beam.merge_tolerance_s, config.skip_unreachable_rays, table, capacity,
            )

        return _collect_arrivals(run, ranges, depths, config)


def build_ray_table(medium: Medium, source_depth_m: float, config: TraceConfig = TraceConfig()) -> RayTable:
    """Tabulate every ray of `config`'s launch fan from `source_depth_m` (m) in `medium`."""
    _check_medium_and_config(medium, config)
    if config.arrivals == "bellhop":
        raise RayTraceConfigError("bellhop arrivals step every ray to its receivers, so they have no ray table:"
                                  " use trace_arrivals or trace_arrivals_batch")
    z, c, source_index = medium.with_source(source_depth_m)
    beam = _BeamSettings.of(config, float(c[source_index]))
    rows, rays = K.build_ray_tables(
        z, c, source_index, beam.angles_rad, config.bottom_sound_speed_mps,
        config.bottom_attenuation_db_per_wavelength, config.bottom_density_ratio,
    )
    z, c = z.copy(), c.copy()  # the table's own, read-only: with_source may hand out the medium's arrays
    for array in (rows, rays, z, c):
        array.flags.writeable = False
    return RayTable(medium, float(source_depth_m), config, rows, rays, z, c, float(c[source_index]), beam)


def trace_arrivals_batch(medium: Medium, source_depth_m: float, grids, config: TraceConfig = TraceConfig()) -> list[Arrivals]:
    """`trace_arrivals` for many receiver grids [(ranges_m, depths_m), ...] from one source: each ray is traced once
    for all of them (a ray table in the exact mode, one pass of BELLHOP's beams in the bellhop mode)."""
    _check_medium_and_config(medium, config)
    z, _, source_index = medium.with_source(source_depth_m)
    checked = [(_receiver_ranges(r), _receiver_depths(d, medium.bottom_depth_m)) for r, d in grids]
    if not checked:
        return []
    if config.arrivals == "bellhop":
        return _bellhop_arrivals(medium, float(z[source_index]), checked, config)
    table = build_ray_table(medium, source_depth_m, config)
    return [table.arrivals(r, d) for r, d in checked]


def _bottom_sound_speed(config: TraceConfig) -> complex:
    """The bottom's complex sound speed as BELLHOP's CRCI makes it (dB per wavelength plus Thorp, 'WT')."""
    f = config.frequency_hz
    c = config.bottom_sound_speed_mps
    f2 = (f / 1000.0) ** 2
    thorp_db_per_km_bellhop = 3.3e-3 + 0.11 * f2 / (1.0 + f2) + 44.0 * f2 / (4100.0 + f2) + 3e-4 * f2
    alpha = config.bottom_attenuation_db_per_wavelength * f / (8.6858896 * c) + thorp_db_per_km_bellhop / 8685.8896
    return complex(c, alpha * c * c / (2.0 * math.pi * f))


def _bellhop_arrivals(medium: Medium, source_depth_m: float, grids, config: TraceConfig) -> list[Arrivals]:
    """BELLHOP's arrivals (`_bellhop.arrivals`) on several grids at once: their range entries sorted together."""
    from . import _bellhop as B

    z, c = medium.samples()
    entry_range, entry_grid, entry_index, first, depths_flat = [], [], [], [], []
    offset = 0
    for g, (ranges, depths) in enumerate(grids):
        for i, r in enumerate(ranges):
            entry_range.append(r)
            entry_grid.append(g)
            entry_index.append(i)
            first.append(offset)
            depths_flat.append(depths)
            offset += depths.size
    order = np.argsort(np.asarray(entry_range), kind="stable")
    rx_r = np.ascontiguousarray(np.asarray(entry_range)[order])
    counts = np.array([depths_flat[k].size for k in order], dtype=np.int64)
    rx_first = np.ascontiguousarray(np.concatenate(([0], np.cumsum(counts)[:-1])).astype(np.int64))
    rx_z = np.ascontiguousarray(np.concatenate([depths_flat[k] for k in order]))
    # The fan as BELLHOP builds it (SubTab: alpha_1 + i * step, in degrees, then radians).
    n = config.num_rays
    step_deg = (config.max_angle_deg - config.min_angle_deg) / (n - 1)
    angles = (config.min_angle_deg + np.arange(n) * step_deg) * (math.pi / 180.0)
    cp = _bottom_sound_speed(config)
    count, rows = B.arrivals(np.ascontiguousarray(z), np.ascontiguousarray(c), source_depth_m, angles,
                             float(angles[1] - angles[0]), float(config.frequency_hz), float(config.bellhop_step_m),
                             cp.real, cp.imag, float(config.bottom_density_ratio), rx_r, rx_first, counts, rx_z)
    rows = rows[:count].astype(np.float64)
    entry = rows[:, B.A_RANGE].astype(np.int64)
    original = order[entry]  # the entry's index in the unsorted list
    grid_of = np.asarray(entry_grid, dtype=np.int64)[original]
    index_of = np.asarray(entry_index, dtype=np.int64)[original]
    out = []
    for g, (ranges, depths) in enumerate(grids):
        mine = np.flatnonzero(grid_of == g)
        r = rows[mine]
        none = np.full(mine.size, -1, dtype=np.int64)  # BELLHOP does not count turning points
        out.append(Arrivals(
            ranges_m=ranges, depths_m=depths, range_index=index_of[mine], depth_index=r[:, B.A_DEPTH].astype(np.int64),
            delay_s=r[:, B.A_DELAY].copy(), amplitude=r[:, B.A_AMP].copy(), launch_angle_deg=r[:, B.A_SRC].copy(),
            arrival_angle_deg=r[:, B.A_RCV].copy(), surface_bounces=r[:, B.A_NTOP].astype(np.int64),
            bottom_bounces=r[:, B.A_NBOT].astype(np.int64), upper_turning_points=none, lower_turning_points=none,
        ))
    return out


@dataclass(frozen=True, eq=False)
class RayPaths:
    """Ray positions sampled in range: arrays of shape (num_rays, num_ranges)."""

    launch_angle_deg: np.ndarray
    range_m: np.ndarray
    depth_m: np.ndarray
    travel_time_s: np.ndarray
    surface_bounces: np.ndarray
    bottom_bounces: np.ndarray


def _positions(medium: Medium, source_depth_m: float, angles_deg, ranges_m) -> tuple[np.ndarray, np.ndarray]:
    _check_medium_and_config(medium, TraceConfig())
    z, c, source_index = medium.with_source(source_depth_m)
    angles = check.launch_angles(angles_deg)
    # A perfectly horizontal ray sits on its own turning point; nudge it by a negligible angle.
    angles = np.where(np.abs(angles) < 1e-9, 1e-9, angles)
    ranges = check.array(ranges_m, "ranges_m", "m", 0.0, check.MAX_RANGE_M)
    out = np.empty((angles.size, ranges.size, K.NUM_OUT))
    K.trace_positions(z, c, source_index, np.radians(angles), ranges, out)
    return angles, out


def trace_paths(medium: Medium, source_depth_m: float, angles_deg, max_range_m: float, step_m: float = 5.0) -> RayPaths:
    """Ray paths from the source to `max_range_m`, sampled every `step_m` of range (exact at each sample)."""
    max_range_m = check.positive(max_range_m, "max_range_m", "m")
    if max_range_m > check.MAX_RANGE_M:
        raise GeometryError(f"max_range_m must be <= {check.MAX_RANGE_M:g} m, got {max_range_m:g} m")
    step_m = check.positive(step_m, "step_m", "m")
    ranges = np.append(np.arange(0.0, max_range_m, step_m), max_range_m)
    angles, out = _positions(medium, source_depth_m, angles_deg, ranges)
    r = np.broadcast_to(ranges, out.shape[:2]).copy()
    return RayPaths(
        angles, r, out[:, :, K.OUT_Z], out[:, :, K.OUT_TAU],
        out[:, :, K.OUT_NSURF].astype(np.int64), out[:, :, K.OUT_NBOT].astype(np.int64),
    )


def timefronts(medium: Medium, source_depth_m: float, angles_deg, times_s) -> tuple[np.ndarray, np.ndarray]:
    """(range_m, depth_m), each of shape (num_angles, num_times): ray positions at the given travel times."""
    _check_medium_and_config(medium, TraceConfig())
    z, c, source_index = medium.with_source(source_depth_m)
    angles = check.launch_angles(angles_deg)
    angles = np.where(np.abs(angles) < 1e-9, 1e-9, angles)
    # No ray outruns the fastest sound speed, so this bound keeps every range within MAX_RANGE_M.
    times = check.array(times_s, "times_s", "s", 0.0, check.MAX_RANGE_M / float(np.max(c)))
    ranges = np.empty((angles.size, times.size))
    depths = np.empty_like(ranges)
    out = np.empty((1, K.NUM_OUT))
    for i, angle in enumerate(np.radians(angles)):
        K.range_at_time(z, c, source_index, float(angle), times, ranges[i])
        for k in range(times.size):
            K.trace_positions(z, c, source_index, np.array([angle]), ranges[i, k : k + 1], out[None])
            depths[i, k] = out[0, K.OUT_Z]
    return ranges, depths
