"""The five TDA figures (thesis-algorithms.md §2.9) and the EOF-set choice figure, as PNG files.

matplotlib is imported only inside these functions and drawn through its Agg canvas directly (no pyplot, no
global backend switch), so the console can plot from a worker thread. Colours are the Okabe-Ito palette,
distinguishable with red-green colour blindness: the cast in reddish purple (RBR) or vermillion (XCTD) as
the original's purple and orange, the chosen rank in blue, everything else in greys.

What each figure must say for an operator to trust it (issue 18): axes are fitted to what is drawn
(`topside.figure_text.padded_limits`), so an Arctic cast near 1440 m/s and a temperate one near 1500 m/s both
show whole; every quantity carries its unit (the EOF weights are m/s); every title names the cast and its time
in UTC (the logs' zone) with the local clock beside it; every mark has a legend entry (an artist repeating an
entry is labelled ``"_" + label``, which matplotlib leaves out); ray shifts are in metres, as the ranging error
they stand for.

Files: ``<stem>-rank<N>-<name>.png`` (``<stem>-<name>.png`` without a chosen rank), with <stem> ``cast<N>``
and <name> one of `FIGURE_NAMES`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..figure_text import padded_limits, utc_label

__all__ = ["FIGURE_NAMES", "plot_tda", "tda_figures", "plot_choose_set", "cast_name", "CHOSEN_COLOUR", "INSTRUMENT_COLOURS"]

FIGURE_NAMES = ("all-combinations", "kde", "env-error", "ray-shift-on-raytrace", "ray-shift")
CHOSEN_COLOUR = "#0072B2"  # Okabe-Ito blue
INSTRUMENT_COLOURS = {"RBR": "#CC79A7", "XCTD": "#D55E00"}  # reddish purple, vermillion
_OTHER_CAST_COLOUR = "#009E73"  # bluish green, for any other instrument
_GREY = "#9a9a9a"
_DPI = 110


def _figure(width_in: float, height_in: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width_in, height_in), dpi=_DPI)
    FigureCanvasAgg(figure)
    return figure


def _save(figure, path: Path) -> Path:
    figure.savefig(path, dpi=_DPI)
    return path


def _stem(ranking) -> str:
    cast = ranking.gridded.cast
    return f"cast{cast.number}" if cast.number is not None else "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in cast.id)


def cast_name(cast) -> str:
    """'cast 2' for a numbered cast, else the cast's id (its file name): what the operator typed or loaded."""
    return f"cast {cast.number}" if cast.number is not None else cast.id


def _title(ranking, width: int = 120) -> str:
    """'CTD cast 2 (RBR), 2020-03-09 14:05 UTC (06:05 AKDT local)': which cast, and when, in the logs' zone.

    Wrapped at `width` characters so that a long file name or zone still fits a narrow figure.
    """
    import textwrap

    cast = ranking.gridded.cast
    return textwrap.fill(f"CTD {cast_name(cast)} ({cast.source}), {utc_label(cast.time)}", width)


def _same(label: str) -> str:
    """The label of a further artist of an entry already in the legend (matplotlib leaves '_' labels out)."""
    return "_" + label


def _legend(target, *args, **kwargs):
    """`target.legend(...)` with opaque keys: a faint line drawn 127 times over is still a faint key drawn once."""
    legend = target.legend(*args, **kwargs)
    for handle in legend.legend_handles:
        handle.set_alpha(1.0)
    return legend


