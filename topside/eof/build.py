"""Build a Virtual Ocean EOF set from training profiles: QC, gridding, coverage, SVD, K, smoothing, KDEs.

The pipeline is a chain of *passes* over chunks of whole profiles. Each pass turns one chunk into a small partial
result (sums, counts, a 39 x 39 Gram matrix, kernel sums on 100 points) and partials add up, so the same code runs
in memory (one chunk) and on Dask (`scale.py`, many chunks, memory bounded by the chunk size):

1. *level statistics*: QC counts, and per level the count, sum and sum of squares of sound speed;
2. the *plan* from them: the levels that pass the coverage rule, the provisional mean and standard deviation;
   profiles covering too few of those levels, or beyond ``outlier_sigma`` standard deviations at any covered level,
   are rejected; levels that fail the coverage rule are filled in every profile (below);
3. *mean and Gram matrix* (Dask) or the anomaly matrix and its SVD (in memory);
4. *weight statistics* (count, moments, range) of the projections on the K kept EOFs;
5. *kernel sums* of the Gaussian KDE of each EOF's weights on its 100-point grid.

Missing values at covered levels do not contribute: their anomaly is zero (thesis section 4.1.2: "missing depths
are NaN and do not contribute"). Uncovered levels are filled *before* the SVD, so the stored EOFs stay orthonormal:
above the shallowest covered level a profile holds its shallowest covered value (the mixed layer under ice); below
the deepest covered level it continues at ``deep_gradient_per_s`` (0.0163 s^-1, Mackenzie's pressure term; the ICEX20
file continues at 0.016 from 3000 to 4000 m, with the same EOF values at both levels); an uncovered level between
covered ones is interpolated linearly.

The Gram route of pass 3 is exact: with ``b = x - m1`` (provisional mean ``m1``, zero where missing) and ``p`` the
presence mask, the anomaly about the final mean ``m = m1 + d`` is ``a = b - d p``, so
``A^T A = B^T B - (B^T P) D - D (P^T B) + D (P^T P) D`` with ``D = diag(d)``: one pass gives the mean and the Gram.

Sign convention: every stored EOF has its largest-magnitude entry positive (the shallowest one on a tie).

K: the user's, or the smallest of
- the variance rule: the fewest EOFs whose cumulative variance fraction reaches ``variance_target``;
- North's rule of thumb (North et al. 1982, Mon. Wea. Rev. 110, 699): eigenvalue k has a sampling error of about
  ``lambda_k sqrt(2 / n)``; EOFs are kept while each is separated from the next by more than that error, since
  unseparated EOFs mix arbitrarily from one sample to the next;
- the rank: at most n - 1 EOFs exist for n profiles (the mean removes one degree of freedom);
- ``max_k``.

KDE: Gaussian kernel with Silverman's bandwidth ``h = std * (3 n / 4)^(-1/5)`` (scipy's ``bw_method="silverman"``;
MATLAB's ksdensity default is the same normal-reference rule with a robust std), on 100 points spanning the
weights' range plus 3 bandwidths either side.
"""

from __future__ import annotations

import json
import platform
from dataclasses import asdict, dataclass
from datetime import datetime, timezone

import numpy as np

from onboard.acoustics import EofSet

from .errors import BuildConfigError, TooFewProfilesError, TrainingSetError
from .grid import ICEX20_LEVELS_M, check_levels, grid_sound_speed
from .kde import KdePlan, KdeSums, kernel_sums, make_kde_plan
from .profiles import Profiles
from .qc import QcConfig, QcCounts, clean_profiles
from .smoothing import SMOOTHERS, smooth_shape

__all__ = [
    "BuildConfig", "EofBuild", "build_in_memory", "build_from_profiles", "choose_k", "orient", "project_weights",
    "KRule",
]

#: Values are summed as c - C_REF so that the sums of squares keep their precision (c is about 1450 m/s).
C_REF_MPS = 1450.0


