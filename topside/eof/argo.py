"""Argo profile files (GDAC NetCDF, single or multi-profile, real-time or delayed mode): the adjusted values where
Argo's quality flags pass, the raw ones where no adjusted exist, every profile with its platform and cycle."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputFormatError
from .profiles import Profiles
from .readers import NetcdfSource, _cf_times, _depth_from_pressure  # the NetCDF readers' file handling and helpers

__all__ = ["ArgoSource", "is_argo"]


#: Argo user's manual, reference table 2: 1 good, 2 probably good, 5 value changed, 8 estimated (interpolated).
#: Rejected: 0 no QC performed, 3 probably bad, 4 bad, 9 missing, and anything else (blank, '6', '7', 'A'...).
ARGO_ACCEPTED_FLAGS = frozenset("1258")
ARGO_PARAMETERS = {"PRES": "pressure_dbar", "TEMP": "temperature_c", "PSAL": "salinity_psu"}


def is_argo(dataset) -> bool:
    """An Argo profile file (GDAC ``R*.nc``, ``D*.nc``, ``*_prof.nc``): DATA_MODE beside PRES, TEMP, PSAL."""
    return "DATA_MODE" in dataset.variables and all(name in dataset.variables for name in ARGO_PARAMETERS)


def _chars(variable, rows: slice) -> np.ndarray:
    """A char variable (N_PROF[, N_LEVELS]) as an array of one-character str, fill and NUL as ' '."""
    variable.set_auto_mask(False)
    raw = np.asarray(variable[rows])
    text = np.char.decode(raw.astype("S1"), "ascii", "replace") if raw.dtype.kind == "S" else raw.astype(str)
    return np.where(np.isin(text, ("", "\x00")), " ", text)


def _argo_values(variable, rows: slice) -> np.ndarray:
    return np.ma.filled(np.ma.asarray(variable[rows]).astype(np.float64), np.nan)


def _argo_parameter(dataset, name: str, rows: slice, reading: dict) -> np.ndarray:
    """(n, levels) values of one parameter: ``<name>_ADJUSTED`` per profile where it has any value, else raw;
    samples whose QC flag is not accepted become NaN. `reading` gets the counts: which variable each profile used,
    and the rejections per flag."""
    raw = _argo_values(dataset.variables[name], rows)
    raw_qc = _chars(dataset.variables[f"{name}_QC"], rows)
    adjusted_name = f"{name}_ADJUSTED"
    if adjusted_name in dataset.variables and f"{adjusted_name}_QC" in dataset.variables:
        adjusted = _argo_values(dataset.variables[adjusted_name], rows)
        adjusted_qc = _chars(dataset.variables[f"{adjusted_name}_QC"], rows)
        use = np.any(np.isfinite(adjusted), axis=1)
    else:
        adjusted, adjusted_qc, use = raw, raw_qc, np.zeros(raw.shape[0], dtype=bool)
    values = np.where(use[:, None], adjusted, raw)
    flags = np.where(use[:, None], adjusted_qc, raw_qc)
    _count(reading, f"argo {name} from {adjusted_name}", int(use.sum()))
    _count(reading, f"argo {name} from raw {name} ({adjusted_name} all fill)", int((~use).sum()))
    rejected = np.isfinite(values) & ~np.isin(flags, tuple(ARGO_ACCEPTED_FLAGS))
    for flag in np.unique(flags[rejected]):
        _count(reading, f"argo {name} QC flag {str(flag)!r} rejected samples", int(np.sum(rejected & (flags == flag))))
    values[rejected] = np.nan
    return values


def _count(reading: dict, key: str, count: int) -> None:
    if count:
        reading[key] = reading.get(key, 0) + count


def _argo_flagged(values: np.ndarray, flags: np.ndarray, name: str, reading: dict) -> np.ndarray:
    """Per-profile values (time, position) with a rejected QC flag set to NaN, counted."""
    bad = np.isfinite(values) & ~np.isin(flags, tuple(ARGO_ACCEPTED_FLAGS))
    for flag in np.unique(flags[bad]):
        _count(reading, f"argo {name} QC flag {str(flag)!r} rejected profiles' {name.lower()}", int(np.sum(bad & (flags == flag))))
    return np.where(bad, np.nan, values)


@dataclass(frozen=True)
class ArgoSource:
    """An Argo GDAC profile file (format of the Argo user's manual: N_PROF x N_LEVELS); chunks are profile ranges.

    Per profile and parameter (PRES, TEMP, PSAL) the adjusted variable is used where it holds any value (delayed
    mode 'D' and adjusted 'A' profiles), the raw one where the adjusted values are all fill (real time 'R'), and
    each sample's own QC flag (``<var>_QC`` or ``<var>_ADJUSTED_QC``, whichever was used) decides whether it is
    kept (`ARGO_ACCEPTED_FLAGS`). JULD_QC and POSITION_QC do the same for time and position. ``PROFILE_<var>_QC``
    only grades the share of good levels, so the level flags are what is applied. Every decision is counted in
    `Profiles.reading`, which the build report shows under ``qc.reading``.
    """

    path: str

    @property
    def description(self) -> str:
        return f"Argo {self.path}"

    def _open(self):
        return NetcdfSource(self.path)._open()

    def chunks(self, profiles_per_chunk: int) -> list[tuple[int, int]]:
        with self._open() as dataset:
            num = len(dataset.dimensions["N_PROF"])
        step = max(1, profiles_per_chunk)
        return [(a, min(a + step, num)) for a in range(0, num, step)]

    def read_all(self) -> Profiles:
        chunks = self.chunks(1 << 62)
        return self.read(chunks[0]) if chunks else Profiles.empty()

    def read(self, chunk: tuple[int, int]) -> Profiles:
        rows = slice(*chunk)
        reading: dict = {}
        with self._open() as dataset:
            if not is_argo(dataset):
                raise InputFormatError(self.path, "not an Argo profile file (needs DATA_MODE, PRES, TEMP, PSAL)")
            values = {key: _argo_parameter(dataset, name, rows, reading) for name, key in ARGO_PARAMETERS.items()}
            ids = self._ids(dataset, rows)
            v = dataset.variables
            juld = _argo_values(v["JULD"], rows)
            if "JULD_QC" in v:
                juld = _argo_flagged(juld, _chars(v["JULD_QC"], rows), "JULD", reading)
            times = _cf_times(juld, getattr(v["JULD"], "units", ""), "standard", self.path)
            lat, lon = _argo_values(v["LATITUDE"], rows), _argo_values(v["LONGITUDE"], rows)
            if "POSITION_QC" in v:
                position_qc = _chars(v["POSITION_QC"], rows)
                lat = _argo_flagged(lat, position_qc, "POSITION", reading)
                lon = np.where(np.isfinite(lat), lon, np.nan)
        pressure = values["pressure_dbar"]
        present = np.isfinite(pressure) & (np.isfinite(values["temperature_c"]) | np.isfinite(values["salinity_psu"]))
        row_start = np.concatenate([[0], np.cumsum(present.sum(axis=1))])
        depth = _depth_from_pressure(pressure[present], np.repeat(lat, present.sum(axis=1)))
        m = int(row_start[-1])
        return Profiles(ids, times, lat, lon, row_start, depth, values["temperature_c"][present],
                        values["salinity_psu"][present], np.full(m, np.nan), reading=reading)

    @staticmethod
    def _ids(dataset, rows: slice) -> np.ndarray:
        """'2900313_000' (platform, cycle; 'D' for a descending profile); the N_PROF index on a repeat."""
        import netCDF4

        v = dataset.variables
        platform = [str(p).strip() for p in netCDF4.chartostring(_chars(v["PLATFORM_NUMBER"], rows).astype("S1"))]
        cycle = np.ma.filled(np.ma.asarray(v["CYCLE_NUMBER"][rows]), -1).astype(int)
        direction = _chars(v["DIRECTION"], rows) if "DIRECTION" in v else np.full(len(platform), "A")
        ids = [f"{p}_{c:03d}{'D' if d == 'D' else ''}" for p, c, d in zip(platform, cycle, direction)]
        seen: set[str] = set()
        out = []
        for index, name in zip(range(rows.start, rows.stop), ids):
            out.append(name if name not in seen else f"{name}#{index}")
            seen.add(name)
        return np.asarray(out)


