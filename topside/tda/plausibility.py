"""Is the cast inside what the EOF set was trained on, and can a ranked row's weights be sent at all?

The ranking always produces rows: least squares fits *some* weights to any cast. A temperate cast against the
Arctic set ranks 64 rows whose weights (150-290 m/s) are extrapolations no training profile ever had, outside
the codec's 16-bit field and far outside what the vehicle accepts. This module says so before anyone chooses.

- `training_check(gridded, eof_set)`: the closest profile the set can make with every weight inside its EOF's
  KDE support (bounded least squares on the EOF depths the cast covers). Its largest |residual| and the depth of
  it are the figure: how far, in m/s and where, the cast lies from anything the set spans within its training.
  Beyond `TRAINED_RESIDUAL_MPS` the cast is outside the set. The ten ICEX20 casts leave 0.6-3.6 m/s against
  the ICEX20 set (cast 8, the farthest, at 40 m); the real temperate casts of tests/data/casts 22-101 m/s.
- `WeightBounds.for_set(eof_set, kde_margin, wire)`: per EOF the KDE support (the training), what the vehicle
  accepts (that support widened by the vehicle's `kde_margin`: `onboard.daemon.state.weight_bounds`, the very
  function the vehicle runs) and the wire's range (the codec's `EofWeight.weight` min/max).
- `check_row(weights, eofs, bounds)`: a `RowCheck` per ranked row: sendable or not, which EOFs lie outside the
  training KDE, and for an unsendable row the sentence `choose` refuses with (the EOF, its weight, the bound).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .ingest import GriddedCast

__all__ = ["TRAINED_RESIDUAL_MPS", "TrainingCheck", "WeightBounds", "WeightIssue", "RowCheck", "training_check",
           "check_row"]

#: A cast whose closest in-support profile leaves more than this anywhere is outside the set's training (m/s).
#: Between the ICEX20 casts' 3.6 m/s at most and the temperate casts' 22 m/s at least; a few m/s is also where
#: the thesis' ranging errors stop being decimetres.
TRAINED_RESIDUAL_MPS = 5.0


@dataclass(frozen=True)
class TrainingCheck:
    """How far a cast lies from the profiles the set spans with weights inside the KDE supports."""

    set_name: str
    cast_label: str
    residual_max_mps: float  # largest |cast - closest in-support profile| over the covered EOF depths
    residual_depth_m: float  # where it is
    residual_rms_mps: float
    mean_deviation_max_mps: float  # largest |cast - the set's mean profile (baseval)|
    mean_deviation_depth_m: float
    levels: int  # covered EOF depths compared
    weights_mps: tuple[float, ...]  # the in-support weights of the closest profile
    threshold_mps: float = TRAINED_RESIDUAL_MPS

    @property
    def outside(self) -> bool:
        return self.residual_max_mps > self.threshold_mps

    def text(self) -> str:
        """One sentence with the figures (empty when the cast is inside the set's training)."""
        if not self.outside:
            return ""
        return (f"{self.cast_label} lies outside what set {self.set_name} was trained on:"
                f" {self.residual_max_mps:.1f} m/s at {self.residual_depth_m:g} m ({self.residual_rms_mps:.1f} rms over"
                f" {self.levels} levels; limit {self.threshold_mps:g}) from the nearest profile its EOFs span with"
                f" weights inside their KDE supports, {self.mean_deviation_max_mps:.1f} m/s from its mean profile"
                f" at {self.mean_deviation_depth_m:g} m. The fits extrapolate")

    def to_json(self) -> dict:
        return {"outside_training": self.outside, "set": self.set_name, "cast": self.cast_label,
                "residual_max_mps": round(self.residual_max_mps, 3), "residual_depth_m": self.residual_depth_m,
                "residual_rms_mps": round(self.residual_rms_mps, 3), "threshold_mps": self.threshold_mps,
                "mean_deviation_max_mps": round(self.mean_deviation_max_mps, 3),
                "mean_deviation_depth_m": self.mean_deviation_depth_m, "levels": self.levels}


def training_check(gridded: GriddedCast, eof_set, threshold_mps: float = TRAINED_RESIDUAL_MPS,
                   set_name: str | None = None, cast_label: str | None = None) -> TrainingCheck:
    """Fit the cast with all EOFs, each weight bounded to its KDE support, and measure what is left."""
    from scipy.optimize import lsq_linear

    if not np.array_equal(gridded.eof_depth_m, eof_set.depth_m):
        gridded = gridded.regrid(eof_set.depth_m)
    gridded.require_fittable(eof_set.num_eofs)
    covered = gridded.covered
    depth = eof_set.depth_m[covered]
    deviation = gridded.grid_c_mps[covered] - eof_set.baseval_mps[covered]
    basis = eof_set.eofs.T[covered]
    low, high = eof_set.kde_weight_mps[:, 0], eof_set.kde_weight_mps[:, -1]
    fit = lsq_linear(basis, deviation, bounds=(low, high))
    residual = deviation - basis @ fit.x
    worst, far = int(np.argmax(np.abs(residual))), int(np.argmax(np.abs(deviation)))
    return TrainingCheck(
        set_name=set_name or eof_set.name, cast_label=cast_label or gridded.cast.label(), residual_max_mps=float(abs(residual[worst])),
        residual_depth_m=float(depth[worst]), residual_rms_mps=float(np.sqrt(np.mean(residual ** 2))),
        mean_deviation_max_mps=float(abs(deviation[far])), mean_deviation_depth_m=float(depth[far]),
        levels=int(depth.size), weights_mps=tuple(float(w) for w in fit.x), threshold_mps=threshold_mps)


@dataclass(frozen=True)
class WeightBounds:
    """The three ranges a weight is held against, per EOF (m/s)."""

    set_name: str
    kde: tuple[tuple[float, float], ...]  # the training KDE's support
    vehicle: tuple[tuple[float, float], ...]  # what the vehicle accepts: kde widened by kde_margin
    wire: tuple[float, float]  # what EnvironmentUpdate can carry
    kde_margin: float

    @classmethod
    def for_set(cls, eof_set, kde_margin: float, wire: tuple[float, float], set_name: str | None = None) -> "WeightBounds":
        from onboard.daemon import weight_bounds

        kde = tuple((float(x[0]), float(x[-1])) for x in eof_set.kde_weight_mps)
        vehicle = tuple((float(lo), float(hi)) for lo, hi in weight_bounds(eof_set, kde_margin))
        return cls(set_name or eof_set.name, kde, vehicle, (float(wire[0]), float(wire[1])), float(kde_margin))


@dataclass(frozen=True)
class WeightIssue:
    """One weight outside one bound. `bound` is "wire" (the codec cannot carry it), "vehicle" (the vehicle would
    answer OUT_OF_BOUNDS) or "kde" (outside the training, yet accepted)."""

    eof: int  # 1-based
    weight_mps: float
    bound: str
    low_mps: float
    high_mps: float


@dataclass(frozen=True)
class RowCheck:
    """What the bounds say about one row's weights."""

    issues: tuple[WeightIssue, ...]
    bounds: WeightBounds

    @property
    def sendable(self) -> bool:
        return not any(i.bound in ("wire", "vehicle") for i in self.issues)

    @property
    def outside_kde(self) -> tuple[int, ...]:
        return tuple(sorted({i.eof for i in self.issues}))

    @property
    def mark(self) -> str:
        """The ranking table's `send` column: ok, kde (sendable, outside the training KDE) or NO."""
        return "NO" if not self.sendable else ("kde" if self.issues else "ok")

    def first_refusal(self) -> WeightIssue | None:
        """The issue `choose` names: the first EOF that cannot be sent, the wire's bound before the vehicle's."""
        hard = [i for i in self.issues if i.bound in ("wire", "vehicle")]
        return min(hard, key=lambda i: (i.eof, i.bound != "wire")) if hard else None

    def refusal(self) -> str | None:
        """The sentence that refuses the row: the EOF, its weight, the bound it breaks and where that comes from."""
        first = self.first_refusal()
        if first is None:
            return None
        b = self.bounds
        k = first.eof - 1
        kde_lo, kde_hi = b.kde[k]
        veh_lo, veh_hi = b.vehicle[k]
        vehicle = (f"the vehicle accepts {veh_lo:.3f}..{veh_hi:.3f} m/s (EOF {first.eof}'s KDE support"
                   f" {kde_lo:.3f}..{kde_hi:.3f} widened by kde_margin {b.kde_margin:g})")
        if first.bound == "wire":
            text = (f"EOF {first.eof}'s weight {first.weight_mps:.3f} m/s is outside the codec's bounds"
                    f" {b.wire[0]:g}..{b.wire[1]:g} m/s (EofWeight.weight), and {vehicle}")
        else:
            text = f"EOF {first.eof}'s weight {first.weight_mps:.3f} m/s is outside what {vehicle}"
        others = sorted({i.eof for i in self.issues if i.bound in ("wire", "vehicle")} - {first.eof})
        if others:
            text += f"; EOF{'s' if len(others) > 1 else ''} {', '.join(map(str, others))} too"
        return text

    def to_json(self) -> dict:
        first = self.first_refusal()
        return {"sendable": self.sendable, "send": self.mark, "outside_kde_eofs": list(self.outside_kde),
                "refusal": self.refusal(),
                "refused_eof": first.eof if first else None, "refused_bound": first.bound if first else None}


def check_row(weights, eofs, bounds: WeightBounds) -> RowCheck:
    """Hold each weight against the bounds: every weight sent (unused ones are sent as 0) against the wire and the
    vehicle; the EOFs in use also against the training KDE."""
    issues = []
    used = set(eofs)
    for k, weight in enumerate(weights):
        w = float(weight)
        eof = k + 1
        wire_lo, wire_hi = bounds.wire
        veh_lo, veh_hi = bounds.vehicle[k]
        kde_lo, kde_hi = bounds.kde[k]
        if not wire_lo <= w <= wire_hi:
            issues.append(WeightIssue(eof, w, "wire", wire_lo, wire_hi))
        if not veh_lo <= w <= veh_hi:
            issues.append(WeightIssue(eof, w, "vehicle", veh_lo, veh_hi))
        elif eof in used and not kde_lo <= w <= kde_hi:
            issues.append(WeightIssue(eof, w, "kde", kde_lo, kde_hi))
    return RowCheck(tuple(issues), bounds)