@dataclass(frozen=True)
class BuildConfig:
    """Every setting of an EOF build; `validate()` names the one that is out of range."""

    levels_m: tuple = ICEX20_LEVELS_M
    qc: QcConfig = QcConfig()
    edge_tolerance_m: float = 1.0
    max_gap_m: float | None = None  # None: the wider level spacing, at least 10 m (grid.py)
    min_level_coverage: float = 0.5  # fraction of profiles with data for a level to count as covered
    min_profile_coverage: float = 0.5  # fraction of the covered levels a profile must have
    outlier_sigma: float = 5.0  # reject profiles beyond this many std at any covered level; 0 disables
    deep_gradient_per_s: float = 0.0163
    k: int | None = None
    variance_target: float = 0.95
    max_k: int = 12
    smoothing: str = "none"
    smoothing_factor: float = 0.2
    kde_points: int = 100
    kde_extend_bandwidths: float = 3.0
    title: str = ""

    def validate(self) -> None:
        self.qc.validate()
        check_levels(self.levels_m)
        for name in ("min_level_coverage", "min_profile_coverage"):
            value = getattr(self, name)
            if not 0.0 < value <= 1.0:
                raise BuildConfigError(name, value, "must be a fraction in (0, 1]")
        if self.outlier_sigma < 0:
            raise BuildConfigError("outlier_sigma", self.outlier_sigma, "must be >= 0 (0 disables the test)")
        if self.k is not None and self.k < 1:
            raise BuildConfigError("k", self.k, "must be at least 1")
        if not 0.0 < self.variance_target <= 1.0:
            raise BuildConfigError("variance_target", self.variance_target, "must be a fraction in (0, 1]")
        if self.max_k < 1:
            raise BuildConfigError("max_k", self.max_k, "must be at least 1")
        if self.smoothing not in SMOOTHERS:
            raise BuildConfigError("smoothing", self.smoothing, f"choose one of {SMOOTHERS}")
        if not 0.0 <= self.smoothing_factor < 1.0:
            raise BuildConfigError("smoothing_factor", self.smoothing_factor, "must be in [0, 1)")
        if self.kde_points < 10:
            raise BuildConfigError("kde_points", self.kde_points, "need at least 10 points")
        if self.edge_tolerance_m < 0:
            raise BuildConfigError("edge_tolerance_m", self.edge_tolerance_m, "must be >= 0 m")

    def as_dict(self) -> dict:
        out = asdict(self)
        out["levels_m"] = list(self.levels_m)
        return out


# ------------------------------------------------------------------------------------------------ chunk results

@dataclass(frozen=True, eq=False)
class Gridded:
    """One chunk after QC and gridding: sound speed (n, L), NaN where missing, and the QC counts."""

    values: np.ndarray
    profile_id: np.ndarray
    time: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    qc: QcCounts


def grid_chunk(profiles: Profiles, config: BuildConfig) -> Gridded:
    clean, counts = clean_profiles(profiles, config.qc)
    values = grid_sound_speed(clean, config.levels_m, config.max_gap_m, config.edge_tolerance_m)
    empty = ~np.any(np.isfinite(values), axis=1)
    counts.reject("no_data_on_levels", int(empty.sum()))
    keep = ~empty
    return Gridded(values[keep], clean.profile_id[keep], clean.time[keep], clean.lat_deg[keep], clean.lon_deg[keep], counts)


@dataclass
class LevelStats:
    """Pass 1: per-level count, sum and sum of squares of (c - C_REF) over the profiles that passed QC."""

    count: np.ndarray
    total: np.ndarray
    squares: np.ndarray
    profiles: int
    qc: QcCounts
    time_span: tuple = (None, None)  # first and last profile time (datetime64[s]) among them, for reports

    def __add__(self, other: "LevelStats") -> "LevelStats":
        return LevelStats(self.count + other.count, self.total + other.total, self.squares + other.squares,
                          self.profiles + other.profiles, self.qc + other.qc, _span(self.time_span, other.time_span))


