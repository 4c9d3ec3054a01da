"""PNG figures of EOF builds, duct analyses, the split table and the benchmarks (matplotlib, imported lazily).

Colours: the Okabe-Ito palette (readable with red-green colour blindness), as `topside/figures.py`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..figure_text import padded_limits

__all__ = ["plot_build", "build_figures", "build_title", "plot_ducts", "plot_split", "plot_kmeans", "plot_bootstrap", "plot_ray_cloud"]

PALETTE = ["#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442", "#000000", "#999999"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    _pyplot().close(fig)
    return path


def build_title(result) -> str:
    """'EOF set from Argo x.nc: 8 profiles, 2003-08-13 08:47 to 2003-10-22 08:05 UTC': what was built, from when."""
    from ..figure_text import utc_span_label

    report = result.report
    first, last = report.get("time_span_utc", [None, None])
    span = utc_span_label([t.rstrip("Z") for t in (first, last) if t]) if first else "times unknown"
    return f"EOF set from {report['inputs']}: {report['profiles_used']} profiles, {span}"


def plot_build(result, folder: Path) -> list[Path]:
    """The mean profile and EOF shapes (with variance explained), and each EOF's weight KDE."""
    shapes, kdes = build_figures(result)
    return [_save(shapes, folder / "eof_shapes.png"), _save(kdes, folder / "eof_kdes.png")]


