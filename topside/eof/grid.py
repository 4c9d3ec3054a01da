"""Gridding profiles onto EOF depth levels, vectorised over all profiles, and the per-depth coverage rule.

A level takes the linear interpolation between the two samples that bracket it, if they are at most
`max_gap_m` apart (so a hole in a profile is not bridged), or the nearest end sample if the level lies within
`edge_tolerance_m` beyond the profile (casts start near 2 m, the grid at 0 m). The default largest gap at a level
is the wider of its two level spacings, and at least 10 m: a model on the same levels grids exactly, and a
profile with a 200 m hole leaves the 25-50 m spaced levels inside the hole empty.
"""

from __future__ import annotations

import numpy as np

from .errors import BuildConfigError
from .profiles import Profiles

__all__ = ["ICEX20_LEVELS_M", "default_max_gap_m", "grid_sound_speed", "check_levels"]

#: The 39 standard HYCOM levels of the ICEX20 VO file (m).
ICEX20_LEVELS_M = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0, 50.0, 60.0, 70.0,
                   80.0, 90.0, 100.0, 125.0, 150.0, 200.0, 250.0, 300.0, 350.0, 400.0, 500.0, 600.0, 700.0, 800.0,
                   900.0, 1000.0, 1250.0, 1500.0, 2000.0, 2500.0, 3000.0, 4000.0)

_KEY_SCALE = 20000.0  # > any depth passed by QC (12000 m): keys profile * scale + depth sort by profile, then depth


def check_levels(levels_m) -> np.ndarray:
    levels = np.asarray(levels_m, dtype=np.float64)
    if levels.ndim != 1 or levels.size < 2:
        raise BuildConfigError("levels", levels_m, "need at least 2 depth levels")
    if not np.all(np.isfinite(levels)) or np.any(np.diff(levels) <= 0) or levels[0] < 0 or levels[-1] >= _KEY_SCALE:
        raise BuildConfigError("levels", levels.tolist(), f"depths must be finite, strictly increasing, within 0..{_KEY_SCALE:g} m")
    return levels


def default_max_gap_m(levels_m: np.ndarray, minimum_m: float = 10.0) -> np.ndarray:
    spacing = np.diff(levels_m)
    wider = np.maximum(np.concatenate([[spacing[0]], spacing]), np.concatenate([spacing, [spacing[-1]]]))
    return np.maximum(wider, minimum_m)


def grid_sound_speed(profiles: Profiles, levels_m, max_gap_m=None, edge_tolerance_m: float = 1.0) -> np.ndarray:
    """Sound speed (n_profiles, n_levels) on `levels_m`, NaN where a profile does not reach or has a hole.

    `profiles` must be sorted by depth within each profile (as `clean_profiles` leaves them).
    """
    levels = check_levels(levels_m)
    gaps = default_max_gap_m(levels) if max_gap_m is None else np.broadcast_to(np.asarray(max_gap_m, float), levels.shape)
    n, num_levels = len(profiles), levels.size
    out = np.full((n, num_levels), np.nan)
    good = np.isfinite(profiles.sound_speed_mps)
    owner = profiles.sample_profile[good]
    depth = profiles.depth_m[good]
    speed = profiles.sound_speed_mps[good]
    if depth.size == 0:
        return out
    keys = owner * _KEY_SCALE + depth
    start = np.searchsorted(owner, np.arange(n), "left")
    stop = np.searchsorted(owner, np.arange(n), "right")  # one past each profile's last valid sample
    query = np.arange(n)[:, None] * _KEY_SCALE + levels[None, :]
    right = np.searchsorted(keys, query, "left")  # first sample at or below the level
    left = right - 1
    begin, end = start[:, None], stop[:, None]
    has_right = right < end
    has_left = left >= begin
    r = np.minimum(right, depth.size - 1)
    l_ = np.maximum(left, 0)
    z_r, z_l = depth[r], depth[l_]
    c_r, c_l = speed[r], speed[l_]
    exact = has_right & (z_r == levels[None, :])
    inner = has_left & has_right & ~exact & ((z_r - z_l) <= gaps[None, :])
    with np.errstate(invalid="ignore", divide="ignore"):
        interpolated = c_l + (c_r - c_l) * (levels[None, :] - z_l) / (z_r - z_l)
    out = np.where(inner, interpolated, out)
    out = np.where(exact, c_r, out)
    above = ~has_left & has_right & ~exact & ((z_r - levels[None, :]) <= edge_tolerance_m)
    below = has_left & ~has_right & ((levels[None, :] - z_l) <= edge_tolerance_m)
    out = np.where(above, c_r, out)
    out = np.where(below, c_l, out)
    return out
