"""CTD casts in, gridded casts out: the readers' front door and the TDA's preprocessing.

Readers (`topside.tda.readers`; each returns `Cast`, samples as recorded after cleaning, with this cast's
provenance and warnings):

- `load_casts_csv(path)`: the shared ICEX20 ``ctd_casts.csv`` (all ten casts); pick one with `select_cast`;
- `load_cnv(path)`: a Sea-Bird ``.cnv`` file (SBE Data Processing output; UTF-8 or Windows-1252, psi and feet
  converted, salinity from conductivity, flags and bad_flag, primary or secondary sensors, the down-cast);
- `load_rsk(path)`: an RBR ``.rsk`` file, through RBR's pyrsktools (the optional ``rbr`` extra);
- `load_generic_csv(path, columns={...})`: any delimited text file whose columns are declared by the caller.

When a file has no sound speed column, it is computed from temperature, salinity and depth or pressure with
`onboard.acoustics.soundspeed` (UNESCO / Chen-Millero by default, as the ICEX20 instrument software; Mackenzie
1981 selectable with ``equation="mackenzie"``). Depth and pressure convert with Saunders (1981) at the cast's
latitude, or 45 deg when the file gives none (0.2 % of depth at most; the provenance says so).

Preprocessing (`preprocess`, thesis-algorithms.md §2.0; from the original samples it reproduces the published
``bin_c``, ``bin_num`` and ``grid_c`` of all ten ICEX20 casts to 1e-12 m/s, and from ``ctd_casts.csv``, whose
values are rounded to 1e-4, to 5e-5 m/s):

1. discard samples shallower than 2 m (ice-hut warming);
2. 1 m bins b = 3 .. floor(deepest sample): mean sound speed of the samples with round(depth) = b
   (round half up); a sample that rounds past the last bin is dropped, as in the original (casts 5 and 10);
3. bins 0, 1 and 2 m all get the median of the samples shallower than 4 m (a surface fill, not a mean);
4. gridding: the value at each EOF depth is the 1 m bin at exactly that depth (no averaging), NaN below the
   cast; the covered depths are those at or above the deepest bin.

A bin with no sample (never in the ICEX20 data) is filled by linear interpolation between its neighbours, and
above the shallowest sample by that sample's value. Such depths are not measurements: `GriddedCast.filled_m`
lists them and the first note says so in capitals (a cast that starts at 161 m has 0-160 m invented). The
cast's own warnings come first among the notes, so that they are shown with every cast. Fitting needs more
covered EOF depths than EOFs: `GriddedCast.require_fittable` raises `TooFewDepthsError` otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import TooFewDepthsError
from .readers import (
    DEFAULT_LATITUDE_DEG,
    ICEX20_ZONE,
    SOUND_SPEED_EQUATIONS,
    Cast,
    load_casts_csv,
    load_cnv,
    load_generic_csv,
    load_rsk,
    select_cast,
    sound_speed_from_tsp,
)

__all__ = [
    "Cast",
    "GriddedCast",
    "load_casts_csv",
    "load_cnv",
    "load_rsk",
    "load_generic_csv",
    "select_cast",
    "preprocess",
    "sound_speed_from_tsp",
    "SOUND_SPEED_EQUATIONS",
    "DEFAULT_LATITUDE_DEG",
    "ICEX20_ZONE",
]

DISCARD_TOP_M = 2.0
SURFACE_FILL_BELOW_M = 4.0  # the surface fill is the median of samples shallower than this
SURFACE_BINS = 3  # bins 0, 1, 2 m


@dataclass(frozen=True, eq=False)
class GriddedCast:
    """A cast after the TDA preprocessing: 1 m bins from the surface and its values at the EOF depths.

    `filled_m` are the bins that hold no sample of the cast (filled by interpolation, or above the shallowest
    sample by its value); `notes` start with the cast's warnings, then say what was filled in.
    """

    cast: Cast
    bin_depth_m: np.ndarray  # 0, 1, ..., deepest bin
    bin_c_mps: np.ndarray
    bin_count: np.ndarray  # samples per bin (the surface bins carry the surface-fill count)
    eof_depth_m: np.ndarray
    grid_c_mps: np.ndarray  # c at each EOF depth, NaN below the cast
    notes: tuple[str, ...] = field(default=())
    filled_m: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def covered(self) -> np.ndarray:
        """Mask of the EOF depths the cast covers (where `grid_c_mps` is a number)."""
        return np.isfinite(self.grid_c_mps)

    @property
    def num_covered(self) -> int:
        return int(np.count_nonzero(self.covered))

    @property
    def max_bin_m(self) -> float:
        return float(self.bin_depth_m[-1])

    def fit_problem(self, num_eofs: int) -> str | None:
        """Why this cast cannot be fitted with `num_eofs` EOFs, or None if it can."""
        needed = num_eofs + 1
        if self.num_covered >= needed:
            return None
        covered = self.eof_depth_m[self.covered]
        span = f"{covered[0]:g}-{covered[-1]:g} m" if covered.size else "none"
        return (
            f"{self.cast.label()} reaches {self.max_bin_m:g} m and covers {self.num_covered} of the "
            f"{self.eof_depth_m.size} EOF depths ({span}); a least-squares fit of {num_eofs} EOFs needs at least "
            f"{needed} covered depths (one more than the EOFs, so that the fit has a residual to judge it by)"
        )

    def require_fittable(self, num_eofs: int) -> None:
        problem = self.fit_problem(num_eofs)
        if problem:
            raise TooFewDepthsError(problem)

    def regrid(self, eof_depth_m) -> "GriddedCast":
        """The same bins gridded onto another EOF set's depths."""
        depth = np.asarray(eof_depth_m, dtype=np.float64)
        return GriddedCast(self.cast, self.bin_depth_m, self.bin_c_mps, self.bin_count, depth,
                           _grid(self.bin_depth_m, self.bin_c_mps, depth), self.notes, self.filled_m)

    @property
    def filled_ranges(self) -> str:
        """'0-160, 203' (m): the filled-in bins as ranges, '' when every bin holds samples."""
        return _ranges(self.filled_m.astype(np.int64)) if self.filled_m.size else ""

    def to_json(self) -> dict:
        """The cast's record (provenance, position, warnings) with the gridding: what `cast --json` should carry."""
        filled_eof = self.eof_depth_m[np.isin(self.eof_depth_m, self.filled_m)]
        return {**self.cast.to_json(), "deepest_bin_m": self.max_bin_m, "covered_levels": self.num_covered,
                "levels": int(self.eof_depth_m.size), "filled_depths_m": self.filled_ranges,
                "filled_levels_m": [float(z) for z in filled_eof], "notes": list(self.notes)}