def build_figures(result) -> tuple:
    """The two build figures as matplotlib figures (shapes, KDEs), for `plot_build` and the figure tests."""
    import textwrap

    plt = _pyplot()
    eof_set, report = result.eof_set, result.report
    depth = eof_set.depth_m
    k = eof_set.num_eofs
    title = textwrap.fill(build_title(result), 150)
    fig, axes = plt.subplots(1, 3, figsize=(13, 6.4), gridspec_kw={"width_ratios": [1, 1.4, 1.4]})
    ax = axes[0]
    ax.plot(eof_set.baseval_mps, depth, color="k", marker=".", label="baseval (training mean)")
    ax.set_xlabel("mean sound speed (m/s)")
    ax.set_ylabel("depth (m)")
    ax.set_xlim(*padded_limits(eof_set.baseval_mps, min_span=2.0))
    ax.set_title("baseval (training mean)", fontsize=10)
    ax.legend(fontsize=8, loc="lower left")
    for ax, limit in ((axes[1], 500.0), (axes[2], depth[-1])):
        shown = depth <= limit
        for e in range(k):
            ax.plot(eof_set.eofs[e], depth, marker=".", ms=4, color=PALETTE[e % len(PALETTE)],
                    label=f"EOF {e + 1}: {report['variance_fraction'][e]:.1%}")
        ax.axvline(0.0, color="0.6", lw=0.8, label="zero")
        ax.set_xlim(*padded_limits(eof_set.eofs[:, shown], include=0.0, min_span=0.1))
        ax.set_ylim(limit, 0)
        ax.set_ylabel("depth (m)")
        ax.set_xlabel("EOF value (dimensionless)")
        ax.set_title(f"EOF shapes, 0-{limit:g} m", fontsize=10)
        ax.legend(fontsize=8, loc="lower right", title=f"K = {k}, {report['cumulative_variance'][k - 1]:.1%} total",
                  title_fontsize=8)
    axes[0].set_ylim(depth[-1], 0)
    fig.suptitle(title + "\n" + textwrap.fill(report["k_rule"]["explanation"], 160), fontsize=9)
    fig.tight_layout()
    shapes = fig

    cols = min(k, 4)
    rows = int(np.ceil(k / cols))
    width_in = max(3.2 * cols, 5.0)
    fig, axes = plt.subplots(rows, cols, figsize=(width_in, 2.6 * rows + 1.0), squeeze=False)
    for e in range(rows * cols):
        ax = axes[e // cols][e % cols]
        if e >= k:
            ax.axis("off")
            continue
        x, f = eof_set.kde_weight_mps[e], eof_set.kde_density[e]
        label = f"EOF {e + 1} weight KDE"
        ax.fill_between(x, f, color=PALETTE[e % len(PALETTE)], alpha=0.35, label="_" + label)  # the same entry
        ax.plot(x, f, color=PALETTE[e % len(PALETTE)], label=label)
        std = report["weights"]["std_mps"][e]
        ax.set_title(f"EOF {e + 1}: std {std:.2f} m/s, skew {report['weights']['skewness'][e]:.2f}", fontsize=9)
        ax.set_xlabel("weight (m/s)", fontsize=8)
        ax.set_ylabel("density (1/(m/s))", fontsize=8)
        ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(textwrap.fill(title, int(14 * width_in)) + "\nKDE of the training weights (Silverman bandwidth)", fontsize=9)
    fig.tight_layout()
    return shapes, fig


def _box_by(ax, groups: dict, label: str):
    keys = [k for k, rows in groups.items() if rows]
    data = [groups[k] for k in keys]
    if not data:
        ax.text(0.5, 0.5, "no ducts", transform=ax.transAxes, ha="center")
        return
    ax.boxplot(data, showfliers=False)
    ax.set_xticks(range(1, len(keys) + 1), keys, rotation=45 if len(keys) > 8 else 0, fontsize=8)
    ax.axhline(90.0, color=PALETTE[3], lw=0.8, ls="--", label="weak duct (90 m$^2$/s)")
    ax.set_xlabel(label)
    ax.set_ylabel("kappa (m$^2$/s)")
    ax.legend(fontsize=7, loc="upper left")


def plot_ducts(results, sections, section_depths, summary: dict, folder: Path) -> list[Path]:
    """kappa by year and month, the map of median kappa, and the heat map of profiles by duct class."""
    from .duct import KAPPA_CLASS_EDGES, kappa_class

    plt = _pyplot()
    paths = []
    ducts = [r for r in results if r.has_duct]
    for key, name, label in (("year", "duct_by_year.png", "year"), ("month", "duct_by_month.png", "month")):
        groups: dict = {}
        dts: dict = {}
        for r in ducts:
            if np.isnat(r.time):
                continue
            k = int(str(r.time)[:4]) if key == "year" else int(str(r.time)[5:7])
            groups.setdefault(k, []).append(r.kappa_m2ps)
            dts.setdefault(k, []).append(r.delta_t_c)
        if not groups:
            continue
        groups = dict(sorted(groups.items()))
        fig, ax = plt.subplots(figsize=(max(5.0, 0.5 * len(groups) + 3), 4))
        _box_by(ax, groups, label)
        twin = ax.twinx()
        twin.plot(range(1, len(groups) + 1), [np.nanmedian(dts[k]) for k in groups], color=PALETTE[1], marker="o",
                  label="median dT across the duct")
        twin.set_ylabel("dT (degC)", color=PALETTE[1])
        ax.set_title(f"duct strength by {label} ({len(ducts)} ducts)", fontsize=10)
        fig.tight_layout()
        paths.append(_save(fig, folder / name))
    cells = summary.get("by_map_cell", {})
    located = [(eval(k), v) for k, v in cells.items() if v.get("ducts")]  # noqa: S307 - our own "(lat, lon)" keys
    if located:
        dlat, dlon = summary["map_cell_deg"]
        fig, ax = plt.subplots(figsize=(7, 5))
        lat = np.array([c[0][0] for c in located]) + dlat / 2
        lon = np.array([c[0][1] for c in located]) + dlon / 2
        kappa = np.array([c[1]["kappa_median_m2ps"] for c in located])
        size = np.array([c[1]["profiles"] for c in located], dtype=float)
        points = ax.scatter(lon, lat, c=kappa, s=30 + 170 * size / size.max(), marker="s", cmap="viridis")
        fig.colorbar(points, ax=ax, label="median kappa (m$^2$/s)")
        ax.set_xlabel("longitude (deg E)")
        ax.set_ylabel("latitude (deg N)")
        ax.set_title(f"median duct strength per {dlat:g} x {dlon:g} deg cell (marker size: profiles)", fontsize=10)
        fig.tight_layout()
        paths.append(_save(fig, folder / "duct_map.png"))
    if sections is not None and len(results):
        labels = [kappa_class(r.kappa_m2ps) if r.has_duct else "no duct" for r in results]
        order_names = ["no duct"] + [kappa_class(e) for e in KAPPA_CLASS_EDGES]
        valid = [i for i, r in enumerate(results) if r.status != "insufficient_coverage"]
        valid.sort(key=lambda i: (order_names.index(labels[i]), results[i].kappa_m2ps if results[i].has_duct else 0.0))
        if len(valid) > 2000:
            valid = [valid[j] for j in np.linspace(0, len(valid) - 1, 2000).astype(int)]
        if valid:
            image = sections[valid].T
            fig, ax = plt.subplots(figsize=(10, 5))
            shown = ax.imshow(image, aspect="auto", cmap="viridis", interpolation="nearest",
                              extent=(-0.5, len(valid) - 0.5, section_depths[-1], section_depths[0]),
                              vmin=np.nanpercentile(image, 2), vmax=np.nanpercentile(image, 98))
            fig.colorbar(shown, ax=ax, label="sound speed (m/s)")
            start = 0
            for name in order_names:
                count = sum(1 for i in valid if labels[i] == name)
                if count:
                    ax.axvline(start - 0.5, color="w", lw=1.0)
                    ax.text(start + count / 2 - 0.5, section_depths[-1] * 0.97, name, color="w", ha="center", fontsize=8)
                    start += count
            for j, i in enumerate(valid):
                r = results[i]
                if r.has_duct and len(valid) <= 200:
                    ax.plot([j, j], [r.knee_depth_m, r.bottom_depth_m], color="w", lw=0.8, alpha=0.7)
            ax.set_xlabel("profiles, sorted by duct class (kappa, m$^2$/s) then kappa")
            ax.set_ylabel("depth (m)")
            ax.set_title("profiles by duct class" + (" (white bars: knee to duct bottom)" if len(valid) <= 200 else ""), fontsize=10)
            fig.tight_layout()
            paths.append(_save(fig, folder / "duct_classes.png"))
    if sections is not None and 0 < len(results) <= 16:
        fig, ax = plt.subplots(figsize=(8, 6))
        for n, (r, c) in enumerate(zip(results, sections)):
            color = PALETTE[n % len(PALETTE)]
            ax.plot(c, section_depths, color=color, lw=1.0, label=f"{r.profile_id}: " + (
                f"kappa {r.kappa_m2ps:.0f}" if r.has_duct else r.status.replace("_", " ")))
            if r.has_duct:
                ax.plot([r.knee_c_mps, r.knee_c_mps], [r.knee_depth_m, r.bottom_depth_m], color=color, lw=0.8, ls=":")
                ax.plot(r.knee_c_mps, r.knee_depth_m, marker="v", color=color)
        ax.set_ylim(section_depths[-1], 0)
        ax.set_xlabel("sound speed (m/s)")
        ax.set_ylabel("depth (m)")
        ax.set_title("profiles with knee (triangle) and duct (dotted: knee value down to the duct bottom)", fontsize=9)
        ax.legend(fontsize=7, loc="lower left")
        fig.tight_layout()
        paths.append(_save(fig, folder / "duct_profiles.png"))
    return paths


def plot_split(table, path: Path) -> Path:
    """Test-set reconstruction MAE against K, one line per smoothing factor (thesis Fig. 6.3)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for j, factor in enumerate(table.factors):
        ax.plot(table.ks, table.test_mae_mps[:, j], marker="o", ms=3, color=PALETTE[j % len(PALETTE)],
                label="no smoothing" if factor == 0 else f"{table.method} f = {factor:g}")
    k, f = table.chosen
    ax.plot([k], [table.validation_mae_mps], marker="*", ms=12, color="k", ls="none",
            label=f"validation, K = {k}, f = {f:g}")
    ax.set_yscale("log")
    ax.set_xlabel("number of EOFs K")
    ax.set_ylabel("test-set MAE (m/s)")
    ax.set_title(f"reconstruction error of held-out profiles ({table.counts['training']} training,"
                 f" {table.counts['test']} test, {table.counts['validation']} validation)", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def plot_kmeans(clusters, gridded, eof_set, cutoff_m: float, path: Path) -> Path:
    """Members (thin) and canonical profiles (thick) of each k-means cluster, with their EOF fits (dashed)."""
    plt = _pyplot()
    above = np.isin(eof_set.depth_m, clusters[0].depth_m)
    depth = eof_set.depth_m[above]
    groups = sorted({c.group for c in clusters})
    fig, axes = plt.subplots(1, len(groups), figsize=(5.5 * len(groups), 5.5), squeeze=False)
    ids = {str(p): i for i, p in enumerate(gridded.profile_id)}
    for ax, group in zip(axes[0], groups):
        for c in (c for c in clusters if c.group == group):
            color = PALETTE[(c.index - 1) % len(PALETTE)]
            ax.plot(c.centroid_mps, depth, color=color, lw=2.5, label=f"cluster {c.index}: {c.members} profiles")
            fit = eof_set.baseval_mps[above] + eof_set.eofs[:, above].T @ c.weights_mps
            ax.plot(fit, depth, color=color, lw=1.2, ls="--")
            representative = gridded.values[ids[c.representative_id], above]
            ax.plot(representative, depth, color=color, lw=0.8, alpha=0.7)
        ax.plot(eof_set.baseval_mps[above], depth, color="k", lw=1.0, ls=":", label="VO mean (baseval)")
        ax.set_ylim(cutoff_m, 0)
        ax.set_xlabel("sound speed (m/s)")
        ax.set_ylabel("depth (m)")
        ax.set_title(f"{group}: centroids (thick), EOF fits (dashed), representative members (thin)", fontsize=8)
        ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    return _save(fig, path)


def plot_bootstrap(eof_set, profiles: np.ndarray, path: Path) -> Path:
    """Bootstrapped profiles: a sample of them, the 5-95 % envelope and the mean."""
    plt = _pyplot()
    depth = eof_set.depth_m
    fig, ax = plt.subplots(figsize=(6, 6))
    for row in profiles[:100]:
        ax.plot(row, depth, color=PALETTE[5], lw=0.4, alpha=0.5)
    low, high = np.percentile(profiles, [5, 95], axis=0)
    ax.fill_betweenx(depth, low, high, color=PALETTE[0], alpha=0.25, label="5-95 % of the draws")
    ax.plot(eof_set.baseval_mps, depth, color="k", lw=1.5, label="baseval")
    ax.set_ylim(500, 0)
    ax.set_xlabel("sound speed (m/s)")
    ax.set_ylabel("depth (m)")
    ax.set_title(f"{len(profiles)} profiles drawn through the inverse KDE CDFs (100 shown)", fontsize=9)
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    return _save(fig, path)


def plot_ray_cloud(cloud, source_depth_m: float, path: Path) -> Path:
    """Every member's timefront points, coloured by travel time (thesis Fig. 6.9)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(10, 5))
    for j, t in enumerate(cloud.times_s):
        ax.scatter(cloud.ranges_m[:, :, j].ravel() / 1000.0, cloud.depths_m[:, :, j].ravel(), s=1.5, alpha=0.4,
                   color=PALETTE[j % len(PALETTE)], label=f"{t:g} s")
    ax.invert_yaxis()
    ax.set_xlabel("range (km)")
    ax.set_ylabel("depth (m)")
    ax.set_title(f"timefront ray cloud: {cloud.ranges_m.shape[0]} profiles, {cloud.angles_deg.size} rays from"
                 f" {source_depth_m:g} m", fontsize=10)
    ax.legend(fontsize=8, markerscale=5, title="travel time", title_fontsize=8)
    fig.tight_layout()
    return _save(fig, path)
