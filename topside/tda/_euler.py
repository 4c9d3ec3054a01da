"""Numba kernel of the published TDA ray tracer (thesis-algorithms.md §3). Private: `tracing.py` validates.

The thesis' tracer is an explicit Euler march with a fixed arc-length step through a not-a-knot cubic spline of
c(z); the depth gradient c_z is a second spline fitted through finite differences of the sampled profile (not the
derivative of the c spline). Its step error is part of the published numbers, so the `thesis` ranking mode must
use this march and not the exact circular-arc tracer of `onboard.acoustics`.

Conventions: depth positive down, angles in radians positive **down** (the thesis' `-deg * pi / 180` already
applied by the caller), a flat bottom. Splines are tabulated on a uniform grid (z0, dz) as per-interval cubic
coefficients (a, b, c, d) with value ((a t + b) t + c) t + d, t = z - z_i, and extrapolate with the end cubics.

The kernel records what the ranking needs: each ray's (range, depth) at the requested travel times, by linear
interpolation between the two march points that bracket the time (MATLAB `interp1` on the ray's strictly
increasing travel-time samples). A time the ray never reaches within `num_steps` points gives NaN. Optionally
it stores every march point (for figures). Amplitudes are computed by the original but never used by the TDA,
so they are left out.

Speed: one Euler step is a chain of dependent operations (spline lookup, division, square root), so a single
ray runs at the latency of that chain. All rays of a fan are therefore marched in lock-step, one step of each
in turn: their chains are independent and the CPU overlaps them (about 3x faster than ray after ray).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["trace_timefronts", "trace_paths", "STATUS_OK", "STATUS_COMPLEX_ANGLE"]

STATUS_OK = 0
#: |(c / c0) cos(theta0)| > 1 at a boundary: MATLAB's arccos turns complex and the original drops the combo.
STATUS_COMPLEX_ANGLE = 1

@njit(cache=True, nogil=True)
def _spline(coef, z0, dz, z):
    """Value of the tabulated cubic at depth z (end cubics extrapolate)."""
    n = coef.shape[0]
    x = (z - z0) / dz
    i = int(math.floor(x))
    if i < 0:
        i = 0
    elif i > n - 1:
        i = n - 1
    t = (x - i) * dz
    return ((coef[i, 0] * t + coef[i, 1]) * t + coef[i, 2]) * t + coef[i, 3]


@njit(cache=True, nogil=True)
def _spline2(coef, coef2, z0, dz, z):
    """Values of two cubics tabulated on the same grid at depth z (one index lookup)."""
    n = coef.shape[0]
    x = (z - z0) / dz
    # int() truncates toward zero, which is floor for x >= 0; a point a rounding error above the surface
    # (x slightly negative) lands in interval 0 either way.
    i = int(x)
    if i < 0:
        i = 0
    elif i > n - 1:
        i = n - 1
    t = (x - i) * dz
    a = ((coef[i, 0] * t + coef[i, 1]) * t + coef[i, 2]) * t + coef[i, 3]
    b = ((coef2[i, 0] * t + coef2[i, 1]) * t + coef2[i, 2]) * t + coef2[i, 3]
    return a, b


@njit(cache=True, nogil=True)
def _record(out_r, out_z, times, k, t_a, t_b, r_a, r_b, z_a, z_b):
    """Fill the timefronts in (t_a, t_b] by linear interpolation; returns the next unfilled index."""
    while k < times.shape[0] and times[k] <= t_b:
        f = (times[k] - t_a) / (t_b - t_a)
        out_r[k] = r_a + f * (r_b - r_a)
        out_z[k] = z_a + f * (z_b - z_a)
        k += 1
    return k


@njit(cache=True, nogil=True)
def _fan(c_coef, cz_coef, z0, dz, source_depth, angles, num_steps, ds, bottom_depth, times, out_r, out_z,
         paths, stop_at_last_time):
    """March every ray of a fan in lock-step. out_r/out_z: (rays, times). paths: (rays, num_steps, 3) or empty.

    One pass of the inner loop is one iteration of the original's loop for one ray: a normal step, or a
    boundary interaction that adds two points. A ray stops after point num_steps - 1 (the original's
    truncation), or once its last timefront is filled when `stop_at_last_time`. Returns the first non-OK
    status of any ray (that ray stops there).
    """
    n_rays = angles.shape[0]
    n_times = times.shape[0]
    store = paths.shape[0] > 0
    # Per-ray state: point, speed there, (cos, sin) of the ray angle, the Snell pair (xi, zeta), the segment
    # constants (c0, theta0) reset at each bounce, point index and next timefront.
    r = np.zeros(n_rays)
    z = np.full(n_rays, source_depth)
    tau = np.zeros(n_rays)
    c = np.empty(n_rays)
    cos_th = np.empty(n_rays)
    sin_th = np.empty(n_rays)
    xi = np.empty(n_rays)
    zeta = np.empty(n_rays)
    c_seg = np.empty(n_rays)
    th_seg = np.empty(n_rays)
    step = np.zeros(n_rays, dtype=np.int64)
    nxt = np.zeros(n_rays, dtype=np.int64)
    active = np.ones(n_rays, dtype=np.bool_)
    out_r[:, :] = np.nan
    out_z[:, :] = np.nan
    c_source = _spline(c_coef, z0, dz, source_depth)
    for j in range(n_rays):
        c[j] = c_source
        c_seg[j] = c_source
        th_seg[j] = angles[j]
        # The original stores theta_i and takes its cos/sin each step; keeping (cos, sin) is the same number
        # to rounding (theta is atan2(zeta, xi) or an arccos) and saves three transcendentals per step.
        cos_th[j] = math.cos(angles[j])
        sin_th[j] = math.sin(angles[j])
        xi[j] = cos_th[j] / c_source
        zeta[j] = sin_th[j] / c_source
        if store:
            paths[j, :, :] = np.nan
            paths[j, 0, 0], paths[j, 0, 1], paths[j, 0, 2] = 0.0, source_depth, 0.0
    remaining = n_rays
    status = STATUS_OK
    while remaining > 0:
        for j in range(n_rays):
            if not active[j]:
                continue
            i = step[j]
            k = nxt[j]
            r_try = r[j] + ds * cos_th[j]
            z_try = z[j] + ds * sin_th[j]
            # The original divides by sin(theta) below. A ray exactly horizontal a rounding error outside the
            # water (after a grazing surface reflection in a flat layer, such as the TDA's 0-2 m surface fill, which
            # a 0 deg ray launched near the surface reaches) cannot reach the boundary: where MATLAB carried Inf
            # into the timefronts, this march takes a normal step along it. Any ray that moves vertically is
            # marched exactly as published.
            if (z_try > bottom_depth or z_try < 0.0) and sin_th[j] != 0.0:
                surface = z_try < 0.0
                delta = ((0.0 if surface else bottom_depth) - z[j]) / sin_th[j]
                # Boundary point m+1, with the old segment constants in the Snell angle.
                r1 = r[j] + delta * cos_th[j]
                z1 = z[j] + delta * sin_th[j]
                tau1 = tau[j] + delta / c[j]
                c1 = _spline(c_coef, z0, dz, z1)
                arg = (c1 / c_seg[j]) * math.cos(th_seg[j])
                if arg > 1.0 or arg < -1.0:
                    status = STATUS_COMPLEX_ANGLE if status == STATUS_OK else status
                    active[j] = False
                    remaining -= 1
                    continue
                th1 = math.acos(arg)
                # Segment reset; the bottom reflection flips the angle (flat bottom: angle 0).
                c_seg[j] = c1
                th_seg[j] = th1 if surface else -th1
                # Reflected point m+2: the surface branch uses the speed *before* the boundary for d tau.
                r2 = r1 + delta * math.cos(th_seg[j])
                z2 = z1 + delta * math.sin(th_seg[j])
                tau2 = tau1 + delta / (c[j] if surface else c1)
                c2 = _spline(c_coef, z0, dz, z2)
                xi[j] = math.cos(th_seg[j]) / c1
                zeta[j] = math.sin(th_seg[j]) / c1
                if surface:
                    # theta_{m+2} = arccos((c/c0) cos theta0) in [0, pi]: its sine is non-negative.
                    cos2 = (c2 / c1) * math.cos(th_seg[j])
                    if cos2 > 1.0 or cos2 < -1.0:
                        status = STATUS_COMPLEX_ANGLE if status == STATUS_OK else status
                        active[j] = False
                        remaining -= 1
                        continue
                    sin2 = math.sqrt((1.0 - cos2) * (1.0 + cos2))
                else:
                    h = math.sqrt(xi[j] * xi[j] + zeta[j] * zeta[j])  # theta_{m+2} = atan2(zeta, xi)
                    cos2 = xi[j] / h
                    sin2 = zeta[j] / h
                # Point m+1 always exists; m+2 only before the truncation to num_steps points.
                k = _record(out_r[j], out_z[j], times, k, tau[j], tau1, r[j], r1, z[j], z1)
                if i + 2 < num_steps:
                    k = _record(out_r[j], out_z[j], times, k, tau1, tau2, r1, r2, z1, z2)
                if store:
                    paths[j, i + 1, 0], paths[j, i + 1, 1], paths[j, i + 1, 2] = r1, z1, tau1
                    if i + 2 < num_steps:
                        paths[j, i + 2, 0], paths[j, i + 2, 1], paths[j, i + 2, 2] = r2, z2, tau2
                r[j], z[j], tau[j], c[j], cos_th[j], sin_th[j] = r2, z2, tau2, c2, cos2, sin2
                i += 2
            else:
                c_new, cz_new = _spline2(c_coef, cz_coef, z0, dz, z_try)
                inv_c = 1.0 / c_new
                zeta_new = zeta[j] - cz_new * inv_c * inv_c * ds
                inv_h = 1.0 / math.sqrt(xi[j] * xi[j] + zeta_new * zeta_new)  # theta_{i+1} = atan2(zeta, xi)
                tau_new = tau[j] + ds / c[j]  # the original uses the previous point's speed
                if k < n_times and times[k] <= tau_new:
                    k = _record(out_r[j], out_z[j], times, k, tau[j], tau_new, r[j], r_try, z[j], z_try)
                if store:
                    paths[j, i + 1, 0], paths[j, i + 1, 1], paths[j, i + 1, 2] = r_try, z_try, tau_new
                zeta[j] = zeta_new
                r[j], z[j], tau[j], c[j] = r_try, z_try, tau_new, c_new
                cos_th[j], sin_th[j] = xi[j] * inv_h, zeta_new * inv_h
                i += 1
            step[j] = i
            nxt[j] = k
            if i + 1 >= num_steps or (stop_at_last_time and k >= n_times):
                active[j] = False
                remaining -= 1
    return status


@njit(cache=True, nogil=True)
def trace_timefronts(c_coefs, cz_coefs, z0, dz, source_depths, angles, num_steps, ds, bottom_depth, times,
                     out_r, out_z, status):
    """Trace the fan through every profile: c_coefs/cz_coefs (num_profiles, n, 4); out (num_profiles, rays, times).

    source_depths and num_steps are per profile. status[p] is the first non-OK ray status of profile p.
    """
    empty = np.empty((0, 0, 3))
    for p in range(c_coefs.shape[0]):
        status[p] = _fan(c_coefs[p], cz_coefs[p], z0, dz, source_depths[p], angles, num_steps[p], ds,
                         bottom_depth, times, out_r[p], out_z[p], empty, True)


@njit(cache=True, nogil=True)
def trace_paths(c_coef, cz_coef, z0, dz, source_depth, angles, num_steps, ds, bottom_depth, paths):
    """Every march point (r, z, tau) of each ray into paths (rays, num_steps, 3); rows never reached stay NaN."""
    times = np.empty(0)
    out = np.empty((angles.shape[0], 0))
    return _fan(c_coef, cz_coef, z0, dz, source_depth, angles, num_steps, ds, bottom_depth, times, out, out,
                paths, False)
