"""The KDE of each EOF's training weights (pass 5 of the build): the points and Silverman bandwidths from the weights'
spread, the Gaussian kernel sums (additive over chunks, so Dask can sum them) and the density they give."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .errors import TrainingSetError

if TYPE_CHECKING:  # annotations only: build.py imports this module
    from .build import BuildConfig, WeightStats

__all__ = ["KdePlan", "KdeSums", "silverman_factor", "make_kde_plan", "kernel_sums", "kde_density"]


@dataclass(frozen=True, eq=False)
class KdePlan:
    points: np.ndarray  # (K, m)
    bandwidth: np.ndarray  # (K,)
    std: np.ndarray  # (K,)


def silverman_factor(n: int) -> float:
    return (n * 3.0 / 4.0) ** (-1.0 / 5.0)


def make_kde_plan(ws: WeightStats, config: BuildConfig) -> KdePlan:
    n = ws.n
    mean = ws.sums[0] / n
    std = np.sqrt(np.maximum(ws.sums[1] - n * mean**2, 0.0) / (n - 1))
    bandwidth = std * silverman_factor(n)
    if np.any(bandwidth <= 0):
        raise TrainingSetError(f"EOF weights with zero spread (std {std.tolist()}): cannot estimate their KDE")
    reach = config.kde_extend_bandwidths * bandwidth
    points = np.linspace(ws.low - reach, ws.high + reach, config.kde_points, axis=1)
    return KdePlan(points, bandwidth, std)


@dataclass
class KdeSums:
    """Pass 5: the Gaussian kernel sums of each EOF's weights at its KDE points."""

    n: int
    sums: np.ndarray  # (K, m)

    def __add__(self, other: "KdeSums") -> "KdeSums":
        return KdeSums(self.n + other.n, self.sums + other.sums)


def kernel_sums(weights: np.ndarray, plan: KdePlan, block: int = 8192) -> np.ndarray:
    """sum_i exp(-((x_j - w_ik) / h_k)^2 / 2) for every EOF k and point j, in blocks to bound memory."""
    k, m = plan.points.shape
    out = np.zeros((k, m))
    for start in range(0, len(weights), block):
        w = weights[start:start + block]
        for e in range(k):
            u = (plan.points[e][None, :] - w[:, e][:, None]) / plan.bandwidth[e]
            out[e] += np.exp(-0.5 * u * u).sum(axis=0)
    return out


def kde_density(sums: KdeSums, plan: KdePlan) -> np.ndarray:
    return sums.sums / (sums.n * plan.bandwidth[:, None] * np.sqrt(2.0 * np.pi))
