"""The Beaufort Lens: duct geometry and strength per profile, and summaries by year, month and map cell.

Per profile (thesis chapter 3; digest section 9), after QC and 1 m bin averaging:

- the *knee* (duct top) is a local sound speed maximum inside the search depths, found by `scipy.signal.find_peaks`
  with a minimum prominence (m/s) and a minimum spacing between candidates (m);
- the *duct bottom* is the first depth below the knee where c returns to the knee value (interpolated between the
  1 m points); a knee without one (c never recovers within the profile) makes no duct;
- kappa, the thesis' integral duct strength, is the area between the knee value and the profile,
  ``kappa = integral_{knee}^{bottom} (c_knee - c(z)) dz`` (m^2/s, trapezoid rule on the 1 m points plus the exact
  partial segment at the bottom);
- Duda's geometric parameter ``P = (c_knee - c_min) * (z_bottom - z_knee)`` (m^2/s). For a triangular duct
  kappa = P / 2 exactly; the thesis found kappa ~ 0.61 P over the ITP archive;
- only the duct with the largest kappa is kept;
- the temperature difference across the duct is ``T(knee) - min T`` between knee and bottom: the warm Pacific
  Summer Water of the lens against the cold winter water beneath it;
- the surface layer depth (SLD) is the first depth where potential density (TEOS-10 sigma0, `gsw`) exceeds its
  value at the reference depth (10 m, as de Boyer Montegut et al. 2004, or the shallowest sample if deeper) by
  0.25 kg/m^3; the mixed layer depth (MLD) uses 0.01 kg/m^3. The reference depth keeps near-surface sample noise
  (ice-hut warming, XCTD start-up) out of the criterion. Where the position is unknown,
  Absolute Salinity is taken as Reference Salinity (`gsw.SR_from_SP`); the Absolute Salinity anomaly is below
  0.01 g/kg in the upper Arctic Ocean.

A profile counts only if it has data over `required_m` (40-300 m, as the thesis' 30,465 "valid" ITP profiles).
Duct classes are kappa bands of 90 m^2/s, the weak-duct threshold: 0-90, 90-180, 180-270, 270-360, 360-720, >720.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .errors import BuildConfigError
from .profiles import Profiles
from .qc import QcConfig, QcCounts, clean_profiles

__all__ = ["DuctConfig", "DuctResult", "duct_metrics", "analyse_profiles", "summarise", "KAPPA_CLASS_EDGES", "kappa_class"]

KAPPA_CLASS_EDGES = (0.0, 90.0, 180.0, 270.0, 360.0, 720.0)
WEAK_DUCT_M2PS = 90.0


@dataclass(frozen=True)
class DuctConfig:
    resolution_m: float = 1.0
    prominence_mps: float = 0.5
    spacing_m: float = 20.0
    search_m: tuple[float, float] = (20.0, 300.0)
    required_m: tuple[float, float] = (40.0, 300.0)
    sld_threshold_kgm3: float = 0.25
    mld_threshold_kgm3: float = 0.01
    layer_reference_m: float = 10.0
    qc: QcConfig = QcConfig()

    def validate(self) -> None:
        self.qc.validate()
        for name in ("resolution_m", "spacing_m", "sld_threshold_kgm3", "mld_threshold_kgm3"):
            if not getattr(self, name) > 0:
                raise BuildConfigError(name, getattr(self, name), "must be positive")
        if self.prominence_mps < 0:
            raise BuildConfigError("prominence_mps", self.prominence_mps, "must be >= 0 m/s")
        for name in ("search_m", "required_m"):
            low, high = getattr(self, name)
            if not 0 <= low < high:
                raise BuildConfigError(name, (low, high), "needs 0 <= MIN < MAX (m)")


@dataclass(frozen=True)
class DuctResult:
    """One profile's duct. Lengths in m, speeds in m/s, kappa and P in m^2/s, temperatures in degC; NaN if none."""

    profile_id: str
    time: np.datetime64
    lat_deg: float
    lon_deg: float
    status: str  # "duct", "no_knee", "no_bottom" or "insufficient_coverage"
    knee_depth_m: float = np.nan
    knee_c_mps: float = np.nan
    bottom_depth_m: float = np.nan
    min_depth_m: float = np.nan
    min_c_mps: float = np.nan
    kappa_m2ps: float = np.nan
    duda_p_m2ps: float = np.nan
    delta_t_c: float = np.nan
    sld_m: float = np.nan
    mld_m: float = np.nan

    @property
    def has_duct(self) -> bool:
        return self.status == "duct"

    def as_dict(self) -> dict:
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["time"] = None if np.isnat(self.time) else str(self.time)
        out["kappa_class"] = kappa_class(self.kappa_m2ps) if self.has_duct else "no duct"
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in out.items()}


def kappa_class(kappa_m2ps: float) -> str:
    edges = KAPPA_CLASS_EDGES
    for low, high in zip(edges[:-1], edges[1:]):
        if kappa_m2ps < high:
            return f"{low:g}-{high:g}"
    return f">{edges[-1]:g}"