def _span(*spans) -> tuple:
    """The (first, last) time over several (first, last) pairs; None where no time is known."""
    known = [t for span in spans for t in span if t is not None]
    return (min(known), max(known)) if known else (None, None)


def pass_level_stats(g: Gridded) -> LevelStats:
    present = np.isfinite(g.values)
    shifted = np.where(present, g.values - C_REF_MPS, 0.0)
    times = g.time[~np.isnat(g.time)]
    span = (times.min(), times.max()) if times.size else (None, None)
    return LevelStats(present.sum(axis=0).astype(np.float64), shifted.sum(axis=0), (shifted**2).sum(axis=0), len(g.values),
                      g.qc, span)


@dataclass(frozen=True, eq=False)
class Plan:
    """What pass 1 decided: covered levels, the provisional mean (filled) and std, and the fill description."""

    levels_m: np.ndarray
    covered: np.ndarray
    coverage: np.ndarray
    mean1: np.ndarray  # provisional mean at every level (uncovered levels filled like a profile)
    std1: np.ndarray  # at covered levels; NaN elsewhere
    profiles_qc: int
    fill: dict
    time_span: tuple = (None, None)


def make_plan(stats: LevelStats, config: BuildConfig) -> Plan:
    levels = check_levels(config.levels_m)
    if stats.profiles == 0:
        raise TooFewProfilesError(0, 2, stats.qc.profiles_in, stats.qc.rejected, "profile(s) passed quality control")
    coverage = stats.count / stats.profiles
    covered = coverage >= config.min_level_coverage
    if covered.sum() < 2:
        raise TrainingSetError(
            f"only {int(covered.sum())} of {levels.size} levels have data in at least {config.min_level_coverage:.0%} of the"
            f" {stats.profiles} profiles (coverage per level: {np.round(coverage, 2).tolist()}); lower --min-coverage or"
            " choose levels the data reach")
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = stats.total / stats.count
        variance = (stats.squares - stats.count * mean**2) / (stats.count - 1)
    mean1 = np.where(covered, mean + C_REF_MPS, np.nan)
    std1 = np.where(covered & (stats.count > 1), np.sqrt(np.maximum(variance, 0.0)), np.nan)
    mean1 = fill_uncovered(mean1[None, :], covered, levels, config.deep_gradient_per_s)[0]
    first, last = np.flatnonzero(covered)[[0, -1]]
    fill = {
        "held_from_shallowest_covered_m": levels[:first].tolist(),
        "deep_gradient_from_deepest_covered_m": levels[last + 1:].tolist(),
        "interpolated_m": levels[first:last + 1][~covered[first:last + 1]].tolist(),
        "shallowest_covered_m": float(levels[first]),
        "deepest_covered_m": float(levels[last]),
        "deep_gradient_per_s": config.deep_gradient_per_s,
    }
    return Plan(levels, covered, coverage, mean1, std1, stats.profiles, fill, stats.time_span)


def fill_uncovered(values: np.ndarray, covered: np.ndarray, levels_m: np.ndarray, gradient_per_s: float) -> np.ndarray:
    """Fill the uncovered levels of every row (see the module docstring); NaN anchors stay NaN."""
    out = np.array(values, dtype=np.float64, copy=True)
    index = np.flatnonzero(covered)
    first, last = index[0], index[-1]
    out[:, :first] = out[:, [first]]
    out[:, last + 1:] = out[:, [last]] + gradient_per_s * (levels_m[last + 1:] - levels_m[last])[None, :]
    for j in range(first + 1, last):
        if not covered[j]:
            below = index[index < j][-1]
            above = index[index > j][0]
            t = (levels_m[j] - levels_m[below]) / (levels_m[above] - levels_m[below])
            out[:, j] = out[:, below] + t * (out[:, above] - out[:, below])
    return out