def plot_tda(ranking, n: int | None, out_dir: str | Path) -> list[Path]:
    """Write the five TDA figures for `ranking`, highlighting rank `n` (None: no rank chosen). Returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    row = ranking.row(n) if n is not None else None
    prefix = f"{_stem(ranking)}-rank{n}-" if row is not None else f"{_stem(ranking)}-"
    paths = []
    for name, figure in zip(FIGURE_NAMES, tda_figures(ranking, row)):
        paths.append(_save(figure, out / f"{prefix}{name}.png"))
    return paths


def tda_figures(ranking, row=None) -> list:
    """The five figures (matplotlib `Figure`s, in `FIGURE_NAMES` order) for `ranking`, rank `row` highlighted."""
    cast_colour = INSTRUMENT_COLOURS.get(ranking.gridded.cast.source, _OTHER_CAST_COLOUR)
    makers = (_all_combinations, _kde, _env_error, _ray_shift_on_raytrace, _ray_shift)
    return [make(ranking, row, cast_colour) for make in makers]


def _values_in_window(curves: np.ndarray, depth_m: np.ndarray, bottom_m: float) -> np.ndarray:
    """Every value the piecewise-linear curves (rows over `depth_m`) take between 0 and `bottom_m` m.

    The extremes of a polyline over a depth window are at its vertices inside the window or where it crosses the
    window's edge, so the axis built from these shows every drawn segment whole.
    """
    curves = np.atleast_2d(np.asarray(curves, dtype=np.float64))
    inside = curves[:, depth_m <= bottom_m]
    edge = np.array([np.interp(bottom_m, depth_m, c) for c in curves]) if depth_m[-1] > bottom_m else np.empty(0)
    return np.concatenate([inside.ravel(), edge])


def _all_combinations(ranking, row, cast_colour):
    g, eof = ranking.gridded, ranking.eof_set
    figure = _figure(6.0, 8.0)
    ax = figure.add_subplot(1, 1, 1)
    bottom_m = max(g.max_bin_m, 1.0) * 1.04
    combinations = f"all EOF combinations, N={len(ranking.fits)}"
    for i, estimate in enumerate(ranking.fits.estimates_mps):
        ax.plot(estimate, eof.depth_m, color=(0.55, 0.55, 0.55, 0.12), lw=1.0, label=_same(combinations) if i else combinations)
    ax.plot(g.bin_c_mps, g.bin_depth_m, "-", color=cast_colour, lw=1.0, label="CTD, 1 m bins")
    ax.plot(g.grid_c_mps, g.eof_depth_m, "o", color=cast_colour, ms=6, label="CTD on the EOF depths")
    shown = [_values_in_window(ranking.fits.estimates_mps, eof.depth_m, bottom_m), g.bin_c_mps,
             g.grid_c_mps[g.eof_depth_m <= bottom_m]]
    if row is not None:
        chosen = eof.speeds_at_levels(row.weights)
        ax.plot(chosen, eof.depth_m, "-", color=CHOSEN_COLOUR, lw=2.2,
                label=f"rank {row.rank}: EOFs {' '.join(map(str, row.eofs))}")
        shown.append(_values_in_window(chosen, eof.depth_m, bottom_m))
        weights = "\n".join(f"w{k + 1} = {w:8.3f} m/s" for k, w in enumerate(row.weights))
        ax.text(0.97, 0.35, f"rank {row.rank} weights\n{weights}", transform=ax.transAxes, ha="right", va="top",
                family="monospace", fontsize=9, color=CHOSEN_COLOUR,
                bbox=dict(facecolor="white", edgecolor=CHOSEN_COLOUR, alpha=0.9))
    ax.set_ylim(bottom_m, 0)
    ax.set_xlim(*padded_limits(*shown, min_span=2.0))
    ax.set_xlabel("sound speed c (m/s)")
    ax.set_ylabel("depth (m)")
    ax.grid(True, alpha=0.4)
    ax.set_title(f"EOF fits to the cast\n{_title(ranking, 60)}", fontsize=11)
    _legend(ax, loc="lower left", fontsize=8)
    figure.tight_layout()
    return figure


def _kde(ranking, row, cast_colour):
    from .inspection import weight_percentiles

    eof = ranking.eof_set
    k = eof.num_eofs
    figure = _figure(min(2.0 * k, 16.0), 3.9)
    weights = ranking.fits.weights
    percentiles = weight_percentiles(eof, row.weights, row.eofs) if row is not None else None
    labels = {"zero": "w = 0 (the EOF set's mean profile)", "found": "weights of the fitted subsets",
              "kde": "training-set KDE of the weight", "chosen": f"rank {row.rank} weight" if row is not None else ""}
    for e in range(k):
        ax = figure.add_subplot(1, k, e + 1)
        first = e == 0
        ax.axvline(0.0, ls="--", color=cast_colour, lw=1.5, label=labels["zero"] if first else _same(labels["zero"]))
        found = np.unique(np.round(weights[:, e], 2))
        for j, w in enumerate(found):
            ax.axvline(w, color=cast_colour, alpha=0.18, lw=0.8,
                       label=labels["found"] if first and not j else _same(labels["found"]))
        x, f = eof.kde_weight_mps[e], eof.kde_density[e]
        ax.plot(x, f / f.max(), color="black", lw=1.3, label=labels["kde"] if first else _same(labels["kde"]))
        shown = [x, found, 0.0]
        if row is not None:
            ax.axvline(row.weights[e], color=CHOSEN_COLOUR, lw=2.4, label=labels["chosen"] if first else _same(labels["chosen"]))
            shown.append(row.weights[e])
            p = percentiles[e]
            note = f"{p.percentile:.0f} %" if p.used else "unused"
            ax.set_title(note + (" !" if p.warning else ""), fontsize=9, color="#D55E00" if p.warning else CHOSEN_COLOUR)
        ax.set_xlim(*padded_limits(*shown, min_span=1.0))
        ax.set_ylim(0, 1.05)
        ax.set_xlabel(f"w{e + 1} (m/s)")
        ax.grid(True, alpha=0.4)
        if e:
            ax.set_yticklabels([])
        else:
            ax.set_ylabel("KDE / its maximum (dimensionless)", fontsize=8)
        ax.tick_params(labelsize=8)
    handles, names = figure.axes[0].get_legend_handles_labels()
    _legend(figure, handles, names, loc="lower center", ncol=len(names), fontsize=8, frameon=False)
    figure.suptitle(f"Weights against the training set ({eof.name})"
                    + (f"; rank {row.rank} in blue, its percentile above each panel" if row is not None else "")
                    + f"\n{_title(ranking)}", fontsize=10)
    figure.tight_layout(rect=(0, 0.1, 1, 1))
    return figure


def _env_error(ranking, row, cast_colour):
    g, fits = ranking.gridded, ranking.fits
    depth = g.eof_depth_m[fits.covered]
    passed = np.zeros(len(fits), dtype=bool)
    passed[ranking.passed] = True
    figure = _figure(6.0, 8.0)
    ax = figure.add_subplot(1, 1, 1)
    kept = f"passed the filter (MAE <= {ranking.env_threshold_mps:.2f} m/s)"
    for j, i in enumerate(np.flatnonzero(~passed)):
        ax.plot(fits.depth_error_mps[i], depth, color=(0.6, 0.6, 0.6, 0.2), lw=0.8, label=_same("filtered out") if j else "filtered out")
    for j, i in enumerate(np.flatnonzero(passed)):
        ax.plot(fits.depth_error_mps[i], depth, color=cast_colour, alpha=0.25, lw=0.8, label=_same(kept) if j else kept)
    ax.scatter(np.zeros(depth.size), depth, s=22, color=cast_colour, zorder=3, label="CTD at the covered EOF depths (zero error)")
    if row is not None:
        ax.plot(fits.depth_error_mps[row.combo - 1], depth, "-o", color=CHOSEN_COLOUR, lw=2, ms=4,
                label=f"rank {row.rank} (MAE {row.env_mae_mps:.3f} m/s)", zorder=4)
    bottom_m = max(g.max_bin_m, float(depth.max()) if depth.size else 0.0, 1.0) * 1.04
    ax.set_ylim(bottom_m, 0)
    ax.set_xlim(*padded_limits(fits.depth_error_mps, include=0.0, min_span=0.5))
    ax.set_xlabel("estimate minus cast, delta c (m/s)")
    ax.set_ylabel("CTD depth (m)")
    ax.grid(True, alpha=0.4)
    ax.set_title(f"Depth-dependent sound speed error\n{_title(ranking, 60)}", fontsize=11)
    _legend(ax, loc="lower left", fontsize=8)
    figure.tight_layout()
    return figure


def _grey_for(t: float, t_max: float) -> tuple[float, float, float]:
    level = (t_max + 0.5 - t) / (t_max + 0.5) * 0.8  # the original's (5.5 - t)/5.5, kept off pure white
    return (level, level, level)


def _ray_shift_on_raytrace(ranking, row, cast_colour):
    cfg = ranking.config
    times = np.asarray(cfg.timefronts_s)
    reference = ranking.paths(None)
    figure = _figure(10.0, 7.0)
    ax = figure.add_subplot(1, 1, 1)
    stride = max(1, reference.shape[1] // 2000)
    for i, ray in enumerate(reference):
        ax.plot(ray[::stride, 0], ray[::stride, 1], color=cast_colour, alpha=0.6, lw=1.2,
                label=_same("CTD rays") if i else "CTD rays")
    absolute_r = ranking.reference_r_m[None] + ranking.shift_r_m
    absolute_z = ranking.reference_z_m[None] + ranking.shift_z_m
    for k, t in enumerate(times):
        ax.scatter(absolute_r[:, :, k].ravel(), absolute_z[:, :, k].ravel(), s=10, color=_grey_for(t, times[-1]),
                   alpha=0.4, linewidths=0, label=f"every subset's ray at t = {t:.1f} s")
    ranges, depths = [reference[:, ::stride, 0], absolute_r], [reference[:, ::stride, 1], absolute_z]
    if row is not None:
        chosen = ranking.paths(row.combo)
        for i, ray in enumerate(chosen):
            label = f"rank {row.rank} rays"
            ax.plot(ray[::stride, 0], ray[::stride, 1], color=CHOSEN_COLOUR, alpha=0.5, lw=1.0, label=_same(label) if i else label)
        ranges.append(chosen[:, ::stride, 0])
        depths.append(chosen[:, ::stride, 1])
    low_m, high_m = padded_limits(*depths, include=(0.0, cfg.bottom_depth_m), margin=0.0)
    ax.set_ylim(high_m, low_m)
    ax.set_xlim(*padded_limits(*ranges, include=0.0, margin=0.02))
    ax.set_xlabel("range (m)")
    ax.set_ylabel("depth (m)")
    ax.grid(True, alpha=0.4)
    ax.set_title(f"Ray shift in the water column (source {cfg.source_depth_m:g} m, {ranking.tracer} tracer)\n"
                 f"{_title(ranking)}", fontsize=11)
    _legend(ax, loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
    figure.tight_layout()
    return figure


def _ray_shift(ranking, row, cast_colour):
    cfg = ranking.config
    times = np.asarray(cfg.timefronts_s)
    columns = min(3, times.size)
    rows = int(np.ceil(times.size / columns))
    figure = _figure(10.0, 3.4 * rows + 1.2)
    chosen_i = None
    if row is not None:
        chosen_i = int(np.flatnonzero(ranking.traced == row.combo - 1)[0])
    labels = {"all": "every traced subset, one point per ray", "cast": "CTD (no shift, by definition)",
              "chosen": f"rank {row.rank}, one point per ray" if row is not None else ""}
    for k, t in enumerate(times):
        ax = figure.add_subplot(rows, columns, k + 1)
        first = k == 0
        dr = ranking.shift_r_m[:, :, k]
        dz = ranking.shift_z_m[:, :, k]
        ax.scatter(dr.ravel(), dz.ravel(), s=12, color=(0.45, 0.45, 0.45), alpha=0.25, linewidths=0,
                   label=labels["all"] if first else _same(labels["all"]))
        ax.scatter([0], [0], s=70, color=cast_colour, edgecolors="black", linewidths=0.6, zorder=5,
                   label=labels["cast"] if first else _same(labels["cast"]))
        if chosen_i is not None:
            ax.scatter(dr[chosen_i], dz[chosen_i], s=20, color=CHOSEN_COLOUR, alpha=0.8, zorder=4,
                       label=labels["chosen"] if first else _same(labels["chosen"]))
            spread = row.per_timefront[k].spread_m
            ax.text(0.02, 0.97, f"rank {row.rank} spread {spread:.1f} m", transform=ax.transAxes, va="top",
                    fontsize=8, color=CHOSEN_COLOUR)
        ax.set_xlim(*padded_limits(dr, include=0.0, min_span=1.0, margin=0.08))
        low_m, high_m = padded_limits(dz, include=0.0, min_span=1.0, margin=0.08)
        ax.set_ylim(high_m, low_m)  # depth down, as in the water-column figure
        ax.set_title(f"t = {t:.1f} s (nominal range {_nominal_range_m(ranking, t):.0f} m)", fontsize=10)
        ax.grid(True, alpha=0.4)
        ax.tick_params(labelsize=8)
        ax.set_ylabel("depth shift (m, + deeper)", fontsize=8)
        ax.set_xlabel("range shift (m, + farther)", fontsize=8)
    handles, names = figure.axes[0].get_legend_handles_labels()
    _legend(figure, handles, names, loc="lower center", ncol=len(names), fontsize=8, frameon=False)
    figure.suptitle("Ray shift of each subset from the cast's rays at each travel time"
                    + (f" (rank {row.rank} in blue)" if row is not None else "") + f"\n{_title(ranking)}", fontsize=11)
    figure.tight_layout(rect=(0, 0.05, 1, 1))
    return figure


def _nominal_range_m(ranking, t_s: float) -> float:
    """c(source depth) x t: the range a fixed-speed ranging would give, to judge a shift in metres against."""
    c_source = float(np.interp(ranking.config.source_depth_m, ranking.grid_depth_m, ranking.reference_c_mps))
    return c_source * t_s


def plot_choose_set(choices, out_path: str | Path, threshold_mps: float = 0.5, cast=None) -> Path:
    """Thesis Fig. 4.7 for one cast: the subset errors of each EOF set and the share under the threshold.

    `cast` (a `Cast`), when given, names the cast and its time (UTC) in the title.
    """
    palette = ["#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#F0E442", "#000000"]
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure = _figure(10.0, 4.5)
    left = figure.add_subplot(1, 2, 1)
    right = figure.add_subplot(1, 2, 2)
    usable = [c for c in choices if not c.problem]
    for i, c in enumerate(usable):
        mae = np.sort(np.asarray(c.mae_mps))
        left.step(mae, np.arange(1, mae.size + 1) / mae.size * 100.0, where="post", color=palette[i % len(palette)],
                  lw=1.8, label=c.name)
    left.axvline(threshold_mps, color="0.3", ls="--", lw=1, label=f"threshold {threshold_mps:g} m/s")
    left.set_xscale("log")
    left.set_xlabel("subset mean error (m/s)")
    left.set_ylabel("subsets at or below that error (%)")
    left.grid(True, alpha=0.4, which="both")
    left.legend(fontsize=8)
    names = [c.name for c in usable]
    shares = [100.0 * c.good_share for c in usable]
    bars = right.bar(range(len(usable)), shares, color=[palette[i % len(palette)] for i in range(len(usable))])
    for bar, c in zip(bars, usable):
        right.text(bar.get_x() + bar.get_width() / 2, bar.get_height() + 1, f"best {c.best_mae_mps:.3f}",
                   ha="center", va="bottom", fontsize=8)
    right.set_xticks(range(len(usable)), names, rotation=20, ha="right", fontsize=8)
    right.set_ylim(0, 110)
    right.set_ylabel(f"subsets with error <= {threshold_mps:g} m/s (%)")
    right.grid(True, axis="y", alpha=0.4)
    where = f"CTD {cast_name(cast)} ({cast.source}), {utc_label(cast.time)}" if cast is not None else "this cast"
    figure.suptitle(f"Choosing the EOF set for {where}", fontsize=12)
    figure.tight_layout()
    return _save(figure, out)
