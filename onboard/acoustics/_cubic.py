"""Not-a-knot cubic spline and PCHIP on numpy alone, with SciPy's arithmetic, so that the daemon needs no SciPy.

Importing `scipy.interpolate` costs the vehicle daemon about 55 MB of resident memory; these two interpolants
are all it used from it. Each function repeats, operation for operation, what SciPy 1.17 does for a 1-D float64
`y` (`CubicSpline(x, y, bc_type="not-a-knot")`, `PchipInterpolator(x, y)`, both evaluated through `PPoly`), so
the values are SciPy's to the last bit (on x86-64 with SciPy 1.17.1: the ICEX20 profiles and thousands of random
ones); tests/test_profile.py holds them to SciPy's within 1e-12 relative. What is repeated:

- the node derivatives of the not-a-knot spline: the tridiagonal system of `CubicSpline.__init__` (with its
  special cases of 2 and 3 nodes), solved as LAPACK's DGTSV solves it (`scipy.linalg.solve_banded` with one
  sub- and one super-diagonal calls DGTSV): Gaussian elimination with partial pivoting, then back substitution;
- the PCHIP node derivatives: `PchipInterpolator._find_derivatives` and `_edge_case` (Moler's pchiptx.m);
- the Hermite coefficients of `CubicHermiteSpline.__init__` and `PPoly`'s evaluation (`_ppoly.evaluate`): the
  interval with x[i] <= xq < x[i+1] (the last one closed on the right) and the sum c3 + c2 s + c1 s^2 + c0 s^3
  with the powers of s = xq - x[i] built by repeated multiplication.

Inputs are assumed checked (1-D float64, x strictly increasing, at least 2 nodes, finite): `profile.py` does it.
"""

from __future__ import annotations

import numpy as np

from .errors import ProfileError

__all__ = ["not_a_knot_slopes", "pchip_slopes", "hermite_evaluate"]