@dataclass(frozen=True, eq=False)
class Kept:
    """The profiles of a chunk that pass the plan: filled values (NaN = missing) and where real data were."""

    values: np.ndarray  # (n, L) filled
    observed: np.ndarray  # (n, L) bool: real gridded data at a covered level
    profile_id: np.ndarray
    time: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    qc: QcCounts


def apply_plan(g: Gridded, plan: Plan, config: BuildConfig) -> Kept:
    counts = QcCounts(rejected={}, samples={})
    present = np.isfinite(g.values) & plan.covered[None, :]
    fraction = present.sum(axis=1) / plan.covered.sum()
    short = fraction < config.min_profile_coverage
    counts.reject("profile_coverage", int(short.sum()))
    outlier = np.zeros(len(g.values), dtype=bool)
    if config.outlier_sigma > 0:
        with np.errstate(invalid="ignore"):
            z = np.abs(g.values - plan.mean1[None, :]) / plan.std1[None, :]
        outlier = ~short & np.any(present & (z > config.outlier_sigma), axis=1)
        counts.reject("std_outlier", int(outlier.sum()))
    keep = ~short & ~outlier
    values = np.where(plan.covered[None, :], g.values[keep], np.nan)
    values = fill_uncovered(values, plan.covered, plan.levels_m, config.deep_gradient_per_s)
    return Kept(values, present[keep], g.profile_id[keep], g.time[keep], g.lat_deg[keep], g.lon_deg[keep], counts)


@dataclass
class MeanGram:
    """Pass 3 (Dask): counts, sums about the provisional mean, and the three Gram blocks of the module docstring."""

    profiles: int
    count: np.ndarray
    total: np.ndarray
    btb: np.ndarray
    btp: np.ndarray
    ptp: np.ndarray
    qc: QcCounts

    def __add__(self, other: "MeanGram") -> "MeanGram":
        return MeanGram(self.profiles + other.profiles, self.count + other.count, self.total + other.total,
                        self.btb + other.btb, self.btp + other.btp, self.ptp + other.ptp, self.qc + other.qc)


def pass_mean_gram(kept: Kept, plan: Plan) -> MeanGram:
    present = np.isfinite(kept.values)
    b = np.where(present, kept.values - plan.mean1[None, :], 0.0)
    p = present.astype(np.float64)
    return MeanGram(len(b), p.sum(axis=0), b.sum(axis=0), b.T @ b, b.T @ p, p.T @ p, kept.qc)


@dataclass(frozen=True, eq=False)
class Decomposition:
    """The mean profile, eigenvalues (sigma^2, descending, one per level) and EOF shapes (rows), unoriented."""

    mean_mps: np.ndarray
    eigenvalues: np.ndarray
    shapes: np.ndarray
    profiles: int


def _too_few(left: int, qc: QcCounts | None) -> TooFewProfilesError:
    qc = qc or QcCounts()
    return TooFewProfilesError(left, 2, qc.profiles_in, qc.rejected)


def _check_variance(eigenvalues: np.ndarray, profiles: int, qc: QcCounts | None) -> None:
    """Profiles that are all the same cast (copies the duplicate rule could not see) give no EOF: say so, with counts."""
    if not np.sum(eigenvalues) > 0:
        qc = qc or QcCounts()
        raise TooFewProfilesError(1, 2, qc.profiles_in, qc.rejected,
                                  f"distinct profile(s) (the {profiles} kept have no variance about their mean)")


def decompose_gram(mg: MeanGram, plan: Plan, qc: QcCounts | None = None) -> Decomposition:
    """The mean and EOFs from the Gram blocks; `qc` (every count so far) goes into a too-few-profiles error."""
    if mg.profiles < 2:
        raise _too_few(mg.profiles, qc)
    if np.any(mg.count == 0):
        empty = plan.levels_m[mg.count == 0].tolist()
        raise TrainingSetError(f"no kept profile has data at levels {empty} m")
    d = mg.total / mg.count
    gram = mg.btb - mg.btp * d[None, :] - d[:, None] * mg.btp.T + d[:, None] * mg.ptp * d[None, :]
    gram = 0.5 * (gram + gram.T)
    eigenvalues, vectors = np.linalg.eigh(gram)
    order = np.argsort(eigenvalues)[::-1]
    _check_variance(np.maximum(eigenvalues, 0.0), mg.profiles, qc)
    return Decomposition(plan.mean1 + d, np.maximum(eigenvalues[order], 0.0), vectors[:, order].T, mg.profiles)


