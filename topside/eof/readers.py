"""Profile inputs: long-format CSV, CF discrete-sampling-geometry NetCDF, WHOI ITP ``grd`` text; read whole or by chunk.

Every input is a *source*: a small picklable object that lists its chunks (groups of whole profiles) and reads one
chunk into `Profiles`. The in-memory build reads them all; the Dask build reads each chunk on a worker, so a source
must only hold paths and numbers. Pressure is converted to depth with Saunders (1981) at the profile's latitude
(45 deg when unknown), the same conversion the acoustic core uses.

CSV (long format, one sample per row, rows grouped by profile). Column names are matched case-insensitively:

=================== ==========================================================================
meaning             accepted names
=================== ==========================================================================
profile id          profile_id, profile, cast, station, source, id
time (ISO 8601)     time, utc_time, datetime, date, local_time_akt
latitude            lat, latitude, lat_deg
longitude (deg E)   lon, longitude, lon_deg
depth (m, down)     depth_m, depth
pressure (dbar)     pressure_dbar, pressure, pres
temperature (degC)  temperature_c, temperature, temp, t
salinity (PSU)      salinity_psu, salinity, psal, sp, s
sound speed (m/s)   sound_speed_mps, sound_speed, c
=================== ==========================================================================

NetCDF: CF-1.8 ``featureType = "profile"``, either a contiguous ragged array (a count variable carrying
``sample_dimension``) or an orthogonal / incomplete multidimensional array (profile x level). Variables are found by
``standard_name``: ``sea_water_temperature``, ``sea_water_practical_salinity``, ``speed_of_sound_in_sea_water``,
``depth`` (or ``sea_water_pressure``), ``latitude``, ``longitude``, ``time``; the id by ``cf_role = "profile_id"``.

Argo: GDAC profile files (``R*.nc``, ``D*.nc``, ``*_prof.nc``) are recognised by their DATA_MODE variable and read
by `ArgoSource`: adjusted values where present, the Argo QC flags applied, every choice counted (see its docstring).

ITP: one profile per ``itp*grd*.dat`` file (thesis-algorithms section 5.1). Line 2 holds year, fractional day of
year (1.0 = 1 January 00:00), longitude (deg E), latitude and the number of levels; data start at line 4. Level 3
("final") files have pressure, temperature, salinity, nobs; level 2 ("grddata") files have year, day, pressure,
temperature, salinity. A level-3 file whose first column averages above 2000 actually holds years, and is read
as level 2, as the original reader does.
"""

from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from onboard.acoustics import pressure_to_depth

from .errors import InputFormatError
from .profiles import Profiles

__all__ = ["CsvSource", "NetcdfSource", "ItpSource", "read_itp_file", "write_profiles_netcdf"]

_CSV_ALIASES = {
    "profile_id": ("profile_id", "profile", "cast", "station", "source", "id"),
    "time": ("time", "utc_time", "datetime", "date", "local_time_akt"),
    "lat_deg": ("lat", "latitude", "lat_deg"),
    "lon_deg": ("lon", "longitude", "lon_deg"),
    "depth_m": ("depth_m", "depth"),
    "pressure_dbar": ("pressure_dbar", "pressure", "pres"),
    "temperature_c": ("temperature_c", "temperature", "temp", "t"),
    "salinity_psu": ("salinity_psu", "salinity", "psal", "sp", "s"),
    "sound_speed_mps": ("sound_speed_mps", "sound_speed", "c"),
}


def _depth_from_pressure(pressure_dbar: np.ndarray, lat_deg: np.ndarray) -> np.ndarray:
    lat = np.where(np.isfinite(lat_deg), lat_deg, 45.0)
    return np.asarray(pressure_to_depth(pressure_dbar, lat), dtype=np.float64)


def _parse_time(text: str, path: str, line: int) -> np.datetime64:
    text = text.strip()
    if not text:
        return np.datetime64("NaT")
    try:
        return np.datetime64(text.rstrip("Zz").replace(" ", "T"), "s")
    except ValueError:
        raise InputFormatError(path, f"time {text!r} is not ISO 8601 (e.g. 2020-03-09T06:05:00)", line) from None


def _float(text: str, path: str, line: int, column: str) -> float:
    text = text.strip()
    if not text or text.lower() in ("nan", "na", "null"):
        return np.nan
    try:
        return float(text)
    except ValueError:
        raise InputFormatError(path, f"column {column!r} is not a number: {text!r}", line) from None


