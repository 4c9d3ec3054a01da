"""Ray positions on timefronts for a batch of sound speed profiles, with either of two tracers.

- ``"euler"``: the published TDA tracer (thesis-algorithms.md §3), an Euler march with a 1 m arc step through
  a not-a-knot spline of c(z) and a spline of its finite-difference gradient. The `thesis` ranking needs it:
  its step and interpolation errors are part of the published numbers (they move the ray errors by about
  0.5 m, thesis-algorithms.md §4).
- ``"exact"``: the acoustic core's exact tracer (`onboard.acoustics.raytrace.timefronts`) on the same 1 m
  profile taken as piecewise linear, the same rays the vehicle's navigation uses. The `full` ranking's default.

Every profile is given on a uniform grid 0, dz, 2 dz, ... to the flat bottom. Angles are in degrees from the
horizontal, **positive down** (the `onboard.acoustics` convention; the thesis' input angles are positive up,
and the ICEX20 fan is symmetric, so the fan is the same set of rays).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import RankConfigError

__all__ = ["SplineTables", "spline_tables", "euler_timefronts", "euler_paths", "exact_timefronts", "exact_paths"]


@dataclass(frozen=True, eq=False)
class SplineTables:
    """Per-interval cubic coefficients of c(z) and of c_z(z) for a batch of profiles: (num_profiles, n - 1, 4)."""

    c: np.ndarray
    cz: np.ndarray
    z0_m: float
    dz_m: float


def spline_tables(c_mps: np.ndarray, dz_m: float) -> SplineTables:
    """Not-a-knot splines of each row of `c_mps` (on 0, dz, ...) and of its gradient, as MATLAB builds them."""
    from scipy.interpolate import CubicSpline

    c = np.atleast_2d(np.asarray(c_mps, dtype=np.float64))
    if c.shape[1] < 4:
        raise RankConfigError(f"a profile grid needs at least 4 points for its splines, got {c.shape[1]}")
    z = np.arange(c.shape[1]) * float(dz_m)
    # numpy.gradient on a uniform grid is MATLAB's gradient: central inside, one-sided at the ends.
    gradient = np.gradient(c, z, axis=1)
    tables = []
    for values in (c, gradient):
        spline = CubicSpline(z, values, axis=1, bc_type="not-a-knot")
        # scipy stores (4, n - 1, num_profiles), highest power first; the kernel wants (num_profiles, n - 1, 4).
        tables.append(np.ascontiguousarray(np.transpose(spline.c, (2, 1, 0))))
    return SplineTables(tables[0], tables[1], 0.0, float(dz_m))


def euler_timefronts(tables: SplineTables, source_depth_m: float, angles_deg, times_s, step_m: float,
                     num_steps: int, bottom_depth_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(range_m, depth_m) of shape (num_profiles, num_angles, num_times), and a per-profile ok mask.

    A profile whose march hits a complex reflection angle (the original's "caught ray error") is not ok;
    a time a ray never reaches in `num_steps` points is NaN.
    """
    from . import _euler  # numba loads on the first ranking, not when the console starts

    num = tables.c.shape[0]
    angles = np.radians(np.asarray(angles_deg, dtype=np.float64))
    times = np.ascontiguousarray(np.asarray(times_s, dtype=np.float64))
    r = np.empty((num, angles.size, times.size))
    z = np.empty_like(r)
    status = np.zeros(num, dtype=np.int64)
    _euler.trace_timefronts(tables.c, tables.cz, tables.z0_m, tables.dz_m, np.full(num, float(source_depth_m)),
                            angles, np.full(num, int(num_steps), dtype=np.int64), float(step_m),
                            float(bottom_depth_m), times, r, z, status)
    return r, z, status == _euler.STATUS_OK


def euler_paths(tables: SplineTables, index: int, source_depth_m: float, angles_deg, step_m: float,
                num_steps: int, bottom_depth_m: float) -> np.ndarray:
    """Every march point of profile `index`: (num_angles, num_steps, 3) with columns range, depth, time."""
    from . import _euler

    angles = np.radians(np.asarray(angles_deg, dtype=np.float64))
    out = np.empty((angles.size, int(num_steps), 3))
    _euler.trace_paths(tables.c[index], tables.cz[index], tables.z0_m, tables.dz_m, float(source_depth_m), angles,
                       int(num_steps), float(step_m), float(bottom_depth_m), out)
    return out


def _medium(c_mps: np.ndarray, dz_m: float, bottom_depth_m: float):
    from onboard.acoustics import SoundSpeedProfile
    from onboard.acoustics import Medium

    z = np.arange(c_mps.size) * float(dz_m)
    return Medium.from_profile(SoundSpeedProfile(z, c_mps, "tda"), bottom_depth_m, method="linear", grid_step_m=dz_m)


def exact_timefronts(c_mps: np.ndarray, dz_m: float, source_depth_m: float, angles_deg, times_s,
                     bottom_depth_m: float, problems: dict[int, str] | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """As `euler_timefronts`, with the exact tracer of the acoustic core (every ray reaches every time).

    The exact tracer takes any finite profile, a local minimum or a flat layer at the source included. A profile it
    refuses (a non-finite or non-positive sound speed: its `AcousticsError` names the depth) is not ok, its rays
    NaN, and the error's message goes into `problems` (profile index -> message) when one is given, so that the
    ranking can drop that subset, or say why the cast itself cannot be ranked."""
    from onboard.acoustics import AcousticsError
    from onboard.acoustics import timefronts

    c = np.atleast_2d(np.asarray(c_mps, dtype=np.float64))
    angles = np.asarray(angles_deg, dtype=np.float64)
    times = np.asarray(times_s, dtype=np.float64)
    r = np.empty((c.shape[0], angles.size, times.size))
    z = np.empty_like(r)
    ok = np.ones(c.shape[0], dtype=bool)
    for p in range(c.shape[0]):
        try:
            r[p], z[p] = timefronts(_medium(c[p], dz_m, bottom_depth_m), source_depth_m, angles, times)
        except AcousticsError as exc:
            r[p] = z[p] = np.nan
            ok[p] = False
            if problems is not None:
                problems[p] = str(exc)
    return r, z, ok


def exact_paths(c_mps: np.ndarray, dz_m: float, source_depth_m: float, angles_deg, max_time_s: float,
                bottom_depth_m: float, step_m: float = 10.0) -> np.ndarray:
    """Ray paths of one profile up to `max_time_s`: (num_angles, num_points, 3) range, depth, time (NaN after)."""
    from onboard.acoustics import timefronts, trace_paths

    medium = _medium(np.asarray(c_mps, dtype=np.float64), dz_m, bottom_depth_m)
    angles = np.asarray(angles_deg, dtype=np.float64)
    far, _ = timefronts(medium, source_depth_m, angles, [max_time_s])
    paths = trace_paths(medium, source_depth_m, angles, float(np.nanmax(far)) + step_m, step_m)
    out = np.stack([paths.range_m, paths.depth_m, paths.travel_time_s], axis=-1)
    out[out[:, :, 2] > max_time_s] = np.nan
    return out
