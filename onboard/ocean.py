"""The Virtual Ocean: the one object that vehicle and operator share.

A `VirtualOcean` is an EOF set (a VO file), the weights applied to it or a per-level base offset, the flat bottom
depth and the interpolant of the profile. From these it derives the layered `Medium` the tracer uses, the EOF-set
id, a `profile_hash` of the numbers that define the medium and the 16-bit `weights_hash16` that VehicleStatus
reports. It is immutable: an operator's command gives a new ocean (`with_weights`, `with_base_offset`,
`selected`), so whoever holds the old one keeps a consistent view of it.

Profile on the set's depth levels: ``c = (baseval + d) + eofs.T @ w``. ``d`` is the base offset
(EnvironmentBaseOffset): linear in depth between the listed levels, equal to the shallowest listed offset above
them and to the deepest one below (``numpy.interp``), zero when none is listed. Commands and their semantics:

- `with_weights(w)`: EnvironmentUpdate. A full vector replaces the weights; a mapping {EOF number (1-based):
  weight} changes only the listed EOFs. The base offset stays.
- `with_base_offset({level: offset_mps})`: EnvironmentBaseOffset. Replaces the offset (an empty mapping removes
  it) and sets every weight to zero.
- `selected()`: EnvironmentSelect of this set: the file's baseval, all weights zero, no offset.

Ray tables. `ray_table(source_depth_m)` keeps every ray of the launch fan from one source depth, in a bounded
LRU shared by all oceans of the process and keyed by (profile hash, source depth, tracer settings): the profile
changes rarely and the beacons' depths are few, so each OWTT is evaluated against tables built once
(`group_velocity`). A new profile gets new tables; the old ones age out.
"""

from __future__ import annotations

import hashlib
import math
import struct
import threading
from collections import OrderedDict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from . import icex20
from .acoustics import check_depth, check_positive
from .acoustics.errors import GeometryError, ProfileError
from .acoustics.gvel import GroupVelocityConfig, GroupVelocityEstimate, estimate_group_velocity, receiver_grid
from .acoustics.profile import INTERPOLATIONS, Interpolation, SoundSpeedProfile, harmonic_mean_speed
from .acoustics.raytrace import Medium, RayTable, TraceConfig, build_ray_table, trace_arrivals
from .acoustics.vofile import EofSet, read_vo_file

__all__ = ["VirtualOcean", "weights_hash16", "RayTableCache", "ray_tables", "WEIGHT_RESOLUTION_MPS",
           "OFFSET_RESOLUTION_MPS"]

#: The wire resolutions of EnvironmentUpdate weights and EnvironmentBaseOffset offsets (environment.toml): the
#: hashes quantise to them, so the values topside sent and the values the vehicle decoded hash alike.
WEIGHT_RESOLUTION_MPS = 0.001
OFFSET_RESOLUTION_MPS = 0.01

# How every VirtualOcean turns its profile into a Medium (part of the profile hash).
_GRID_STEP_M = 1.0
_LAYER_TOLERANCE_MPS = 0.002


def _wire_code(value: float, resolution: float) -> int:
    """The codec's wire code of `value` at `resolution`: rounded half up, as codec/bits/fields.py does."""
    return int(math.floor(value * (1.0 / resolution) + 0.5))


def weights_hash16(set_id: int, weights: Iterable[float], base_offset: Mapping[int, float] | None = None) -> int:
    """The 16-bit hash of an applied environment that VehicleStatus.weights_hash carries; topside computes the same.

    Input, in this order, big-endian: the ASCII tag ``VO-WH1``; the set id (uint32); the number of weights (uint8);
    each weight as its wire code at 0.001 m/s (int32: ``floor(w * 1000 + 0.5)``); the number of base offsets
    (uint8); then per offset, by increasing level, the level (uint8) and its code at 0.01 m/s (int16:
    ``floor(d * 100 + 0.5)``). The hash is the first two bytes of the SHA-256 of that, as a big-endian number.
    Quantising first makes the hash of what was sent equal the hash of what was decoded.
    """
    values = [float(w) for w in weights]
    offsets = dict(base_offset or {})
    parts = [b"VO-WH1", (int(set_id) & 0xFFFFFFFF).to_bytes(4, "big"), len(values).to_bytes(1, "big")]
    parts += [_wire_code(w, WEIGHT_RESOLUTION_MPS).to_bytes(4, "big", signed=True) for w in values]
    parts.append(len(offsets).to_bytes(1, "big"))
    for level in sorted(offsets):
        parts.append(int(level).to_bytes(1, "big"))
        parts.append(_wire_code(float(offsets[level]), OFFSET_RESOLUTION_MPS).to_bytes(2, "big", signed=True))
    return int.from_bytes(hashlib.sha256(b"".join(parts)).digest()[:2], "big")


