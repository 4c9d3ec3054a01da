"""Choosing the mission's EOF set (thesis Fig. 4.7): how well each loaded VO file can reproduce a cast.

For each set, every subset is fitted to the cast (`ranking.fit_subsets`, no ray tracing), and the table gives
the share of subset estimates whose mean error is at most `threshold_mps` (0.5 m/s in the thesis) and the
best error with its subset. A set that cannot be fitted to this cast (too few covered depths) gets a row
that says why instead of numbers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import TooFewDepthsError
from .ingest import Cast, GriddedCast, preprocess
from .ranking import fit_subsets

__all__ = ["SetChoice", "choose_set", "choose_set_text", "GOOD_FIT_MPS"]

GOOD_FIT_MPS = 0.5


@dataclass(frozen=True)
class SetChoice:
    """One EOF set's standing for a cast: how many weight subsets it has and covers, and how many (and what share)
    fit the cast within the threshold."""

    name: str
    set_id: int
    num_eofs: int
    num_subsets: int
    num_covered: int
    good_count: int  # subsets with MAE <= threshold
    good_share: float  # 0..1
    best_mae_mps: float
    best_eofs: tuple[int, ...]
    best_combo: int
    mae_mps: tuple[float, ...]  # every subset's MAE, combo order (for the figure)
    problem: str | None = None


def choose_set(cast: Cast | GriddedCast, eof_sets, threshold_mps: float = GOOD_FIT_MPS) -> list[SetChoice]:
    """One `SetChoice` per EOF set, in the order given (sort them yourself if you want a ranking)."""
    out = []
    for eof_set in eof_sets:
        gridded = cast.regrid(eof_set.depth_m) if isinstance(cast, GriddedCast) else preprocess(cast, eof_set.depth_m)
        try:
            fits = fit_subsets(gridded, eof_set)
        except TooFewDepthsError as exc:
            out.append(SetChoice(eof_set.name, eof_set.set_id, eof_set.num_eofs, 2**eof_set.num_eofs - 1,
                                 gridded.num_covered, 0, 0.0, float("nan"), (), 0, (), str(exc)))
            continue
        best = int(np.argmin(fits.env_mae_mps))
        good = int(np.count_nonzero(fits.env_mae_mps <= threshold_mps))
        out.append(SetChoice(
            eof_set.name, eof_set.set_id, eof_set.num_eofs, len(fits), gridded.num_covered, good, good / len(fits),
            float(fits.env_mae_mps[best]), fits.subsets[best], best + 1, tuple(float(v) for v in fits.env_mae_mps),
        ))
    return out


def choose_set_text(choices: list[SetChoice], threshold_mps: float = GOOD_FIT_MPS) -> str:
    """The choice as an 80-column table."""
    lines = [f"{'EOF set':<22} {'id':>10} {'K':>2} {'depths':>6} {f'<= {threshold_mps:g} m/s':>12} {'best MAE':>9}  best EOFs"]
    for c in choices:
        if c.problem:
            lines.append(f"{c.name[:22]:<22} {c.set_id:>#10x} {c.num_eofs:>2} {c.num_covered:>6}  cannot fit: too few covered depths")
            continue
        share = f"{100 * c.good_share:5.1f} % ({c.good_count})"
        lines.append(f"{c.name[:22]:<22} {c.set_id:>#10x} {c.num_eofs:>2} {c.num_covered:>6} {share:>12} "
                     f"{c.best_mae_mps:>9.3f}  {' '.join(map(str, c.best_eofs))}")
    return "\n".join(lines)
