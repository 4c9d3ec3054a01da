"""Light smoothing of EOF shapes along depth: Savitzky-Golay or loess, with a normalised smoothing factor.

The factor is the fraction of the depth levels in one smoothing window, as MATLAB's ``smooth(y, span)`` takes a
span below 1 (the thesis used about 0.2; shapes distort above about 0.6). Zero means no smoothing.

- ``sgolay``: `scipy.signal.savgol_filter`, quadratic, on the level index (the window counts levels, as MATLAB's
  sgolay smoothing does), odd window of ``round(factor * n)`` levels, at least 3.
- ``loess``: local quadratic regression with tricube weights over the ``round(factor * n)`` levels nearest in depth
  (MATLAB's loess, which uses the depth coordinate). scipy has no loess; this is 15 lines of weighted least squares.
"""

from __future__ import annotations

import numpy as np

from .errors import BuildConfigError

__all__ = ["SMOOTHERS", "smooth_shape", "window_levels"]

SMOOTHERS = ("none", "sgolay", "loess")


def window_levels(factor: float, num_levels: int) -> int:
    if not 0.0 <= factor < 1.0:
        raise BuildConfigError("smoothing_factor", factor, "must be in [0, 1): the fraction of levels in a window")
    return int(round(factor * num_levels))


def smooth_shape(values: np.ndarray, depth_m: np.ndarray, method: str, factor: float) -> np.ndarray:
    """The smoothed copy of one shape sampled at `depth_m`; unchanged when the window is under 3 levels."""
    if method not in SMOOTHERS:
        raise BuildConfigError("smoothing", method, f"choose one of {SMOOTHERS}")
    values = np.asarray(values, dtype=np.float64)
    window = window_levels(factor, values.size)
    if method == "none" or window < 3:
        return values.copy()
    if method == "sgolay":
        from scipy.signal import savgol_filter

        window = min(window | 1, values.size if values.size % 2 else values.size - 1)
        return savgol_filter(values, window, 2, mode="interp")
    return _loess(values, np.asarray(depth_m, dtype=np.float64), window)


def _loess(values: np.ndarray, depth: np.ndarray, span: int) -> np.ndarray:
    out = np.empty_like(values)
    span = min(span, values.size)
    for i, z in enumerate(depth):
        distance = np.abs(depth - z)
        nearest = np.argsort(distance, kind="stable")[:span]
        reach = distance[nearest].max() * (1.0 + 1e-9)
        weights = (1.0 - (distance[nearest] / reach) ** 3) ** 3
        x = (depth[nearest] - z) / reach
        design = np.vstack([np.ones_like(x), x, x * x]).T
        root = np.sqrt(weights)
        coefficients, *_ = np.linalg.lstsq(design * root[:, None], values[nearest] * root, rcond=None)
        out[i] = coefficients[0]
    return out
