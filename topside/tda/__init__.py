"""The Tactical Decision Aid (TDA): fit a CTD cast with every EOF subset, rank the subsets, inspect and plot them.

The console (`topside.console`) calls only the names exported here. A session goes:

    casts = load_casts_csv(data_dir / "ctd_casts.csv")          # or load_cnv(path), load_rsk(path), load_generic_csv(path, columns=...)
    cast = select_cast(casts, number=2)                         # or time="2020-03-09 06:05"
    eof_set = onboard.acoustics.vofile.read_vo_file(path)
    choices = choose_set(cast, [eof_set, ...])                  # which VO file (thesis Fig. 4.7); choose_set_text()
    gridded = preprocess(cast, eof_set.depth_m)                 # 1 m bins, EOF-depth grid, covered mask
    ranking = rank(gridded, eof_set, mode="thesis" | "full", config=RankConfig(),
                   progress=lambda done, total: ..., cancel=threading.Event())
    ranking.table_text(20); ranking.to_json_rows()              # rank --json: one dict per row
    show_text(ranking, 1)                                       # weights vs KDE, sketch, ranging error
    training_check(gridded, eof_set).text()                     # is the cast inside the set's training?
    check_row(row.weights, row.eofs, WeightBounds.for_set(eof_set, kde_margin, (-32.768, 32.767))).sendable
    plot_tda(ranking, 1, out_dir)                               # the five PNGs (matplotlib, lazily)

`RankRow.to_json()` gives exactly {"rank", "eofs" (1-based), "combo", "env_mae_mps", "ray_error_m",
"ray_spread_m", "weights" (K floats, 0 for unused EOFs), "penalty"}. Errors derive from `TdaError`:
`CastFileError` (names file, line, column), `CastSelectionError`, `TooFewDepthsError`, `RankConfigError`,
`RayTraceError`, `RankingCancelled`. Angles are degrees from the horizontal, positive down, as in
`onboard.acoustics`. Nothing here imports matplotlib or numba until a figure or a ranking is asked for.
"""

from .errors import (
    CastFileError,
    CastSelectionError,
    RankConfigError,
    RankingCancelled,
    RayTraceError,
    TdaError,
    TooFewDepthsError,
)
from .figures import FIGURE_NAMES, plot_choose_set, plot_tda
from .ingest import (
    ICEX20_ZONE,
    SOUND_SPEED_EQUATIONS,
    Cast,
    GriddedCast,
    load_casts_csv,
    load_cnv,
    load_generic_csv,
    load_rsk,
    preprocess,
    select_cast,
    sound_speed_from_tsp,
)
from .inspection import (
    SHOW_PAGES,
    RangingErrorRow,
    WeightPercentile,
    nominal_ranging_error,
    show_text,
    sketch_profile,
    weight_percentiles,
)
from .ranking import (
    ICEX20_LAUNCH_ANGLES_DEG,
    ICEX20_TIMEFRONTS_S,
    MODES,
    RankConfig,
    Ranking,
    RankRow,
    SubsetFits,
    TimefrontShift,
    enumerate_subsets,
    fit_subsets,
    pinned_reference,
    rank,
)
from .plausibility import (
    TRAINED_RESIDUAL_MPS,
    RowCheck,
    TrainingCheck,
    WeightBounds,
    WeightIssue,
    check_row,
    training_check,
)
from .selection import GOOD_FIT_MPS, SetChoice, choose_set, choose_set_text

__all__ = [
    "TdaError",
    "CastFileError",
    "CastSelectionError",
    "TooFewDepthsError",
    "RankConfigError",
    "RayTraceError",
    "RankingCancelled",
    "Cast",
    "GriddedCast",
    "load_casts_csv",
    "load_cnv",
    "load_generic_csv",
    "load_rsk",
    "select_cast",
    "preprocess",
    "sound_speed_from_tsp",
    "SOUND_SPEED_EQUATIONS",
    "ICEX20_ZONE",
    "RankConfig",
    "RankRow",
    "Ranking",
    "TimefrontShift",
    "SubsetFits",
    "rank",
    "fit_subsets",
    "enumerate_subsets",
    "pinned_reference",
    "MODES",
    "ICEX20_LAUNCH_ANGLES_DEG",
    "ICEX20_TIMEFRONTS_S",
    "SetChoice",
    "choose_set",
    "choose_set_text",
    "GOOD_FIT_MPS",
    "WeightPercentile",
    "RangingErrorRow",
    "weight_percentiles",
    "nominal_ranging_error",
    "sketch_profile",
    "show_text",
    "SHOW_PAGES",
    "plot_tda",
    "plot_choose_set",
    "FIGURE_NAMES",
    "TRAINED_RESIDUAL_MPS",
    "TrainingCheck",
    "WeightBounds",
    "WeightIssue",
    "RowCheck",
    "training_check",
    "check_row",
]
