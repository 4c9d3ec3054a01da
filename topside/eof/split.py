"""The 70/15/15 split of a large training set, and the test-set reconstruction MAE against K and smoothing factor.

Each profile goes to training, test or validation by a seeded hash of its id (not of its position), so the split
does not depend on file order or chunking. The EOFs are built from the training profiles alone (its own coverage
plan and mean); test and validation profiles are gridded and screened by the training plan, projected on the
first K smoothed EOFs, and the MAE is taken over their observed values at covered levels (the residual the TDA's
environmental penalty measures). The table reproduces thesis Fig. 6.3: the MAE falls with K and rises with the
smoothing factor; the validation set scores the configuration chosen on the test set.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, replace

import numpy as np

from .build import BuildConfig, anomalies, apply_plan, decompose_svd, finish_shapes, grid_chunk, make_plan, pass_level_stats, Gridded
from .errors import BuildConfigError, TrainingSetError
from .profiles import Profiles

__all__ = ["split_labels", "SplitTable", "evaluate_split", "SPLIT_FRACTIONS"]

SPLIT_FRACTIONS = (0.70, 0.15, 0.15)
NAMES = ("training", "test", "validation")


def split_labels(profile_id: np.ndarray, seed: int = 0, fractions=SPLIT_FRACTIONS) -> np.ndarray:
    """0 (training), 1 (test) or 2 (validation) per profile, from a seeded BLAKE2 hash of the id."""
    if len(fractions) != 3 or abs(sum(fractions) - 1.0) > 1e-9 or min(fractions) <= 0:
        raise BuildConfigError("split fractions", fractions, "need three positive fractions that add up to 1")
    key = str(seed).encode()
    u = np.array([int.from_bytes(hashlib.blake2b(str(pid).encode(), digest_size=8, key=key).digest(), "big")
                  for pid in profile_id], dtype=np.float64) / 2.0**64
    edges = np.cumsum(fractions)[:2]
    return np.searchsorted(edges, u, side="right")


@dataclass(frozen=True)
class SplitTable:
    ks: tuple[int, ...]
    factors: tuple[float, ...]
    method: str
    test_mae_mps: np.ndarray  # (len(ks), len(factors))
    validation_mae_mps: float  # at the build's K and smoothing factor
    chosen: tuple[int, float]
    counts: dict  # profiles per set

    def as_dict(self) -> dict:
        return {"k": list(self.ks), "smoothing_factors": list(self.factors), "method": self.method,
                "test_mae_mps": self.test_mae_mps.tolist(), "validation_mae_mps": self.validation_mae_mps,
                "chosen": {"k": self.chosen[0], "smoothing_factor": self.chosen[1]}, "profiles": self.counts}

    def format(self) -> str:
        head = "   K " + "".join(f"  f={f:<5g}" for f in self.factors)
        rows = [f"test-set MAE (m/s) of the {self.method} EOFs built on the training set", head]
        for i, k in enumerate(self.ks):
            rows.append(f"{k:>4} " + "".join(f"  {v:7.4f}" for v in self.test_mae_mps[i]))
        rows.append(f"validation MAE at K = {self.chosen[0]}, f = {self.chosen[1]:g}: {self.validation_mae_mps:.4f} m/s;"
                    f" profiles {self.counts}")
        return "\n".join(rows)


def _rows(g: Gridded, mask: np.ndarray) -> Gridded:
    return Gridded(g.values[mask], g.profile_id[mask], g.time[mask], g.lat_deg[mask], g.lon_deg[mask], g.qc)


def _mae(kept, mean, eofs: np.ndarray) -> float:
    if not len(kept.values):
        return float("nan")
    a = anomalies(kept, mean)
    projector = np.linalg.solve(eofs @ eofs.T, eofs)
    residual = (a - (a @ projector.T) @ eofs)[kept.observed]
    return float(np.abs(residual).mean())


def evaluate_split(profiles: Profiles, config: BuildConfig, factors=(0.0, 0.1, 0.2, 0.3, 0.4, 0.6), seed: int = 0,
                   k_max: int | None = None, chosen_k: int | None = None) -> tuple[SplitTable, np.ndarray]:
    """The MAE table and the split labels of `profiles` (build the final set from the label-0 profiles)."""
    method = config.smoothing if config.smoothing != "none" else "sgolay"
    g = grid_chunk(profiles, config)
    labels = split_labels(g.profile_id, seed)
    counts = {NAMES[i]: int(np.sum(labels == i)) for i in range(3)}
    if min(counts.values()) < 2:
        raise TrainingSetError(f"the split leaves too few profiles in a set ({counts}); the split is for large sets")
    train = _rows(g, labels == 0)
    plan = make_plan(pass_level_stats(train), config)
    kept = {i: apply_plan(_rows(g, labels == i), plan, config) for i in range(3)}
    dec = decompose_svd(kept[0])
    limit = min(k_max or config.max_k, kept[0].values.shape[0] - 1, plan.levels_m.size)
    ks = tuple(range(1, limit + 1))
    table = np.full((len(ks), len(factors)), np.nan)
    full = {}
    for j, factor in enumerate(factors):
        shapes = finish_shapes(dec, replace(config, k=limit, smoothing=method if factor > 0 else "none", smoothing_factor=factor))
        full[factor] = shapes.eofs
        for i, k in enumerate(ks):
            table[i, j] = _mae(kept[1], dec.mean_mps, shapes.eofs[:k])
    k_chosen = chosen_k or min(limit, config.k or limit)
    factor_chosen = config.smoothing_factor if config.smoothing != "none" else 0.0
    if factor_chosen not in full:
        shapes = finish_shapes(dec, replace(config, k=limit, smoothing=method if factor_chosen > 0 else "none"))
        full[factor_chosen] = shapes.eofs
    validation = _mae(kept[2], dec.mean_mps, full[factor_chosen][:k_chosen])
    return SplitTable(ks, tuple(float(f) for f in factors), method, table, validation, (k_chosen, factor_chosen), counts), labels
