"""Benchmark and synthetic profiles from an EOF set (thesis chapter 6): k-means, bootstrapping, the ray cloud.

- *k-means* (`scipy.cluster.vq.kmeans2`, k-means++ seeding, seeded): profiles gridded on the VO file's levels, the
  part above the cut-off depth (750 m in the thesis), squared Euclidean distance. Run per calendar month when the
  profiles have times. Each cluster gives its centroid (the canonical profile), the member nearest to it (a real,
  representative profile) and the centroid's EOF weights: the least-squares fit over the levels above the cut-off
  (a table like thesis Table 6.1).
- *Bootstrapping*: N x K uniform numbers mapped through each EOF's inverse KDE CDF (the cumulative trapezoid
  integral of ``pdf_freq`` over ``pdf_val``, normalised, inverted by monotone linear interpolation) give N weight
  vectors and N synthetic profiles ``baseval + eofs.T @ w``.
- *Ray cloud*: the timefronts of every ensemble member (source depth, launch angles and travel times configurable;
  the thesis used 50 m, -60:5:60 deg, 1-5 s, a flat 4000 m bottom) traced with the onboard tracer. The spread of the
  cloud at each travel time (per ray, the standard deviation across members of its range and depth) measures
  the ranging uncertainty that the ensemble's sound speed variability implies (thesis Fig. 6.9).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from onboard.acoustics import EofSet

from .errors import BuildConfigError, TrainingSetError

__all__ = ["kmeans_profiles", "inverse_kde_sampler", "bootstrap_weights", "ray_cloud", "KMeansCluster", "RayCloud", "parse_range"]


def parse_range(text: str) -> np.ndarray:
    """'START:STEP:STOP' (inclusive) or comma-separated values."""
    try:
        if ":" in text:
            start, step, stop = (float(v) for v in text.split(":"))
            if step <= 0:
                raise ValueError
            return np.arange(start, stop + 0.5 * step, step)
        return np.array([float(v) for v in text.split(",") if v.strip()])
    except ValueError:
        raise BuildConfigError("range", text, "expected START:STEP:STOP with STEP > 0, or comma-separated numbers") from None


@dataclass(frozen=True)
class KMeansCluster:
    group: str  # calendar month "YYYY-MM", or "all"
    index: int
    members: int
    fraction: float
    centroid_mps: np.ndarray  # on `depth_m`, the levels used (above the cut-off, reached by half the profiles)
    depth_m: np.ndarray
    representative_id: str
    weights_mps: np.ndarray  # least-squares EOF weights of the centroid
    fit_mae_mps: float

    def as_dict(self) -> dict:
        return {"group": self.group, "cluster": self.index, "members": self.members, "fraction": self.fraction,
                "representative": self.representative_id, "weights_mps": self.weights_mps.tolist(),
                "fit_mae_mps": self.fit_mae_mps, "centroid_mps": self.centroid_mps.tolist(), "depth_m": self.depth_m.tolist()}


def kmeans_profiles(values: np.ndarray, profile_id: np.ndarray, time: np.ndarray, eof_set: EofSet, k: int = 2,
                    cutoff_m: float = 750.0, seed: int = 0) -> tuple[list[KMeansCluster], dict]:
    """k-means of gridded profiles (n, L) on the VO levels above `cutoff_m`; profiles with gaps there are left out."""
    from scipy.cluster.vq import kmeans2

    if k < 1:
        raise BuildConfigError("clusters", k, "must be at least 1")
    # The levels above the cut-off that at least half the profiles reach (casts start near 2 m, not at 0 m).
    above = (eof_set.depth_m <= cutoff_m) & (np.mean(np.isfinite(values), axis=0) >= 0.5)
    if above.sum() < 2:
        raise BuildConfigError("cutoff", cutoff_m, f"leaves {int(above.sum())} levels of the VO file above it with data")
    data = values[:, above]
    complete = np.all(np.isfinite(data), axis=1)
    if complete.sum() < k:
        raise TrainingSetError(f"{int(complete.sum())} profiles have data at all {int(above.sum())} levels above"
                               f" {cutoff_m:g} m; k-means with k = {k} needs at least k")
    info = {"profiles": int(len(values)), "complete_above_cutoff": int(complete.sum()), "levels_used": int(above.sum())}
    months = np.array(["all" if np.isnat(t) else str(t)[:7] for t in time])
    clusters = []
    rng = np.random.default_rng(seed)
    design = eof_set.eofs[:, above].T
    for group in sorted(set(months[complete])):
        rows = np.flatnonzero(complete & (months == group))
        if rows.size < k:
            raise TrainingSetError(f"{group}: {rows.size} complete profiles above {cutoff_m:g} m, fewer than k = {k}")
        centroids, labels = kmeans2(data[rows], k, minit="++", seed=rng)
        for c in range(k):
            members = rows[labels == c]
            if members.size == 0:
                continue
            distance = np.sum((data[members] - centroids[c]) ** 2, axis=1)
            weights, *_ = np.linalg.lstsq(design, centroids[c] - eof_set.baseval_mps[above], rcond=None)
            fit = eof_set.baseval_mps[above] + design @ weights
            clusters.append(KMeansCluster(group, c + 1, int(members.size), float(members.size / rows.size), centroids[c],
                                          eof_set.depth_m[above],
                                          str(profile_id[members[np.argmin(distance)]]), weights,
                                          float(np.mean(np.abs(fit - centroids[c])))))
    return clusters, info


def inverse_kde_sampler(kde_x: np.ndarray, kde_f: np.ndarray):
    """u in [0, 1] -> weight, through the normalised cumulative trapezoid integral of one EOF's KDE."""
    from scipy.integrate import cumulative_trapezoid

    cdf = cumulative_trapezoid(np.maximum(kde_f, 0.0), kde_x, initial=0.0)
    if not cdf[-1] > 0:
        raise TrainingSetError("a KDE integrates to zero: cannot draw weights from it")
    cdf /= cdf[-1]
    keep = np.concatenate([[True], np.diff(cdf) > 0])  # flat tails would make the inverse ambiguous
    return lambda u: np.interp(u, cdf[keep], kde_x[keep])


