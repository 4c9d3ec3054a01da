"""The TDA ranking: every EOF subset fitted to a cast, judged by its sound speed error and its ray shifts.

`rank(gridded_cast, eof_set, mode, config)` follows thesis-algorithms.md §2:

1. all 2^K - 1 non-empty subsets of the K EOFs, by size then lexicographically (the 1-based position in that
   order is the *combo index*: 8 = {1,2}, 15 = {2,4}, 107 = {1,2,4,6,7}, 127 = all seven);
2. least-squares weights on the EOF depths the cast covers (no weighting, no regularisation); the estimate
   c_hat = baseval + E w on all EOF depths;
3. environmental penalty: mean |c_hat - c_cast| over the covered EOF depths (m/s);
4. pre-filter: only subsets with that error at or below its mean over all subsets are ray traced;
5. reference: the cast's 1 m bins, "pinned" below the deepest covered EOF depth to baseval + offset;
   candidates: c_hat interpolated linearly onto the same 1 m grid to the flat bottom;
6. the same ray fan traced through both; each ray's shift at a travel time is the (range, depth) distance
   between the two rays then; ray error = mean shift over the fan, ray spread = sample std (N - 1);
7. penalty = z(env error) + z(ray error) + z(ray spread), z-scores (N - 1) over the subsets that passed the
   pre-filter and traced; rows sorted by ascending penalty, stably (ties keep combo order).

Modes:

- ``"thesis"``: exactly the published TDA, including its quirks: only the **last** timefront (5 s) counts
  (the original overwrote the metric at every travel time), and rays come from the published Euler tracer.
- ``"full"`` (default): the quirks fixed. Every timefront counts: ray error = mean shift over all rays and
  timefronts, ray spread = mean over timefronts of the per-timefront spread (the spread at a fixed travel time
  is the nominal ranging error there, so it is not mixed with the growth of the shift with time). Rays come
  from the acoustic core's exact tracer unless `RankConfig.tracer` says otherwise. The per-timefront
  breakdown is in `RankRow.per_timefront` in both modes.

`RankRow.env_std_mps` is the row's own std of |c_hat - c|; the published table's sspSTD column was left in
combo order by a bug, which is not copied.

A subset whose rays cannot be traced (a complex reflection angle in the Euler march, a travel time a ray
never reaches, or a profile the exact tracer refuses, its reason in `Ranking.drop_reasons`) is dropped from the
z-score population and listed in `Ranking.dropped`, as the original did. The exact tracer takes any finite
profile, a local sound speed minimum or a flat 1 m layer at the source included (issue 18): a cast whose own rays
fail raises `RayTraceError` with the reason, never an arithmetic error.
"""

from __future__ import annotations

import itertools
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Literal

import numpy as np

from onboard import icex20

from . import tracing
from .errors import RankConfigError, RankingCancelled, RayTraceError
from .ingest import GriddedCast

__all__ = [
    "ICEX20_LAUNCH_ANGLES_DEG",
    "ICEX20_TIMEFRONTS_S",
    "RankConfig",
    "SubsetFits",
    "TimefrontShift",
    "RankRow",
    "Ranking",
    "enumerate_subsets",
    "fit_subsets",
    "pinned_reference",
    "rank",
    "MODES",
]

Mode = Literal["full", "thesis"]
MODES = ("full", "thesis")

#: The ICEX20 TDA fan: -30:5:-15, -10:2:10, 15:5:30 degrees (19 rays).
ICEX20_LAUNCH_ANGLES_DEG = (-30.0, -25.0, -20.0, -15.0, *(float(a) for a in range(-10, 11, 2)), 15.0, 20.0, 25.0, 30.0)
#: The ICEX20 timefronts (one-way travel times, s).
ICEX20_TIMEFRONTS_S = (0.6, 1.3, 2.0, 3.0, 4.0, 5.0)

ProgressCallback = Callable[[int, int], None]
Cancel = Callable[[], bool] | threading.Event