def anomalies(kept: Kept, mean_mps: np.ndarray) -> np.ndarray:
    """Anomaly matrix (n, L) about the mean, zero where missing."""
    return np.where(np.isfinite(kept.values), kept.values - mean_mps[None, :], 0.0)


def decompose_svd(kept: Kept, qc: QcCounts | None = None) -> Decomposition:
    """The mean and EOFs from the SVD of the anomalies; `qc` (every count so far) goes into a too-few error."""
    n, num_levels = kept.values.shape
    if n < 2:
        raise _too_few(n, qc)
    counts = np.isfinite(kept.values).sum(axis=0)
    if np.any(counts == 0):
        raise TrainingSetError(f"no kept profile has data at level indices {np.flatnonzero(counts == 0).tolist()}")
    with np.errstate(invalid="ignore"):
        mean = np.nanmean(kept.values, axis=0)
    a = anomalies(kept, mean)
    _, singular, vt = np.linalg.svd(a, full_matrices=False)
    eigenvalues = np.zeros(num_levels)
    eigenvalues[: singular.size] = singular**2
    _check_variance(eigenvalues, n, qc)
    shapes = np.zeros((num_levels, num_levels))
    shapes[: vt.shape[0]] = vt
    if vt.shape[0] < num_levels:  # fewer profiles than levels: complete the basis (these EOFs carry no variance)
        q, _ = np.linalg.qr(np.vstack([vt, np.eye(num_levels)]).T)
        shapes[vt.shape[0]:] = q[:, vt.shape[0]:num_levels].T
    return Decomposition(mean, eigenvalues, shapes, n)


# ------------------------------------------------------------------------------------------------ K, signs, smoothing

@dataclass(frozen=True)
class KRule:
    """How K was chosen: the value, what limited it, and each candidate with its reason."""

    k: int
    limited_by: str
    candidates: dict
    explanation: str


def choose_k(eigenvalues: np.ndarray, profiles: int, config: BuildConfig) -> KRule:
    """How many EOFs to keep: the configured K, or the smallest of the variance target, North's rule of thumb
    (eigenvalues not separated by their sampling error), the rank the profiles allow and `max_k`; with the reason."""
    lam = np.asarray(eigenvalues, dtype=np.float64)
    total = lam.sum()
    if not total > 0:
        raise TrainingSetError("the training profiles have no variance about their mean")
    fraction = lam / total
    cumulative = np.cumsum(fraction)
    rank = int(min(np.sum(lam > 1e-12 * lam[0]), profiles - 1))
    k_variance = int(np.searchsorted(cumulative, config.variance_target - 1e-12) + 1)
    error = lam * np.sqrt(2.0 / profiles)
    separated = (lam[:-1] - lam[1:]) > error[:-1]
    k_north = int(np.argmin(separated)) if not separated.all() else lam.size
    candidates = {
        "variance": {"k": k_variance, "reason": f"{cumulative[min(k_variance, lam.size) - 1]:.1%} cumulative variance"
                     f" reaches the target {config.variance_target:.0%}"},
        "north": {"k": k_north, "reason": f"eigenvalue sampling error ~ sqrt(2/n) = {np.sqrt(2.0 / profiles):.0%} with n ="
                  f" {profiles}; EOF {k_north + 1} is not separated from EOF {k_north + 2} by more than that"
                  if k_north < lam.size - 1 else "every eigenvalue is separated from the next"},
        "rank": {"k": rank, "reason": f"{profiles} profiles span at most {profiles - 1} anomaly dimensions"
                 f" ({int(np.sum(lam > 1e-12 * lam[0]))} non-zero eigenvalues)"},
        "max_k": {"k": config.max_k, "reason": "the configured maximum"},
    }
    if config.k is not None:
        if config.k > rank:
            raise TrainingSetError(f"K = {config.k} asked, but the training set supports at most {rank} EOFs"
                                   f" ({candidates['rank']['reason']})")
        limited = "user"
        k = config.k
    else:
        limited = min(("variance", "north", "rank", "max_k"), key=lambda name: candidates[name]["k"])
        k = max(1, candidates[limited]["k"])
    explanation = (f"K = {k}: chosen by the user" if limited == "user" else
                   f"K = {k}, limited by the {limited} rule: {candidates[limited]['reason']}")
    if limited == "north" and candidates["north"]["k"] == 0:
        explanation += "; even EOF 1 is not separated from EOF 2, so K = 1 is a weak choice"
    if profiles < 30:
        explanation += f". With only {profiles} profiles each KDE rests on {profiles} weights: a rough guide, not a distribution"
    return KRule(k, limited, candidates, explanation)