def not_a_knot_slopes(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """dy/dx at the nodes of the not-a-knot cubic spline through (x, y), as `CubicSpline` computes them."""
    n = x.size
    dx = np.diff(x)
    slope = np.diff(y) / dx
    if n == 2:
        # One interval: not-a-knot is a convention; SciPy clamps both ends to the chord's slope (a line).
        return np.full(2, slope[0])
    if n == 3:
        # Both conditions coincide: SciPy takes the parabola through the three points, a 3 x 3 system solved
        # by LAPACK's GESV, which numpy.linalg.solve calls too.
        a = np.zeros((3, 3))
        a[0, 0] = 1
        a[0, 1] = 1
        a[1, 0] = dx[1]
        a[1, 1] = 2 * (dx[0] + dx[1])
        a[1, 2] = dx[0]
        a[2, 1] = 1
        a[2, 2] = 1
        b = np.array([2 * slope[0], 3 * (dx[0] * slope[1] + dx[1] * slope[0]), 2 * slope[1]])
        return np.linalg.solve(a, b)
    # Row i (1..n-2): dx[i] s[i-1] + 2 (dx[i-1] + dx[i]) s[i] + dx[i-1] s[i+1] = 3 (dx[i] m[i-1] + dx[i-1] m[i]).
    diagonal = np.empty(n)
    upper = np.empty(n - 1)
    lower = np.empty(n - 1)
    b = np.empty(n)
    diagonal[1:-1] = 2 * (dx[:-1] + dx[1:])
    upper[1:] = dx[:-1]
    lower[:-1] = dx[1:]
    b[1:-1] = 3 * (dx[1:] * slope[:-1] + dx[:-1] * slope[1:])
    # Not-a-knot: the third derivative is continuous across x[1] and across x[n-2].
    d = x[2] - x[0]
    diagonal[0] = dx[1]
    upper[0] = d
    b[0] = ((dx[0] + 2 * d) * dx[1] * slope[0] + dx[0] ** 2 * slope[1]) / d
    d = x[-1] - x[-3]
    diagonal[-1] = dx[-2]
    lower[-1] = d
    b[-1] = (dx[-1] ** 2 * slope[-2] + (2 * d + dx[-1]) * dx[-2] * slope[-1]) / d
    return _solve_tridiagonal(lower, diagonal, upper, b)


def _solve_tridiagonal(lower: np.ndarray, diagonal: np.ndarray, upper: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve the tridiagonal system (sub-, main and super-diagonal) for one right-hand side, in DGTSV's order of
    operations: elimination with partial pivoting (a row swap makes a second super-diagonal), then back
    substitution. A zero pivot means a singular system, which strictly increasing nodes never give."""
    dl, d, du, x = (np.array(a, dtype=np.float64) for a in (lower, diagonal, upper, b))
    n = d.size
    du2 = np.zeros(max(n - 2, 0))
    for i in range(n - 1):
        if abs(d[i]) >= abs(dl[i]):
            if d[i] == 0.0:
                raise ProfileError(f"singular spline system: zero pivot in row {i} of {n}")
            fact = dl[i] / d[i]
            d[i + 1] = d[i + 1] - fact * du[i]
            x[i + 1] = x[i + 1] - fact * x[i]
        else:
            fact = d[i] / dl[i]
            d[i] = dl[i]
            temp = d[i + 1]
            d[i + 1] = du[i] - fact * temp
            if i < n - 2:
                du2[i] = du[i + 1]
                du[i + 1] = -fact * du2[i]
            du[i] = temp
            temp = x[i]
            x[i] = x[i + 1]
            x[i + 1] = temp - fact * x[i + 1]
    if d[n - 1] == 0.0:
        raise ProfileError(f"singular spline system: zero pivot in row {n - 1} of {n}")
    x[n - 1] = x[n - 1] / d[n - 1]
    if n > 1:
        x[n - 2] = (x[n - 2] - du[n - 2] * x[n - 1]) / d[n - 2]
    for i in range(n - 3, -1, -1):
        x[i] = (x[i] - du[i] * x[i + 1] - du2[i] * x[i + 2]) / d[i]
    return x


def pchip_slopes(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """dy/dx at the nodes of the shape-preserving PCHIP interpolant through (x, y), as `PchipInterpolator`."""
    hk = x[1:] - x[:-1]
    mk = (y[1:] - y[:-1]) / hk
    if y.size == 2:
        return np.array([mk[0], mk[0]])
    smk = np.sign(mk)
    flat_or_turning = (smk[1:] != smk[:-1]) | (mk[1:] == 0) | (mk[:-1] == 0)
    w1 = 2 * hk[1:] + hk[:-1]
    w2 = hk[1:] + 2 * hk[:-1]
    with np.errstate(divide="ignore", invalid="ignore"):  # the divisions by a zero slope are masked out below
        whmean = (w1 / mk[:-1] + w2 / mk[1:]) / (w1 + w2)
    dk = np.zeros_like(y)
    dk[1:-1][~flat_or_turning] = 1.0 / whmean[~flat_or_turning]
    dk[0] = _pchip_end(hk[0], hk[1], mk[0], mk[1])
    dk[-1] = _pchip_end(hk[-1], hk[-2], mk[-1], mk[-2])
    return dk


def _pchip_end(h0: float, h1: float, m0: float, m1: float) -> float:
    """One-sided three-point derivative at an end, limited so that the interpolant keeps the data's shape."""
    d = ((2 * h0 + h1) * m0 - h0 * m1) / (h0 + h1)
    if np.sign(d) != np.sign(m0):
        return 0.0
    if np.sign(m0) != np.sign(m1) and abs(d) > 3.0 * abs(m0):
        return 3.0 * m0
    return d


def hermite_evaluate(x: np.ndarray, y: np.ndarray, dydx: np.ndarray, xq: np.ndarray) -> np.ndarray:
    """The cubic Hermite interpolant of (x, y, dydx) at xq (every xq within [x[0], x[-1]])."""
    dx = np.diff(x)
    slope = np.diff(y) / dx
    t = (dydx[:-1] + dydx[1:] - 2 * slope) / dx
    c0 = t / dx
    c1 = (slope - dydx[:-1]) / dx - t
    c2 = dydx[:-1]
    c3 = y[:-1]
    xq = np.asarray(xq, dtype=np.float64)
    interval = np.minimum(np.searchsorted(x, xq, side="right") - 1, x.size - 2)
    interval = np.maximum(interval, 0)
    s = xq - x[interval]
    s2 = s * s
    s3 = s2 * s
    return ((c3[interval] + c2[interval] * s) + c1[interval] * s2) + c0[interval] * s3