# --------------------------------------------------------------------------------------------- preprocessing


def _round_half_up(depth: np.ndarray) -> np.ndarray:
    # MATLAB round() is half away from zero; every kept sample is positive, so floor(x + 0.5) is the same.
    return np.floor(depth + 0.5).astype(np.int64)


def _grid(bin_depth: np.ndarray, bin_c: np.ndarray, eof_depth: np.ndarray) -> np.ndarray:
    grid = np.full(eof_depth.shape, np.nan)
    covered = eof_depth <= bin_depth[-1]
    # EOF depths are whole metres in practice, where this is exactly "the bin at that depth"; a fractional
    # depth falls between two bins and is interpolated.
    grid[covered] = np.interp(eof_depth[covered], bin_depth, bin_c)
    return grid


def preprocess(cast: Cast, eof_depths_m) -> GriddedCast:
    """Bin `cast` to 1 m and grid it onto `eof_depths_m` (see the module docstring for the exact rules)."""
    eof_depth = np.asarray(eof_depths_m, dtype=np.float64)
    depth, c = cast.depth_m, cast.c_mps
    finite = np.isfinite(depth) & np.isfinite(c)
    keep = finite & (depth >= DISCARD_TOP_M)
    if not np.any(keep):
        raise TooFewDepthsError(f"{cast.label()}: no sample at or below {DISCARD_TOP_M:g} m (the top 2 m are discarded)")
    depth, c = depth[keep], c[keep]
    last_bin = int(math.floor(float(depth.max())))
    if last_bin < SURFACE_BINS:
        raise TooFewDepthsError(f"{cast.label()}: the cast reaches only {depth.max():.2f} m, not a single 1 m bin below the surface fill")
    index = _round_half_up(depth)
    inside = index <= last_bin
    index, c_in = index[inside], c[inside]
    counts = np.bincount(index, minlength=last_bin + 1)
    sums = np.bincount(index, weights=c_in, minlength=last_bin + 1)
    bin_depth = np.arange(last_bin + 1, dtype=np.float64)
    bin_c = np.full(last_bin + 1, np.nan)
    body = slice(SURFACE_BINS, None)
    with np.errstate(invalid="ignore", divide="ignore"):
        bin_c[body] = sums[body] / counts[body]
    bin_count = counts.astype(np.int64)
    notes: list[str] = list(cast.warnings)
    shallow = depth < SURFACE_FILL_BELOW_M
    if np.any(shallow):
        bin_c[:SURFACE_BINS] = np.median(c[shallow])
        bin_count[:SURFACE_BINS] = int(np.count_nonzero(shallow))
    empty = np.flatnonzero(~np.isfinite(bin_c))
    if empty.size:
        filled = np.flatnonzero(np.isfinite(bin_c))
        bin_c[empty] = np.interp(empty, filled, bin_c[filled])
        above, gaps = empty[empty < filled[0]], empty[empty > filled[0]]
        if gaps.size:
            notes.append(f"{gaps.size} empty 1 m bin(s) at {_ranges(gaps)} m interpolated linearly (not measured)")
        if above.size:
            notes.insert(0, f"NOT MEASURED, FILLED IN: {_ranges(above)} m hold the value of the {filled[0]} m bin; the "
                            f"shallowest sample is at {depth.min():.1f} m and none is shallower than "
                            f"{SURFACE_FILL_BELOW_M:g} m for the surface fill")
    dropped = int(np.count_nonzero(~inside))
    if dropped:
        notes.append(f"{dropped} sample(s) below the last whole bin ({last_bin} m) left out, as in the original")
    return GriddedCast(cast, bin_depth, bin_c, bin_count, eof_depth, _grid(bin_depth, bin_c, eof_depth), tuple(notes),
                       empty.astype(np.float64))


def _ranges(indices: np.ndarray) -> str:
    parts, start = [], int(indices[0])
    previous = start
    for value in list(indices[1:]) + [None]:
        if value is not None and int(value) == previous + 1:
            previous = int(value)
            continue
        parts.append(f"{start}" if start == previous else f"{start}-{previous}")
        if value is not None:
            start = previous = int(value)
    return ", ".join(parts)