def orient(shapes: np.ndarray) -> np.ndarray:
    """Flip each row so that its largest-magnitude entry is positive (the shallowest such entry on a tie)."""
    shapes = np.array(shapes, dtype=np.float64, copy=True)
    for row in shapes:
        magnitude = np.abs(row)
        lead = int(np.flatnonzero(magnitude >= magnitude.max() * (1.0 - 1e-9))[0])
        if row[lead] < 0:
            row *= -1.0
    return shapes


def project_weights(a: np.ndarray, shapes: np.ndarray) -> np.ndarray:
    """Least-squares weights (n, K) of anomalies `a` (n, L) on the rows of `shapes` (plain projection if orthonormal)."""
    projector = np.linalg.solve(shapes @ shapes.T, shapes)
    return a @ projector.T


@dataclass(frozen=True, eq=False)
class Shapes:
    rule: KRule
    eofs: np.ndarray  # (K, L), oriented, smoothed, unit norm
    raw: np.ndarray  # (K, L) oriented, before smoothing
    projector: np.ndarray  # (K, L): w = a @ projector.T


def finish_shapes(dec: Decomposition, config: BuildConfig) -> Shapes:
    rule = choose_k(dec.eigenvalues, dec.profiles, config)
    raw = orient(dec.shapes[: rule.k])
    smoothed = np.array([smooth_shape(row, np.asarray(config.levels_m), config.smoothing, config.smoothing_factor) for row in raw])
    smoothed /= np.linalg.norm(smoothed, axis=1, keepdims=True)
    smoothed = orient(smoothed)
    return Shapes(rule, smoothed, raw, np.linalg.solve(smoothed @ smoothed.T, smoothed))


# ------------------------------------------------------------------------------------------------ weights and KDE

@dataclass
class WeightStats:
    """Pass 4: count, moments and range of each EOF's weights, and the training reconstruction residual."""

    n: int
    sums: np.ndarray  # (4, K): sum of w, w^2, w^3, w^4
    low: np.ndarray
    high: np.ndarray
    residual_abs: float
    residual_sq: float
    residual_count: int

    def __add__(self, other: "WeightStats") -> "WeightStats":
        return WeightStats(self.n + other.n, self.sums + other.sums, np.minimum(self.low, other.low),
                           np.maximum(self.high, other.high), self.residual_abs + other.residual_abs,
                           self.residual_sq + other.residual_sq, self.residual_count + other.residual_count)