def bootstrap_weights(eof_set: EofSet, n: int, seed: int = 0) -> np.ndarray:
    """(n, K) weights, each EOF's drawn independently through its inverse KDE CDF."""
    if n < 1:
        raise BuildConfigError("bootstrap", n, "must be at least 1")
    rng = np.random.default_rng(seed)
    u = rng.uniform(size=(n, eof_set.num_eofs))
    return np.column_stack([inverse_kde_sampler(eof_set.kde_weight_mps[e], eof_set.kde_density[e])(u[:, e])
                            for e in range(eof_set.num_eofs)])


@dataclass(frozen=True, eq=False)
class RayCloud:
    angles_deg: np.ndarray
    times_s: np.ndarray
    ranges_m: np.ndarray  # (members, angles, times)
    depths_m: np.ndarray
    failed_rays: int = 0  # (member, angle) pairs the tracer could not follow (NaN in the arrays)

    def spread(self) -> list[dict]:
        """Per travel time: the median and largest (over rays) std across members of range and depth."""
        out = []
        with np.errstate(invalid="ignore"):
            range_std = np.nanstd(self.ranges_m, axis=0, ddof=1)
            depth_std = np.nanstd(self.depths_m, axis=0, ddof=1)
        for j, t in enumerate(self.times_s):
            out.append({"time_s": float(t), "range_std_median_m": float(np.nanmedian(range_std[:, j])),
                        "range_std_max_m": float(np.nanmax(range_std[:, j])),
                        "depth_std_median_m": float(np.nanmedian(depth_std[:, j])),
                        "depth_std_max_m": float(np.nanmax(depth_std[:, j]))})
        return out


def ray_cloud(eof_set: EofSet, weights: np.ndarray, source_depth_m: float = 50.0, angles_deg=np.arange(-60.0, 61.0, 5.0),
              times_s=(1.0, 2.0, 3.0, 4.0, 5.0), bottom_m: float = 4000.0, progress=None) -> RayCloud:
    """Timefronts of each weight vector's profile (linear between the VO levels, as the TDA) with the onboard tracer."""
    from onboard.acoustics import Medium, timefronts

    angles = np.asarray(angles_deg, dtype=np.float64)
    times = np.asarray(times_s, dtype=np.float64)
    ranges = np.empty((len(weights), angles.size, times.size))
    depths = np.empty_like(ranges)
    failed = 0
    for i, w in enumerate(weights):
        if progress is not None and i and i % 100 == 0:
            progress(f"ray cloud: {i} of {len(weights)} members")
        medium = Medium.from_profile(eof_set.profile(w), bottom_m, "linear")
        try:
            ranges[i], depths[i] = timefronts(medium, source_depth_m, angles, times)
        except ZeroDivisionError:
            # The onboard tracer divides by zero for some exactly horizontal launches (reported upstream);
            # trace ray by ray and leave the failing ones out of the cloud, counted.
            for a, angle in enumerate(angles):
                try:
                    r, d = timefronts(medium, source_depth_m, [angle], times)
                    ranges[i, a], depths[i, a] = r[0], d[0]
                except ZeroDivisionError:
                    ranges[i, a] = depths[i, a] = np.nan
                    failed += 1
    return RayCloud(angles, times, ranges, depths, failed)