@dataclass(frozen=True)
class RankConfig:
    """Every knob of the ranking (defaults: the ICEX20 TDA). Angles are degrees from horizontal, positive down."""

    source_depth_m: float = 30.0
    launch_angles_deg: tuple[float, ...] = ICEX20_LAUNCH_ANGLES_DEG
    timefronts_s: tuple[float, ...] = ICEX20_TIMEFRONTS_S
    bottom_depth_m: float = icex20.BOTTOM_DEPTH_M  # flat bottom of the published runs
    grid_step_m: float = 1.0  # the profile grid handed to the tracer (0, 1, ..., bottom)
    march_step_m: float = 1.0  # arc-length step of the Euler tracer
    # The Euler march runs round(step_budget * c(zs) * max(timefronts) / march_step) points (10806 for cast 2).
    step_budget: float = 1.5
    prefilter: bool = True  # trace only subsets whose env error is at or below the mean
    tracer: Literal["auto", "euler", "exact"] = "auto"  # auto: euler for thesis mode, exact for full mode
    chunk: int = 8  # profiles per kernel call between progress reports and cancellation checks

    def validate(self) -> None:
        if not self.bottom_depth_m > 0 or not self.grid_step_m > 0 or not self.march_step_m > 0:
            raise RankConfigError("bottom depth, grid step and march step must be positive")
        ratio = self.bottom_depth_m / self.grid_step_m
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 3:
            raise RankConfigError(f"the bottom ({self.bottom_depth_m:g} m) must be a whole number (>= 3) of grid steps ({self.grid_step_m:g} m)")
        if not 0 < self.source_depth_m < self.bottom_depth_m:
            raise RankConfigError(f"source depth {self.source_depth_m:g} m is outside the water column (0, {self.bottom_depth_m:g}) m")
        angles = np.asarray(self.launch_angles_deg, dtype=float)
        if angles.size < 2 or not np.all(np.isfinite(angles)) or np.any(np.abs(angles) >= 89.9):
            raise RankConfigError(f"need at least 2 launch angles within (-89.9, 89.9) deg, got {self.launch_angles_deg}")
        times = np.asarray(self.timefronts_s, dtype=float)
        if times.size < 1 or not np.all(np.isfinite(times)) or np.any(times <= 0) or np.any(np.diff(times) <= 0):
            raise RankConfigError(f"timefronts must be positive and increasing, got {self.timefronts_s}")
        if not self.step_budget >= 1.0:
            raise RankConfigError(f"step_budget must be at least 1 (rays must outlast the last timefront), got {self.step_budget}")
        if self.tracer not in ("auto", "euler", "exact"):
            raise RankConfigError(f"tracer must be auto, euler or exact, got {self.tracer!r}")
        if self.chunk < 1:
            raise RankConfigError(f"chunk must be at least 1, got {self.chunk}")

    def tracer_for(self, mode: Mode) -> str:
        if self.tracer != "auto":
            return self.tracer
        return "euler" if mode == "thesis" else "exact"


# --------------------------------------------------------------------------------------------- fitting


def enumerate_subsets(num_eofs: int) -> list[tuple[int, ...]]:
    """All non-empty subsets of 1..K in combo order (size, then lexicographic): element i is combo i + 1."""
    return [s for size in range(1, num_eofs + 1) for s in itertools.combinations(range(1, num_eofs + 1), size)]


@dataclass(frozen=True, eq=False)
class SubsetFits:
    """Least-squares fits of every EOF subset to one gridded cast (arrays indexed by combo - 1)."""

    subsets: tuple[tuple[int, ...], ...]  # 1-based EOF numbers
    weights: np.ndarray  # (n, K), zeros for unused EOFs
    estimates_mps: np.ndarray  # (n, num_depth): c_hat on the EOF depths
    depth_error_mps: np.ndarray  # (n, num_covered): c_hat - c_cast on the covered EOF depths
    env_mae_mps: np.ndarray  # (n,)
    env_std_mps: np.ndarray  # (n,): sample std of |c_hat - c_cast|
    covered: np.ndarray  # mask over the EOF depths

    def __len__(self) -> int:
        return len(self.subsets)


