"""Quality control of raw profiles, vectorised over all samples, with a count for every reason.

Per sample (the value is set to NaN and counted; the profile stays):
- *range*: depth, temperature, salinity and sound speed outside physical bounds;
- *spike*: the Argo spike test (Argo quality control manual, test 9): with neighbours v1, v3 of v2,
  ``|v2 - (v1 + v3)/2| - |(v3 - v1)/2|`` above a threshold that is looser above 500 dbar than below.
  Temperature 6 / 2 degC and salinity 0.9 / 0.3 PSU are Argo's; sound speed 27 / 9 m/s are Argo's temperature
  thresholds times dc/dT ~ 4.6 m/s per degC, for sound velocimeter data without T and S.

Per profile:
- *duplicates* (first, before anything else): a profile whose samples (depth, T, S, c) are identical to an earlier
  one's is removed; counted as ``duplicate_profile`` when time and position also match (the same file given twice,
  the same ITP profile in two downloads) and as ``duplicate_values`` otherwise (a copy relabelled). Left in, such
  copies weight the EOFs towards one cast, and a set of copies has no variance at all. Only duplicates inside one
  chunk are seen: the in-memory build is one chunk; a Dask build sees those within each chunk;
- *non-monotonic depth* (mixed down- and up-casts, as the ICEX20 RBR casts): ``sort`` re-sorts the samples and
  averages them in ``bin_m`` bins (the TDA bins casts to 1 m), ``reject`` drops the profile;
- *no valid samples*: nothing left with a sound speed.

Sound speed is computed where it is missing and T and S are valid, with the chosen equation of
`onboard.acoustics.soundspeed` (UNESCO by default: the ICEX20 instrument speeds match it to 0.02 m/s).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from onboard.acoustics import EQUATIONS, SoundSpeedRangeWarning

from .errors import BuildConfigError
from .profiles import Profiles, merge_counts

__all__ = ["QcConfig", "QcCounts", "clean_profiles"]


@dataclass(frozen=True)
class QcConfig:
    """Thresholds of the quality control; every number is in the unit its name says."""

    depth_range_m: tuple[float, float] = (0.0, 12000.0)
    temperature_range_c: tuple[float, float] = (-2.5, 40.0)
    salinity_range_psu: tuple[float, float] = (0.0, 42.0)
    sound_speed_range_mps: tuple[float, float] = (1375.0, 1650.0)
    spike_temperature_c: tuple[float, float] = (6.0, 2.0)  # above / below spike_split_m (Argo)
    spike_salinity_psu: tuple[float, float] = (0.9, 0.3)
    spike_sound_speed_mps: tuple[float, float] = (27.0, 9.0)
    spike_split_m: float = 500.0
    nonmonotonic: str = "sort"  # or "reject"
    bin_m: float = 1.0
    equation: str = "unesco"

    def validate(self) -> None:
        if self.nonmonotonic not in ("sort", "reject"):
            raise BuildConfigError("nonmonotonic", self.nonmonotonic, "choose 'sort' or 'reject'")
        if self.equation not in EQUATIONS:
            raise BuildConfigError("equation", self.equation, f"choose one of {sorted(EQUATIONS)}")
        if not self.bin_m > 0:
            raise BuildConfigError("bin_m", self.bin_m, "must be positive (m)")
        for name in ("depth_range_m", "temperature_range_c", "salinity_range_psu", "sound_speed_range_mps"):
            low, high = getattr(self, name)
            if not low < high:
                raise BuildConfigError(name, (low, high), "the lower bound must be below the upper bound")


@dataclass
class QcCounts:
    """How many profiles came in, were rejected (per reason), and how many samples each test touched."""

    profiles_in: int = 0
    rejected: dict = field(default_factory=dict)
    samples: dict = field(default_factory=dict)
    reading: dict = field(default_factory=dict)  # the readers' counts (Profiles.reading): variables used, flags

    def reject(self, reason: str, count: int) -> None:
        if count:
            self.rejected[reason] = self.rejected.get(reason, 0) + int(count)

    def sample(self, reason: str, count: int) -> None:
        if count:
            self.samples[reason] = self.samples.get(reason, 0) + int(count)

    def __add__(self, other: "QcCounts") -> "QcCounts":
        out = QcCounts(self.profiles_in + other.profiles_in, dict(self.rejected), dict(self.samples),
                       merge_counts([self.reading, other.reading]))
        for reason, count in other.rejected.items():
            out.reject(reason, count)
        for reason, count in other.samples.items():
            out.sample(reason, count)
        return out

    @property
    def profiles_rejected(self) -> int:
        return int(sum(self.rejected.values()))

    def as_dict(self) -> dict:
        return {"profiles_in": self.profiles_in, "profiles_rejected": dict(sorted(self.rejected.items())),
                "samples": dict(sorted(self.samples.items())), "reading": dict(sorted(self.reading.items()))}


def _fingerprint(values: tuple, with_metadata: tuple = ()) -> bytes:
    import hashlib

    digest = hashlib.blake2b(digest_size=16)
    for array in with_metadata + values:
        digest.update(np.ascontiguousarray(array).tobytes())
    return digest.digest()


def find_duplicates(profiles: Profiles) -> tuple[np.ndarray, np.ndarray]:
    """Masks (n,) of the profiles that repeat an earlier one: (same time, position and values; same values only).

    NaN compares equal here (as a missing value), so two copies of a file with gaps are still one cast.
    """
    same_all = np.zeros(len(profiles), dtype=bool)
    same_values = np.zeros(len(profiles), dtype=bool)
    seen_values: set[bytes] = set()
    seen_all: set[bytes] = set()
    fields = (profiles.depth_m, profiles.temperature_c, profiles.salinity_psu, profiles.sound_speed_mps)
    for i in range(len(profiles)):
        part = slice(profiles.row_start[i], profiles.row_start[i + 1])
        values = tuple(np.where(np.isnan(f[part]), np.nan, f[part]) for f in fields)  # one NaN bit pattern
        key = _fingerprint(values)
        meta = (profiles.time[i:i + 1].astype(np.int64), np.nan_to_num(profiles.lat_deg[i:i + 1], nan=999.0),
                np.nan_to_num(profiles.lon_deg[i:i + 1], nan=999.0))
        full = _fingerprint(values, meta)
        if full in seen_all:
            same_all[i] = True
        elif key in seen_values:
            same_values[i] = True
        seen_values.add(key)
        seen_all.add(full)
    return same_all, same_values


def _flag_range(values: np.ndarray, bounds: tuple[float, float]) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return np.isfinite(values) & ((values < bounds[0]) | (values > bounds[1]))


def _flag_spikes(values: np.ndarray, depth: np.ndarray, owner: np.ndarray, thresholds, split_m: float) -> np.ndarray:
    flags = np.zeros(values.size, dtype=bool)
    if values.size < 3:
        return flags
    v1, v2, v3 = values[:-2], values[1:-1], values[2:]
    same = (owner[:-2] == owner[1:-1]) & (owner[1:-1] == owner[2:])
    with np.errstate(invalid="ignore"):
        test = np.abs(v2 - 0.5 * (v1 + v3)) - np.abs(0.5 * (v3 - v1))
        limit = np.where(depth[1:-1] < split_m, thresholds[0], thresholds[1])
        flags[1:-1] = same & (test > limit)
    return flags


def _sort_and_bin(profiles: Profiles, owner: np.ndarray, resort: np.ndarray, bin_m: float) -> tuple[Profiles, np.ndarray, int]:
    """Sort the samples of the profiles in `resort` by depth and average them in bins; others keep every sample."""
    order = np.lexsort((profiles.depth_m, owner))
    depth = profiles.depth_m[order]
    owner = owner[order]
    fields = [profiles.temperature_c[order], profiles.salinity_psu[order], profiles.sound_speed_mps[order]]
    binned = resort[owner]
    bins = np.floor(depth / bin_m)
    starts = np.ones(depth.size, dtype=bool)
    starts[1:] = (owner[1:] != owner[:-1]) | ~binned[1:] | (bins[1:] != bins[:-1])
    group = np.cumsum(starts) - 1
    groups = int(group[-1]) + 1 if group.size else 0
    merged = depth.size - groups

    def mean(values):  # NaN-aware mean per group
        good = np.isfinite(values)
        total = np.bincount(group, weights=np.where(good, values, 0.0), minlength=groups)
        count = np.bincount(group, weights=good.astype(float), minlength=groups)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(count > 0, total / np.maximum(count, 1), np.nan)

    new_owner = owner[starts]
    counts = np.bincount(new_owner, minlength=len(profiles))
    out = Profiles(profiles.profile_id, profiles.time, profiles.lat_deg, profiles.lon_deg,
                   np.concatenate([[0], np.cumsum(counts)]), mean(depth), *(mean(f) for f in fields))
    return out, new_owner, merged


def clean_profiles(profiles: Profiles, config: QcConfig = QcConfig()) -> tuple[Profiles, QcCounts]:
    """Quality-controlled profiles (sorted by depth, sound speed filled in) and the counts per reason.

    Rejected profiles are removed; flagged samples become NaN (a sample keeps its depth if any value survives).
    """
    config.validate()
    counts = QcCounts(profiles_in=len(profiles), reading=dict(profiles.reading))
    if not len(profiles):
        return profiles, counts
    same_all, same_values = find_duplicates(profiles)
    counts.reject("duplicate_profile", int(same_all.sum()))
    counts.reject("duplicate_values", int(same_values.sum()))
    if same_all.any() or same_values.any():
        profiles = profiles.select(~(same_all | same_values))
    owner = profiles.sample_profile
    depth = profiles.depth_m.copy()
    bad_depth = ~np.isfinite(depth) | _flag_range(depth, config.depth_range_m)
    counts.sample("depth_missing_or_out_of_range", int(bad_depth.sum()))
    keep = ~bad_depth
    kept_counts = np.bincount(owner[keep], minlength=len(profiles))
    p = Profiles(profiles.profile_id, profiles.time, profiles.lat_deg, profiles.lon_deg,
                 np.concatenate([[0], np.cumsum(kept_counts)]), depth[keep], profiles.temperature_c[keep],
                 profiles.salinity_psu[keep], profiles.sound_speed_mps[keep])
    owner = owner[keep]

    steps = np.diff(p.depth_m)
    inside = owner[1:] == owner[:-1]
    nonmonotonic = np.zeros(len(p), dtype=bool)
    nonmonotonic[owner[1:][inside & (steps <= 0)]] = True
    if config.nonmonotonic == "reject":
        counts.reject("nonmonotonic_depth", int(nonmonotonic.sum()))
        p = p.select(~nonmonotonic)
        owner = p.sample_profile
    elif nonmonotonic.any():
        counts.sample("profiles_resorted", int(nonmonotonic.sum()))
        p, owner, merged = _sort_and_bin(p, owner, nonmonotonic, config.bin_m)
        counts.sample("merged_into_depth_bins", merged)

    t, s, c = p.temperature_c.copy(), p.salinity_psu.copy(), p.sound_speed_mps.copy()
    for name, values, bounds in (("temperature", t, config.temperature_range_c), ("salinity", s, config.salinity_range_psu),
                                 ("sound_speed", c, config.sound_speed_range_mps)):
        flags = _flag_range(values, bounds)
        counts.sample(f"range_{name}", int(flags.sum()))
        values[flags] = np.nan
    for name, values, thresholds in (("temperature", t, config.spike_temperature_c), ("salinity", s, config.spike_salinity_psu),
                                     ("sound_speed", c, config.spike_sound_speed_mps)):
        flags = _flag_spikes(values, p.depth_m, owner, thresholds, config.spike_split_m)
        counts.sample(f"spike_{name}", int(flags.sum()))
        values[flags] = np.nan

    missing = ~np.isfinite(c) & np.isfinite(t) & np.isfinite(s)
    if missing.any():
        lat = p.lat_deg[owner[missing]]
        with warnings.catch_warnings():
            # Arctic waters are below UNESCO's fitted 0 degC; the equation is well behaved there (soundspeed.py).
            warnings.simplefilter("ignore", SoundSpeedRangeWarning)
            computed = EQUATIONS[config.equation](t[missing], s[missing], p.depth_m[missing], np.where(np.isfinite(lat), lat, 45.0))
        c[missing] = computed
        counts.sample("sound_speed_computed", int(missing.sum()))
        flags = missing & _flag_range(c, config.sound_speed_range_mps)
        counts.sample("range_sound_speed_computed", int(flags.sum()))
        c[flags] = np.nan

    p = Profiles(p.profile_id, p.time, p.lat_deg, p.lon_deg, p.row_start, p.depth_m, t, s, c)
    valid = np.bincount(owner[np.isfinite(c)], minlength=len(p)) > 0
    counts.reject("no_valid_samples", int((~valid).sum()))
    return (p if valid.all() else p.select(valid)), counts
