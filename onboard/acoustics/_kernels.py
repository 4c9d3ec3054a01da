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

Storage. A half-cycle's table keeps only the cumulative columns (range, time, arc length, d(range)/dp) per row.
Each row's depth, sound speed and sin|theta| are those of a medium node, or of the turning point, and are
recomputed from the nodes with the expressions that built the row (`_row_zc`, `_row_sine`), so nothing is lost
and a launch fan's tables take 4/7 of the memory. The per-ray constants (RAY_* slots) say which node row r is.
Rays of the same ray parameter (a symmetric fan's mirrored up- and down-going rays) share one half-cycle's rows.

Two ways to the same arrivals. `trace_arrivals` builds each ray's half-cycle on the fly (nothing kept).
`build_ray_tables` keeps every half-cycle of a source depth's launch fan, and `arrivals_from_tables` then only
evaluates them at the receivers: the profile changes rarely and the source depths are few, so the onboard
ranging builds once and evaluates many times. Both go through `_ray_beams`, so their arithmetic is the same to
the bit. That routine first asks whether a ray can reach a receiver at all over the span of receiver ranges
(`_span_misses_receivers`, a bound that is safe by construction), then evaluates only the depth and beam width
at each range, and the travel time and arc length (the transcendental part) only where the beam reaches a
receiver. Most rays reach none.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Table columns of a descending half-cycle (one row per interface crossed, first row = top of the cycle).
COL_X, COL_T, COL_ARC, COL_DXDP = 0, 1, 2, 3
NUM_COLS = 4

# Evaluation outputs of `evaluate_ray` (one row per requested range). The last slots say where in the half-cycle
# the point is, so that its travel time and arc length can be completed later (`_path_at`).
OUT_Z, OUT_TAU, OUT_ARC, OUT_DZDP, OUT_SIN, OUT_C, OUT_NSURF, OUT_NBOT, OUT_NUTP, OUT_NLTP, OUT_DCDZ = range(11)
OUT_ROW, OUT_DZ, OUT_PLOC, OUT_CYCLES, OUT_BRANCH, OUT_C_ROW, OUT_S_ROW = range(11, 18)
NUM_OUT = 18

# Per-ray constants of a tabulated half-cycle (one row per launch angle in `build_ray_tables`).
(RAY_P, RAY_INV_P, RAY_THETA0, RAY_OFFSET, RAY_ROWS, RAY_SOURCE_ROW, RAY_TOP_SURFACE, RAY_BOTTOM_SEAFLOOR,
 RAY_FIRST_NODE, RAY_Z_TOP, RAY_Z_BOTTOM, RAY_R_BOTTOM, RAY_HALF_X, RAY_HALF_T, RAY_HALF_ARC, RAY_HALF_D,
 RAY_U0, RAY_T0, RAY_A0, RAY_D0, RAY_TAN_MAX, RAY_MONOTONE) = range(22)
NUM_RAY = 22

# Below this sin(theta) a layer end counts as a turning point for `_span_misses_receivers` (far above round-off).
_SAFE_SINE = 1e-4

# Launch angles closer to horizontal than this (rad) are traced as the horizontal ray (`launch_parameter`).
GRAZING_ANGLE_RAD = 1e-5

# Constants of the layer below one half-cycle row, kept while consecutive points stay in it (`_locate_geometry`).
LAYER_ROW, LAYER_Z, LAYER_C, LAYER_S, LAYER_X, LAYER_D, LAYER_DZ, LAYER_G, LAYER_P = range(9)
NUM_LAYER = 9


@njit(cache=True, nogil=True)
def launch_parameter(theta0, c_source):
    """The ray parameter p = cos(theta0) / c_source of a ray launched at theta0 (rad), with the small-angle rule.

    Why the rule. A ray launched at theta0 turns where c = c_source / cos(theta0), only c_source theta0^2 / 2 above
    the source's speed: for |theta0| below about 1e-7 rad that is within a few float64 ulps of c_source, and
    whether the ray counts as horizontal (p c_source >= 1, `_sine` = 0) or as a ray of sin ~ 1.5e-8 depends on
    how 1 / c_source rounds. Such a ray in a nearly flat layer (a 1e-9 m/s local minimum at the source) turns
    over tens of km of range with its speed and angle known to a few ulps, and its travel time inside that arc
    comes out wrong by tens of percent. So a launch within GRAZING_ANGLE_RAD (1e-5 rad, 0.00057 deg) of
    horizontal is the horizontal ray: p is the smallest float with p c_source >= 1. It turns at the source towards
    any lower sound speed beside it, or, with none (a local minimum, a flat layer, constant c), stays at the source
    depth (`_horizontal_ray`). Above 1e-5 rad the turning offset is at least 3e5 ulps of c; the ICEX20 fans have
    no ray below 2.9e-4 rad except the TDA's 0 deg ray, which is horizontal by this rule."""
    if abs(theta0) >= GRAZING_ANGLE_RAD:
        return math.cos(theta0) / c_source
    p = 1.0 / c_source
    while p * c_source < 1.0:
        p = np.nextafter(p, np.inf)
    return p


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


@njit(cache=True, nogil=True, inline="always")
def _turns_at(p, c_node):
    """Whether a ray of parameter p is horizontal (or would be evanescent) where the sound speed is c_node.

    The same test as `_sine` returning 0, so that the nodes the cycle stops at are exactly the nodes whose sine is
    0: testing c >= 1/p instead disagrees with it by a rounding of 1/p, and a ray horizontal at the source could
    then cross a flat layer with sin = 0 at both ends (a 0/0 range)."""
    return p * c_node >= 1.0


@njit(cache=True, nogil=True, inline="always")
def _turning_depth(z_a, c_a, z_b, c_b, near_is_a, p, inv_p):
    """Depth where c reaches 1/p in the layer between nodes a and b (a above b), interpolated from node a as the
    tracer always has; `near_is_a` says which node the ray is at (the other one it cannot enter). A ray already
    horizontal at its node (the source on a local minimum, or beside a flat layer) turns right there: no
    division by c_b - c_a, which is 0 for a flat layer. Otherwise 1/p lies between the two speeds up to rounding,
    and the fraction is clamped to the layer."""
    if _turns_at(p, c_a if near_is_a else c_b):
        return z_a if near_is_a else z_b
    fraction = (inv_p - c_a) / (c_b - c_a)
    fraction = min(max(fraction, 0.0), 1.0)
    return z_a + fraction * (z_b - z_a)


@njit(cache=True, nogil=True)
def _cycle_bounds(z, c, source_index, p, inv_p):
    """Where the ray of ray parameter p (inv_p = 1/p) turns: (top node, top depth, top is the surface, bottom node,
    bottom depth, bottom is the seafloor). Upward from the source: the surface (node 0), or the layer where c
    reaches 1/p; likewise downward. A ray horizontal at the source with no lower speed on either side (a local
    minimum, a flat layer, constant c) turns at the source on both sides: its half-cycle has no range, and
    `evaluate_ray` takes it as the horizontal ray it is the limit of."""
    n = z.size
    top = source_index
    z_top = z[0]
    top_is_surface = True
    while top > 0:
        if _turns_at(p, c[top - 1]):
            z_top = _turning_depth(z[top - 1], c[top - 1], z[top], c[top], False, p, inv_p)
            top_is_surface = False
            break
        top -= 1
    bottom = source_index
    z_bot = z[n - 1]
    bottom_is_seafloor = True
    while bottom < n - 1:
        if _turns_at(p, c[bottom + 1]):
            z_bot = _turning_depth(z[bottom], c[bottom], z[bottom + 1], c[bottom + 1], True, p, inv_p)
            bottom_is_seafloor = False
            break
        bottom += 1
    return top, z_top, top_is_surface, bottom, z_bot, bottom_is_seafloor


@njit(cache=True, nogil=True)
def half_cycle_rows(z, c, source_index, p):
    """The number of rows `build_half_cycle` writes for ray parameter p (without computing them)."""
    top, _, top_is_surface, bottom, _, bottom_is_seafloor = _cycle_bounds(z, c, source_index, p, 1.0 / p)
    first_node = 1 if top_is_surface else top
    return 1 + max(bottom + 1 - first_node, 0) + (0 if bottom_is_seafloor else 1)


@njit(cache=True, nogil=True)
def build_half_cycle(z, c, source_index, p, table, rays, k):
    """Tabulate the descending half-cycle of ray parameter p launched from node `source_index`.

    Fills `table` (rows x NUM_COLS) and the slots of rays[k] that say which node each row is (RAY_P, RAY_INV_P,
    RAY_TOP_SURFACE, RAY_BOTTOM_SEAFLOOR, RAY_FIRST_NODE, RAY_Z_TOP, RAY_Z_BOTTOM). Returns (rows, source_row,
    smallest sin|theta| of the rows).
    """
    inv_p = 1.0 / p
    top, z_top, top_is_surface, bottom, z_bot, bottom_is_seafloor = _cycle_bounds(z, c, source_index, p, inv_p)
    # Interfaces strictly inside the cycle: below the top point down to the last node above the bottom point.
    first_node = 1 if top_is_surface else top
    rays[k, RAY_P] = p
    rays[k, RAY_INV_P] = inv_p
    rays[k, RAY_TOP_SURFACE] = 1.0 if top_is_surface else 0.0
    rays[k, RAY_BOTTOM_SEAFLOOR] = 1.0 if bottom_is_seafloor else 0.0
    rays[k, RAY_FIRST_NODE] = first_node
    rays[k, RAY_Z_TOP] = z_top
    rays[k, RAY_Z_BOTTOM] = z_bot
    if top_is_surface:
        z_old, c_old, s_old = z[0], c[0], _sine(p, c[0])
    else:
        z_old, c_old, s_old = z_top, inv_p, 0.0
    s_min = s_old
    table[0, COL_X] = 0.0
    table[0, COL_T] = 0.0
    table[0, COL_ARC] = 0.0
    table[0, COL_DXDP] = 0.0
    rows = 1
    source_row = 0  # a source on the surface node is the top row itself
    for node in range(first_node, bottom + 1):
        s_new = _sine(p, c[node])
        _append_row(table, rows, p, z_old, c_old, s_old, z[node], c[node], s_new)
        z_old, c_old, s_old = z[node], c[node], s_new
        s_min = min(s_min, s_new)
        if node == source_index:
            source_row = rows
        rows += 1
    if not bottom_is_seafloor:
        _append_row(table, rows, p, z_old, c_old, s_old, z_bot, inv_p, 0.0)
        s_min = 0.0
        rows += 1
    return rows, source_row, s_min


@njit(cache=True, nogil=True)
def _append_row(table, row, p, z_old, c_old, s_old, z_new, c_new, s_new):
    prev = row - 1
    dz = z_new - z_old
    if dz <= 0.0:
        x, tau, arc = 0.0, 0.0, 0.0
        dxdp = 0.0
    else:
        x, tau, arc = _segment(p, c_old, c_new, dz, s_old, s_new)
        dxdp = _segment_dxdp(p, x, s_old, s_new)
    table[row, COL_X] = table[prev, COL_X] + x
    table[row, COL_T] = table[prev, COL_T] + tau
    table[row, COL_ARC] = table[prev, COL_ARC] + arc
    table[row, COL_DXDP] = table[prev, COL_DXDP] + dxdp


@njit(cache=True, nogil=True, inline="always")
def _row_zc(z, c, rays, k, rows, r):
    """Depth and sound speed of row r of ray k's half-cycle: the top point, a node, or the lower turning point."""
    if r == 0:
        if rays[k, RAY_TOP_SURFACE] > 0.0:
            return z[0], c[0]
        return rays[k, RAY_Z_TOP], rays[k, RAY_INV_P]
    if r == rows - 1 and rays[k, RAY_BOTTOM_SEAFLOOR] == 0.0:
        return rays[k, RAY_Z_BOTTOM], rays[k, RAY_INV_P]
    node = int(rays[k, RAY_FIRST_NODE]) + r - 1
    return z[node], c[node]


@njit(cache=True, nogil=True, inline="always")
def _row_sine(c, rays, k, rows, r):
    """sin|theta| at row r of ray k's half-cycle (0 at a turning point), as `build_half_cycle` computed it."""
    if r == 0:
        if rays[k, RAY_TOP_SURFACE] > 0.0:
            return _sine(rays[k, RAY_P], c[0])
        return 0.0
    if r == rows - 1 and rays[k, RAY_BOTTOM_SEAFLOOR] == 0.0:
        return 0.0
    return _sine(rays[k, RAY_P], c[int(rays[k, RAY_FIRST_NODE]) + r - 1])


@njit(cache=True, nogil=True, inline="always")
def _find_row(table, base, rows, x, guess):
    """The last row (counted from `base`) whose cumulative range is <= x, row 0 if none; x is below the last
    row's. With `guess` >= 0 (the row of a nearby x) it walks from there, else it bisects: the same row either way."""
    if guess < 0:
        lo = 0
        hi = rows - 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if table[base + mid, COL_X] <= x:
                lo = mid
            else:
                hi = mid
        return lo
    lo = min(guess, rows - 2)
    if table[base + lo, COL_X] <= x:
        while table[base + lo + 1, COL_X] <= x:
            lo += 1
    else:
        while lo > 0 and table[base + lo, COL_X] > x:
            lo -= 1
    return lo


@njit(cache=True, nogil=True, inline="always")
def _load_layer(z, c, table, base, rays, k, rows, lo, layer):
    """Keep in `layer` the constants of the layer below row lo (LAYER_* slots): computed once per layer, not per point."""
    z_a, c_a = _row_zc(z, c, rays, k, rows, lo)
    z_b, c_b = _row_zc(z, c, rays, k, rows, lo + 1)
    s_a = _row_sine(c, rays, k, rows, lo)
    dz_layer = z_b - z_a
    layer[LAYER_ROW] = lo
    layer[LAYER_Z] = z_a
    layer[LAYER_C] = c_a
    layer[LAYER_S] = s_a
    layer[LAYER_X] = table[base + lo, COL_X]
    layer[LAYER_D] = table[base + lo, COL_DXDP]
    layer[LAYER_DZ] = dz_layer
    layer[LAYER_G] = 0.0
    layer[LAYER_P] = 0.0
    if dz_layer > 0.0:
        layer[LAYER_G] = (c_b - c_a) / dz_layer
        layer[LAYER_P] = math.sqrt((1.0 - s_a) * (1.0 + s_a)) / c_a


@njit(cache=True, nogil=True, inline="always")
def _locate_geometry(z, c, table, base, rays, k, rows, x, layer):
    """Point of ray k's descending half-cycle (table rows base.. base + rows - 1) at cumulative range x, without
    its travel time and arc length: (row, dz, z, dxdp, s, c, dc/dz, p, c of the row, s of the row). The point lies
    dz below row `row`, on a ray of local parameter p; `_locate_path` completes it. `layer` keeps the last layer
    located (LAYER_ROW -1: none, e.g. for a new ray): the search starts there and its constants are reused while
    the point stays in it."""
    last = rows - 1
    if x >= table[base + last, COL_X]:
        z_l, c_l = _row_zc(z, c, rays, k, rows, last)
        z_u, c_u = _row_zc(z, c, rays, k, rows, last - 1)
        g = (c_l - c_u) / (z_l - z_u) if z_l - z_u > 0.0 else 0.0
        s_l = _row_sine(c, rays, k, rows, last)
        return last, 0.0, z_l, table[base + last, COL_DXDP], s_l, c_l, g, 0.0, c_l, s_l
    lo = _find_row(table, base, rows, x, int(layer[LAYER_ROW]))
    if lo != layer[LAYER_ROW]:
        _load_layer(z, c, table, base, rays, k, rows, lo, layer)
    z_a = layer[LAYER_Z]
    c_a = layer[LAYER_C]
    s_a = layer[LAYER_S]
    dz_layer = layer[LAYER_DZ]
    if dz_layer <= 0.0:
        return lo, 0.0, z_a, layer[LAYER_D], s_a, c_a, 0.0, 0.0, c_a, s_a
    g = layer[LAYER_G]
    p = layer[LAYER_P]
    dx = x - layer[LAYER_X]
    s = s_a - p * g * dx
    if s < 0.0:
        s = 0.0
    elif s > 1.0:
        s = 1.0
    c_pt = math.sqrt((1.0 - s) * (1.0 + s)) / p
    dz = dx * (s_a + s) / (p * (c_pt + c_a)) if s_a + s > 0.0 else 0.0
    if dz > dz_layer:
        dz = dz_layer
    dxdp = _segment_dxdp(p, dx, s_a, max(s, 1e-12)) if dz > 0.0 else 0.0
    return lo, dz, z_a + dz, layer[LAYER_D] + dxdp, s, c_pt, g, p, c_a, s_a


@njit(cache=True, nogil=True, inline="always")
def _locate_path(table, base, row, dz, p, c_pt, s, c_row, s_row):
    """Cumulative travel time and arc length of the point `_locate_geometry` found."""
    r = base + row
    if dz > 0.0:
        _, tau, arc = _segment(p, c_row, c_pt, dz, s_row, s)
        return table[r, COL_T] + tau, table[r, COL_ARC] + arc
    return table[r, COL_T], table[r, COL_ARC]


@njit(cache=True, nogil=True)
def ray_constants(table, rows, source_row, theta0, rays, k):
    """Fill the cycle slots of rays[k] for the half-cycle in table[0:rows] launched at theta0 (rad; its sign says
    up or down); `build_half_cycle` filled the node slots."""
    half_x = table[rows - 1, COL_X]
    half_t = table[rows - 1, COL_T]
    half_arc = table[rows - 1, COL_ARC]
    half_d = table[rows - 1, COL_DXDP]
    xs = table[source_row, COL_X]
    rays[k, RAY_THETA0] = theta0
    rays[k, RAY_ROWS] = rows
    rays[k, RAY_SOURCE_ROW] = source_row
    rays[k, RAY_HALF_X] = half_x
    rays[k, RAY_HALF_T] = half_t
    rays[k, RAY_HALF_ARC] = half_arc
    rays[k, RAY_HALF_D] = half_d
    if theta0 > 0.0:  # launched downward: the source is on the descending branch
        rays[k, RAY_U0] = xs
        rays[k, RAY_T0] = table[source_row, COL_T]
        rays[k, RAY_A0] = table[source_row, COL_ARC]
        rays[k, RAY_D0] = table[source_row, COL_DXDP]
    else:
        rays[k, RAY_U0] = 2.0 * half_x - xs
        rays[k, RAY_T0] = 2.0 * half_t - table[source_row, COL_T]
        rays[k, RAY_A0] = 2.0 * half_arc - table[source_row, COL_ARC]
        rays[k, RAY_D0] = 2.0 * half_d - table[source_row, COL_DXDP]


@njit(cache=True, nogil=True, inline="always")
def _point_at(z, c, table, base, rows, rays, k, range_m, layer):
    """Where ray k is at one horizontal range, as the few numbers a beam needs to know whether it reaches a
    receiver: (u, cycles, branch, row, dz, z, dz/dp, s, c, dc/dz, p_local, c_row, s_row). `_store_point` writes
    them out. The unfolded range is continuous in the range, so `layer` from a nearby range is a good start."""
    half_x = rays[k, RAY_HALF_X]
    half_d = rays[k, RAY_HALF_D]
    period = 2.0 * half_x
    u = rays[k, RAY_U0] + range_m
    cycles = math.floor(u / period)
    w = u - cycles * period
    if w <= half_x:
        row, dz, z_pt, dxdp, s, c_pt, g, p_loc, c_row, s_row = _locate_geometry(z, c, table, base, rays, k, rows,
                                                                                w, layer)
        sign = 1.0
        ud = cycles * 2.0 * half_d + dxdp
    else:
        row, dz, z_pt, dxdp, s, c_pt, g, p_loc, c_row, s_row = _locate_geometry(z, c, table, base, rays, k, rows,
                                                                                period - w, layer)
        sign = -1.0
        ud = (cycles + 1.0) * 2.0 * half_d - dxdp
    cot = rays[k, RAY_P] * c_pt / max(s, 1e-12)
    dzdp = -sign * (ud - rays[k, RAY_D0]) / cot
    return u, cycles, sign, row, dz, z_pt, dzdp, s, c_pt, g, p_loc, c_row, s_row


@njit(cache=True, nogil=True, inline="always")
def _store_point(out, j, rays, k, u, cycles, sign, row, dz, z_pt, dzdp, s, c_pt, g, p_loc, c_row, s_row):
    """Write a `_point_at` result to out[j] with its four event counts: every output but OUT_TAU and OUT_ARC,
    which `_path_at` completes from the OUT_ROW.. slots."""
    half_x = rays[k, RAY_HALF_X]
    u0 = rays[k, RAY_U0]
    period = 2.0 * half_x
    top_events = cycles - math.floor(u0 / period)
    bottom_events = math.floor((u - half_x) / period) - math.floor((u0 - half_x) / period)
    top_is_surface = rays[k, RAY_TOP_SURFACE] > 0.0
    bottom_is_seafloor = rays[k, RAY_BOTTOM_SEAFLOOR] > 0.0
    out[j, OUT_Z] = z_pt
    out[j, OUT_DZDP] = dzdp
    out[j, OUT_SIN] = sign * s
    out[j, OUT_C] = c_pt
    out[j, OUT_DCDZ] = g
    out[j, OUT_NSURF] = top_events if top_is_surface else 0.0
    out[j, OUT_NUTP] = 0.0 if top_is_surface else top_events
    out[j, OUT_NBOT] = bottom_events if bottom_is_seafloor else 0.0
    out[j, OUT_NLTP] = 0.0 if bottom_is_seafloor else bottom_events
    out[j, OUT_ROW] = row
    out[j, OUT_DZ] = dz
    out[j, OUT_PLOC] = p_loc
    out[j, OUT_CYCLES] = cycles
    out[j, OUT_BRANCH] = sign
    out[j, OUT_C_ROW] = c_row
    out[j, OUT_S_ROW] = s_row


@njit(cache=True, nogil=True, inline="always")
def _path_at(table, base, rays, k, out, j):
    """Complete out[j] from `_store_point` with the travel time (OUT_TAU) and arc length (OUT_ARC) from the source."""
    tau, arc = _locate_path(table, base, int(out[j, OUT_ROW]), out[j, OUT_DZ], out[j, OUT_PLOC], out[j, OUT_C],
                            abs(out[j, OUT_SIN]), out[j, OUT_C_ROW], out[j, OUT_S_ROW])
    cycles = out[j, OUT_CYCLES]
    half_t = rays[k, RAY_HALF_T]
    half_arc = rays[k, RAY_HALF_ARC]
    if out[j, OUT_BRANCH] > 0.0:
        ut = cycles * 2.0 * half_t + tau
        ua = cycles * 2.0 * half_arc + arc
    else:
        ut = (cycles + 1.0) * 2.0 * half_t - tau
        ua = (cycles + 1.0) * 2.0 * half_arc - arc
    out[j, OUT_TAU] = ut - rays[k, RAY_T0]
    out[j, OUT_ARC] = ua - rays[k, RAY_A0]


@njit(cache=True, nogil=True)
def evaluate_ray(z, c, table, rows, rays, k, ranges, out):
    """Where ray k (half-cycle in table[0:rows], constants rays[k]) is at each horizontal range (m): depth, travel
    time, arc length, dz/dp at fixed range, signed sin(theta) (positive = going down), sound speed and the four
    event counts. Fills `out`. A ray whose half-cycle has no range is the horizontal ray at the source
    (`_horizontal_ray`)."""
    if rays[k, RAY_HALF_X] <= 0.0:
        _horizontal_ray(z, c, rays, k, rows, ranges, out)
        return
    layer = np.full(NUM_LAYER, -1.0)
    for j in range(ranges.size):
        u, cycles, sign, row, dz, z_pt, dzdp, s, c_pt, g, p_loc, c_row, s_row = _point_at(z, c, table, 0, rows, rays,
                                                                                         k, ranges[j], layer)
        _store_point(out, j, rays, k, u, cycles, sign, row, dz, z_pt, dzdp, s, c_pt, g, p_loc, c_row, s_row)
        _path_at(table, 0, rays, k, out, j)


@njit(cache=True, nogil=True)
def _horizontal_ray(z, c, rays, k, rows, ranges, out):
    """`evaluate_ray` for a ray launched horizontally where no lower sound speed lies on either side of the source:
    on a local minimum, beside a flat layer, in constant c. Its half-cycle has no range (both turning points are
    the source), so it cannot be unfolded; it is the limit of the rays launched at small angles, and that limit is
    analytic. At a minimum they are ducted rays turning in the layer above and below, their turning depths
    within O(theta0^2) of the source and their half-cycle O(theta0) long, so they tend to the horizontal line at
    the source depth, travelled at the source's sound speed; in a flat layer the horizontal ray is straight
    already. So at range r: depth z_s, time r / c_s, arc length r, no bounce, no turning point counted (their
    count grows without bound in the limit, the events have no extent), dz/dp 0 (the tube of a caustic: such a
    ray carries no beam, which is why `_ray_setup` leaves it out of the arrivals)."""
    z_s, c_s = _row_zc(z, c, rays, k, rows, int(rays[k, RAY_SOURCE_ROW]))
    for j in range(ranges.size):
        out[j, :] = 0.0
        out[j, OUT_Z] = z_s
        out[j, OUT_TAU] = ranges[j] / c_s
        out[j, OUT_ARC] = ranges[j]
        out[j, OUT_C] = c_s
        out[j, OUT_C_ROW] = c_s
        out[j, OUT_ROW] = rays[k, RAY_SOURCE_ROW]
        out[j, OUT_BRANCH] = 1.0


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
def _ray_setup(z, c, source_index, theta0, bottom_c, bottom_atten, bottom_density_ratio, c_min, table, rays, k):
    """Tabulate the half-cycle of the ray launched at theta0 (rad) into table[0:] and its constants into rays[k],
    with the bottom reflection loss. c_min: the slowest sound speed of the water column. Returns (rows written,
    whether the ray goes anywhere)."""
    p = launch_parameter(theta0, c[source_index])
    rows, source_row, s_min = build_half_cycle(z, c, source_index, p, table, rays, k)
    if table[rows - 1, COL_X] <= 0.0:
        return rows, False
    ray_constants(table, rows, source_row, theta0, rays, k)
    rays[k, RAY_R_BOTTOM] = 1.0
    if rays[k, RAY_BOTTOM_SEAFLOOR] > 0.0:
        rays[k, RAY_R_BOTTOM] = bottom_reflection_magnitude(p, c[z.size - 1], bottom_c, bottom_atten,
                                                            bottom_density_ratio)
    pc = p * c_min  # |tan(theta)| is largest at the slowest sound speed
    rays[k, RAY_TAN_MAX] = math.sqrt((1.0 - pc) * (1.0 + pc)) / pc
    reflects = rays[k, RAY_TOP_SURFACE] > 0.0 and rays[k, RAY_BOTTOM_SEAFLOOR] > 0.0
    rays[k, RAY_MONOTONE] = 1.0 if reflects and s_min >= _SAFE_SINE else 0.0
    return rows, True


@njit(cache=True, nogil=True)
def _first_with_same_p(p):
    """owner[i]: the lowest index j with p[j] == p[i] exactly (i itself when no earlier ray has its p)."""
    n = p.size
    order = np.argsort(p, kind="mergesort")  # stable: the first of a run of equal p is its lowest index
    owner = np.empty(n, dtype=np.int64)
    start = 0
    while start < n:
        end = start + 1
        while end < n and p[order[end]] == p[order[start]]:
            end += 1
        for m in range(start, end):
            owner[order[m]] = order[start]
        start = end
    return owner


@njit(cache=True, nogil=True)
def build_ray_tables(z, c, source_index, angles_rad, bottom_c, bottom_atten, bottom_density_ratio):
    """Every ray of the fan tabulated once: (rows, rays). `rows` stacks the half-cycles (NUM_COLS columns);
    rays[i] holds ray i's constants, its first row (RAY_OFFSET) and row count (RAY_ROWS, 0: the ray goes nowhere).

    A half-cycle depends on the ray parameter p alone, and the rays launched up and down at mirrored angles of a
    symmetric fan have the same p: rays whose p is equal to the bit share one block of rows (RAY_OFFSET points to
    it), which keeps an ICEX20 fan's table at about 60 % of the size with every number unchanged."""
    n_rays = angles_rad.size
    p = np.empty(n_rays)
    for i in range(n_rays):
        p[i] = launch_parameter(angles_rad[i], c[source_index])  # as _ray_setup computes it
    owner = _first_with_same_p(p)
    counts = np.zeros(n_rays, dtype=np.int64)
    offsets = np.zeros(n_rays, dtype=np.int64)
    total = 0
    for i in range(n_rays):
        if owner[i] == i:
            counts[i] = half_cycle_rows(z, c, source_index, p[i])
            offsets[i] = total
            total += counts[i]
    rows_all = np.empty((total, NUM_COLS))
    rays = np.zeros((n_rays, NUM_RAY))
    c_min = c.min()
    for i in range(n_rays):
        k = owner[i]  # k <= i: its block is allocated; a ray sharing it writes the same values into it again
        rows, useful = _ray_setup(z, c, source_index, angles_rad[i], bottom_c, bottom_atten, bottom_density_ratio,
                                  c_min, rows_all[offsets[k] : offsets[k] + counts[k]], rays, i)
        if rows != counts[k]:
            raise RuntimeError("half_cycle_rows disagrees with build_half_cycle")
        rays[i, RAY_OFFSET] = offsets[k]
        rays[i, RAY_ROWS] = rows if useful else 0
    return rows_all, rays


@njit(cache=True, nogil=True)
def _span_misses_receivers(z, c, table, base, rows, rays, k, r_min, r_max, tube_per_dzdp, sigma_min,
                           window_sigmas, rx_min, rx_max):
    """True if ray k certainly reaches no receiver depth (rx_min..rx_max) at any range in r_min..r_max, so that
    it need not be evaluated there; False if it might.

    Why this is safe. A beam reaches a receiver if its depth is within `window_sigmas` beam widths, and the width
    is |dz/dp| |dp/dtheta0| d_theta0 with |dz/dp| = |D - d0| |tan(theta)|, D the unfolded d(range)/dp. Along
    any layer whose ends are not turning points, d(range)/dp grows with range, so over a span that stays in one
    branch of one cycle D lies between its values at the table rows around the span's ends; a ray that reflects
    at both the surface and the bottom has no turning point at all, so D lies between the values at the start
    and end of the cycles it spans (RAY_MONOTONE). |tan(theta)| is largest where c is smallest (RAY_TAN_MAX).
    Depth is monotonic along a branch, so the same rows bound it. The margin is far above round-off, so the
    arrivals are exactly those of evaluating every range."""
    half_x = rays[k, RAY_HALF_X]
    half_d = rays[k, RAY_HALF_D]
    period = 2.0 * half_x
    u_a = rays[k, RAY_U0] + r_min
    u_b = rays[k, RAY_U0] + r_max
    if u_b - u_a >= half_x:
        return False
    cycles_a = math.floor(u_a / period)
    cycles_b = math.floor(u_b / period)
    w_a = u_a - cycles_a * period
    w_b = u_b - cycles_b * period
    down_a = w_a <= half_x
    down_b = w_b <= half_x
    x_a = w_a if down_a else period - w_a
    x_b = w_b if down_b else period - w_b
    d0 = rays[k, RAY_D0]
    last = rows - 1
    inside = cycles_a == cycles_b and down_a == down_b and max(x_a, x_b) < table[base + last, COL_X]
    if inside:
        row_a = _find_row(table, base, rows, min(x_a, x_b), -1)
        row_b = _find_row(table, base, rows, max(x_a, x_b), row_a)
        for r in range(row_a, row_b + 2):
            if _row_sine(c, rays, k, rows, r) < _SAFE_SINE:
                inside = False
                break
    if inside:
        z_lo = _row_zc(z, c, rays, k, rows, row_a)[0]
        z_hi = _row_zc(z, c, rays, k, rows, row_b + 1)[0]
        if down_a:
            d_lo = cycles_a * 2.0 * half_d + table[base + row_a, COL_DXDP]
            d_hi = cycles_a * 2.0 * half_d + table[base + row_b + 1, COL_DXDP]
        else:
            d_lo = (cycles_a + 1.0) * 2.0 * half_d - table[base + row_b + 1, COL_DXDP]
            d_hi = (cycles_a + 1.0) * 2.0 * half_d - table[base + row_a, COL_DXDP]
    elif rays[k, RAY_MONOTONE] > 0.0:
        z_a_lo, z_a_hi = _depth_bracket(z, c, table, base, rows, rays, k, x_a)
        z_b_lo, z_b_hi = _depth_bracket(z, c, table, base, rows, rays, k, x_b)
        through_surface = cycles_a != cycles_b  # from the ascending branch of one cycle to the next one's top
        through_bottom = not through_surface and down_a != down_b
        z_lo = z[0] if through_surface else min(z_a_lo, z_b_lo)
        z_hi = z[z.size - 1] if through_bottom else max(z_a_hi, z_b_hi)
        d_lo = cycles_a * 2.0 * half_d
        d_hi = (cycles_b + 1.0) * 2.0 * half_d
    else:
        return False
    spread = max(abs(d_lo - d0), abs(d_hi - d0))
    tube = spread * rays[k, RAY_TAN_MAX] * tube_per_dzdp
    reach = window_sigmas * max(tube, sigma_min) * (1.0 + 1e-6) + 1e-6
    return z_lo - rx_max > reach or rx_min - z_hi > reach


@njit(cache=True, nogil=True)
def _depth_bracket(z, c, table, base, rows, rays, k, x):
    """Depths of the rows just above and just below the half-cycle point at cumulative range x."""
    last = rows - 1
    if x >= table[base + last, COL_X]:
        z_last = _row_zc(z, c, rays, k, rows, last)[0]
        return z_last, z_last
    lo = _find_row(table, base, rows, x, -1)
    return _row_zc(z, c, rays, k, rows, lo)[0], _row_zc(z, c, rays, k, rows, lo + 1)[0]


@njit(cache=True, nogil=True)
def _ray_beams(i, z, c, table, base, rows, rays, k, ranges, r_min, r_max, c_source, d_angle_rad, sigma_min,
               absorption_db_per_m, rx_depths, rx_min, rx_max, window_sigmas, delay_order, merge_tolerance_s, prune,
               layer, out, last_ray, key, sums, arrivals, count, capacity):
    """Add the Gaussian beam of ray i (constants rays[k], half-cycle in table rows base..) at every receiver range
    to the arrivals at every receiver depth it reaches. Returns the new arrival count, or -1 if `capacity` was too
    small. Only the depth and beam width are computed at a range whose beam reaches no receiver depth, never the
    travel time and arc length; a ray that certainly reaches none over the whole span is not evaluated at all
    (unless `prune` is False: the exhaustive oracle of the tests)."""
    dpdtheta = -math.sin(rays[k, RAY_THETA0]) / c_source
    if prune and _span_misses_receivers(z, c, table, base, rows, rays, k, r_min, r_max, abs(dpdtheta) * d_angle_rad,
                              sigma_min, window_sigmas, rx_min, rx_max):
        return count
    layer[LAYER_ROW] = -1.0  # a new half-cycle
    for j in range(ranges.size):
        u, cycles, sign, row, dz, z_pt, dzdp, s, c_pt, g, p_loc, c_row, s_row = _point_at(z, c, table, base, rows,
                                                                                         rays, k, ranges[j], layer)
        dzdtheta = abs(dzdp * dpdtheta)
        if dzdtheta <= 0.0:
            continue
        tube = dzdtheta * d_angle_rad
        sigma = max(tube, sigma_min)
        reach = window_sigmas * sigma
        if rx_min - z_pt > reach or z_pt - rx_max > reach:
            continue
        _store_point(out, j, rays, k, u, cycles, sign, row, dz, z_pt, dzdp, s, c_pt, g, p_loc, c_row, s_row)
        count = _add_beam(i, j, table, base, rays, k, ranges[j], dzdtheta, tube, sigma, reach, absorption_db_per_m,
                          rx_depths, delay_order, merge_tolerance_s, out, last_ray, key, sums, arrivals, count,
                          capacity)
        if count < 0:
            return -1
    return count


@njit(cache=True, nogil=True)
def _add_beam(i, j, table, base, rays, k, range_m, dzdtheta, tube, sigma, reach, absorption_db_per_m, rx_depths,
              delay_order, merge_tolerance_s, out, last_ray, key, sums, arrivals, count, capacity):
    """The beam of ray i at range j (geometry in out[j]) into the arrivals of the receiver depths within reach."""
    _path_at(table, base, rays, k, out, j)
    loss = rays[k, RAY_R_BOTTOM] ** out[j, OUT_NBOT] * 10.0 ** (-absorption_db_per_m * out[j, OUT_ARC] / 20.0)
    if loss <= 0.0:
        return count
    base_amp = loss * tube / (math.sqrt(2.0 * math.pi) * sigma) / math.sqrt(range_m * dzdtheta)
    zr = out[j, OUT_Z]
    dtau_dz = out[j, OUT_SIN] / out[j, OUT_C]
    d2tau_dz2 = _vertical_slowness_gradient(rays[k, RAY_P], out[j, OUT_SIN], out[j, OUT_C], out[j, OUT_DCDZ],
                                            out[j, OUT_DZDP])
    theta_here = math.asin(min(1.0, abs(out[j, OUT_SIN])))
    if out[j, OUT_SIN] < 0.0:
        theta_here = -theta_here
    branch = 1.0 if out[j, OUT_SIN] >= 0.0 else -1.0
    theta0 = rays[k, RAY_THETA0]
    for m in range(rx_depths.size):
        offset = rx_depths[m] - zr
        if abs(offset) > reach:
            continue
        a = base_amp * math.exp(-0.5 * (offset / sigma) ** 2)
        if not a > 0.0:
            # Underflowed to 0 (thousands of bottom bounces of a near-vertical ray): it adds nothing, and an arrival
            # made only of such contributions would have no mean delay (0/0). A contribution of any amplitude
            # the sums can hold is kept, so every ICEX20 arrival is unchanged.
            continue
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
    return count


@njit(cache=True, nogil=True)
def trace_arrivals(z, c, source_index, angles_rad, d_angle_rad, ranges, rx_depths, sigma_min,
                   absorption_db_per_m, bottom_c, bottom_atten, bottom_density_ratio, window_sigmas,
                   delay_order, merge_tolerance_s, prune, arrivals, capacity):
    """Gaussian-beam arrivals at every (range, depth) receiver, each ray's half-cycle built on the fly.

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
    table = np.empty((z.size + 2, NUM_COLS))
    rays = np.zeros((1, NUM_RAY))
    layer = np.full(NUM_LAYER, -1.0)
    n_r = ranges.size
    n_z = rx_depths.size
    out = np.empty((n_r, NUM_OUT))
    last_ray = np.full((n_r, n_z), -2, dtype=np.int64)
    key = np.zeros((n_r, n_z, 5))
    sums = np.zeros((n_r, n_z, 4))  # sum a, sum a*tau, sum a*theta0, sum a*theta
    rx_min, rx_max = rx_depths.min(), rx_depths.max()
    r_min, r_max = ranges.min(), ranges.max()
    c_min = c.min()
    count = 0
    for i in range(angles_rad.size):
        rows, useful = _ray_setup(z, c, source_index, angles_rad[i], bottom_c, bottom_atten, bottom_density_ratio,
                                  c_min, table, rays, 0)
        if not useful:
            continue
        count = _ray_beams(i, z, c, table, 0, rows, rays, 0, ranges, r_min, r_max, c[source_index], d_angle_rad,
                           sigma_min, absorption_db_per_m, rx_depths, rx_min, rx_max, window_sigmas, delay_order,
                           merge_tolerance_s, prune, layer, out, last_ray, key, sums, arrivals, count, capacity)
        if count < 0:
            return -1
    return _flush_arrivals(last_ray, key, sums, arrivals, count, capacity)


@njit(cache=True, nogil=True)
def arrivals_from_tables(z, c, rows_all, rays, c_source, d_angle_rad, ranges, rx_depths, sigma_min,
                         absorption_db_per_m, window_sigmas, delay_order, merge_tolerance_s, prune, arrivals, capacity):
    """The arrivals of `trace_arrivals` (same columns, same values) from the half-cycles `build_ray_tables` kept
    for the nodes z, c (with the source node)."""
    n_r = ranges.size
    n_z = rx_depths.size
    layer = np.full(NUM_LAYER, -1.0)
    out = np.empty((n_r, NUM_OUT))
    last_ray = np.full((n_r, n_z), -2, dtype=np.int64)
    key = np.zeros((n_r, n_z, 5))
    sums = np.zeros((n_r, n_z, 4))
    rx_min, rx_max = rx_depths.min(), rx_depths.max()
    r_min, r_max = ranges.min(), ranges.max()
    count = 0
    for i in range(rays.shape[0]):
        rows = int(rays[i, RAY_ROWS])
        if rows == 0:
            continue
        count = _ray_beams(i, z, c, rows_all, int(rays[i, RAY_OFFSET]), rows, rays, i, ranges, r_min, r_max,
                           c_source, d_angle_rad, sigma_min, absorption_db_per_m, rx_depths, rx_min, rx_max,
                           window_sigmas, delay_order, merge_tolerance_s, prune, layer, out, last_ray, key, sums,
                           arrivals, count, capacity)
        if count < 0:
            return -1
    return _flush_arrivals(last_ray, key, sums, arrivals, count, capacity)


@njit(cache=True, nogil=True)
def _flush_arrivals(last_ray, key, sums, arrivals, count, capacity):
    """Emit the arrival still being accumulated at every receiver; returns the count or -1 (capacity)."""
    for j in range(last_ray.shape[0]):
        for m in range(last_ray.shape[1]):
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
    rays = np.zeros((1, NUM_RAY))
    for i in range(angles_rad.size):
        theta0 = angles_rad[i]
        p = launch_parameter(theta0, c[source_index])
        rows, source_row, _ = build_half_cycle(z, c, source_index, p, table, rays, 0)
        ray_constants(table, rows, source_row, theta0, rays, 0)
        evaluate_ray(z, c, table, rows, rays, 0, ranges, out_all[i])


@njit(cache=True, nogil=True)
def range_at_time(z, c, source_index, theta0, times, out_ranges):
    """Horizontal range (m) a ray has reached at each travel time, by bisection on the exact tau(range)."""
    table = np.empty((z.size + 2, NUM_COLS))
    rays = np.zeros((1, NUM_RAY))
    p = launch_parameter(theta0, c[source_index])
    rows, source_row, _ = build_half_cycle(z, c, source_index, p, table, rays, 0)
    ray_constants(table, rows, source_row, theta0, rays, 0)
    if rays[0, RAY_HALF_X] <= 0.0:  # the horizontal ray at the source (`_horizontal_ray`): r = c_s t exactly
        c_s = _row_zc(z, c, rays, 0, rows, source_row)[1]
        for k in range(times.size):
            out_ranges[k] = max(times[k], 0.0) * c_s
        return
    one = np.empty((1, NUM_OUT))
    at = np.empty(1)
    for k in range(times.size):
        # Horizontal progress is never faster than the fastest sound speed.
        lo, hi = 0.0, max(times[k], 0.0) * np.max(c) + 1.0
        while hi - lo > 1e-7:
            at[0] = 0.5 * (lo + hi)
            evaluate_ray(z, c, table, rows, rays, 0, at, one)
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