def fit_subsets(gridded: GriddedCast, eof_set) -> SubsetFits:
    """Fit every subset of `eof_set`'s EOFs to `gridded` (regridded onto the set's depths if needed)."""
    gridded = _on_depths(gridded, eof_set)
    gridded.require_fittable(eof_set.num_eofs)
    covered = gridded.covered
    basis = eof_set.eofs.T  # (num_depth, K)
    target = gridded.grid_c_mps[covered] - eof_set.baseval_mps[covered]
    subsets = enumerate_subsets(eof_set.num_eofs)
    weights = np.zeros((len(subsets), eof_set.num_eofs))
    for n, subset in enumerate(subsets):
        columns = [e - 1 for e in subset]
        weights[n, columns] = np.linalg.lstsq(basis[covered][:, columns], target, rcond=None)[0]
    estimates = eof_set.baseval_mps[None, :] + weights @ eof_set.eofs
    error = estimates[:, covered] - gridded.grid_c_mps[covered][None, :]
    absolute = np.abs(error)
    std = absolute.std(axis=1, ddof=1) if absolute.shape[1] > 1 else np.full(len(subsets), np.nan)
    return SubsetFits(tuple(subsets), weights, estimates, error, absolute.mean(axis=1), std, covered)


def _on_depths(gridded: GriddedCast, eof_set) -> GriddedCast:
    same = gridded.eof_depth_m.shape == eof_set.depth_m.shape and np.array_equal(gridded.eof_depth_m, eof_set.depth_m)
    return gridded if same else gridded.regrid(eof_set.depth_m)


def pinned_reference(gridded: GriddedCast, eof_set, grid_depth_m: np.ndarray) -> np.ndarray:
    """The cast's 1 m bins to the deepest covered EOF depth, then baseval + offset below; linear onto the grid."""
    gridded = _on_depths(gridded, eof_set)
    depth = eof_set.depth_m
    i_star = int(np.flatnonzero(depth <= gridded.max_bin_m)[-1])
    z_star = float(depth[i_star])
    upto = gridded.bin_depth_m <= z_star
    c_star = float(np.interp(z_star, gridded.bin_depth_m, gridded.bin_c_mps))
    offset = c_star - float(eof_set.baseval_mps[i_star])
    z = np.concatenate([gridded.bin_depth_m[upto], depth[i_star + 1:]])
    c = np.concatenate([gridded.bin_c_mps[upto], eof_set.baseval_mps[i_star + 1:] + offset])
    if z[-1] < grid_depth_m[-1]:  # an EOF set shallower than the bottom: continue its last gradient
        slope = (c[-1] - c[-2]) / (z[-1] - z[-2])
        z = np.append(z, grid_depth_m[-1])
        c = np.append(c, c[-1] + slope * (grid_depth_m[-1] - z[-2]))
    return np.interp(grid_depth_m, z, c)


def _estimates_on_grid(estimates: np.ndarray, eof_depth: np.ndarray, grid_depth_m: np.ndarray) -> np.ndarray:
    out = np.empty((estimates.shape[0], grid_depth_m.size))
    for i, row in enumerate(estimates):
        out[i] = np.interp(grid_depth_m, eof_depth, row)
        below = grid_depth_m > eof_depth[-1]
        if np.any(below):  # continue the last gradient (the VO profile's documented extension)
            slope = (row[-1] - row[-2]) / (eof_depth[-1] - eof_depth[-2])
            out[i, below] = row[-1] + slope * (grid_depth_m[below] - eof_depth[-1])
    return out


# --------------------------------------------------------------------------------------------- results


@dataclass(frozen=True)
class TimefrontShift:
    """Ray shifts of one subset at one travel time, over the fan (m)."""

    time_s: float
    mean_m: float  # mean |shift| over the rays
    spread_m: float  # sample std (N - 1) of |shift| over the rays
    range_spread_m: float  # sample std of the range component alone (the along-path ranging error)


