"""What `show N` prints: weights against their training KDEs, a terminal sketch, ranging error per timefront.

- `weight_percentiles(eof_set, weights, eofs)`: where each weight sits in its EOF's training KDE (the CDF is
  the trapezoid integral of the stored density, normalised to 1). A weight in the outer `tail_percent` on
  either side, or outside the KDE grid altogether, gets a warning: such a profile is atypical of the training
  set and the thesis treats it as a warning sign.
- `sketch_profile(...)`: cast vs estimate as text, depth down the rows, at most 80 columns.
- `nominal_ranging_error(ranking, rank)`: the ray-shift spread at each timefront, read as a nominal ranging
  error (m and % of the nominal range c(zs) t), as the thesis reads its relative ray-shift figure.
- `show_text(ranking, rank, page=None)`: all of the above as one block, or one page of it ("weights": the
  numbers, "sketch": the picture), each of which fits an 80 x 24 terminal with the console's prompt and toolbar.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .ingest import GriddedCast

__all__ = [
    "WeightPercentile",
    "RangingErrorRow",
    "weight_percentiles",
    "sketch_profile",
    "nominal_ranging_error",
    "show_text",
    "SHOW_PAGES",
    "TAIL_PERCENT",
]

#: A weight below this percentile or above 100 minus it is flagged.
TAIL_PERCENT = 2.5


@dataclass(frozen=True)
class WeightPercentile:
    """One EOF weight of a ranked subset, with where it falls in the training set's KDE (a warning when it is in
    a tail)."""

    eof: int  # 1-based
    weight: float  # m/s
    used: bool  # False: the subset leaves this EOF out (weight 0)
    percentile: float  # 0..100 in the training KDE
    warning: str | None

    def text(self) -> str:
        if not self.used:
            return f"w{self.eof} = {self.weight:8.3f}   (not in the subset)"
        mark = f"  ! {self.warning}" if self.warning else ""
        return f"w{self.eof} = {self.weight:8.3f}   percentile {self.percentile:5.1f}{mark}"


def weight_percentiles(eof_set, weights, eofs=None, tail_percent: float = TAIL_PERCENT) -> list[WeightPercentile]:
    """Percentile of each weight in its EOF's training KDE; `eofs` (1-based) are the ones in use (default all)."""
    w = np.asarray(weights, dtype=np.float64)
    used = set(range(1, w.size + 1)) if eofs is None else set(eofs)
    out = []
    for k in range(w.size):
        x = eof_set.kde_weight_mps[k]
        f = eof_set.kde_density[k]
        cdf = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(x))])
        cdf = cdf / cdf[-1] if cdf[-1] > 0 else np.linspace(0.0, 1.0, x.size)
        value = float(w[k])
        percentile = 100.0 * float(np.interp(value, x, cdf))
        warning = None
        if (k + 1) in used:
            if value < x[0] or value > x[-1]:
                warning = f"outside the training KDE ({x[0]:.1f} to {x[-1]:.1f})"
            elif percentile < tail_percent or percentile > 100.0 - tail_percent:
                warning = f"{'lower' if percentile < 50 else 'upper'} {tail_percent:g} % tail of the training set"
        out.append(WeightPercentile(k + 1, value, (k + 1) in used, percentile, warning))
    return out


@dataclass(frozen=True)
class RangingErrorRow:
    """One timefront of `nominal_ranging_error`: the ranked subset's ray-shift spread read as a ranging error."""

    time_s: float
    nominal_range_m: float  # c(source depth) x travel time
    spread_m: float  # std of the ray shift over the fan at this travel time
    range_spread_m: float  # std of its range component
    percent: float  # spread as % of the nominal range

    def text(self) -> str:
        return (f"t = {self.time_s:4.1f} s  ~{self.nominal_range_m / 1000:5.2f} km   +/- {self.spread_m:6.2f} m "
                f"({self.percent:4.2f} %)   range part +/- {self.range_spread_m:5.2f} m")


def nominal_ranging_error(ranking, rank: int) -> list[RangingErrorRow]:
    """The ray-shift spread of a ranked subset at each timefront, read as a nominal ranging error."""
    row = ranking.row(rank)
    c_source = float(np.interp(ranking.config.source_depth_m, ranking.grid_depth_m, ranking.reference_c_mps))
    out = []
    for tf in row.per_timefront:
        nominal = c_source * tf.time_s
        out.append(RangingErrorRow(tf.time_s, nominal, tf.spread_m, tf.range_spread_m, 100.0 * tf.spread_m / nominal))
    return out


