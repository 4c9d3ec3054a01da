"""Delimited text casts: the shared ICEX20 ``ctd_casts.csv`` (all ten casts) and any CSV whose columns the
operator declares.

Both read UTF-8, Windows-1252 or Latin-1 (`read_text`). The shared ``ctd_casts.csv`` is curated, so its
reader stops at the first bad row with its line and column. An operator's CSV is a field file: a row with a
wrong field count or a cell that is not a number is skipped and counted in the cast's warnings with its line
(`account_bad_rows`), so one slip does not cost the cast, and the file is refused only when bad rows
outnumber good ones. Values outside `PLAUSIBLE` (sentinels such as -99 or 9999) are removed and counted too.
"""

from __future__ import annotations

import csv
import math
from datetime import datetime, timedelta
from pathlib import Path
from zoneinfo import ZoneInfo

import numpy as np

from ..errors import CastFileError, CastSelectionError
from .cast import Cast
from .profile import Record, account_bad_rows, build_cast_arrays
from .text import read_text

__all__ = ["load_casts_csv", "select_cast", "load_generic_csv", "GENERIC_FIELDS", "ICEX20_ZONE"]

#: Local time zone of the ICEX20 camp logs ("AKT" in the field notes; AKDT, UTC-8, on 2020-03-08..12).
ICEX20_ZONE = ZoneInfo("America/Anchorage")
GENERIC_FIELDS = ("depth_m", "pressure_dbar", "temperature_c", "salinity_psu", "c_mps")
_ICEX20_COLUMNS = ("cast", "instrument", "local_time_akt", "depth_m", "temperature_c", "salinity_psu")
_ICEX20_LATITUDE, _ICEX20_LONGITUDE = 71.18, -142.41


def _parse_float(text: str, path: Path, line: int, column: str) -> float:
    value = text.strip()
    try:
        number = float(value)
    except ValueError:
        raise CastFileError(str(path), f"not a number: {value!r}", line, column) from None
    if not math.isfinite(number):
        raise CastFileError(str(path), f"not a finite number: {value!r}", line, column)
    return number


def _icex20_rows(path: Path, lines: list[str]):
    reader = csv.reader(lines)
    try:
        header = [name.strip() for name in next(reader)]
    except StopIteration:
        raise CastFileError(str(path), "the file is empty", 1) from None
    except csv.Error as exc:
        raise CastFileError(str(path), f"unreadable header ({exc})", 1) from None
    missing = [name for name in _ICEX20_COLUMNS if name not in header]
    if missing:
        raise CastFileError(str(path), f"missing column(s) {', '.join(missing)}; the header is {header}", 1)
    line = 1
    try:
        for line, row in enumerate(reader, start=2):
            if row and any(cell.strip() for cell in row):
                if len(row) != len(header):
                    raise CastFileError(str(path), f"{len(row)} fields, the header has {len(header)}", line)
                yield line, dict(zip(header, row))
    except csv.Error as exc:
        raise CastFileError(str(path), f"unreadable row ({exc})", line + 1) from None


def _icex20_group(groups: dict, path: Path, line: int, row: dict) -> dict:
    number = _parse_float(row["cast"], path, line, "cast")
    if number != int(number) or number < 0:
        raise CastFileError(str(path), f"cast number must be a whole number, got {row['cast']!r}", line, "cast")
    group = groups.get(int(number))
    if group is None:
        stamp = row["local_time_akt"].strip()
        try:
            time = datetime.fromisoformat(stamp).replace(tzinfo=ICEX20_ZONE) if stamp else None
        except ValueError:
            raise CastFileError(str(path), f"not an ISO local time: {stamp!r}", line, "local_time_akt") from None
        group = groups[int(number)] = {"instrument": row["instrument"].strip(), "time": time, "first": line,
                                       "line": [], "depth": [], "t": [], "s": [], "c": []}
    elif row["instrument"].strip() != group["instrument"]:
        raise CastFileError(str(path), f"cast {int(number)} changes instrument from {group['instrument']!r} "
                            f"to {row['instrument'].strip()!r}", line, "instrument")
    return group