def pass_weight_stats(kept: Kept, mean_mps: np.ndarray, shapes: Shapes) -> WeightStats:
    a = anomalies(kept, mean_mps)
    w = a @ shapes.projector.T
    k = shapes.eofs.shape[0]
    residual = (a - w @ shapes.eofs)[kept.observed]
    powers = np.stack([np.sum(w**p, axis=0) for p in (1, 2, 3, 4)]) if len(w) else np.zeros((4, k))
    low = w.min(axis=0) if len(w) else np.full(k, np.inf)
    high = w.max(axis=0) if len(w) else np.full(k, -np.inf)
    return WeightStats(len(w), powers, low, high, float(np.abs(residual).sum()), float((residual**2).sum()), int(residual.size))


def pass_kde(kept: Kept, mean_mps: np.ndarray, shapes: Shapes, plan: KdePlan) -> KdeSums:
    w = anomalies(kept, mean_mps) @ shapes.projector.T
    return KdeSums(len(w), kernel_sums(w, plan))


# ------------------------------------------------------------------------------------------------ the result

@dataclass(frozen=True, eq=False)
class EofBuild:
    """A built EOF set and its report (QC counts, coverage, variance, K rule, KDE and residual statistics)."""

    eof_set: EofSet
    report: dict
    decomposition: Decomposition

    def write(self, path) -> "object":
        from onboard.acoustics import write_vo_file

        return write_vo_file(self.eof_set, path, provenance=f"vo eof build: {self.report['k_rule']['explanation']}")


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("virtual-ocean")
    except Exception:  # noqa: BLE001 - an uninstalled checkout has no metadata; the provenance says so
        return "unknown (not installed)"


def assemble(dec: Decomposition, shapes: Shapes, ws: WeightStats, kde_plan: KdePlan, density: np.ndarray, plan: Plan,
             qc: QcCounts, config: BuildConfig, inputs: str, engine: str) -> EofBuild:
    lam = dec.eigenvalues
    fraction = lam / lam.sum()
    n = ws.n
    mean = ws.sums[0] / n
    central2 = ws.sums[1] / n - mean**2
    central3 = ws.sums[2] / n - 3 * mean * ws.sums[1] / n + 2 * mean**3
    central4 = ws.sums[3] / n - 4 * mean * ws.sums[2] / n + 6 * mean**2 * ws.sums[1] / n - 3 * mean**4
    with np.errstate(invalid="ignore", divide="ignore"):
        skew = central3 / central2**1.5
        kurtosis = central4 / central2**2 - 3.0
    k = shapes.rule.k
    orthonormality = float(np.max(np.abs(shapes.eofs @ shapes.eofs.T - np.eye(k))))
    report = {
        "inputs": inputs,
        "engine": engine,
        "qc": qc.as_dict(),
        "profiles_after_qc": plan.profiles_qc,
        "profiles_used": dec.profiles,
        "time_span_utc": [None if t is None else f"{t}Z" for t in plan.time_span],  # of the profiles after QC
        "levels_m": plan.levels_m.tolist(),
        "level_coverage": np.round(plan.coverage, 4).tolist(),
        "covered_levels": int(plan.covered.sum()),
        "fill": plan.fill,
        "variance_fraction": fraction.tolist(),
        "cumulative_variance": np.cumsum(fraction).tolist(),
        "k": k,
        "k_rule": asdict(shapes.rule),
        "smoothing": {"method": config.smoothing, "factor": config.smoothing_factor,
                      "max_orthonormality_error": orthonormality},
        "weights": {"std_mps": kde_plan.std.tolist(), "mean_mps": mean.tolist(), "skewness": skew.tolist(),
                    "excess_kurtosis": kurtosis.tolist(), "min_mps": ws.low.tolist(), "max_mps": ws.high.tolist()},
        "kde": {"bandwidth_mps": kde_plan.bandwidth.tolist(), "points": config.kde_points,
                "integral": [float(np.trapezoid(density[e], kde_plan.points[e])) for e in range(k)]},
        "training_residual": {"mae_mps": ws.residual_abs / max(ws.residual_count, 1),
                              "rms_mps": float(np.sqrt(ws.residual_sq / max(ws.residual_count, 1))),
                              "values": ws.residual_count},
        "config": config.as_dict(),
    }
    attributes = {
        "title": config.title or f"Virtual Ocean EOF set, {k} EOFs from {dec.profiles} profiles",
        "in_file": inputs,
        "creation_date": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "source": f"virtual-ocean {_version()} topside.eof ({engine}), Python {platform.python_version()}",
        "profiles_used": dec.profiles,
        "k_rule": shapes.rule.explanation,
        "variance_fraction": " ".join(f"{v:.6f}" for v in fraction[:k]),
        "qc_counts": json.dumps(qc.as_dict(), sort_keys=True),
        "filled_levels": json.dumps(plan.fill, sort_keys=True),
        "build_config": json.dumps(config.as_dict(), sort_keys=True),
    }
    eof_set = EofSet(plan.levels_m, dec.mean_mps, shapes.eofs, kde_plan.points, density, attributes=attributes,
                     name=config.title or "eof-build")
    return EofBuild(eof_set, report, dec)


