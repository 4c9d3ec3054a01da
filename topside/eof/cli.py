"""The `vo eof ...` and `vo duct` commands: their parsers (registered in vocli.py's table) and their handlers,
argument objects in, files, text or JSON out."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from .errors import EofError

__all__ = ["run_eof", "run_duct", "parse_levels", "COMMANDS"]


def parse_levels(text: str):
    from .grid import ICEX20_LEVELS_M

    if text.strip().lower() == "icex20":
        return ICEX20_LEVELS_M
    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise EofError(f"--levels: expected 'icex20' or comma-separated depths in m, got {text!r}") from None


def _progress(args):
    if getattr(args, "quiet", False):
        return None
    started = time.monotonic()

    def report(stage: str) -> None:
        print(f"[{time.monotonic() - started:7.1f} s] {stage}", file=sys.stderr, flush=True)

    return report


def _build_config(args):
    from .build import BuildConfig
    from .grid import check_levels
    from .qc import QcConfig

    levels = parse_levels(args.levels)
    check_levels(levels)
    return BuildConfig(
        levels_m=tuple(levels), qc=QcConfig(nonmonotonic=args.nonmonotonic, equation=args.equation),
        min_level_coverage=args.min_coverage, min_profile_coverage=args.min_profile_coverage,
        outlier_sigma=args.outlier_sigma, k=args.k, variance_target=args.variance, max_k=args.max_k,
        smoothing=args.smooth, smoothing_factor=args.smooth_factor, title=args.title,
    )


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def format_build(report: dict, out: Path) -> str:
    qc = report["qc"]
    lines = [
        f"{out}: {report['k']} EOFs on {len(report['levels_m'])} levels from {report['profiles_used']} profiles"
        f" ({report['engine']})",
        f"  inputs: {report['inputs']}",
        f"  QC: {qc['profiles_in']} profiles in, rejected: "
        + (", ".join(f"{k} {v}" for k, v in qc["profiles_rejected"].items()) or "none"),
        "  samples: " + (", ".join(f"{k} {v}" for k, v in qc["samples"].items()) or "no sample flagged"),
        f"  levels covered ({report['config']['min_level_coverage']:.0%} rule): {report['covered_levels']}"
        f" ({report['fill']['shallowest_covered_m']:g}..{report['fill']['deepest_covered_m']:g} m)",
    ]
    fill = report["fill"]
    if fill["held_from_shallowest_covered_m"]:
        lines.append(f"    held at the shallowest covered value: {fill['held_from_shallowest_covered_m']} m")
    if fill["deep_gradient_from_deepest_covered_m"]:
        lines.append(f"    continued at {fill['deep_gradient_per_s']} 1/s below: {fill['deep_gradient_from_deepest_covered_m']} m")
    if fill["interpolated_m"]:
        lines.append(f"    interpolated: {fill['interpolated_m']} m")
    lines.append("  " + report["k_rule"]["explanation"])
    for name, candidate in report["k_rule"]["candidates"].items():
        lines.append(f"    {name:>8} rule: K <= {candidate['k']:<3} {candidate['reason']}")
    fractions = report["variance_fraction"]
    cumulative = report["cumulative_variance"]
    lines.append("  EOF  variance  cumulative  weight std (m/s)  skew  ex.kurtosis  KDE bandwidth")
    w = report["weights"]
    for k in range(report["k"]):
        lines.append(f"  {k + 1:>3}  {fractions[k]:8.2%}  {cumulative[k]:10.2%}  {w['std_mps'][k]:16.3f}  {w['skewness'][k]:5.2f}"
                     f"  {w['excess_kurtosis'][k]:11.2f}  {report['kde']['bandwidth_mps'][k]:13.3f}")
    res = report["training_residual"]
    lines.append(f"  training reconstruction with K = {report['k']}: MAE {res['mae_mps']:.3f} m/s, RMS {res['rms_mps']:.3f} m/s"
                 f" over {res['values']} observed values")
    if report["smoothing"]["method"] != "none":
        lines.append(f"  smoothing {report['smoothing']['method']} factor {report['smoothing']['factor']}:"
                     f" max |E E^T - I| = {report['smoothing']['max_orthonormality_error']:.2e}")
    return "\n".join(lines)


def _cmd_build(args) -> int:
    from .build import build_in_memory
    from .sources import open_source

    config = _build_config(args)
    source = open_source(args.inputs, args.format, args.id_column)
    progress = _progress(args)
    started = time.monotonic()
    split = None
    if args.split:
        if args.dask:
            raise EofError("--split runs in memory (the test-set table needs the gridded test profiles); drop --dask")
        from .build import build_from_profiles
        from .split import evaluate_split, split_labels

        if progress:
            progress(f"reading {source.description}")
        profiles = source.read_all()
        factors = tuple(float(v) for v in args.split_factors.split(",") if v.strip())
        train = split_labels(profiles.profile_id, args.seed) == 0
        result = build_from_profiles(profiles.select(train), config, f"{source.description} (70% training split)", progress)
        if progress:
            progress(f"70/15/15 split: test-set MAE for K = 1..{config.max_k} and smoothing factors {list(factors)}")
        split, _ = evaluate_split(profiles, config, factors, args.seed, chosen_k=result.report["k"])
    elif args.dask:
        from .scale import build_on_dask

        result = build_on_dask(source, config, scheduler=args.dask, profiles_per_chunk=args.chunk, progress=progress)
    else:
        result = build_in_memory(source, config, progress=progress)
    out = Path(args.out)
    result.write(out)
    report = dict(result.report, output=str(out), elapsed_s=round(time.monotonic() - started, 3),
                  eof_set_id=f"0x{result.eof_set.set_id:08x}")
    if split is not None:
        report["split"] = split.as_dict()
    figures = []
    if args.figures:
        from .figures import plot_build, plot_split

        figures = plot_build(result, Path(args.figures))
        if split is not None:
            figures.append(plot_split(split, Path(args.figures) / "split_mae.png"))
        report["figures"] = [str(f) for f in figures]
    if args.json:
        print(json.dumps(report, default=_json_default))
    else:
        print(format_build(report, out))
        if split is not None:
            print(split.format())
        print(f"  EOF-set id {report['eof_set_id']}, {report['elapsed_s']:.1f} s")
        for figure in figures:
            print(f"  figure: {figure}")
    return 0


def format_benchmarks(report: dict) -> str:
    lines = [f"k-means (k-means++, seed {report['seed']}) on {report['kmeans_info']['complete_above_cutoff']} of"
             f" {report['kmeans_info']['profiles']} profiles complete above {report['cutoff_m']:g} m"
             f" ({report['kmeans_info']['levels_used']} levels):"]
    k = len(report["clusters"][0]["weights_mps"]) if report["clusters"] else 0
    lines.append(f"  {'group':<8} {'cl':>2} {'members':>7} {'share':>6}  {'representative':<16}"
                 + "".join(f" {'w' + str(e + 1):>7}" for e in range(k)) + "  fit MAE")
    for c in report["clusters"]:
        lines.append(f"  {c['group']:<8} {c['cluster']:>2} {c['members']:>7} {c['fraction']:6.1%}  {c['representative'][:16]:<16}"
                     + "".join(f" {w:7.3f}" for w in c["weights_mps"]) + f"  {c['fit_mae_mps']:.3f} m/s")
    b = report["bootstrap"]
    lines.append(f"bootstrap: {b['profiles']} profiles through the inverse KDE CDFs; weight std per EOF"
                 f" {np.round(b['weight_std_mps'], 3).tolist()} (KDE std {np.round(b['kde_std_mps'], 3).tolist()})")
    if b.get("csv"):
        lines.append(f"  written to {b['csv']} (long format, readable by vo eof build and vo duct)")
    cloud = report.get("ray_cloud")
    if cloud:
        lines.append(f"ray cloud: {cloud['members']} members, source {cloud['source_depth_m']:g} m, {cloud['rays']} rays,"
                     f" bottom {cloud['bottom_m']:g} m"
                     + (f", {cloud['failed_rays']} (member, ray) pairs the tracer could not follow" if cloud["failed_rays"] else "")
                     + "; spread across members:")
        for row in cloud["spread"]:
            lines.append(f"  {row['time_s']:4.1f} s: range std median {row['range_std_median_m']:7.2f} m (max"
                         f" {row['range_std_max_m']:7.2f}), depth std median {row['depth_std_median_m']:7.2f} m (max"
                         f" {row['depth_std_max_m']:7.2f})")
    return "\n".join(lines)


def _cmd_benchmarks(args) -> int:
    from onboard.acoustics import read_vo_file

    from .benchmarks import bootstrap_weights, kmeans_profiles, parse_range, ray_cloud
    from .build import BuildConfig, grid_chunk
    from .qc import QcConfig
    from .sources import open_source

    progress = _progress(args)
    eof_set = read_vo_file(args.vo)
    source = open_source(args.inputs, args.format, args.id_column)
    if progress:
        progress(f"reading {source.description}")
    config = BuildConfig(levels_m=tuple(eof_set.depth_m), qc=QcConfig(nonmonotonic=args.nonmonotonic, equation=args.equation))
    gridded = grid_chunk(source.read_all(), config)
    clusters, info = kmeans_profiles(gridded.values, gridded.profile_id, gridded.time, eof_set, args.clusters, args.cutoff, args.seed)
    weights = bootstrap_weights(eof_set, args.bootstrap, args.seed)
    profiles = eof_set.baseval_mps[None, :] + weights @ eof_set.eofs
    kde_std = [float(np.sqrt(np.trapezoid(f * x**2, x) - np.trapezoid(f * x, x) ** 2))
               for x, f in zip(eof_set.kde_weight_mps, eof_set.kde_density)]
    report = {"vo": args.vo, "seed": args.seed, "cutoff_m": args.cutoff, "kmeans_info": info,
              "clusters": [c.as_dict() for c in clusters],
              "bootstrap": {"profiles": args.bootstrap, "weight_std_mps": weights.std(axis=0, ddof=1).tolist(),
                            "kde_std_mps": kde_std}}
    if args.out:
        with open(args.out, "w") as handle:
            handle.write("profile_id,depth_m,sound_speed_mps\n")
            for i, row in enumerate(profiles):
                handle.writelines(f"boot{i},{z:g},{c:.4f}\n" for z, c in zip(eof_set.depth_m, row))
        report["bootstrap"]["csv"] = args.out
    cloud = None
    if args.cloud > 0:
        angles, times = parse_range(args.angles), parse_range(args.times)
        members = weights[: args.cloud]
        if progress:
            progress(f"ray cloud: {len(members)} members x {angles.size} rays x {times.size} times")
        cloud = ray_cloud(eof_set, members, args.source_depth, angles, times, args.bottom, progress)
        report["ray_cloud"] = {"members": len(members), "source_depth_m": args.source_depth, "rays": int(angles.size),
                               "bottom_m": args.bottom, "failed_rays": cloud.failed_rays, "spread": cloud.spread()}
    figures = []
    if args.figures:
        from .figures import plot_bootstrap, plot_kmeans, plot_ray_cloud

        folder = Path(args.figures)
        figures = [plot_kmeans(clusters, gridded, eof_set, args.cutoff, folder / "kmeans.png"),
                   plot_bootstrap(eof_set, profiles, folder / "bootstrap.png")]
        if cloud is not None:
            figures.append(plot_ray_cloud(cloud, args.source_depth, folder / "ray_cloud.png"))
        report["figures"] = [str(f) for f in figures]
    if args.json:
        print(json.dumps(report, default=_json_default))
    else:
        print(format_benchmarks(report))
        for figure in figures:
            print(f"figure: {figure}")
    return 0


def run_eof(args) -> int:
    handlers = {"build": _cmd_build, "benchmarks": _cmd_benchmarks}
    try:
        return handlers[args.action](args)
    except EofError as exc:
        print(f"vo eof {args.action}: error: {exc}", file=sys.stderr)
        return 2


def format_ducts(results, summary) -> str:
    lines = []
    if len(results) <= 60:
        lines.append(f"{'profile':<14} {'time':<19} {'status':<22} {'knee m':>7} {'c_knee':>8} {'bottom m':>8} {'kappa':>7}"
                     f" {'P':>7} {'dT degC':>7} {'SLD m':>6}")
        for r in results:
            f = lambda v, fmt: "" if not np.isfinite(v) else format(v, fmt)  # noqa: E731
            time_text = "" if np.isnat(r.time) else str(r.time)
            lines.append(f"{r.profile_id[:14]:<14} {time_text:<19} {r.status:<22} {f(r.knee_depth_m, '.0f'):>7}"
                         f" {f(r.knee_c_mps, '.2f'):>8} {f(r.bottom_depth_m, '.1f'):>8} {f(r.kappa_m2ps, '.1f'):>7}"
                         f" {f(r.duda_p_m2ps, '.1f'):>7} {f(r.delta_t_c, '.2f'):>7} {f(r.sld_m, '.1f'):>6}")
    overall = summary["overall"]
    lines.append(f"{overall['profiles']} profiles with data over the required depths, {overall['ducts']} with a duct;"
                 f" status counts {summary['status']}")
    if overall.get("ducts"):
        lines.append(f"median kappa {overall['kappa_median_m2ps']:.1f} m^2/s (quartiles "
                     f"{overall['kappa_quartiles_m2ps'][0]:.1f}-{overall['kappa_quartiles_m2ps'][1]:.1f}),"
                     f" median kappa/P {overall['kappa_over_p_median']:.2f}, weak (< 90 m^2/s) {overall['weak_fraction']:.0%}")
        lines.append("classes: " + ", ".join(f"{k} {v}" for k, v in summary["classes"].items()))
    for name in ("by_year", "by_month"):
        groups = summary[name]
        if len(groups) > 1 or (name == "by_year" and groups):
            lines.append(f"{name.replace('_', ' ')}: " + "; ".join(
                f"{k}: {g['ducts']}/{g['profiles']} ducts" + (f", median kappa {g['kappa_median_m2ps']:.0f}" if g.get("ducts") else "")
                for k, g in groups.items()))
    return "\n".join(lines)


def _cmd_duct(args) -> int:
    import csv as csv_module

    from .duct import DuctConfig, analyse_profiles, summarise
    from .qc import QcConfig
    from .sources import open_source

    try:
        search = tuple(float(v) for v in args.search.split(","))
        cell = tuple(float(v) for v in args.map_grid.split(","))
    except ValueError:
        raise EofError(f"--search and --map-grid take two comma-separated numbers, got {args.search!r}, {args.map_grid!r}") from None
    config = DuctConfig(prominence_mps=args.prominence, spacing_m=args.spacing, search_m=search,
                        qc=QcConfig(nonmonotonic=args.nonmonotonic, equation=args.equation))
    progress = _progress(args)
    source = open_source(args.inputs, args.format, args.id_column)
    if progress:
        progress(f"reading {source.description}")
    section_depths = np.arange(0.0, 501.0, 2.0) if args.figures else None
    results, qc, sections = analyse_profiles(source.read_all(), config, progress, section_depths)
    summary = summarise(results, cell)
    summary["qc"] = qc.as_dict()
    if args.csv:
        rows = [r.as_dict() for r in results]
        with open(args.csv, "w", newline="") as handle:
            writer = csv_module.DictWriter(handle, fieldnames=list(rows[0]) if rows else ["profile_id"])
            writer.writeheader()
            writer.writerows(rows)
    figures = []
    if args.figures:
        from .figures import plot_ducts

        figures = plot_ducts(results, sections, section_depths, summary, Path(args.figures))
    if args.json:
        print(json.dumps({"summary": summary, "profiles": [r.as_dict() for r in results],
                          "figures": [str(f) for f in figures]}, default=_json_default))
    else:
        print(format_ducts(results, summary))
        for figure in figures:
            print(f"figure: {figure}")
    return 0


def run_duct(args) -> int:
    try:
        return _cmd_duct(args)
    except EofError as exc:
        print(f"vo duct: error: {exc}", file=sys.stderr)
        return 2


# -- the parsers (vocli.py's table names each command with its help line) ----------------------------------------


def _inputs() -> argparse.ArgumentParser:
    """The options every `vo eof` action and `vo duct` share: the training profiles and how to read them."""
    inputs = argparse.ArgumentParser(add_help=False)
    inputs.add_argument("inputs", nargs="+", help="profile files or folders: CSV (long format), NetCDF (CF profiles), ITP grd")
    inputs.add_argument("--format", default="auto", choices=("auto", "csv", "netcdf", "itp"))
    inputs.add_argument("--id-column", help="CSV column that names the profile (default: profile_id, cast, source...)")
    inputs.add_argument("--equation", default="unesco", choices=("unesco", "mackenzie", "del_grosso"),
                        help="sound speed where the input has only T and S")
    inputs.add_argument("--nonmonotonic", default="sort", choices=("sort", "reject"), help="profiles whose depth goes back up")
    inputs.add_argument("--json", action="store_true", help="print a JSON summary")
    inputs.add_argument("--figures", metavar="DIR", help="write PNG figures into DIR (needs matplotlib)")
    inputs.add_argument("--quiet", action="store_true", help="no progress lines on stderr")

    return inputs


def _add_eof(sub, help_text: str) -> None:
    inputs = _inputs()
    p = sub.add_parser("eof", help=help_text)
    eof = p.add_subparsers(dest="action", required=True)
    b = eof.add_parser("build", parents=[inputs], help="training profiles in, a VO file out")
    b.add_argument("-o", "--out", required=True, help="VO NetCDF file to write")
    b.add_argument("--levels", default="icex20", help="'icex20' (39 levels, 0-4000 m) or comma-separated depths (m)")
    b.add_argument("--min-coverage", type=float, default=0.5, help="fraction of profiles a level needs to be covered")
    b.add_argument("--min-profile-coverage", type=float, default=0.5, help="fraction of covered levels a profile needs")
    b.add_argument("--outlier-sigma", type=float, default=5.0, help="reject profiles beyond N std at a level (0: off)")
    b.add_argument("-k", "--k", type=int, help="number of EOFs (default: the K rule)")
    b.add_argument("--variance", type=float, default=0.95, help="cumulative variance target of the K rule")
    b.add_argument("--max-k", type=int, default=12)
    b.add_argument("--smooth", default="none", choices=("none", "sgolay", "loess"))
    b.add_argument("--smooth-factor", type=float, default=0.2, help="fraction of the levels in a smoothing window")
    b.add_argument("--split", action="store_true", help="70/15/15 split: test-set MAE against K and smoothing factor")
    b.add_argument("--split-factors", default="0,0.1,0.2,0.3,0.4,0.6", help="smoothing factors of the split table")
    b.add_argument("--seed", type=int, default=0, help="seed of the split")
    b.add_argument("--dask", nargs="?", const="threads", metavar="SCHEDULER",
                   help="run on Dask: threads (default), processes, sync, local (a LocalCluster) or tcp://HOST:PORT")
    b.add_argument("--chunk", type=int, default=50_000, help="profiles per Dask chunk")
    b.add_argument("--title", default="", help="title attribute of the VO file")
    b.set_defaults(func=run_eof)

    m = eof.add_parser("benchmarks", parents=[inputs], help="k-means canonical profiles, bootstrapped profiles, ray cloud")
    m.add_argument("--vo", required=True, help="the VO file whose EOFs give the weights")
    m.add_argument("--clusters", type=int, default=2, help="k of k-means")
    m.add_argument("--cutoff", type=float, default=750.0, help="k-means uses the profile above this depth (m)")
    m.add_argument("--bootstrap", type=int, default=1000, help="N synthetic profiles drawn through the inverse KDE CDFs")
    m.add_argument("--cloud", type=int, default=100, help="ensemble members traced for the ray cloud (0: none)")
    m.add_argument("--source-depth", type=float, default=50.0, help="m")
    m.add_argument("--angles", default="-60:5:60", help="launch angles START:STEP:STOP (deg, positive down)")
    m.add_argument("--times", default="1,2,3,4,5", help="timefront travel times (s)")
    m.add_argument("--bottom", type=float, default=4000.0, help="flat bottom (m)")
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--out", help="write the bootstrapped profiles to this CSV (long format)")
    m.set_defaults(func=run_eof)


def _add_duct(sub, help_text: str) -> None:
    inputs = _inputs()
    d = sub.add_parser("duct", parents=[inputs], help=help_text)
    d.add_argument("--prominence", type=float, default=0.5, help="minimum knee prominence (m/s)")
    d.add_argument("--spacing", type=float, default=20.0, help="minimum spacing between candidate knees (m)")
    d.add_argument("--search", default="20,300", help="knee search depths MIN,MAX (m)")
    d.add_argument("--map-grid", default="1,2", help="map cell size DLAT,DLON (deg)")
    d.add_argument("--csv", help="write the per-profile results to this CSV")
    d.set_defaults(func=run_duct)


# The subcommands this package adds to `vo`.
COMMANDS = {"eof": _add_eof, "duct": _add_duct}