def load_casts_csv(path: str | Path, equation: str = "unesco") -> list[Cast]:
    """All casts of an ICEX20-style ``ctd_casts.csv``, ordered by cast number.

    Columns: cast, instrument, local_time_akt (ISO local time, Alaska), depth_m, temperature_c, salinity_psu
    and optionally sound_speed_mps (computed with `equation` when absent). The camp position (71.18 N,
    142.41 W) is attached to every cast. Samples stay in file order (the RBR casts mix down- and up-cast, and
    the published preprocessing bins them all).
    """
    text = read_text(path)
    path = text.path
    groups: dict[int, dict] = {}
    has_c = False
    for line, row in _icex20_rows(path, text.lines):
        has_c = "sound_speed_mps" in row
        group = _icex20_group(groups, path, line, row)
        group["line"].append(line)
        group["depth"].append(_parse_float(row["depth_m"], path, line, "depth_m"))
        group["t"].append(_parse_float(row["temperature_c"], path, line, "temperature_c"))
        group["s"].append(_parse_float(row["salinity_psu"], path, line, "salinity_psu"))
        if has_c:
            group["c"].append(_parse_float(row["sound_speed_mps"], path, line, "sound_speed_mps"))
    if not groups:
        raise CastFileError(str(path), "no data rows")
    casts = []
    for number, g in sorted(groups.items()):
        record = Record(line=np.asarray(g["line"]), depth_m=np.asarray(g["depth"]), temperature_c=np.asarray(g["t"]),
                        salinity_psu=np.asarray(g["s"]), c_mps=np.asarray(g["c"]) if has_c else None)
        arrays, notes, problems = build_cast_arrays(record, what=str(path), latitude=_ICEX20_LATITUDE,
                                                    equation=equation, downcast=False)
        casts.append(Cast(
            id=str(number), time=g["time"], latitude_deg=_ICEX20_LATITUDE, longitude_deg=_ICEX20_LONGITUDE,
            source=g["instrument"], number=number, warnings=tuple(problems),
            provenance=f"{path.name} lines {g['first']}-{g['line'][-1]} ({len(g['depth'])} samples); {'; '.join(notes)}",
            **arrays,
        ))
    return casts


def select_cast(casts, number: int | None = None, time=None, tolerance: timedelta = timedelta(hours=12)) -> Cast:
    """The cast with this `number`, or the one nearest in time to `time` (within `tolerance`).

    `time` is a datetime or an ISO string ('2020-03-09 06:05'); a time without a zone is read in the zone of
    the casts (Alaska local time for the ICEX20 file).
    """
    casts = list(casts)
    if (number is None) == (time is None):
        raise CastSelectionError("select a cast by number or by time (exactly one of them)")
    if number is not None:
        for cast in casts:
            if cast.number == number:
                return cast
        available = ", ".join(str(c.number) for c in casts if c.number is not None) or "none"
        raise CastSelectionError(f"no cast number {number}; available: {available}")
    if isinstance(time, str):
        try:
            time = datetime.fromisoformat(time.strip())
        except ValueError:
            raise CastSelectionError(f"not a time: {time!r} (use e.g. 2020-03-09 06:05)") from None
    timed = [c for c in casts if c.time is not None]
    if not timed:
        raise CastSelectionError("none of the casts has a time")

    def gap(cast: Cast) -> float:
        wanted = time if time.tzinfo else time.replace(tzinfo=cast.time.tzinfo)
        return abs((cast.time - wanted).total_seconds())

    best = min(timed, key=gap)
    if gap(best) > tolerance.total_seconds():
        listing = "; ".join(f"{c.number if c.number is not None else c.id}: {c.time_label()}" for c in timed)
        raise CastSelectionError(f"no cast within {tolerance} of {time}; casts: {listing}")
    return best


def _splitter(header: str, delimiter: str | None):
    if delimiter is None:
        for candidate in (",", ";", "\t"):
            if candidate in header:
                delimiter = candidate
                break
    if delimiter is None or delimiter == " ":
        return lambda text: text.split()
    return lambda text: next(csv.reader([text], delimiter=delimiter))