def sketch_profile(gridded: GriddedCast, eof_set, weights, width: int = 80, height: int = 16,
                   label: str = "estimate") -> str:
    """Cast ('o', mean of the 1 m bins in each row's depth band) vs estimate ('*'); '@' where they share a cell.

    Rows are depth bands from the surface to the deepest bin; the right column is estimate minus cast (m/s).
    """
    width = max(40, int(width))
    height = max(4, int(height))
    plot_w = width - 17  # "300 m |" + plot + "| -0.12" fits `width`
    z_max = gridded.max_bin_m
    edges = np.linspace(0.0, z_max + 1.0, height + 1)
    estimate = eof_set.speeds_at_levels(np.asarray(weights, dtype=np.float64))
    rows = []
    for top, bottom in zip(edges[:-1], edges[1:]):
        inside = (gridded.bin_depth_m >= top) & (gridded.bin_depth_m < bottom)
        if not np.any(inside):
            inside = np.abs(gridded.bin_depth_m - 0.5 * (top + bottom)) == np.min(np.abs(gridded.bin_depth_m - 0.5 * (top + bottom)))
        cast_c = float(gridded.bin_c_mps[inside].mean())
        est_c = float(np.interp(gridded.bin_depth_m[inside], eof_set.depth_m, estimate).mean())
        rows.append((top, cast_c, est_c))
    values = np.array([[c, e] for _, c, e in rows])
    lo, hi = float(values.min()), float(values.max())
    pad = max(0.05 * (hi - lo), 0.05)
    lo, hi = lo - pad, hi + pad

    def column(c: float) -> int:
        return int(round((c - lo) / (hi - lo) * (plot_w - 1)))

    lines = [f"{'':7}{lo:<10.1f}{'c (m/s)':^{plot_w - 20}}{hi:>10.1f} {'est-cast':>8}"]
    lines.append(f"{'':6} +{'-' * plot_w}+")
    for top, cast_c, est_c in rows:
        cells = [" "] * plot_w
        i_cast, i_est = column(cast_c), column(est_c)
        cells[i_cast] = "o"
        cells[i_est] = "@" if i_est == i_cast else "*"
        lines.append(f"{top:4.0f} m |{''.join(cells)}| {est_c - cast_c:+6.2f}")
    lines.append(f"{'':6} +{'-' * plot_w}+")
    legend = f"o cast (1 m bins)   * {label}   @ both"
    lines.append(f"{'':7}{legend[: width - 7]}")
    return "\n".join(line[:width] for line in lines)


SHOW_PAGES = ("weights", "sketch")


def show_text(ranking, rank: int, width: int = 80, page: str | None = None) -> str:
    """The `show N` block for a ranked row: page "weights" (penalties, weights against the KDE, ranging error),
    page "sketch" (cast vs estimate), or both (None). One page fits an 80 x 24 terminal with the prompt."""
    if page not in (None, *SHOW_PAGES):
        raise ValueError(f"page must be one of {SHOW_PAGES}, got {page!r}")
    row = ranking.row(rank)
    k = ranking.eof_set.num_eofs
    title = f"rank {row.rank}: EOFs {row.subset_label(k)} (combo {row.combo}), penalty {row.penalty:.3f} [{ranking.mode}]"
    lines = [title]
    if page in (None, "weights"):
        lines += [
            f"  env MAE {row.env_mae_mps:.3f} m/s (std {row.env_std_mps:.3f})   ray error {row.ray_error_m:.2f} m"
            f"   spread {row.ray_spread_m:.2f} m",
            "weights (m/s) and where they sit in the training KDE:",
        ]
        lines += ["  " + p.text() for p in weight_percentiles(ranking.eof_set, row.weights, row.eofs)]
        lines.append("nominal ranging error (ray-shift spread) per timefront:")
        lines += ["  " + e.text() for e in nominal_ranging_error(ranking, rank)]
    if page in (None, "sketch"):
        lines += sketch_profile(ranking.gridded, ranking.eof_set, row.weights, width=width, height=15,
                                label=f"rank {row.rank}").splitlines()
    return "\n".join(line[:width] for line in lines)