@dataclass(frozen=True, eq=False)
class VirtualOcean:
    """An EOF set with its applied weights or base offset, over a flat bottom. Build with the class methods."""

    eof_set: EofSet
    weights: np.ndarray  # (K,) m/s, read-only
    base_offset: tuple[tuple[int, float], ...] = ()  # (level, offset m/s), increasing level
    bottom_depth_m: float = icex20.BOTTOM_DEPTH_M
    interpolation: Interpolation = "spline"
    name: str = ""

    def __post_init__(self) -> None:
        weights = np.array(self.weights, dtype=np.float64)
        if weights.shape != (self.eof_set.num_eofs,):
            raise ProfileError(f"weights: expected {self.eof_set.num_eofs} values for EOF set {self.eof_set.name!r},"
                               f" got shape {weights.shape}")
        if not np.all(np.isfinite(weights)):
            raise ProfileError(f"weights must be finite, got {weights.tolist()}")
        weights.flags.writeable = False
        object.__setattr__(self, "weights", weights)
        object.__setattr__(self, "base_offset", _checked_offset(dict(self.base_offset), self.eof_set.num_depth))
        if not (isinstance(self.bottom_depth_m, (int, float)) and math.isfinite(self.bottom_depth_m)
                and self.bottom_depth_m > 0):
            raise GeometryError(f"bottom_depth_m must be a positive number of metres, got {self.bottom_depth_m!r}")
        object.__setattr__(self, "bottom_depth_m", float(self.bottom_depth_m))
        if self.interpolation not in INTERPOLATIONS:
            raise ProfileError(f"interpolation must be one of {INTERPOLATIONS}, got {self.interpolation!r}")
        if not self.name:
            object.__setattr__(self, "name", self.eof_set.name)

    # Constructors ----------------------------------------------------------------------------------------------

    @classmethod
    def from_eof_set(cls, eof_set: EofSet, weights=None, bottom_depth_m: float = icex20.BOTTOM_DEPTH_M,
                     interpolation: Interpolation = "spline", base_offset: Mapping[int, float] | None = None,
                     name: str = "") -> "VirtualOcean":
        """An ocean on `eof_set` with `weights` (None: all zero) or a `base_offset` {level: m/s} (not both)."""
        if weights is not None and base_offset:
            raise ProfileError("a base offset comes with all weights zero; give weights or base_offset, not both")
        w = np.zeros(eof_set.num_eofs) if weights is None else weights
        return cls(eof_set, w, tuple((base_offset or {}).items()), bottom_depth_m, interpolation, name)

    @classmethod
    def from_file(cls, path: str | Path, weights=None, bottom_depth_m: float = icex20.BOTTOM_DEPTH_M,
                  interpolation: Interpolation = "spline", name: str = "") -> "VirtualOcean":
        """Read a VO file (raises `VirtualOceanFileError`) and apply `weights` (None: all zero)."""
        return cls.from_eof_set(read_vo_file(path), weights, bottom_depth_m, interpolation, name=name)

    @classmethod
    def from_profile(cls, profile: SoundSpeedProfile, bottom_depth_m: float = icex20.BOTTOM_DEPTH_M,
                     interpolation: Interpolation = "spline") -> "VirtualOcean":
        """A fixed profile (a CTD cast, a model analysis) as an ocean: an EOF set with no EOFs on its levels."""
        eof_set = EofSet(profile.depth_m, profile.c_mps, np.empty((0, profile.depth_m.size)), np.empty((0, 0)),
                         np.empty((0, 0)), name=profile.name)
        return cls.from_eof_set(eof_set, None, bottom_depth_m, interpolation)

    # Derivations: each returns a new ocean ---------------------------------------------------------------------

    def with_weights(self, weights) -> "VirtualOcean":
        """New weights (EnvironmentUpdate): a full vector of K values, or {EOF number (1-based): weight} to change
        only those EOFs. The base offset, bottom and interpolant stay."""
        if isinstance(weights, Mapping):
            new = self.weights.copy()
            for index, value in weights.items():
                if not (isinstance(index, (int, np.integer)) and 1 <= index <= self.eof_set.num_eofs):
                    raise ProfileError(f"weights: EOF number {index!r} is outside 1..{self.eof_set.num_eofs}")
                new[int(index) - 1] = value
            weights = new
        return VirtualOcean(self.eof_set, weights, self.base_offset, self.bottom_depth_m, self.interpolation, self.name)

    def with_base_offset(self, offsets: Mapping[int, float]) -> "VirtualOcean":
        """A base offset {level (0-based): m/s} (EnvironmentBaseOffset) with all weights zero; {} removes it."""
        return VirtualOcean(self.eof_set, np.zeros(self.eof_set.num_eofs), tuple(dict(offsets).items()),
                            self.bottom_depth_m, self.interpolation, self.name)

    def selected(self) -> "VirtualOcean":
        """This set as EnvironmentSelect leaves it: the file's baseval, all weights zero, no offset."""
        return VirtualOcean(self.eof_set, np.zeros(self.eof_set.num_eofs), (), self.bottom_depth_m,
                            self.interpolation, self.name)

    # What the ocean is -----------------------------------------------------------------------------------------

    @cached_property
    def set_id(self) -> int:
        """The 32-bit EOF-set id (a content hash of the set; see `onboard.acoustics.vofile`)."""
        return self.eof_set.set_id

    @cached_property
    def level_speeds_mps(self) -> np.ndarray:
        """Sound speed (m/s) on the set's depth levels: (baseval + d) + eofs.T @ w."""
        base = self.eof_set.baseval_mps
        if self.base_offset:
            levels, offsets = zip(*self.base_offset)
            base = base + np.interp(self.eof_set.depth_m, self.eof_set.depth_m[list(levels)], offsets)
        speeds = base + self.eof_set.eofs.T @ self.weights
        speeds.flags.writeable = False
        return speeds

    @cached_property
    def profile(self) -> SoundSpeedProfile:
        """The profile as nodes on the set's levels (interpolate it, never the EOFs)."""
        return SoundSpeedProfile(self.eof_set.depth_m, self.level_speeds_mps, self.name)

    @cached_property
    def medium(self) -> Medium:
        """The layered medium of the tracer: the profile sampled every metre to the bottom with the interpolant."""
        return Medium.from_profile(self.profile, self.bottom_depth_m, self.interpolation, _GRID_STEP_M,
                                   _LAYER_TOLERANCE_MPS)

    @cached_property
    def profile_hash(self) -> str:
        """16 hex digits: SHA-256 of the numbers that define the medium (level depths and speeds as float64
        little-endian, bottom depth, interpolant, grid step and layer tolerance). Equal hashes, equal media."""
        digest = hashlib.sha256(b"virtual-ocean profile v1\0")
        digest.update(struct.pack("<I", self.eof_set.num_depth))
        digest.update(np.ascontiguousarray(self.eof_set.depth_m, dtype="<f8").tobytes())
        digest.update(np.ascontiguousarray(self.level_speeds_mps, dtype="<f8").tobytes())
        digest.update(struct.pack("<ddd", self.bottom_depth_m, _GRID_STEP_M, _LAYER_TOLERANCE_MPS))
        digest.update(self.interpolation.encode("ascii"))
        return digest.hexdigest()[:16]

    @cached_property
    def weights_hash16(self) -> int:
        """VehicleStatus.weights_hash of this ocean (formula: `weights_hash16`)."""
        return weights_hash16(self.set_id, self.weights, dict(self.base_offset))

    def harmonic_mean_speed(self, z1_m: float, z2_m: float) -> float:
        """Harmonic mean sound speed (m/s) of the medium between two depths: the no-arrival fallback."""
        return harmonic_mean_speed(self.medium.depth_m, self.medium.c_mps, check_depth(z1_m, "z1_m", self.bottom_depth_m),
                                   check_depth(z2_m, "z2_m", self.bottom_depth_m))

    def __repr__(self) -> str:
        offset = f", base_offset={dict(self.base_offset)}" if self.base_offset else ""
        return (f"VirtualOcean({self.name!r}, set 0x{self.set_id:08x}, weights={np.round(self.weights, 3).tolist()}"
                f"{offset}, bottom {self.bottom_depth_m:g} m, {self.interpolation}, profile {self.profile_hash})")

    # Ranging ---------------------------------------------------------------------------------------------------

    def ray_table(self, source_depth_m: float, config: TraceConfig | None = None) -> RayTable:
        """Every ray of the launch fan from `source_depth_m`, from the shared cache (built on first use)."""
        config = GroupVelocityConfig().trace if config is None else config
        source = check_depth(source_depth_m, "source_depth_m", self.bottom_depth_m, open_interval=True)
        config.validate()
        return ray_tables.get(self, source, config)

    def prebuild_ray_tables(self, source_depths_m: Iterable[float], config: TraceConfig | None = None) -> None:
        """Build the tables for these source depths now (e.g. right after an update, off the serial loop)."""
        for depth in source_depths_m:
            self.ray_table(depth, config)

    def group_velocity(self, source_depth_m: float, receiver_depth_m: float, seed_range_m: float, owtt_s: float,
                       config: GroupVelocityConfig = GroupVelocityConfig(),
                       seed_sigma_m: float = 0.0) -> dict[str, GroupVelocityEstimate]:
        """MBC and NBC estimates for one OWTT, evaluated against the cached ray table of the source depth (with
        BELLHOP's arrivals, `TraceConfig.bellhop_compatible()`, every beam is stepped again instead).

        The same answer as `estimate_group_velocity(self.medium, ...)`, which traces every ray again."""
        source = check_depth(source_depth_m, "source_depth_m", self.bottom_depth_m, open_interval=True)
        receiver = check_depth(receiver_depth_m, "receiver_depth_m", self.bottom_depth_m)
        check_positive(seed_range_m, "seed_range_m", "m")
        check_positive(owtt_s, "owtt_s", "s")
        config.validate()
        ranges, depths = receiver_grid(seed_range_m, receiver, config, self.bottom_depth_m)
        if config.trace.arrivals == "bellhop":
            # BELLHOP's beams are stepped to the receivers every time: there is no table to keep.
            arrivals = trace_arrivals(self.medium, source, ranges, depths, config.trace)
        else:
            arrivals = ray_tables.get(self, source, config.trace).arrivals(ranges, depths)
        return estimate_group_velocity(self.medium, source, receiver, seed_range_m, owtt_s, config, arrivals,
                                       seed_sigma_m)


