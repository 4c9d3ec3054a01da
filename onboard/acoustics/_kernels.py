"""Numba kernels of the ray tracer. Private: callers go through `raytrace.py`, which validates inputs.

Method. The profile is a stack of layers in which c varies linearly with depth, so each ray is an arc of a
circle inside a layer and its horizontal range, travel time, arc length and d(range)/d(ray parameter) have
closed forms. The medium is range independent with a flat bottom, so a ray oscillates between the same two
depths forever (surface or upper turning point, bottom or lower turning point): one descending half-cycle,
tabulated once per ray at the layer interfaces, describes the whole ray. A ray is then evaluated at any range
by unfolding that half-cycle, in O(log n), without stepping. Nothing is integrated numerically, so there is
no step-size error and no ray has to be stopped early: the cost of a ray is independent of its range.

Conventions: depth z positive down; ray angles theta from the horizontal, positive pointing down (BELLHOP's
convention); the ray parameter p = cos(theta) / c is constant along a ray (Snell); s = sin|theta| >= 0.
All kernels take contiguous float64/int64 arrays and scalars only.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Table columns of a descending half-cycle (one row per interface crossed, first row = top of the cycle).
COL_Z, COL_C, COL_S, COL_X, COL_T, COL_ARC, COL_DXDP = 0, 1, 2, 3, 4, 5, 6
NUM_COLS = 7

# Evaluation outputs of `evaluate_ray` (one row per requested range).
OUT_Z, OUT_TAU, OUT_ARC, OUT_DZDP, OUT_SIN, OUT_C, OUT_NSURF, OUT_NBOT, OUT_NUTP, OUT_NLTP, OUT_DCDZ = range(11)
NUM_OUT = 11


@njit(cache=True, nogil=True)
def _sine(p, c):
    """sin|theta| where cos(theta) = p c, accurate near grazing."""
    pc = p * c
    if pc >= 1.0:
        return 0.0
    return math.sqrt((1.0 - pc) * (1.0 + pc))


@njit(cache=True, nogil=True)
def _log1p_ratio(x):
    """log1p(x) / x, continuous at 0."""
    if abs(x) < 1e-8:
        return 1.0 - 0.5 * x
    return math.log1p(x) / x


@njit(cache=True, nogil=True)
def _asin_ratio(v):
    """asin(v) / v, continuous at 0."""
    if abs(v) < 1e-8:
        return 1.0 + v * v / 6.0
    return math.asin(v) / v


@njit(cache=True, nogil=True)
def _segment(p, c1, c2, dz, s1, s2):
    """Range, travel time and arc length of a ray crossing a linear layer from c1 to c2 over dz >= 0.

    Written without dividing by the gradient, so an isovelocity layer needs no special case.
    """
    x = p * dz * (c1 + c2) / (s1 + s2)
    k = c2 * s1 + c1 * s2
    q = (c1 + c2) / k
    g = (c2 - c1) / dz if dz > 0.0 else 0.0
    # T = ln(c2 (1 + s1) / (c1 (1 + s2))) / g, rearranged to log1p of a quantity proportional to dz * g.
    tau = dz * (1.0 + q) / (c1 * (1.0 + s2)) * _log1p_ratio(g * dz * (1.0 + q) / (c1 * (1.0 + s2)))
    arc = dz * q * _asin_ratio(p * g * dz * q)
    return x, tau, arc


@njit(cache=True, nogil=True)
def _segment_dxdp(p, x, s1, s2):
    """d(range)/dp across a segment; a segment ending at a turning point (s = 0) moves with p."""
    if s1 <= 0.0:
        return -x / (p * s2 * s2)
    if s2 <= 0.0:
        return -x / (p * s1 * s1)
    return x / (p * s1 * s2)


@njit(cache=True, nogil=True)
def build_half_cycle(z, c, source_index, p, table):
    """Tabulate the descending half-cycle of ray parameter p launched from node `source_index`.

    Fills `table` (rows x NUM_COLS) and returns (rows, source_row, top_is_surface, bottom_is_seafloor).
    """
    n = z.size
    inv_p = 1.0 / p
    # Upward from the source: the surface (node 0), or the layer where c reaches 1/p.
    top = source_index
    z_top = z[0]
    top_is_surface = True
    while top > 0:
        if c[top - 1] >= inv_p:
            z_top = z[top - 1] + (inv_p - c[top - 1]) / (c[top] - c[top - 1]) * (z[top] - z[top - 1])
            top_is_surface = False
            break
        top -= 1
    bottom = source_index
    z_bot = z[n - 1]
    bottom_is_seafloor = True
    while bottom < n - 1:
        if c[bottom + 1] >= inv_p:
            z_bot = z[bottom] + (inv_p - c[bottom]) / (c[bottom + 1] - c[bottom]) * (z[bottom + 1] - z[bottom])
            bottom_is_seafloor = False
            break
        bottom += 1
    if top_is_surface:
        table[0, COL_Z] = z[0]
        table[0, COL_C] = c[0]
        table[0, COL_S] = _sine(p, c[0])
    else:
        table[0, COL_Z] = z_top
        table[0, COL_C] = inv_p
        table[0, COL_S] = 0.0
    table[0, COL_X] = 0.0
    table[0, COL_T] = 0.0
    table[0, COL_ARC] = 0.0
    table[0, COL_DXDP] = 0.0
    rows = 1
    # Interfaces strictly inside the cycle: below the top point down to the last node above the bottom point.
    first_node = 1 if top_is_surface else top
    source_row = 0  # a source on the surface node is the top row itself
    for k in range(first_node, bottom + 1):
        _append_row(table, rows, p, z[k], c[k], _sine(p, c[k]))
        if k == source_index:
            source_row = rows
        rows += 1
    if not bottom_is_seafloor:
        _append_row(table, rows, p, z_bot, inv_p, 0.0)
        rows += 1
    return rows, source_row, top_is_surface, bottom_is_seafloor


@njit(cache=True, nogil=True)
def _append_row(table, row, p, z_new, c_new, s_new):
    prev = row - 1
    z_old = table[prev, COL_Z]
    c_old = table[prev, COL_C]
    s_old = table[prev, COL_S]
    dz = z_new - z_old
    if dz <= 0.0:
        x, tau, arc = 0.0, 0.0, 0.0
        dxdp = 0.0
    else:
        x, tau, arc = _segment(p, c_old, c_new, dz, s_old, s_new)
        dxdp = _segment_dxdp(p, x, s_old, s_new)
    table[row, COL_Z] = z_new
    table[row, COL_C] = c_new
    table[row, COL_S] = s_new
    table[row, COL_X] = table[prev, COL_X] + x
    table[row, COL_T] = table[prev, COL_T] + tau
    table[row, COL_ARC] = table[prev, COL_ARC] + arc
    table[row, COL_DXDP] = table[prev, COL_DXDP] + dxdp


@njit(cache=True, nogil=True)
def _locate(table, rows, x):
    """Point of the descending half-cycle at cumulative range x: (z, tau, arc, dxdp, s, c, dc/dz)."""
    lo = 0
    hi = rows - 1
    if x >= table[hi, COL_X]:
        return (table[hi, COL_Z], table[hi, COL_T], table[hi, COL_ARC], table[hi, COL_DXDP],
                table[hi, COL_S], table[hi, COL_C], _gradient(table, hi - 1))
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if table[mid, COL_X] <= x:
            lo = mid
        else:
            hi = mid
    z_a = table[lo, COL_Z]
    c_a = table[lo, COL_C]
    s_a = table[lo, COL_S]
    dz_layer = table[hi, COL_Z] - z_a
    if dz_layer <= 0.0:
        return z_a, table[lo, COL_T], table[lo, COL_ARC], table[lo, COL_DXDP], s_a, c_a, 0.0
    g = (table[hi, COL_C] - c_a) / dz_layer
    dx = x - table[lo, COL_X]
    p = math.sqrt((1.0 - s_a) * (1.0 + s_a)) / c_a
    s = s_a - p * g * dx
    if s < 0.0:
        s = 0.0
    elif s > 1.0:
        s = 1.0
    c_pt = math.sqrt((1.0 - s) * (1.0 + s)) / p
    dz = dx * (s_a + s) / (p * (c_pt + c_a)) if s_a + s > 0.0 else 0.0
    if dz > dz_layer:
        dz = dz_layer
    _, tau, arc = _segment(p, c_a, c_pt, dz, s_a, s) if dz > 0.0 else (0.0, 0.0, 0.0)
    dxdp = _segment_dxdp(p, dx, s_a, max(s, 1e-12)) if dz > 0.0 else 0.0
    return z_a + dz, table[lo, COL_T] + tau, table[lo, COL_ARC] + arc, table[lo, COL_DXDP] + dxdp, s, c_pt, g


@njit(cache=True, nogil=True)
def _gradient(table, row):
    dz = table[row + 1, COL_Z] - table[row, COL_Z]
    if dz <= 0.0:
        return 0.0
    return (table[row + 1, COL_C] - table[row, COL_C]) / dz


@njit(cache=True, nogil=True)
def evaluate_ray(table, rows, source_row, top_is_surface, bottom_is_seafloor, p, launch_down, ranges, out):
    """Where a ray is at each horizontal range (m): depth, travel time, arc length, dz/dp at fixed range,
    signed sin(theta) (positive = going down), sound speed and the four event counts. Fills `out`."""
    half_x = table[rows - 1, COL_X]
    half_t = table[rows - 1, COL_T]
    half_arc = table[rows - 1, COL_ARC]
    half_d = table[rows - 1, COL_DXDP]
    xs = table[source_row, COL_X]
    if launch_down:
        u0, t0, a0, d0 = xs, table[source_row, COL_T], table[source_row, COL_ARC], table[source_row, COL_DXDP]
    else:
        u0 = 2.0 * half_x - xs
        t0 = 2.0 * half_t - table[source_row, COL_T]
        a0 = 2.0 * half_arc - table[source_row, COL_ARC]
        d0 = 2.0 * half_d - table[source_row, COL_DXDP]
    period = 2.0 * half_x
    for j in range(ranges.size):
        u = u0 + ranges[j]
        cycles = math.floor(u / period)
        w = u - cycles * period
        if w <= half_x:
            z, tau, arc, dxdp, s, c_pt, g = _locate(table, rows, w)
            sign = 1.0
            ut = cycles * 2.0 * half_t + tau
            ua = cycles * 2.0 * half_arc + arc
            ud = cycles * 2.0 * half_d + dxdp
        else:
            z, tau, arc, dxdp, s, c_pt, g = _locate(table, rows, period - w)
            sign = -1.0
            ut = (cycles + 1.0) * 2.0 * half_t - tau
            ua = (cycles + 1.0) * 2.0 * half_arc - arc
            ud = (cycles + 1.0) * 2.0 * half_d - dxdp
        top_events = cycles - math.floor(u0 / period)
        bottom_events = math.floor((u - half_x) / period) - math.floor((u0 - half_x) / period)
        cot = p * c_pt / max(s, 1e-12)
        out[j, OUT_Z] = z
        out[j, OUT_TAU] = ut - t0
        out[j, OUT_ARC] = ua - a0
        out[j, OUT_DZDP] = -sign * (ud - d0) / cot
        out[j, OUT_SIN] = sign * s
        out[j, OUT_C] = c_pt
        out[j, OUT_DCDZ] = g
        out[j, OUT_NSURF] = top_events if top_is_surface else 0.0
        out[j, OUT_NUTP] = 0.0 if top_is_surface else top_events
        out[j, OUT_NBOT] = bottom_events if bottom_is_seafloor else 0.0
        out[j, OUT_NLTP] = 0.0 if bottom_is_seafloor else bottom_events


@njit(cache=True, nogil=True)
def bottom_reflection_magnitude(p, c_water, c_bottom, attenuation_db_per_wavelength, density_ratio):
    """|R| of a fluid half-space (Rayleigh), at horizontal slowness p, with attenuation in dB per wavelength."""
    delta = attenuation_db_per_wavelength / (40.0 * math.pi / math.log(10.0))
    slow_b = complex(1.0, delta) / c_bottom
    kz_w = math.sqrt(max(1.0 / (c_water * c_water) - p * p, 0.0))
    kz_b = np.sqrt(slow_b * slow_b - p * p)
    if kz_b.imag < 0.0:
        kz_b = -kz_b
    num = density_ratio * kz_w - kz_b
    den = density_ratio * kz_w + kz_b
    if abs(den) == 0.0:
        return 1.0
    return abs(num / den)


@njit(cache=True, nogil=True)
def trace_arrivals(z, c, source_index, angles_rad, d_angle_rad, ranges, rx_depths, sigma_min,
                   absorption_db_per_m, bottom_c, bottom_atten, bottom_density_ratio, window_sigmas,
                   delay_order, merge_tolerance_s, arrivals, capacity):
    """Gaussian-beam arrivals at every (range, depth) receiver.

    Each ray is a geometric Gaussian beam of vertical half-width sigma = |dz/dtheta0| d_angle (at least
    `sigma_min`); its amplitude is the geometric spreading amplitude 1 / sqrt(r |dz/dtheta0|) (unit source
    at 1 m), times the Gaussian, times bottom-reflection and volume-absorption losses. Contributions of
    consecutive rays with the same path topology at the same receiver, whose delays agree within
    `merge_tolerance_s` with the arrival so far, are summed coherently into one arrival (an eigenray); its delay
    and angles are amplitude-weighted means. A beam's delay at a receiver off its ray is the ray's travel time
    carried along the wavefront: `delay_order` 0 takes the ray's own time at the receiver range, 1 adds the
    first-order term (the time at the foot of the perpendicular, as BELLHOP does), 2 also the wavefront
    curvature. Arrival columns:
    range index, depth index, delay s, amplitude, launch angle rad, arrival angle rad (positive = down),
    surface bounces, bottom bounces, upper turning points, lower turning points.
    Returns the number of arrivals written, or -1 if `capacity` was too small.
    """
    n_nodes = z.size
    n_r = ranges.size
    n_z = rx_depths.size
    table = np.empty((n_nodes + 2, NUM_COLS))
    out = np.empty((n_r, NUM_OUT))
    c_s = c[source_index]
    # The arrival being accumulated at each receiver: last ray index, path topology, amplitude-weighted sums.
    last_ray = np.full((n_r, n_z), -2, dtype=np.int64)
    key = np.zeros((n_r, n_z, 5))
    sums = np.zeros((n_r, n_z, 4))  # sum a, sum a*tau, sum a*theta0, sum a*theta
    count = 0
    c_bottom_water = c[n_nodes - 1]
    for i in range(angles_rad.size):
        theta0 = angles_rad[i]
        p = math.cos(theta0) / c_s
        rows, srow, top_surf, bot_floor = build_half_cycle(z, c, source_index, p, table)
        if table[rows - 1, COL_X] <= 0.0:
            continue
        evaluate_ray(table, rows, srow, top_surf, bot_floor, p, theta0 > 0.0, ranges, out)
        r_bot = 1.0
        if bot_floor:
            r_bot = bottom_reflection_magnitude(p, c_bottom_water, bottom_c, bottom_atten, bottom_density_ratio)
        dpdtheta = -math.sin(theta0) / c_s
        for j in range(n_r):
            dzdtheta = abs(out[j, OUT_DZDP] * dpdtheta)
            tube = dzdtheta * d_angle_rad
            sigma = max(tube, sigma_min)
            loss = r_bot ** out[j, OUT_NBOT] * 10.0 ** (-absorption_db_per_m * out[j, OUT_ARC] / 20.0)
            if loss <= 0.0 or dzdtheta <= 0.0:
                continue
            base_amp = loss * tube / (math.sqrt(2.0 * math.pi) * sigma) / math.sqrt(ranges[j] * dzdtheta)
            zr = out[j, OUT_Z]
            dtau_dz = out[j, OUT_SIN] / out[j, OUT_C]
            d2tau_dz2 = _vertical_slowness_gradient(p, out[j, OUT_SIN], out[j, OUT_C], out[j, OUT_DCDZ],
                                                    out[j, OUT_DZDP])
            theta_here = math.asin(min(1.0, abs(out[j, OUT_SIN])))
            if out[j, OUT_SIN] < 0.0:
                theta_here = -theta_here
            branch = 1.0 if out[j, OUT_SIN] >= 0.0 else -1.0
            for m in range(n_z):
                offset = rx_depths[m] - zr
                if abs(offset) > window_sigmas * sigma:
                    continue
                a = base_amp * math.exp(-0.5 * (offset / sigma) ** 2)
                tau = out[j, OUT_TAU]
                if delay_order >= 1:
                    tau += offset * dtau_dz
                if delay_order >= 2:
                    tau += 0.5 * offset * offset * d2tau_dz2
                same = (last_ray[j, m] == i - 1
                        and abs(tau - sums[j, m, 1] / sums[j, m, 0]) <= merge_tolerance_s
                        and key[j, m, 0] == out[j, OUT_NSURF] and key[j, m, 1] == out[j, OUT_NBOT]
                        and key[j, m, 2] == out[j, OUT_NUTP] and key[j, m, 3] == out[j, OUT_NLTP]
                        and key[j, m, 4] == branch)
                if not same and last_ray[j, m] >= 0:
                    if count >= capacity:
                        return -1
                    _emit(arrivals, count, j, m, key, sums)
                    count += 1
                if not same:
                    sums[j, m, 0] = 0.0
                    sums[j, m, 1] = 0.0
                    sums[j, m, 2] = 0.0
                    sums[j, m, 3] = 0.0
                    key[j, m, 0] = out[j, OUT_NSURF]
                    key[j, m, 1] = out[j, OUT_NBOT]
                    key[j, m, 2] = out[j, OUT_NUTP]
                    key[j, m, 3] = out[j, OUT_NLTP]
                    key[j, m, 4] = branch
                sums[j, m, 0] += a
                sums[j, m, 1] += a * tau
                sums[j, m, 2] += a * theta0
                sums[j, m, 3] += a * theta_here
                last_ray[j, m] = i
    for j in range(n_r):
        for m in range(n_z):
            if last_ray[j, m] >= 0:
                if count >= capacity:
                    return -1
                _emit(arrivals, count, j, m, key, sums)
                count += 1
    return count


@njit(cache=True, nogil=True)
def _vertical_slowness_gradient(p, sin_signed, c, dcdz, dzdp):
    """d2(tau)/dz2 along a vertical at fixed range: the wavefront curvature term of a Gaussian beam delay."""
    s = abs(sin_signed)
    if s < 1e-6 or dzdp == 0.0:
        return 0.0
    sign = 1.0 if sin_signed >= 0.0 else -1.0
    return -sign / s * (dcdz / (c * c) + p * c / dzdp)


@njit(cache=True, nogil=True)
def _emit(arrivals, row, j, m, key, sums):
    a = sums[j, m, 0]
    arrivals[row, 0] = j
    arrivals[row, 1] = m
    arrivals[row, 2] = sums[j, m, 1] / a
    arrivals[row, 3] = a
    arrivals[row, 4] = sums[j, m, 2] / a
    arrivals[row, 5] = sums[j, m, 3] / a
    arrivals[row, 6] = key[j, m, 0]
    arrivals[row, 7] = key[j, m, 1]
    arrivals[row, 8] = key[j, m, 2]
    arrivals[row, 9] = key[j, m, 3]


@njit(cache=True, nogil=True)
def trace_positions(z, c, source_index, angles_rad, ranges, out_all):
    """Ray positions at the given ranges for every launch angle: out_all[i, j, :] as in `evaluate_ray`."""
    table = np.empty((z.size + 2, NUM_COLS))
    for i in range(angles_rad.size):
        theta0 = angles_rad[i]
        p = math.cos(theta0) / c[source_index]
        rows, srow, top_surf, bot_floor = build_half_cycle(z, c, source_index, p, table)
        evaluate_ray(table, rows, srow, top_surf, bot_floor, p, theta0 > 0.0, ranges, out_all[i])


@njit(cache=True, nogil=True)
def range_at_time(z, c, source_index, theta0, times, out_ranges):
    """Horizontal range (m) a ray has reached at each travel time, by bisection on the exact tau(range)."""
    table = np.empty((z.size + 2, NUM_COLS))
    p = math.cos(theta0) / c[source_index]
    rows, srow, top_surf, bot_floor = build_half_cycle(z, c, source_index, p, table)
    one = np.empty((1, NUM_OUT))
    at = np.empty(1)
    for k in range(times.size):
        # Horizontal progress is never faster than the fastest sound speed.
        lo, hi = 0.0, max(times[k], 0.0) * np.max(c) + 1.0
        while hi - lo > 1e-7:
            at[0] = 0.5 * (lo + hi)
            evaluate_ray(table, rows, srow, top_surf, bot_floor, p, theta0 > 0.0, at, one)
            if one[0, OUT_TAU] < times[k]:
                lo = at[0]
            else:
                hi = at[0]
        out_ranges[k] = 0.5 * (lo + hi)


@njit(cache=True, nogil=True)
def simplify_polyline(z, c, tolerance):
    """Indices of the nodes kept when merging linear layers while no dropped node deviates from the chord by
    more than `tolerance` (m/s). The first and last nodes are always kept."""
    n = z.size
    keep = np.empty(n, dtype=np.int64)
    keep[0] = 0
    kept = 1
    anchor = 0
    while anchor < n - 1:
        end = anchor + 1
        while end + 1 < n:
            candidate = end + 1
            slope = (c[candidate] - c[anchor]) / (z[candidate] - z[anchor])
            ok = True
            for k in range(anchor + 1, candidate):
                if abs(c[anchor] + slope * (z[k] - z[anchor]) - c[k]) > tolerance:
                    ok = False
                    break
            if not ok:
                break
            end = candidate
        keep[kept] = end
        kept += 1
        anchor = end
    return keep[:kept]