# --------------------------------------------------------------------------------------------------- CSV

@dataclass(frozen=True)
class CsvSource:
    """A long-format CSV file, rows grouped by profile (see the module docstring)."""

    path: str
    id_column: str | None = None

    @property
    def description(self) -> str:
        return f"CSV {self.path}"

    def _columns(self) -> tuple[dict[str, int], int]:
        """Column index per meaning, and the byte offset where the data rows start."""
        path = Path(self.path)
        if not path.is_file():
            raise InputFormatError(self.path, "no such file")
        with path.open("rb") as handle:
            header = handle.readline()
            data_start = handle.tell()
        names = [n.strip().lower() for n in next(csv.reader([header.decode("utf-8-sig")]))]
        found = {}
        for meaning, aliases in _CSV_ALIASES.items():
            if meaning == "profile_id" and self.id_column:
                aliases = (self.id_column.lower(),)
            for alias in aliases:
                if alias in names:
                    found[meaning] = names.index(alias)
                    break
        if "profile_id" not in found:
            raise InputFormatError(self.path, f"no profile id column (one of {_CSV_ALIASES['profile_id']}); columns are {names}")
        if "depth_m" not in found and "pressure_dbar" not in found:
            raise InputFormatError(self.path, f"needs a depth or pressure column; columns are {names}")
        if "sound_speed_mps" not in found and not ("temperature_c" in found and "salinity_psu" in found):
            raise InputFormatError(self.path, f"needs sound speed, or temperature and salinity; columns are {names}")
        return found, data_start

    def chunks(self, profiles_per_chunk: int) -> list[tuple[int, int]]:
        """Byte ranges that start at profile boundaries, each holding about `profiles_per_chunk` profiles."""
        columns, start = self._columns()
        size = Path(self.path).stat().st_size
        with open(self.path, "rb") as handle:
            handle.seek(start)
            sample = handle.read(1 << 20)
        lines = sample.split(b"\n")[:-1] or [sample]
        ids = {_csv_id(line, columns["profile_id"]) for line in lines}
        bytes_per_profile = max(1.0, (len(sample) if len(lines) > 1 else size) / max(1, len(ids)))
        step = max(1, int(bytes_per_profile * profiles_per_chunk))
        bounds = [start]
        with open(self.path, "rb") as handle:
            offset = start + step
            while offset < size:
                boundary = _next_profile_start(handle, offset, columns["profile_id"], size)
                if boundary >= size:
                    break
                if boundary > bounds[-1]:
                    bounds.append(boundary)
                offset = max(boundary, bounds[-1]) + step
        bounds.append(size)
        return [(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]

    def read(self, chunk: tuple[int, int]) -> Profiles:
        columns, _ = self._columns()
        start, end = chunk
        with open(self.path, "rb") as handle:
            handle.seek(start)
            text = handle.read(end - start).decode("utf-8")
        try:
            return _parse_csv_rows(csv.reader(io.StringIO(text)), columns, self.path, 1)
        except InputFormatError as exc:  # name the file line, counted only now that it is needed
            line = None if exc.line is None else exc.line + _count_lines_before(self.path, start)
            raise InputFormatError(self.path, exc.problem, line) from None

    def read_all(self) -> Profiles:
        columns, start = self._columns()
        with open(self.path, newline="", encoding="utf-8-sig") as handle:
            reader = csv.reader(handle)
            next(reader)
            return _parse_csv_rows(reader, columns, self.path, 2)


def _csv_id(line: bytes, index: int) -> str:
    fields = next(csv.reader([line.decode("utf-8", "replace")]), [])
    return fields[index].strip() if index < len(fields) else ""


def _next_profile_start(handle, offset: int, id_index: int, size: int) -> int:
    """Byte offset of the first line, after the line holding `offset`, whose profile differs from that line's."""
    handle.seek(offset - 1)
    handle.readline()  # finish the line that holds offset - 1
    position = handle.tell()
    first = handle.readline()
    if not first:
        return size
    current = _csv_id(first, id_index)
    position += len(first)
    while True:
        line = handle.readline()
        if not line:
            return size
        if _csv_id(line, id_index) != current:
            return position
        position += len(line)


def _count_lines_before(path: str, offset: int) -> int:
    """Lines before byte `offset` (for error messages that name the file line); cheap enough for chunk sizes."""
    count = 0
    with open(path, "rb") as handle:
        remaining = offset
        while remaining > 0:
            block = handle.read(min(remaining, 1 << 24))
            if not block:
                break
            count += block.count(b"\n")
            remaining -= len(block)
    return count


def _parse_csv_rows(rows, columns: dict[str, int], path: str, first_line: int) -> Profiles:
    sample_names = ("depth_m", "pressure_dbar", "temperature_c", "salinity_psu", "sound_speed_mps")
    values = {name: [] for name in sample_names}
    ids, times, lats, lons, starts = [], [], [], [], []
    seen: set[str] = set()
    current = None
    id_index = columns["profile_id"]
    for line, row in enumerate(rows, start=first_line):
        if not row or all(not field.strip() for field in row):
            continue
        if len(row) <= max(columns.values()):
            raise InputFormatError(path, f"row has {len(row)} fields, expected at least {max(columns.values()) + 1}", line)
        pid = row[id_index].strip()
        if pid != current:
            if pid in seen:
                raise InputFormatError(path, f"profile {pid!r} appears again after other profiles: group the rows by profile", line)
            seen.add(pid)
            current = pid
            ids.append(pid)
            starts.append(len(values["depth_m"]))
            times.append(_parse_time(row[columns["time"]], path, line) if "time" in columns else np.datetime64("NaT"))
            lats.append(_float(row[columns["lat_deg"]], path, line, "lat") if "lat_deg" in columns else np.nan)
            lons.append(_float(row[columns["lon_deg"]], path, line, "lon") if "lon_deg" in columns else np.nan)
        for name in sample_names:
            values[name].append(_float(row[columns[name]], path, line, name) if name in columns else np.nan)
    if not ids:
        return Profiles.empty()
    arrays = {name: np.asarray(v, dtype=np.float64) for name, v in values.items()}
    row_start = np.asarray(starts + [arrays["depth_m"].size], dtype=np.int64)
    lat = np.asarray(lats, dtype=np.float64)
    if "depth_m" not in columns:
        sample_lat = np.repeat(lat, np.diff(row_start))
        arrays["depth_m"] = _depth_from_pressure(arrays["pressure_dbar"], sample_lat)
    return Profiles(np.asarray(ids), np.asarray(times, dtype="datetime64[s]"), lat, np.asarray(lons, dtype=np.float64),
                    row_start, arrays["depth_m"], arrays["temperature_c"], arrays["salinity_psu"], arrays["sound_speed_mps"])


# --------------------------------------------------------------------------------------------------- NetCDF DSG

_TIME_UNITS = re.compile(r"^\s*(seconds?|minutes?|hours?|days?)\s+since\s+(\d{4}-\d{1,2}-\d{1,2})(?:[ T](\d{1,2}:\d{2}(?::\d{2}(?:\.\d*)?)?))?\s*(?:Z|UTC|\+00:?00)?\s*$", re.I)
_UNIT_SECONDS = {"second": 1.0, "minute": 60.0, "hour": 3600.0, "day": 86400.0}


def _cf_times(values: np.ndarray, units: str, calendar: str, path: str) -> np.ndarray:
    match = _TIME_UNITS.match(units or "")
    if not match or calendar.lower() not in ("standard", "gregorian", "proleptic_gregorian"):
        raise InputFormatError(path, f"time units {units!r} (calendar {calendar!r}) are not '<unit> since <date>' in the standard calendar")
    unit = match.group(1).lower().rstrip("s")
    date = match.group(2).split("-")
    epoch_text = f"{int(date[0]):04d}-{int(date[1]):02d}-{int(date[2]):02d}T{(match.group(3) or '00:00:00')}"
    if epoch_text.count(":") == 1:
        epoch_text += ":00"
    epoch = np.datetime64(epoch_text.split(".")[0], "s")
    seconds = np.asarray(values, dtype=np.float64) * _UNIT_SECONDS[unit]
    out = np.full(seconds.shape, np.datetime64("NaT"), dtype="datetime64[s]")
    good = np.isfinite(seconds)
    out[good] = epoch + np.round(seconds[good]).astype(np.int64).astype("timedelta64[s]")
    return out


def _find_variable(dataset, standard_names: tuple[str, ...], names: tuple[str, ...]):
    for variable in dataset.variables.values():
        if getattr(variable, "standard_name", None) in standard_names:
            return variable
    for name in names:
        if name in dataset.variables:
            return dataset.variables[name]
    return None


@dataclass(frozen=True)
class NetcdfSource:
    """A CF profile collection (contiguous ragged or multidimensional layout); chunks are profile index ranges."""

    path: str

    @property
    def description(self) -> str:
        return f"NetCDF {self.path}"

    def _open(self):
        import netCDF4

        if not Path(self.path).is_file():
            raise InputFormatError(self.path, "no such file")
        try:
            dataset = netCDF4.Dataset(self.path, "r")
        except OSError as exc:
            raise InputFormatError(self.path, f"not a readable NetCDF file ({exc})") from None
        dataset.set_auto_mask(True)
        return dataset

    def _layout(self, dataset) -> dict:
        count = next((v for v in dataset.variables.values() if hasattr(v, "sample_dimension")), None)
        variables = {
            "temperature_c": _find_variable(dataset, ("sea_water_temperature",), ("temperature", "temp", "TEMP")),
            "salinity_psu": _find_variable(dataset, ("sea_water_practical_salinity", "sea_water_salinity"), ("salinity", "PSAL")),
            "sound_speed_mps": _find_variable(dataset, ("speed_of_sound_in_sea_water",), ("sound_speed",)),
            "depth_m": _find_variable(dataset, ("depth",), ("depth", "DEPTH")),
            "pressure_dbar": _find_variable(dataset, ("sea_water_pressure",), ("pressure", "PRES")),
        }
        if variables["depth_m"] is None and variables["pressure_dbar"] is None:
            raise InputFormatError(self.path, "no depth or sea_water_pressure variable")
        if variables["sound_speed_mps"] is None and (variables["temperature_c"] is None or variables["salinity_psu"] is None):
            raise InputFormatError(self.path, "needs speed_of_sound_in_sea_water, or sea_water_temperature and sea_water_practical_salinity")
        data = next(v for k, v in variables.items() if v is not None and k not in ("depth_m", "pressure_dbar"))
        if count is not None:
            profile_dim = count.dimensions[0]
            num = len(dataset.dimensions[profile_dim])
            layout = "ragged"
        else:
            if data.ndim != 2:
                raise InputFormatError(self.path, f"variable {data.name!r} has dimensions {data.dimensions}: expected (profile, level) or a ragged array with sample_dimension")
            profile_dim = data.dimensions[0]
            num = len(dataset.dimensions[profile_dim])
            layout = "multidimensional"
        return {"layout": layout, "count": count, "variables": variables, "profile_dim": profile_dim, "num": num}

    def chunks(self, profiles_per_chunk: int) -> list[tuple[int, int, int, int]]:
        with self._open() as dataset:
            layout = self._layout(dataset)
            num = layout["num"]
            if layout["layout"] == "ragged":
                offsets = np.concatenate([[0], np.cumsum(np.asarray(layout["count"][:], dtype=np.int64))])
            else:
                offsets = np.zeros(num + 1, dtype=np.int64)
        edges = list(range(0, num, max(1, profiles_per_chunk))) + [num]
        return [(a, b, int(offsets[a]), int(offsets[b])) for a, b in zip(edges[:-1], edges[1:])]

    def read_all(self) -> Profiles:
        chunks = self.chunks(1 << 62)
        return self.read(chunks[0]) if chunks else Profiles.empty()

    def read(self, chunk: tuple[int, int, int, int]) -> Profiles:
        first, last, sample_first, sample_last = chunk
        with self._open() as dataset:
            layout = self._layout(dataset)
            profile_dim = layout["profile_dim"]
            n = last - first

            def per_profile(standard_names, names, default):
                variable = _find_variable(dataset, standard_names, names)
                if variable is None or variable.dimensions[:1] != (profile_dim,) or variable.ndim != 1:
                    return default
                return variable[first:last]

            id_variable = next((v for v in dataset.variables.values() if getattr(v, "cf_role", None) == "profile_id"), None)
            if id_variable is not None:
                raw = id_variable[first:last] if id_variable.ndim == 1 else id_variable[first:last, :]
                if id_variable.dtype == "S1" or (hasattr(raw, "dtype") and raw.dtype.kind == "S" and raw.ndim == 2):
                    import netCDF4

                    raw = netCDF4.chartostring(np.asarray(raw))
                ids = np.asarray([str(v) for v in np.asarray(raw).tolist()])
            else:
                ids = np.asarray([f"{Path(self.path).stem}:{i}" for i in range(first, last)])
            lat = np.ma.filled(np.asarray(per_profile(("latitude",), ("lat", "latitude"), np.full(n, np.nan)), dtype=float), np.nan)
            lon = np.ma.filled(np.asarray(per_profile(("longitude",), ("lon", "longitude"), np.full(n, np.nan)), dtype=float), np.nan)
            time_variable = _find_variable(dataset, ("time",), ("time",))
            if time_variable is not None and time_variable.dimensions == (profile_dim,):
                raw_time = np.ma.filled(np.asarray(time_variable[first:last], dtype=float), np.nan)
                times = _cf_times(raw_time, getattr(time_variable, "units", ""), getattr(time_variable, "calendar", "standard"), self.path)
            else:
                times = np.full(n, np.datetime64("NaT"), dtype="datetime64[s]")
            values = {}
            if layout["layout"] == "ragged":
                counts = np.asarray(layout["count"][first:last], dtype=np.int64)
                row_start = np.concatenate([[0], np.cumsum(counts)])
                for name, variable in layout["variables"].items():
                    if variable is None:
                        continue
                    values[name] = np.ma.filled(np.ma.asarray(variable[sample_first:sample_last]).astype(float), np.nan)
            else:
                grids = {}
                levels = None
                for name, variable in layout["variables"].items():
                    if variable is None:
                        continue
                    if variable.ndim == 1:
                        grids[name] = np.broadcast_to(np.ma.filled(variable[:].astype(float), np.nan), (n, variable.shape[0]))
                    else:
                        grids[name] = np.ma.filled(variable[first:last, :].astype(float), np.nan)
                    levels = grids[name].shape[1]
                vertical = grids.get("depth_m", grids.get("pressure_dbar"))
                present = np.isfinite(vertical) & np.any([np.isfinite(g) for k, g in grids.items() if k not in ("depth_m", "pressure_dbar")], axis=0)
                counts = present.sum(axis=1)
                row_start = np.concatenate([[0], np.cumsum(counts)])
                for name, grid in grids.items():
                    values[name] = np.broadcast_to(grid, (n, levels))[present]
            m = int(row_start[-1])
            nan = np.full(m, np.nan)
            depth_variable = layout["variables"]["depth_m"]
            if "depth_m" in values:
                depth = values["depth_m"]
                if depth_variable is not None and getattr(depth_variable, "positive", "down").lower() == "up":
                    depth = -depth
            else:
                depth = _depth_from_pressure(values["pressure_dbar"], np.repeat(lat, np.diff(row_start)))
        return Profiles(ids, times, lat, lon, row_start, depth, values.get("temperature_c", nan),
                        values.get("salinity_psu", nan), values.get("sound_speed_mps", nan))


def write_profiles_netcdf(profiles: Profiles, path: str | Path, title: str = "profiles") -> Path:
    """Write `profiles` as a CF-1.8 contiguous ragged array profile collection (what `NetcdfSource` reads)."""
    import netCDF4

    path = Path(path)
    with netCDF4.Dataset(path, "w", format="NETCDF4") as ds:
        ds.Conventions = "CF-1.8"
        ds.featureType = "profile"
        ds.title = title
        ds.createDimension("profile", len(profiles))
        ds.createDimension("obs", int(profiles.row_start[-1]))
        pid = ds.createVariable("profile_id", str, ("profile",))
        pid.cf_role = "profile_id"
        pid[:] = profiles.profile_id.astype(object)
        count = ds.createVariable("row_size", "i4", ("profile",))
        count.sample_dimension = "obs"
        count.long_name = "number of samples in each profile"
        count[:] = profiles.num_samples
        time = ds.createVariable("time", "f8", ("profile",), fill_value=np.nan)
        time.standard_name = "time"
        time.units = "seconds since 1970-01-01 00:00:00"
        time.calendar = "standard"
        seconds = profiles.time.astype("datetime64[s]").astype(np.int64).astype(np.float64)
        time[:] = np.where(np.isnat(profiles.time), np.nan, seconds)
        for name, standard, units, values in (("lat", "latitude", "degrees_north", profiles.lat_deg),
                                              ("lon", "longitude", "degrees_east", profiles.lon_deg)):
            variable = ds.createVariable(name, "f8", ("profile",), fill_value=np.nan)
            variable.standard_name, variable.units = standard, units
            variable[:] = values
        for name, standard, units, values in (
            ("depth", "depth", "m", profiles.depth_m),
            ("temperature", "sea_water_temperature", "degree_Celsius", profiles.temperature_c),
            ("salinity", "sea_water_practical_salinity", "1", profiles.salinity_psu),
            ("sound_speed", "speed_of_sound_in_sea_water", "m s-1", profiles.sound_speed_mps),
        ):
            if name != "depth" and not np.any(np.isfinite(values)):
                continue
            variable = ds.createVariable(name, "f8" if name == "depth" else "f4", ("obs",), fill_value=np.nan)
            variable.standard_name, variable.units = standard, units
            if name == "depth":
                variable.positive = "down"
            variable[:] = values
    return path


# --------------------------------------------------------------------------------------------------- ITP

@dataclass(frozen=True)
class ItpSource:
    """WHOI Ice-Tethered Profiler ``grd`` files (one profile per file); chunks are groups of files."""

    files: tuple[str, ...]

    @classmethod
    def from_paths(cls, paths) -> "ItpSource":
        files = []
        for path in map(Path, paths):
            if path.is_dir():
                files.extend(sorted(str(p) for p in path.rglob("*grd*.dat")))
            elif path.is_file():
                files.append(str(path))
            else:
                raise InputFormatError(str(path), "no such file or folder")
        if not files:
            raise InputFormatError(", ".join(map(str, paths)), "no ITP *grd*.dat files found")
        return cls(tuple(files))

    @property
    def description(self) -> str:
        return f"ITP {len(self.files)} files"

    def chunks(self, profiles_per_chunk: int) -> list[tuple[int, int]]:
        step = max(1, profiles_per_chunk)
        return [(a, min(a + step, len(self.files))) for a in range(0, len(self.files), step)]

    def read(self, chunk: tuple[int, int]) -> Profiles:
        return Profiles.from_lists([read_itp_file(f) for f in self.files[chunk[0]:chunk[1]]])

    def read_all(self) -> Profiles:
        return self.read((0, len(self.files)))


def read_itp_file(path: str) -> dict:
    """One ITP ``grd`` profile as a record for `Profiles.from_lists` (depth from pressure at the buoy's latitude)."""
    try:
        lines = Path(path).read_text(errors="replace").splitlines()
    except OSError as exc:
        raise InputFormatError(path, f"cannot read ({exc})") from None
    if len(lines) < 3:
        raise InputFormatError(path, f"has {len(lines)} lines; an ITP grd file has a 3-line header")
    head = lines[1]
    fields = head.split()
    if len(fields) < 4:  # fixed-width fallback: 5, 10, 10, 10 characters
        fields = [head[0:5], head[5:15], head[15:25], head[25:35]]
    try:
        year, day, lon, lat = (float(v) for v in fields[:4])
    except ValueError:
        raise InputFormatError(path, f"header line is not 'year day lon lat ndepths': {head!r}", 2) from None
    header = lines[2].lower()
    rows = []
    for number, line in enumerate(lines[3:], start=4):
        text = line.strip()
        if not text or text.startswith("%"):
            continue
        try:
            rows.append([float(v) for v in text.split()])
        except ValueError:
            raise InputFormatError(path, f"data line is not numbers: {text!r}", number) from None
    width = min((len(r) for r in rows), default=0)
    data = np.array([r[:width] for r in rows], dtype=np.float64).reshape(len(rows), width)
    names = [w for w in re.split(r"[\s%]+", header) if w]
    if "year" in header and any(w.startswith("pressure") for w in names):
        p = next(i for i, w in enumerate(names) if w.startswith("pressure"))  # level 2 header names its columns
    elif width >= 5 and data.size and np.nanmean(data[:, 0]) > 2000:
        p = 2  # years in the first column: the level-2 layout, even in a "final" file (the original reader's check)
    else:
        p = 0  # level 3: pressure, temperature, salinity, nobs
    if width < p + 3:
        raise InputFormatError(path, f"data lines have {width} columns; expected pressure, temperature, salinity")
    pressure, temperature, salinity = data[:, p], data[:, p + 1], data[:, p + 2]
    time = np.datetime64(f"{int(year):04d}-01-01T00:00:00", "s") + np.timedelta64(int(round((day - 1.0) * 86400.0)), "s")
    return {
        "profile_id": Path(path).stem,
        "time": time,
        "lat_deg": lat,
        "lon_deg": lon,
        "depth_m": _depth_from_pressure(pressure, np.full(pressure.shape, lat)),
        "temperature_c": temperature,
        "salinity_psu": salinity,
        "sound_speed_mps": np.full(pressure.shape, np.nan),
    }
