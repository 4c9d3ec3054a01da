"""A collection of raw profiles as one contiguous ragged array (CF discrete sampling geometry layout).

Profile ``i`` owns samples ``row_start[i]:row_start[i + 1]``. Missing values are NaN. Depth is in metres,
positive down (readers convert pressure with Saunders 1981 at the profile's latitude). Keeping every profile in a
handful of flat arrays lets quality control and gridding run vectorised over hundreds of thousands of profiles.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Profiles", "merge_counts"]

_SAMPLE_FIELDS = ("depth_m", "temperature_c", "salinity_psu", "sound_speed_mps")
_PROFILE_FIELDS = ("profile_id", "time", "lat_deg", "lon_deg")


@dataclass(frozen=True, eq=False)
class Profiles:
    """Ragged profiles: per-profile metadata, per-sample values and the offsets that join them."""

    profile_id: np.ndarray  # (n,) str
    time: np.ndarray  # (n,) datetime64[s], NaT when unknown
    lat_deg: np.ndarray  # (n,) NaN when unknown
    lon_deg: np.ndarray  # (n,) degrees east, NaN when unknown
    row_start: np.ndarray  # (n + 1,) int64 offsets into the sample arrays
    depth_m: np.ndarray  # (m,)
    temperature_c: np.ndarray  # (m,)
    salinity_psu: np.ndarray  # (m,)
    sound_speed_mps: np.ndarray  # (m,)
    # What the reader decided, as counts (e.g. Argo: which variable was used, QC flags rejected): they must reach
    # the build report, and a reader is the only place that knows them. Summed by `concatenate`.
    reading: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.profile_id)
        object.__setattr__(self, "profile_id", np.asarray(self.profile_id, dtype=str))
        object.__setattr__(self, "time", np.asarray(self.time, dtype="datetime64[s]"))
        for name in ("lat_deg", "lon_deg", *_SAMPLE_FIELDS):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=np.float64))
        object.__setattr__(self, "row_start", np.asarray(self.row_start, dtype=np.int64))
        m = self.depth_m.size
        if self.row_start.shape != (n + 1,) or self.row_start[0] != 0 or self.row_start[-1] != m:
            raise ValueError(f"row_start must run from 0 to {m} with {n + 1} entries, got {self.row_start[:3]}...")
        if np.any(np.diff(self.row_start) < 0):
            raise ValueError("row_start must not decrease")
        for name in _PROFILE_FIELDS:
            if getattr(self, name).shape != (n,):
                raise ValueError(f"{name} must have shape ({n},), got {getattr(self, name).shape}")
        for name in _SAMPLE_FIELDS:
            if getattr(self, name).shape != (m,):
                raise ValueError(f"{name} must have shape ({m},), got {getattr(self, name).shape}")

    def __len__(self) -> int:
        return int(self.profile_id.size)

    @property
    def num_samples(self) -> np.ndarray:
        return np.diff(self.row_start)

    @property
    def sample_profile(self) -> np.ndarray:
        """Index of the profile that owns each sample."""
        return np.repeat(np.arange(len(self)), self.num_samples)

    def profile(self, i: int) -> dict:
        """One profile's metadata and samples (views), for reports and tests."""
        s = slice(self.row_start[i], self.row_start[i + 1])
        out = {name: getattr(self, name)[i] for name in _PROFILE_FIELDS}
        out.update({name: getattr(self, name)[s] for name in _SAMPLE_FIELDS})
        return out

    def select(self, keep: np.ndarray) -> "Profiles":
        """The profiles where the boolean mask `keep` (n,) is true, in order."""
        keep = np.asarray(keep, dtype=bool)
        counts = self.num_samples[keep]
        sample_keep = np.repeat(keep, self.num_samples)
        return Profiles(
            self.profile_id[keep], self.time[keep], self.lat_deg[keep], self.lon_deg[keep],
            np.concatenate([[0], np.cumsum(counts)]),
            *(getattr(self, name)[sample_keep] for name in _SAMPLE_FIELDS), reading=dict(self.reading),
        )

    @classmethod
    def empty(cls, reading: dict | None = None) -> "Profiles":
        return cls(*cls._empty_arrays(), reading=dict(reading or {}))

    @staticmethod
    def _empty_arrays() -> tuple:
        nothing = np.empty(0)
        return (np.empty(0, dtype=str), np.empty(0, dtype="datetime64[s]"), nothing, nothing, np.zeros(1, np.int64),
                nothing, nothing, nothing, nothing)

    @classmethod
    def concatenate(cls, parts: list["Profiles"]) -> "Profiles":
        reading = merge_counts(p.reading for p in parts)
        parts = [p for p in parts if len(p)]
        if not parts:
            return cls(*cls._empty_arrays(), reading=reading)
        counts = np.concatenate([p.num_samples for p in parts])
        return cls(
            np.concatenate([p.profile_id for p in parts]), np.concatenate([p.time for p in parts]),
            np.concatenate([p.lat_deg for p in parts]), np.concatenate([p.lon_deg for p in parts]),
            np.concatenate([[0], np.cumsum(counts)]),
            *(np.concatenate([getattr(p, name) for p in parts]) for name in _SAMPLE_FIELDS), reading=reading,
        )

    @classmethod
    def from_lists(cls, records: list[dict]) -> "Profiles":
        """Build from a list of dicts with profile_id, time, lat_deg, lon_deg and per-sample arrays."""
        if not records:
            return cls.empty()
        counts = [len(r["depth_m"]) for r in records]
        nan = lambda r, k: np.asarray(r.get(k, np.full(len(r["depth_m"]), np.nan)), dtype=np.float64)  # noqa: E731
        return cls(
            np.array([str(r["profile_id"]) for r in records]),
            np.array([r.get("time", np.datetime64("NaT")) for r in records], dtype="datetime64[s]"),
            np.array([r.get("lat_deg", np.nan) for r in records], dtype=np.float64),
            np.array([r.get("lon_deg", np.nan) for r in records], dtype=np.float64),
            np.concatenate([[0], np.cumsum(counts)]),
            *(np.concatenate([nan(r, k) for r in records]) for k in _SAMPLE_FIELDS),
        )


def merge_counts(parts) -> dict:
    """The key-wise sum of count dictionaries (reader counts of several files or chunks)."""
    out: dict = {}
    for part in parts:
        for key, count in part.items():
            out[key] = out.get(key, 0) + int(count)
    return out