def _first_crossing(depth: np.ndarray, values: np.ndarray, start: int, level: float, rising: bool = True) -> tuple[float, int]:
    """Depth where `values` first reaches `level` after index `start` (interpolated), and the index after it."""
    tail = values[start + 1:]
    hits = np.flatnonzero(tail >= level if rising else tail <= level)
    if hits.size == 0:
        return np.nan, -1
    i = start + 1 + int(hits[0])
    v0, v1 = values[i - 1], values[i]
    fraction = 1.0 if v1 == v0 else (level - v0) / (v1 - v0)
    return float(depth[i - 1] + fraction * (depth[i] - depth[i - 1])), i


def _layer_depth(depth: np.ndarray, sigma0: np.ndarray, threshold: float, reference_m: float) -> float:
    good = np.isfinite(sigma0)
    if good.sum() < 2:
        return np.nan
    z, s = depth[good], sigma0[good]
    start = int(np.searchsorted(z, reference_m)) if z[0] < reference_m else 0
    if start >= z.size - 1:
        return np.nan
    reference = float(np.interp(max(reference_m, z[0]), z, s))
    crossing, _ = _first_crossing(z, s, start, reference + threshold)
    return crossing


def duct_metrics(depth_m, c_mps, temperature_c=None, sigma0_kgm3=None, config: DuctConfig = DuctConfig(),
                 meta: tuple = ("profile", np.datetime64("NaT"), np.nan, np.nan)) -> DuctResult:
    """The duct of one profile given on increasing depths (any spacing; resampled to `resolution_m`)."""
    from scipy.signal import find_peaks

    z = np.asarray(depth_m, dtype=np.float64)
    c = np.asarray(c_mps, dtype=np.float64)
    t = np.full(z.shape, np.nan) if temperature_c is None else np.asarray(temperature_c, dtype=np.float64)
    sig = np.full(z.shape, np.nan) if sigma0_kgm3 is None else np.asarray(sigma0_kgm3, dtype=np.float64)
    good = np.isfinite(z) & np.isfinite(c)
    layers = dict(sld_m=_layer_depth(z, sig, config.sld_threshold_kgm3, config.layer_reference_m),
                  mld_m=_layer_depth(z, sig, config.mld_threshold_kgm3, config.layer_reference_m))
    if good.sum() < 3 or z[good].min() > config.required_m[0] or z[good].max() < config.required_m[1]:
        return DuctResult(*meta, "insufficient_coverage", **layers)
    grid, speed, temperature = _resample(z[good], c[good], t[good], config.resolution_m)
    window = (grid >= config.search_m[0]) & (grid <= config.search_m[1])
    distance = max(1, int(round(config.spacing_m / config.resolution_m)))
    peaks, _ = find_peaks(speed, prominence=config.prominence_mps if config.prominence_mps > 0 else None, distance=distance)
    peaks = peaks[window[peaks]]
    if peaks.size == 0:
        return DuctResult(*meta, "no_knee", **layers)
    best = None
    for k in peaks:
        c_knee = speed[k]
        bottom, after = _first_crossing(grid, speed, k, c_knee)
        if after < 0:
            continue
        inside = slice(k, after)  # points knee .. last point before the crossing
        deficit = c_knee - speed[inside]
        kappa = float(np.trapezoid(deficit, grid[inside]) + 0.5 * deficit[-1] * (bottom - grid[after - 1]))
        if best is None or kappa > best[0]:
            j = k + int(np.argmin(speed[inside]))
            t_inside = temperature[inside]
            delta_t = float(temperature[k] - np.nanmin(t_inside)) if np.any(np.isfinite(t_inside)) else np.nan
            best = (kappa, grid[k], c_knee, bottom, grid[j], speed[j], delta_t)
    if best is None:
        return DuctResult(*meta, "no_bottom", knee_depth_m=float(grid[peaks[0]]), knee_c_mps=float(speed[peaks[0]]), **layers)
    kappa, z_knee, c_knee, bottom, z_min, c_min, delta_t = best
    return DuctResult(*meta, "duct", float(z_knee), float(c_knee), float(bottom), float(z_min), float(c_min), kappa,
                      float((c_knee - c_min) * (bottom - z_knee)), delta_t, **layers)


def _resample(z: np.ndarray, c: np.ndarray, t: np.ndarray, resolution: float):
    """Bin means on a regular grid (dense casts lose their sample noise), linear interpolation across empty bins."""
    first = int(np.round(z[0] / resolution))
    index = np.round(z / resolution).astype(np.int64) - first  # bins centred on multiples of the resolution
    size = int(index[-1]) + 1
    grid = resolution * (first + np.arange(size))

    def binned(values):
        # Bin means of depth and value together, then interpolation onto the grid: a gradient inside a bin
        # whose samples sit off-centre does not bias the value.
        ok = np.isfinite(values)
        n = np.bincount(index[ok], minlength=size)
        have = n > 0
        if have.sum() < 2:
            return np.full(size, np.nan)
        depth = np.bincount(index[ok], weights=z[ok], minlength=size)[have] / n[have]
        mean = np.bincount(index[ok], weights=values[ok], minlength=size)[have] / n[have]
        return np.interp(grid, depth, mean)

    return grid, binned(c), binned(t)