@dataclass(frozen=True)
class RankRow:
    """One ranked subset. `eofs` are 1-based; `weights` has K entries, 0 for unused EOFs (m/s)."""

    rank: int
    eofs: tuple[int, ...]
    combo: int
    env_mae_mps: float
    env_std_mps: float
    ray_error_m: float
    ray_spread_m: float
    weights: tuple[float, ...]
    penalty: float
    per_timefront: tuple[TimefrontShift, ...]

    def subset_label(self, num_eofs: int | None = None) -> str:
        """'1 2 - 4 - 6 7' (a slot per EOF)."""
        k = num_eofs or len(self.weights)
        return " ".join(str(e) if e in self.eofs else "-" for e in range(1, k + 1))

    def to_json(self) -> dict:
        return {
            "rank": self.rank,
            "eofs": list(self.eofs),
            "combo": self.combo,
            "env_mae_mps": self.env_mae_mps,
            "ray_error_m": self.ray_error_m,
            "ray_spread_m": self.ray_spread_m,
            "weights": list(self.weights),
            "penalty": self.penalty,
        }


@dataclass(frozen=True, eq=False)
class Ranking:
    """A ranking and everything needed to inspect and plot it."""

    mode: str
    config: RankConfig
    tracer: str
    gridded: GriddedCast
    eof_set: object  # onboard.acoustics.vofile.EofSet
    fits: SubsetFits
    env_threshold_mps: float
    passed: np.ndarray  # combo - 1 of the subsets that passed the pre-filter
    traced: np.ndarray  # combo - 1 of the subsets that traced (the z-score population), in combo order
    dropped: tuple[int, ...]  # combos that passed the pre-filter but failed to trace
    rows: tuple[RankRow, ...]
    grid_depth_m: np.ndarray  # the tracer's profile grid
    reference_c_mps: np.ndarray  # the pinned cast on that grid
    reference_r_m: np.ndarray  # (rays, times)
    reference_z_m: np.ndarray
    shift_r_m: np.ndarray  # (len(traced), rays, times): candidate minus reference
    shift_z_m: np.ndarray
    num_steps: int  # Euler march length (also reported for the exact tracer)
    elapsed_s: float = 0.0
    # combo -> the acoustic core's reason for a subset the exact tracer refused (the Euler tracer's drops have none)
    drop_reasons: dict = field(default_factory=dict)
    _by_combo: dict = field(default_factory=dict, repr=False)

    def __len__(self) -> int:
        return len(self.rows)

    def row(self, rank: int) -> RankRow:
        if not 1 <= rank <= len(self.rows):
            raise IndexError(f"rank {rank} is out of range 1..{len(self.rows)}")
        return self.rows[rank - 1]

    def row_for_combo(self, combo: int) -> RankRow | None:
        """The ranked row of a combo index, or None if that subset was filtered out or dropped."""
        if not self._by_combo:
            self._by_combo.update({r.combo: r for r in self.rows})
        return self._by_combo.get(combo)

    def to_json_rows(self) -> list[dict]:
        return [row.to_json() for row in self.rows]

    def candidate_c_mps(self, combo: int) -> np.ndarray:
        """The estimate of a combo on the tracer grid."""
        return _estimates_on_grid(self.fits.estimates_mps[combo - 1 : combo], self.eof_set.depth_m, self.grid_depth_m)[0]

    def paths(self, combo: int | None = None) -> np.ndarray:
        """Ray paths (rays, points, 3: range, depth, time; NaN past the last timefront) of a combo or the cast."""
        c = self.reference_c_mps if combo is None else self.candidate_c_mps(combo)
        cfg = self.config
        t_max = float(cfg.timefronts_s[-1])
        if self.tracer == "euler":
            tables = tracing.spline_tables(c[None, :], cfg.grid_step_m)
            out = tracing.euler_paths(tables, 0, cfg.source_depth_m, cfg.launch_angles_deg, cfg.march_step_m,
                                      self.num_steps, cfg.bottom_depth_m)
            out[out[:, :, 2] > t_max] = np.nan
            return out
        return tracing.exact_paths(c, cfg.grid_step_m, cfg.source_depth_m, cfg.launch_angles_deg, t_max, cfg.bottom_depth_m)

    def table_text(self, limit: int | None = 20) -> str:
        """The ranking as a fixed-width table that fits 80 columns."""
        k = self.eof_set.num_eofs
        subset_width = max(len("EOFs"), 2 * k - 1)
        lines = [f"{'rank':>4}  {'EOFs':<{subset_width}}  {'combo':>5}  {'env MAE':>8}  {'ray err':>8}  {'spread':>7}  {'penalty':>8}",
                 f"{'':>4}  {'':<{subset_width}}  {'':>5}  {'(m/s)':>8}  {'(m)':>8}  {'(m)':>7}  {'':>8}"]
        for row in self.rows[: limit if limit else None]:
            lines.append(f"{row.rank:>4}  {row.subset_label(k):<{subset_width}}  {row.combo:>5}  {row.env_mae_mps:>8.3f}  "
                         f"{row.ray_error_m:>8.2f}  {row.ray_spread_m:>7.2f}  {row.penalty:>8.3f}")
        return "\n".join(lines)

    def summary(self) -> str:
        """One paragraph on what was ranked and how."""
        text = f"{self.gridded.cast.label()} vs {self.eof_set.name}: {len(self.fits)} subsets, "
        if self.config.prefilter:
            text += f"{self.passed.size} passed the environmental filter (MAE <= {self.env_threshold_mps:.3f} m/s)"
        else:
            text += "no environmental filter"
        text += f", {self.traced.size} ranked; mode {self.mode}, {self.tracer} tracer, {len(self.config.launch_angles_deg)} rays"
        text += f", timefronts {', '.join(f'{t:g}' for t in self.config.timefronts_s)} s"
        if self.dropped:
            text += f"; dropped (ray errors): combos {', '.join(map(str, self.dropped))}"
        return text + f"; {self.elapsed_s:.2f} s."