def _checked_offset(offsets: dict, num_levels: int) -> tuple[tuple[int, float], ...]:
    checked = []
    for level, offset in offsets.items():
        if not (isinstance(level, (int, np.integer)) and 0 <= level < num_levels):
            raise ProfileError(f"base_offset: level {level!r} is outside 0..{num_levels - 1}")
        value = float(offset)
        if not math.isfinite(value):
            raise ProfileError(f"base_offset: offset at level {level} must be finite, got {offset!r}")
        checked.append((int(level), value))
    return tuple(sorted(checked))


class RayTableCache:
    """A bounded, thread-safe LRU of ray tables, keyed by (profile hash, source depth, tracer settings).

    Bounded by memory (`max_bytes`; the least recently used tables go first, the newest always stays). A table
    that another thread is building is waited for, not built twice.
    """

    def __init__(self, max_bytes: int = 96 * 2**20):
        if max_bytes <= 0:
            raise ValueError(f"max_bytes must be positive, got {max_bytes}")
        self.max_bytes = int(max_bytes)
        self._tables: OrderedDict[tuple, RayTable] = OrderedDict()
        self._building: dict[tuple, threading.Event] = {}
        self._lock = threading.Lock()
        self.hits = 0
        self.builds = 0

    def get(self, ocean: VirtualOcean, source_depth_m: float, config: TraceConfig) -> RayTable:
        key = (ocean.profile_hash, float(source_depth_m), config)
        while True:
            with self._lock:
                table = self._tables.get(key)
                if table is not None:
                    self._tables.move_to_end(key)
                    self.hits += 1
                    return table
                pending = self._building.get(key)
                if pending is None:
                    pending = self._building[key] = threading.Event()
                    break
            pending.wait()  # another thread is building it; then look again
        try:
            table = build_ray_table(ocean.medium, source_depth_m, config)
            with self._lock:
                self._tables[key] = table
                self.builds += 1
                self._evict()
            return table
        finally:
            with self._lock:
                del self._building[key]
            pending.set()

    def _evict(self) -> None:
        while len(self._tables) > 1 and sum(t.nbytes for t in self._tables.values()) > self.max_bytes:
            self._tables.popitem(last=False)

    def discard_other_profiles(self, profile_hash: str) -> int:
        """Drop the tables of every profile but `profile_hash`; returns how many went. For a process that has
        switched to a new ocean: the old tables would otherwise stay resident until the byte budget pushes them out."""
        with self._lock:
            stale = [key for key in self._tables if key[0] != profile_hash]
            for key in stale:
                del self._tables[key]
        return len(stale)

    def holds(self, ocean: VirtualOcean, source_depth_m: float, config: TraceConfig | None = None) -> bool:
        """Whether the table of `ocean` from `source_depth_m` is built (without building it or touching the LRU)."""
        config = GroupVelocityConfig().trace if config is None else config
        with self._lock:
            return (ocean.profile_hash, float(source_depth_m), config) in self._tables

    @property
    def nbytes(self) -> int:
        with self._lock:
            return sum(t.nbytes for t in self._tables.values())

    def __len__(self) -> int:
        with self._lock:
            return len(self._tables)

    def clear(self) -> None:
        with self._lock:
            self._tables.clear()


#: The process's ray tables: an ICEX20 table is 10-11 MiB (3600 rays; mirrored rays share their rows), the default
#: budget (96 MiB) holds eight. Set `ray_tables.max_bytes` to change it; the newest table always stays.
ray_tables = RayTableCache()