def _sigma0(profiles: Profiles) -> np.ndarray:
    import gsw

    owner = profiles.sample_profile
    lat = profiles.lat_deg[owner]
    lon = profiles.lon_deg[owner]
    known = np.isfinite(lat) & np.isfinite(lon)
    pressure = gsw.p_from_z(-profiles.depth_m, np.where(np.isfinite(lat), lat, 45.0))
    sp = profiles.salinity_psu
    sa = np.where(known, gsw.SA_from_SP(sp, pressure, np.where(known, lon, 0.0), np.where(known, lat, 0.0)), gsw.SR_from_SP(sp))
    ct = gsw.CT_from_t(sa, profiles.temperature_c, pressure)
    return np.asarray(gsw.sigma0(sa, ct), dtype=np.float64)


def analyse_profiles(profiles: Profiles, config: DuctConfig = DuctConfig(), progress=None,
                     section_depths_m=None) -> tuple[list[DuctResult], QcCounts, np.ndarray | None]:
    """QC, then `duct_metrics` for every profile; the QC counts say what was removed on the way.

    With `section_depths_m`, also returns each profile's sound speed there (float32, NaN outside the profile),
    for the heat map of profiles by duct class.
    """
    config.validate()
    clean, counts = clean_profiles(profiles, config.qc)
    sigma0 = _sigma0(clean) if len(clean) else np.empty(0)
    results = []
    sections = None if section_depths_m is None else np.full((len(clean), len(section_depths_m)), np.nan, np.float32)
    for i in range(len(clean)):
        if progress is not None and i and i % 10000 == 0:
            progress(f"duct analysis: {i} of {len(clean)} profiles")
        s = slice(clean.row_start[i], clean.row_start[i + 1])
        meta = (str(clean.profile_id[i]), clean.time[i], float(clean.lat_deg[i]), float(clean.lon_deg[i]))
        results.append(duct_metrics(clean.depth_m[s], clean.sound_speed_mps[s], clean.temperature_c[s], sigma0[s], config, meta))
        if sections is not None:
            good = np.isfinite(clean.sound_speed_mps[s])
            z, c = clean.depth_m[s][good], clean.sound_speed_mps[s][good]
            if z.size >= 2:
                sections[i] = np.interp(section_depths_m, z, c, left=np.nan, right=np.nan)
    return results, counts, sections


def _stats(rows: list[DuctResult]) -> dict:
    ducts = [r for r in rows if r.has_duct]
    out = {"profiles": len(rows), "ducts": len(ducts)}
    if not ducts:
        return out
    kappa = np.array([r.kappa_m2ps for r in ducts])
    p = np.array([r.duda_p_m2ps for r in ducts])

    def median(name):
        values = np.array([getattr(r, name) for r in ducts], dtype=float)
        values = values[np.isfinite(values)]
        return float(np.median(values)) if values.size else None

    out.update({
        "kappa_median_m2ps": float(np.median(kappa)),
        "kappa_quartiles_m2ps": [float(v) for v in np.percentile(kappa, [25, 75])],
        "kappa_over_p_median": float(np.median(kappa / p)),
        "weak_fraction": float(np.mean(kappa < WEAK_DUCT_M2PS)),
        "knee_depth_median_m": median("knee_depth_m"),
        "bottom_depth_median_m": median("bottom_depth_m"),
        "delta_t_median_c": median("delta_t_c"),
        "sld_median_m": median("sld_m"),
    })
    return out


def summarise(results: list[DuctResult], map_cell_deg: tuple[float, float] = (1.0, 2.0)) -> dict:
    """Overall, per-year, per-month and per-map-cell statistics of the profiles with enough coverage."""
    valid = [r for r in results if r.status != "insufficient_coverage"]
    statuses = {}
    for r in results:
        statuses[r.status] = statuses.get(r.status, 0) + 1
    classes = {}
    for r in valid:
        label = kappa_class(r.kappa_m2ps) if r.has_duct else "no duct"
        classes[label] = classes.get(label, 0) + 1

    def grouped(key):
        groups: dict = {}
        for r in valid:
            k = key(r)
            if k is not None:
                groups.setdefault(k, []).append(r)
        return {str(k): _stats(v) for k, v in sorted(groups.items())}

    def year(r):
        return None if np.isnat(r.time) else int(str(r.time)[:4])

    def month(r):
        return None if np.isnat(r.time) else int(str(r.time)[5:7])

    dlat, dlon = map_cell_deg

    def cell(r):
        if not (np.isfinite(r.lat_deg) and np.isfinite(r.lon_deg)):
            return None
        return (float(np.floor(r.lat_deg / dlat) * dlat), float(np.floor(r.lon_deg / dlon) * dlon))

    return {
        "overall": _stats(valid),
        "status": statuses,
        "classes": classes,
        "by_year": grouped(year),
        "by_month": grouped(month),
        "by_map_cell": grouped(cell),
        "map_cell_deg": list(map_cell_deg),
    }
