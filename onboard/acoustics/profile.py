"""Depth-dependent sound speed profiles and their evaluation on arbitrary depth grids.

A `SoundSpeedProfile` is a set of (depth_m, c_mps) nodes, depth positive down and strictly increasing. It is
evaluated with one of three interpolants:

- ``"linear"``: piecewise linear (what the TDA used, MATLAB ``interp1`` default);
- ``"pchip"``: shape-preserving piecewise cubic Hermite (no overshoot between levels);
- ``"spline"``: not-a-knot cubic spline (what the published BELLHOP runs used before sampling at 1 m).

Below the last node the profile continues with the gradient of the last segment (the ICEX20 file's own
4000 m level is such a linear extension of 0.016 s^-1); above the first node it is held constant.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ._checks import number, profile_nodes
from ._cubic import hermite_evaluate, not_a_knot_slopes, pchip_slopes
from .errors import ProfileError

Interpolation = Literal["linear", "pchip", "spline"]
INTERPOLATIONS: tuple[str, ...] = ("linear", "pchip", "spline")

__all__ = ["SoundSpeedProfile", "Interpolation", "INTERPOLATIONS", "harmonic_mean_speed"]


def _check_nodes(depth_m: np.ndarray, c_mps: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
    """The nodes, checked (`_checks.profile_nodes`: finite, depth increasing, a repeated sample merged) and c > 0."""
    if depth_m.ndim != 1 or c_mps.shape != depth_m.shape:
        raise ProfileError(f"{what}: depth and sound speed must be 1-D of equal length, got {depth_m.shape} and {c_mps.shape}")
    depth_m, c_mps = profile_nodes(depth_m, c_mps, what)
    if depth_m.size < 2:
        raise ProfileError(f"{what}: need at least 2 depth levels, got {depth_m.size}")
    if np.any(c_mps <= 0):
        i = int(np.argmin(c_mps))
        raise ProfileError(f"{what}: sound speed must be positive, min is {c_mps[i]} m/s at {depth_m[i]:g} m")
    return depth_m, c_mps


@dataclass(frozen=True, eq=False)
class SoundSpeedProfile:
    """Sound speed nodes (depth_m positive down, strictly increasing; c_mps in m/s) and a name for reports.

    A sample repeated at the same depth with the same sound speed is merged into one node; the same depth with
    two speeds, a depth going back up and a non-finite value are refused with a `ProfileError` naming the depth
    (`_checks.profile_nodes` says why)."""

    depth_m: np.ndarray
    c_mps: np.ndarray
    name: str = "profile"

    def __post_init__(self) -> None:
        depth = np.ascontiguousarray(self.depth_m, dtype=np.float64)
        c = np.ascontiguousarray(self.c_mps, dtype=np.float64)
        depth, c = _check_nodes(depth, c, self.name)
        depth.flags.writeable = False
        c.flags.writeable = False
        object.__setattr__(self, "depth_m", depth)
        object.__setattr__(self, "c_mps", c)

    def evaluate(self, depth_m, method: Interpolation = "linear") -> np.ndarray:
        """Sound speed (m/s) at the given depths (m), with the chosen interpolant and the documented extension."""
        z = np.asarray(depth_m, dtype=np.float64)
        zn, cn = self.depth_m, self.c_mps
        if method == "linear":
            inside = np.interp(z, zn, cn)
        elif method in ("pchip", "spline"):
            # SciPy's PchipInterpolator and not-a-knot CubicSpline to the bit, without importing SciPy (_cubic.py).
            slopes = pchip_slopes(zn, cn) if method == "pchip" else not_a_knot_slopes(zn, cn)
            inside = hermite_evaluate(zn, cn, slopes, np.clip(z, zn[0], zn[-1]).ravel()).reshape(z.shape)
        else:
            raise ProfileError(f"{self.name}: unknown interpolation {method!r}; choose one of {INTERPOLATIONS}")
        tail_gradient = (cn[-1] - cn[-2]) / (zn[-1] - zn[-2])
        below = z > zn[-1]
        out = np.where(below, cn[-1] + tail_gradient * (z - zn[-1]), inside)
        out = np.where(z < zn[0], cn[0], out)
        return out

    def resampled(self, depth_m, method: Interpolation = "linear", name: str | None = None) -> "SoundSpeedProfile":
        """A new profile whose nodes are the given depths, evaluated with `method`."""
        z = np.asarray(depth_m, dtype=np.float64)
        return SoundSpeedProfile(z, self.evaluate(z, method), name or self.name)

    def on_uniform_grid(self, bottom_depth_m: float, step_m: float = 1.0, method: Interpolation = "spline") -> "SoundSpeedProfile":
        """Sample from the surface to `bottom_depth_m` every `step_m` (the bottom itself is always a node)."""
        if not bottom_depth_m > 0 or not step_m > 0:
            raise ProfileError(f"{self.name}: bottom depth and step must be positive, got {bottom_depth_m}, {step_m}")
        z = np.arange(0.0, bottom_depth_m, step_m)
        z = np.append(z[z < bottom_depth_m - 1e-9 * step_m], bottom_depth_m)
        return self.resampled(z, method)

    def harmonic_mean_between(self, z1_m: float, z2_m: float) -> float:
        """Harmonic mean sound speed (m/s) of the piecewise-linear profile between two depths."""
        return harmonic_mean_speed(self.depth_m, self.c_mps, z1_m, z2_m)


def harmonic_mean_speed(depth_m: np.ndarray, c_mps: np.ndarray, z1_m: float, z2_m: float) -> float:
    """Harmonic mean of a piecewise-linear c(z) between z1 and z2: (z2 - z1) / integral(dz / c)."""
    depth_m = np.asarray(depth_m, dtype=np.float64)
    c_mps = np.asarray(c_mps, dtype=np.float64)
    depth_m, c_mps = _check_nodes(depth_m, c_mps, "harmonic_mean_speed")
    lo, hi = sorted((_finite_depth(z1_m, "z1_m"), _finite_depth(z2_m, "z2_m")))
    if hi - lo < 1e-9:
        return float(np.interp(lo, depth_m, c_mps))
    inner = depth_m[(depth_m > lo) & (depth_m < hi)]
    z = np.concatenate(([lo], inner, [hi]))
    c = np.interp(z, depth_m, c_mps)
    dz = np.diff(z)
    c1, c2 = c[:-1], c[1:]
    # Exact integral of dz / c over a linear segment: dz * ln(c2 / c1) / (c2 - c1), -> dz / c when c2 == c1.
    ratio = c2 / c1
    with np.errstate(divide="ignore", invalid="ignore"):
        exact = dz * np.log(ratio) / (c2 - c1)
    slowness = np.where(np.abs(c2 - c1) < 1e-9, dz / (0.5 * (c1 + c2)), exact)
    return float((hi - lo) / slowness.sum())


def _finite_depth(value, name: str) -> float:
    return number(value, name, "m", ProfileError)
