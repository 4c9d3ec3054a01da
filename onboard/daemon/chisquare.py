"""Chi-square quantiles for the position filter's consistency tests, from the standard library alone.

`scipy.stats` costs the vehicle daemon about 20 MB of resident memory on top of the rest of SciPy, for two calls
of `chi2.ppf`. The filter's degrees of freedom are small integers (2 for the fix-against-filter test, the number
of beacons minus 2 for a fix's residuals), where the quantile has closed forms or a short, well-conditioned
search; tests/test_chisquare.py holds the values to SciPy's.

- 2 dof: the exponential distribution of mean 2, ``x = -2 ln(1 - p)``;
- 1 dof, p > 0.5: the square of the normal quantile of half the upper tail, ``x = Phi^-1((1 - p) / 2)^2``
  (`statistics.NormalDist.inv_cdf`, Wichura's AS 241, about 1e-16 relative);
- otherwise: bisection on the regularised incomplete gamma function of half-integer or integer order, written as
  its finite sums (Abramowitz & Stegun 26.4.4, 26.4.5 for the upper tail; the power series 6.5.29 for the
  lower tail), to the last bit the float search can resolve.
"""

from __future__ import annotations

import math
import numbers
from functools import lru_cache
from statistics import NormalDist

from .errors import DaemonError

__all__ = ["chi2_quantile", "ChiSquareError"]

_NORMAL = NormalDist()


class ChiSquareError(DaemonError, ValueError):
    """A chi-square quantile was asked for outside its domain; the message names the value."""


def chi2_quantile(probability: float, dof: int) -> float:
    """The x with P(X <= x) = `probability` for X chi-square with `dof` degrees of freedom (scipy's chi2.ppf).

    `probability` is the lower-tail probability in (0, 1); `dof` a positive integer."""
    if isinstance(dof, bool) or not isinstance(dof, numbers.Integral) or dof < 1:
        raise ChiSquareError(f"degrees of freedom must be a positive integer, got {dof!r}")
    p = float(probability)
    if not 0.0 < p < 1.0:
        raise ChiSquareError(f"probability must lie in (0, 1), got {probability!r}")
    return _quantile(p, int(dof))


@lru_cache(maxsize=64)  # the filter asks for the same few (p, dof) pairs over and over
def _quantile(p: float, dof: int) -> float:
    # 1 - p is exact for p >= 0.5 (Sterbenz), so the upper tail, where the filter's tests live, loses nothing.
    alpha = 1.0 - p
    if dof == 2:
        return -2.0 * math.log1p(-p)
    if dof == 1 and p > 0.5:
        z = _NORMAL.inv_cdf(0.5 * alpha)
        return z * z
    a = 0.5 * dof
    if p <= 0.5:
        return _bisect(lambda x: _lower_tail(a, 0.5 * x) < p, dof)
    return _bisect(lambda x: _upper_tail(dof, 0.5 * x) > alpha, dof)


def _bisect(below_quantile, dof: int) -> float:
    """The quantile as the boundary of a predicate that holds below it, to adjacent floats."""
    lo, hi = 0.0, float(dof)
    while below_quantile(hi):
        lo, hi = hi, 2.0 * hi
    while True:
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            return hi
        if below_quantile(mid):
            lo = mid
        else:
            hi = mid


def _upper_tail(dof: int, y: float) -> float:
    """Q(dof / 2, y), the regularised upper incomplete gamma function, as the finite sum of A&S 26.4.4 (odd dof)
    or 26.4.5 (even dof): every term positive, so accurate however small Q is."""
    if dof % 2 == 0:
        term, total = 1.0, 1.0
        for j in range(1, dof // 2):
            term *= y / j
            total += term
        return math.exp(-y) * total
    # Odd: erfc(sqrt(y)) + e^-y sum_{j=1}^{(dof-1)/2} y^(j-1/2) / Gamma(j + 1/2).
    term = math.sqrt(y) / math.gamma(1.5)
    total = 0.0
    for j in range(1, (dof + 1) // 2):
        total += term
        term *= y / (j + 0.5)
    return math.erfc(math.sqrt(y)) + math.exp(-y) * total


def _lower_tail(a: float, y: float) -> float:
    """P(a, y), the regularised lower incomplete gamma function, by its power series (A&S 6.5.29): accurate where
    P is small, which is where the lower quantiles need it."""
    if y <= 0.0:
        return 0.0
    term = 1.0 / a
    total = term
    n = 1
    while term > total * 1e-17:
        term *= y / (a + n)
        total += term
        n += 1
    return math.exp(a * math.log(y) - y - math.lgamma(a)) * total