# --------------------------------------------------------------------------------------------- ranking


def _zscore(x: np.ndarray) -> np.ndarray:
    if x.size < 2:
        return np.zeros_like(x)
    std = x.std(ddof=1)
    return (x - x.mean()) / std if std > 0 else np.zeros_like(x)


def _cancelled(cancel) -> bool:
    if cancel is None:
        return False
    is_set = getattr(cancel, "is_set", None)
    return bool(is_set() if is_set is not None else cancel())


def rank(gridded_cast: GriddedCast, eof_set, mode: Mode = "full", config: RankConfig | None = None,
         progress: ProgressCallback | None = None, cancel: Cancel | None = None) -> Ranking:
    """Rank every EOF subset of `eof_set` for `gridded_cast` (see the module docstring).

    `progress(done, total)` is called after each batch of ray traces (the cast itself first); `cancel` is a
    callable returning True, or a `threading.Event`, checked between batches: the ranking then raises
    `RankingCancelled`. Raises `TooFewDepthsError` for a cast that cannot be fitted, `RayTraceError` when the
    cast's own rays fail.
    """
    started = time.perf_counter()
    config = config or RankConfig()
    if mode not in MODES:
        raise RankConfigError(f"mode must be one of {MODES}, got {mode!r}")
    config.validate()
    tracer = config.tracer_for(mode)
    gridded = _on_depths(gridded_cast, eof_set)
    fits = fit_subsets(gridded, eof_set)
    threshold = float(np.mean(fits.env_mae_mps))
    passed = np.flatnonzero(fits.env_mae_mps <= threshold) if config.prefilter else np.arange(len(fits))

    grid = np.arange(int(round(config.bottom_depth_m / config.grid_step_m)) + 1) * config.grid_step_m
    reference = pinned_reference(gridded, eof_set, grid)
    candidates = _estimates_on_grid(fits.estimates_mps[passed], eof_set.depth_m, grid)
    c_source = float(np.interp(config.source_depth_m, grid, reference))
    num_steps = int(round(config.step_budget * c_source * config.timefronts_s[-1] / config.march_step_m))

    profiles = np.vstack([reference[None, :], candidates])
    total = profiles.shape[0]
    r = np.empty((total, len(config.launch_angles_deg), len(config.timefronts_s)))
    z = np.empty_like(r)
    ok = np.zeros(total, dtype=bool)
    tables = tracing.spline_tables(profiles, config.grid_step_m) if tracer == "euler" else None
    problems: dict[int, str] = {}  # profile index -> why the exact tracer refused it
    done = 0
    while done < total:
        if _cancelled(cancel):
            raise RankingCancelled(done, total)
        stop = 1 if done == 0 else min(total, done + config.chunk)
        if tables is not None:
            part = tracing.SplineTables(tables.c[done:stop], tables.cz[done:stop], tables.z0_m, tables.dz_m)
            r[done:stop], z[done:stop], ok[done:stop] = tracing.euler_timefronts(
                part, config.source_depth_m, config.launch_angles_deg, config.timefronts_s, config.march_step_m,
                num_steps, config.bottom_depth_m)
        else:
            chunk_problems: dict[int, str] = {}
            r[done:stop], z[done:stop], ok[done:stop] = tracing.exact_timefronts(
                profiles[done:stop], config.grid_step_m, config.source_depth_m, config.launch_angles_deg,
                config.timefronts_s, config.bottom_depth_m, chunk_problems)
            problems.update({done + i: text for i, text in chunk_problems.items()})
        done = stop
        if progress is not None:
            progress(done, total)
    ok &= np.all(np.isfinite(r), axis=(1, 2)) & np.all(np.isfinite(z), axis=(1, 2))
    if not ok[0]:
        why = problems.get(0) or f"a complex reflection angle or a ray short of {config.timefronts_s[-1]:g} s"
        raise RayTraceError(f"the rays of {gridded.cast.label()} itself cannot be traced with the {tracer} tracer "
                            f"({why}); nothing to rank against")
    good = ok[1:]
    traced = passed[good]
    dropped = tuple(int(c) + 1 for c in passed[~good])
    drop_reasons = {int(passed[i - 1]) + 1: text for i, text in problems.items() if i > 0}
    shift_r = r[1:][good] - r[0][None]
    shift_z = z[1:][good] - z[0][None]
    distance = np.hypot(shift_r, shift_z)  # (n, rays, times)
    per_mean = distance.mean(axis=1)  # (n, times)
    per_std = distance.std(axis=1, ddof=1)
    per_range_std = shift_r.std(axis=1, ddof=1)
    if mode == "thesis":
        ray_error, ray_spread = per_mean[:, -1], per_std[:, -1]
    else:
        ray_error, ray_spread = per_mean.mean(axis=1), per_std.mean(axis=1)
    env = fits.env_mae_mps[traced]
    penalty = _zscore(env) + _zscore(ray_error) + _zscore(ray_spread)
    order = np.argsort(penalty, kind="stable")
    rows = []
    for position, i in enumerate(order, start=1):
        combo = int(traced[i])
        rows.append(RankRow(
            rank=position,
            eofs=fits.subsets[combo],
            combo=combo + 1,
            env_mae_mps=float(env[i]),
            env_std_mps=float(fits.env_std_mps[combo]),
            ray_error_m=float(ray_error[i]),
            ray_spread_m=float(ray_spread[i]),
            weights=tuple(float(w) for w in fits.weights[combo]),
            penalty=float(penalty[i]),
            per_timefront=tuple(TimefrontShift(float(t), float(per_mean[i, k]), float(per_std[i, k]), float(per_range_std[i, k]))
                                for k, t in enumerate(config.timefronts_s)),
        ))
    return Ranking(
        mode=mode, config=config, tracer=tracer, gridded=gridded, eof_set=eof_set, fits=fits,
        env_threshold_mps=threshold, passed=passed, traced=traced, dropped=dropped, rows=tuple(rows),
        grid_depth_m=grid, reference_c_mps=reference, reference_r_m=r[0], reference_z_m=z[0],
        shift_r_m=shift_r, shift_z_m=shift_z, num_steps=num_steps, elapsed_s=time.perf_counter() - started,
        drop_reasons=drop_reasons,
    )
