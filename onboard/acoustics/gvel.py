"""Group velocity for one-way travel time ranging: minimal (MBC) and nearest (NBC) bounce criteria.

Given a measured one-way travel time owtt_s between a source at depth z_s and a receiver at depth z_r, and a
seed range q_hat (the navigation system's extrapolated horizontal range), the estimator traces arrivals on a
small receiver grid around (q_hat, z_r) and turns the OWTT into a horizontal range r = v * owtt with a
horizontal group velocity v (thesis sections 5.3-5.4, digest section 7). Arrivals of all grid points are
pooled, each weighted by its power a^2; the bounce count is surface plus bottom bounces.

- MBC (the field method): the arrivals with the fewest bounces present; v = q_hat sum(a^2) / sum(t a^2),
  sigma_v = sqrt(sum((t - q_hat/v)^2 a^2) / sum(a^2)) v^2 / q_hat.
- NBC: for each bounce count j in 0..max_bounces the power-weighted mean delay t_j; the j whose t_j is nearest
  the measured OWTT is chosen, v = q_hat / t_j, and sigma_v as above over that class.
- Fallback (no arrival at all on the grid, e.g. a shadow zone): v = harmonic-mean sound speed between the
  source and receiver depths, sigma_v = NaN, flagged.

NBC with an uncertain seed (`seed_sigma_m` > 0, the navigation's 1-sigma of q_hat along the line of sight): NBC
takes q_hat as exact, so a seed more than half a class spacing off (6-16 m at ICEX20's 1-3 km) picks the
neighbouring class, whose range then agrees with the wrong position, and a filter fed by it locks in. Here each
bounce class j present on the grid is a hypothesis, equally likely a priori: its range r_j = v_j owtt (v_j = q_hat /
t_j) must be where the vehicle is, so its posterior is p_j ~ N(r_j - q_hat; 0, seed_sigma^2). The class of the
highest posterior is the nearest, as in the thesis' NBC, so the choice is unchanged (on the 1252 ICEX20 events with
q_hat = GPS range, exact arrivals, weighted profile: the choice of 1251 at any seed_sigma). What changes is that the ambiguity the other classes leave
is reported, not hidden: `ambiguity_m` = sqrt(sum_j p_j (r_j - r_chosen)^2), the spread of the class mixture about
the chosen range, which the navigation filter adds to the range's variance, so a range whose class the seed cannot
tell weighs little and cannot lock a wrong position in; `class_probability` is p of the chosen class. This is the
Gaussian-mixture measurement of probabilistic data association (Bar-Shalom, Daum & Huang, "The probabilistic data
association filter", IEEE Control Systems 29(6), 2009), the bounce classes as the candidate measurements, collapsed
to its best component and its spread. (Weighting the classes by their arrival power instead, or by their own delay
spread, changed the choice on 6-29 % of those events and raised the median error from 1.96 m to 2.3-3.7 m.)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _checks as check
from .errors import GeometryError, RayTraceConfigError
from .raytrace import Arrivals, Medium, TraceConfig, trace_arrivals

__all__ = ["GroupVelocityConfig", "GroupVelocityEstimate", "estimate_group_velocity", "receiver_grid",
           "bounce_means", "CRITERIA"]

CRITERIA = ("mbc", "nbc")


@dataclass(frozen=True)
class GroupVelocityConfig:
    """Receiver grid and bounce classes (defaults: the thesis' 11 x 11 grid over 10 m x 20 m, bounces 0-4)."""

    grid_ranges: int = 11
    grid_depths: int = 11
    grid_width_m: float = 10.0
    grid_height_m: float = 20.0
    max_bounces: int = 4
    # The onboard default: the exact rays with first-order beam delays and merging within 0.05 rad. A vehicle's seed
    # is its own extrapolated range, so the choice rests on the in situ seeds of the ICEX20 record (vo replay
    # --arrivals exact,exact1): a lower NBC median than TraceConfig.exact() there in both profiles, its bootstrap
    # interval clear of zero, at the same cost per OWTT on a cached ray table (README, "Two ways to form arrivals",
    # with the figures and the links that carry the difference). BELLHOP's arrivals have no table to fit the budget.
    trace: TraceConfig = field(default_factory=TraceConfig.exact_first_order)

    def validate(self) -> None:
        """Raise `RayTraceConfigError` naming the first setting that is out of its meaningful range."""
        E = RayTraceConfigError
        check.integer(self.grid_ranges, "grid_ranges (receiver grid points in range)", 1, E)
        check.integer(self.grid_depths, "grid_depths (receiver grid points in depth)", 1, E)
        check.non_negative(self.grid_width_m, "grid_width_m (receiver grid width)", "m", E)
        check.non_negative(self.grid_height_m, "grid_height_m (receiver grid height)", "m", E)
        check.integer(self.max_bounces, "max_bounces", 0, E)
        if not isinstance(self.trace, TraceConfig):
            raise E(f"trace must be a TraceConfig, got {type(self.trace).__name__}")
        self.trace.validate()


@dataclass(frozen=True)
class GroupVelocityEstimate:
    """The outcome of one estimate. Ranges in m, speeds in m/s, times in s."""

    criterion: str
    group_velocity_mps: float
    group_velocity_std_mps: float
    bounces: int  # chosen bounce class; -1 when the fallback was used
    arrival_count: int  # arrivals in the chosen class (all arrivals on the grid for the fallback: 0)
    range_m: float  # v * owtt
    fallback: bool
    bounce_mean_delay_s: tuple  # power-weighted mean delay per bounce count 0..max_bounces (NaN: none)
    total_arrivals: int
    class_probability: float = 1.0  # posterior of the chosen class given the seed's uncertainty (NBC; 1: decisive)
    ambiguity_m: float = 0.0  # spread of the class hypotheses about range_m (NBC with seed_sigma_m > 0), m


def receiver_grid(seed_range_m: float, receiver_depth_m: float, config: GroupVelocityConfig, bottom_depth_m: float):
    """(ranges, depths) of the receiver grid centred on (seed range, receiver depth), clipped to the water."""
    bottom_depth_m = check.positive(bottom_depth_m, "bottom_depth_m", "m")
    seed_range_m = _seed_range(seed_range_m)
    receiver_depth_m = check.depth(receiver_depth_m, "receiver_depth_m", bottom_depth_m)
    half_w, half_h = config.grid_width_m / 2.0, config.grid_height_m / 2.0
    ranges = seed_range_m + np.linspace(-half_w, half_w, config.grid_ranges) if config.grid_ranges > 1 else np.array([seed_range_m])
    depths = receiver_depth_m + np.linspace(-half_h, half_h, config.grid_depths) if config.grid_depths > 1 else np.array([receiver_depth_m])
    ranges = ranges[ranges > 0.0]
    depths = np.unique(np.clip(depths, 0.0, bottom_depth_m))
    return ranges, depths


def bounce_means(arrivals: Arrivals, max_bounces: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per bounce count 0..max_bounces: power-weighted mean delay (NaN if none), total power, arrival count."""
    bounces = arrivals.bounces
    power = arrivals.amplitude**2
    means = np.full(max_bounces + 1, np.nan)
    powers = np.zeros(max_bounces + 1)
    counts = np.zeros(max_bounces + 1, dtype=np.int64)
    for j in range(max_bounces + 1):
        mask = bounces == j
        if np.any(mask) and power[mask].sum() > 0:
            powers[j] = power[mask].sum()
            means[j] = float(np.sum(arrivals.delay_s[mask] * power[mask]) / powers[j])
            counts[j] = int(mask.sum())
    return means, powers, counts


def _speed_and_std(seed_range_m: float, delay: np.ndarray, power: np.ndarray) -> tuple[float, float, float]:
    mean_delay = float(np.sum(delay * power) / np.sum(power))
    v = seed_range_m / mean_delay
    spread = np.sqrt(np.sum((delay - seed_range_m / v) ** 2 * power) / np.sum(power))
    return v, float(spread * v * v / seed_range_m), mean_delay


def estimate_group_velocity(
    medium: Medium,
    source_depth_m: float,
    receiver_depth_m: float,
    seed_range_m: float,
    owtt_s: float,
    config: GroupVelocityConfig = GroupVelocityConfig(),
    arrivals: Arrivals | None = None,
    seed_sigma_m: float = 0.0,
) -> dict[str, GroupVelocityEstimate]:
    """MBC and NBC estimates for one OWTT (both from one ray trace). Pass `arrivals` to reuse a trace.
    `seed_sigma_m`: 1-sigma of the seed range (0: exact, the thesis' NBC; see the module docstring)."""
    if not isinstance(config, GroupVelocityConfig):
        raise RayTraceConfigError(f"config must be a GroupVelocityConfig, got {type(config).__name__}")
    config.validate()
    if not isinstance(medium, Medium):
        raise GeometryError(f"medium must be a Medium, got {type(medium).__name__}")
    source_depth_m = check.depth(source_depth_m, "source_depth_m", medium.bottom_depth_m, open_interval=True)
    receiver_depth_m = check.depth(receiver_depth_m, "receiver_depth_m", medium.bottom_depth_m)
    seed_range_m = _seed_range(seed_range_m)
    owtt_s = check.positive(owtt_s, "owtt_s (the one-way travel time)", "s")
    seed_sigma_m = check.non_negative(seed_sigma_m, "seed_sigma_m (1-sigma of the seed range)", "m")
    if arrivals is not None and not isinstance(arrivals, Arrivals):
        raise GeometryError(f"arrivals must be Arrivals or None, got {type(arrivals).__name__}")
    if arrivals is None:
        ranges, depths = receiver_grid(seed_range_m, receiver_depth_m, config, medium.bottom_depth_m)
        arrivals = trace_arrivals(medium, source_depth_m, ranges, depths, config.trace)
    means, _, counts = bounce_means(arrivals, config.max_bounces)
    if len(arrivals) == 0:
        v = medium_harmonic_speed(medium, source_depth_m, receiver_depth_m)
        fallback = GroupVelocityEstimate("", v, float("nan"), -1, 0, v * owtt_s, True, tuple(means), 0)
        return {name: _renamed(fallback, name) for name in CRITERIA}
    power = arrivals.amplitude**2
    bounces = arrivals.bounces
    results = {}
    fewest = int(bounces.min())
    mask = bounces == fewest
    v, std, _ = _speed_and_std(seed_range_m, arrivals.delay_s[mask], power[mask])
    results["mbc"] = GroupVelocityEstimate("mbc", v, std, fewest, int(mask.sum()), v * owtt_s, False, tuple(means), len(arrivals))
    if np.all(np.isnan(means)):
        # Only arrivals with more than max_bounces bounces: NBC has nothing to choose from, use MBC's class.
        results["nbc"] = _renamed(results["mbc"], "nbc")
    else:
        chosen = int(np.nanargmin(np.abs(means - owtt_s)))
        probability, ambiguity = 1.0, 0.0
        if seed_sigma_m > 0:
            chosen, probability, ambiguity = _class_posterior(arrivals, means, seed_range_m, seed_sigma_m, owtt_s)
        mask = bounces == chosen
        v, std, _ = _speed_and_std(seed_range_m, arrivals.delay_s[mask], power[mask])
        results["nbc"] = GroupVelocityEstimate("nbc", v, std, chosen, int(counts[chosen]), v * owtt_s, False, tuple(means),
                                               len(arrivals), probability, ambiguity)
    return results


def _class_posterior(arrivals: Arrivals, means: np.ndarray, seed_range_m: float, seed_sigma_m: float,
                     owtt_s: float) -> tuple[int, float, float]:
    """(chosen class, its posterior, the mixture's spread about its range in m): see the module docstring."""
    classes = np.flatnonzero(np.isfinite(means))
    power = arrivals.amplitude**2
    ranges = np.array([_speed_and_std(seed_range_m, arrivals.delay_s[arrivals.bounces == j],
                                      power[arrivals.bounces == j])[0] * owtt_s for j in classes])
    log_post = -0.5 * ((ranges - seed_range_m) / seed_sigma_m) ** 2
    post = np.exp(log_post - log_post.max())
    post /= post.sum()
    best = int(np.argmax(post))
    ambiguity = float(np.sqrt(np.sum(post * (ranges - ranges[best]) ** 2)))
    return int(classes[best]), float(post[best]), ambiguity


def _seed_range(value) -> float:
    seed = check.positive(value, "seed_range_m (the seed range q_hat)", "m")
    if seed > check.MAX_RANGE_M:
        raise GeometryError(f"seed_range_m (the seed range q_hat) must be <= {check.MAX_RANGE_M:g} m, got {seed:g} m")
    return seed


def _renamed(estimate: GroupVelocityEstimate, criterion: str) -> GroupVelocityEstimate:
    return GroupVelocityEstimate(criterion, *(getattr(estimate, f) for f in GroupVelocityEstimate.__dataclass_fields__ if f != "criterion"))


def medium_harmonic_speed(medium: Medium, z1_m: float, z2_m: float) -> float:
    from .profile import harmonic_mean_speed

    return harmonic_mean_speed(medium.depth_m, medium.c_mps, z1_m, z2_m)