# ------------------------------------------------------------------------------------------------ in memory

def _progress(callback, stage: str) -> None:
    if callback is not None:
        callback(stage)


def build_from_profiles(profiles: Profiles, config: BuildConfig = BuildConfig(), inputs: str = "profiles",
                        progress=None) -> EofBuild:
    """The in-memory build: one chunk, the SVD of the anomaly matrix, scipy's Gaussian KDE."""
    from scipy.stats import gaussian_kde

    config.validate()
    _progress(progress, f"quality control and gridding of {len(profiles)} profiles")
    g = grid_chunk(profiles, config)
    stats = pass_level_stats(g)
    plan = make_plan(stats, config)
    kept = apply_plan(g, plan, config)
    qc = stats.qc + kept.qc
    _progress(progress, f"SVD of {len(kept.values)} x {plan.levels_m.size} anomalies")
    dec = decompose_svd(kept, qc)
    shapes = finish_shapes(dec, config)
    ws = pass_weight_stats(kept, dec.mean_mps, shapes)
    kde_plan = make_kde_plan(ws, config)
    _progress(progress, f"KDE of {shapes.rule.k} weight distributions")
    w = anomalies(kept, dec.mean_mps) @ shapes.projector.T
    density = np.array([gaussian_kde(w[:, e], bw_method="silverman")(kde_plan.points[e]) for e in range(shapes.rule.k)])
    return assemble(dec, shapes, ws, kde_plan, density, plan, qc, config, inputs, "in memory")


def build_in_memory(source, config: BuildConfig = BuildConfig(), progress=None) -> EofBuild:
    """Read every profile of `source` (see sources.py), then `build_from_profiles`."""
    _progress(progress, f"reading {source.description}")
    return build_from_profiles(source.read_all(), config, source.description, progress)


# ------------------------------------------------------------------------------------------------ Dask tasks
# Module-level functions of (source, chunk, ...) so that Dask can ship them to worker processes.

def task_level_stats(source, chunk, config: BuildConfig) -> LevelStats:
    return pass_level_stats(grid_chunk(source.read(chunk), config))


def task_mean_gram(source, chunk, config: BuildConfig, plan: Plan) -> MeanGram:
    return pass_mean_gram(apply_plan(grid_chunk(source.read(chunk), config), plan, config), plan)


def task_weight_stats(source, chunk, config: BuildConfig, plan: Plan, mean_mps: np.ndarray, shapes: Shapes) -> WeightStats:
    return pass_weight_stats(apply_plan(grid_chunk(source.read(chunk), config), plan, config), mean_mps, shapes)


def task_kde(source, chunk, config: BuildConfig, plan: Plan, mean_mps: np.ndarray, shapes: Shapes, kde_plan: KdePlan) -> KdeSums:
    return pass_kde(apply_plan(grid_chunk(source.read(chunk), config), plan, config), mean_mps, shapes, kde_plan)