def _check_declared(columns: dict[str, str], header: list[str]) -> None:
    """Raise ValueError when the declared fields cannot make a cast; the message lists the file's header."""
    unknown = set(columns) - set(GENERIC_FIELDS)
    listing = f"the file's header is {header}"
    if unknown:
        raise ValueError(f"unknown field(s) {sorted(unknown)}; declare any of {GENERIC_FIELDS}; {listing}")
    if "depth_m" not in columns and "pressure_dbar" not in columns:
        raise ValueError(f"declare a depth_m or a pressure_dbar column; {listing}")
    if "c_mps" not in columns and not ("temperature_c" in columns and "salinity_psu" in columns):
        raise ValueError(f"declare a c_mps column, or both temperature_c and salinity_psu; {listing}")


def _generic_row(split, row: str, header: list[str], index: dict[str, int]) -> dict[str, float] | str:
    """The declared fields of one data row as numbers, or why the row cannot be read (for the warning)."""
    try:
        cells = split(row)
    except csv.Error as exc:
        return f"unreadable ({exc})"
    if len(cells) != len(header):
        return f"{len(cells)} fields, the header has {len(header)}"
    parsed = {}
    for fieldname, i in index.items():
        value = cells[i].strip().strip('"')
        try:
            number = float(value)
        except ValueError:
            return f"column {header[i]!r}: not a number: {value!r}"
        if not math.isfinite(number):
            return f"column {header[i]!r}: not a finite number: {value!r}"
        parsed[fieldname] = number
    return parsed


def load_generic_csv(path: str | Path, columns: dict[str, str], *, delimiter: str | None = None,
                     cast_id: str | None = None, time: datetime | None = None, latitude_deg: float | None = None,
                     longitude_deg: float | None = None, source: str = "csv", equation: str = "unesco",
                     comment: str = "#") -> Cast:
    """A cast from a delimited text file with a header line; `columns` maps our fields to its column names.

    Fields: ``depth_m`` or ``pressure_dbar`` (one is required), ``c_mps``, ``temperature_c``,
    ``salinity_psu`` (sound speed, or both temperature and salinity). Example:
    ``columns={"depth_m": "Depth (m)", "temperature_c": "Temp", "salinity_psu": "Sal"}``.
    `delimiter` None sniffs comma, semicolon, tab or whitespace. Lines starting with `comment` are skipped.
    Too few declared fields raise ValueError naming the file's header, so the operator can declare them.
    Unreadable rows are skipped and named in the cast's warnings; a file with more bad rows than good is refused.
    """
    text = read_text(path)
    path = text.path
    numbered = [(n, line) for n, line in enumerate(text.lines, start=1)
                if line.strip() and not line.lstrip().startswith(comment)]
    if not numbered:
        raise CastFileError(str(path), "the file has no header line")
    header_line, header_text = numbered[0]
    split = _splitter(header_text, delimiter)
    header = [name.strip().strip('"') for name in split(header_text)]
    _check_declared(columns, header)
    index = {}
    for fieldname, name in columns.items():
        if name not in header:
            raise CastFileError(str(path), f"declared column {name!r} (for {fieldname}) is not in the header {header}", header_line)
        index[fieldname] = header.index(name)
    values: dict[str, list[float]] = {f: [] for f in columns}
    lines, bad = [], []
    for number, row in numbered[1:]:
        parsed = _generic_row(split, row, header, index)
        if isinstance(parsed, str):
            bad.append((number, parsed))
            continue
        for fieldname, value in parsed.items():
            values[fieldname].append(value)
        lines.append(number)
    skipped: list[str] = []
    account_bad_rows(path, bad, len(lines), skipped)
    if not lines:
        raise CastFileError(str(path), "no data rows after the header")
    record = Record(line=np.asarray(lines), **{f: np.asarray(v) for f, v in values.items()})
    arrays, notes, problems = build_cast_arrays(record, what=str(path), latitude=latitude_deg, equation=equation,
                                                downcast=False)
    problems = skipped + problems
    account = [f"{path.name} ({arrays['depth_m'].size} samples)", *([text.note] if text.note else []), *notes]
    return Cast(
        id=cast_id or path.stem, time=time, latitude_deg=latitude_deg, longitude_deg=longitude_deg, source=source,
        provenance="; ".join(account), warnings=tuple(problems), **arrays,
    )
