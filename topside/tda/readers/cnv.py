"""Sea-Bird ``.cnv`` files as SBE Data Processing writes them.

The header (lines up to ``*END*``) names each column (``# name 3 = t090C: Temperature [ITS-90, deg C]``), the
bad-data value (``# bad_flag``) and, in the lines the deck unit or the operator wrote, the position and time.
The reader takes:

- pressure ``prDM``/``prdM``/``prSM``/``prM``/``pr``/``pr50M`` in dbar and ``prDE``/``prdE`` in psi (converted:
  read as dbar they put the cast 45 % too deep); depth ``depSM``/``depS`` (salt water, m) and ``depSF`` (ft),
  and fresh-water depth ``depFM``/``depF`` (m) and ``depFF`` (ft), which is pressure x 1.019716 m/dbar and is
  turned back into pressure rather than used as a depth in sea water;
- temperature ``t090C``/``tv290C`` (ITS-90), ``t068C`` (IPTS-68, converted to ITS-90: T90 = T68 / 1.00024),
  in deg F where the code ends in F; salinity ``sal00``; conductivity ``c0S/m``/``c0mS/cm``/``c0uS/cm`` when
  there is no salinity (TEOS-10); the file's sound speed ``svCM``/``svDM``/``svWM`` (m/s) or ``svCF`` (ft/s);
  `sensor="secondary"` takes ``t190C``/``t168C``, ``sal11``, ``c1...`` and ``svCM1`` instead;
- ``flag`` (SBE's loop edit marks a scan bad by setting its flag to ``bad_flag``; 0 is good) and ``bad_flag`` in
  a data column (a value that stands for "no data"): such rows are removed and counted;
- latitude from ``* NMEA Latitude = 71 20.70 N``, ``** Latitude: N44 41.056`` or, failing those, the latitude
  SBE used for its depth column (``depSM: Depth [salt water, m], lat = 48.38``); time from ``* NMEA UTC`` or
  ``# start_time``.

Rows are split on white space; when a value fills its whole field and runs into the next (``13.5173-460.180640``)
the row is split by SBE's field width, 11 characters per column. A row that still does not parse is skipped,
counted and named by its line; a file where most rows fail is refused with the first bad line.

Why not python-ctd or pycnv: see `load_cnv`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ..errors import CastFileError
from .cast import Cast
from .profile import Record, account_bad_rows, build_cast_arrays
from .text import read_text

__all__ = ["load_cnv", "SENSORS", "FIELD_WIDTH"]

SENSORS = ("primary", "secondary")
#: SBE Data Processing writes every value right-aligned in 11 characters.
FIELD_WIDTH = 11
PSI_TO_DBAR = 0.6894757293168
FRESH_WATER_M_PER_DBAR = 1.019716  # SBE: depth [fresh water] = pressure x 1.019716
FOOT_M = 0.3048
ITS90_PER_IPTS68 = 1.0 / 1.00024

_PRESSURE = ("prDM", "prdM", "prSM", "prM", "pr", "pr50M", "prDE", "prdE")
_PSI = ("prDE", "prdE")
_DEPTH = ("depSM", "depS", "depSF", "depFM", "depF", "depFF")
_TEMPERATURE = {"primary": ("t090C", "tv290C", "t090", "t068C", "tv268C", "t068", "t090F", "t068F"),
                "secondary": ("t190C", "t190", "t168C", "t168", "t190F", "t168F")}
_SALINITY = {"primary": ("sal00", "sal"), "secondary": ("sal11",)}
_CONDUCTIVITY = {"primary": ("c0S/m", "c0mS/cm", "c0uS/cm", "cond0S/m", "cond0mS/cm", "cond0uS/cm"),
                 "secondary": ("c1S/m", "c1mS/cm", "c1uS/cm", "cond1S/m", "cond1mS/cm", "cond1uS/cm")}
_SOUND_SPEED = {"primary": ("svCM", "svDM", "svWM", "svCF"), "secondary": ("svCM1", "svDM1", "svWM1", "svCF1")}
_TO_MSCM = {"S/m": 10.0, "mS/cm": 1.0, "uS/cm": 1e-3}
_NAME = re.compile(r"#\s*name\s+(\d+)\s*=\s*([^:]+?)\s*:\s*(.*)$")
_POSITION = re.compile(r"^\*{1,2}\s*(?:NMEA\s+)?(Lat|Latitude|Lon|Long|Longitude)\s*[:=]\s*(.*)$", re.IGNORECASE)
_DEPTH_LAT = re.compile(r"lat\s*=\s*(-?\d+(?:\.\d*)?)")
_TIME = "%b %d %Y %H:%M:%S"


@dataclass(frozen=True)
class _Column:
    index: int
    code: str
    description: str


@dataclass
class _Header:
    columns: dict[int, _Column]
    data_start: int  # line number of *END*
    bad_flag: float | None = None
    latitude: float | None = None
    longitude: float | None = None
    time: datetime | None = None
    instrument: str = "SBE"


def _coordinate(text: str) -> float | None:
    """'71 20.70 N', 'N44 41.056', '142 24.60 W', '-71.18', "71°20.7'N" -> signed decimal degrees."""
    cleaned = re.sub(r"[°'\"]", " ", text).replace(",", " ").strip()
    hemisphere = re.findall(r"[NSEWnsew]", cleaned)
    numbers = re.findall(r"-?\d+(?:\.\d*)?", cleaned)
    if not numbers:
        return None
    degrees = float(numbers[0])
    minutes = float(numbers[1]) / 60.0 if len(numbers) > 1 else 0.0
    value = math.copysign(abs(degrees) + minutes, degrees if degrees != 0 else 1.0)
    if hemisphere and hemisphere[-1].upper() in ("S", "W"):
        value = -abs(value)
    return value


def _time(text: str) -> datetime | None:
    stamp = text.split("[")[0].strip()
    try:
        return datetime.strptime(stamp, _TIME).replace(tzinfo=timezone.utc)
    except ValueError:
        return None


def _header_line(header: _Header, path: Path, number: int, text: str) -> None:
    match = _NAME.match(text)
    if match:
        index = int(match.group(1))
        header.columns[index] = _Column(index, match.group(2).strip(), match.group(3).strip())
        return
    value = text.split("=", 1)[1].strip() if "=" in text else ""
    if text.startswith("# bad_flag"):
        try:
            header.bad_flag = float(value)
        except ValueError:
            raise CastFileError(str(path), f"bad_flag is not a number: {value!r}", number, "bad_flag") from None
        return
    position = _POSITION.match(text)
    if position:
        coordinate = _coordinate(position.group(2))
        if position.group(1).lower().startswith("lat"):
            header.latitude = header.latitude if coordinate is None else coordinate
        else:
            header.longitude = header.longitude if coordinate is None else coordinate
    elif text.startswith("* NMEA UTC") and value:
        header.time = _time(value) or header.time
    elif text.startswith("# start_time") and header.time is None:
        header.time = _time(value)
    elif text.startswith("* Sea-Bird"):
        header.instrument = text[2:].split("Data File")[0].strip() or header.instrument


def _read_header(path: Path, lines: list[str]) -> _Header:
    header = _Header(columns={}, data_start=0)
    for number, raw in enumerate(lines, start=1):
        text = raw.strip()
        if text.startswith("*END*"):
            header.data_start = number
            break
        if text and not text.startswith(("*", "#")):
            raise CastFileError(str(path), "data before the *END* header line", number)
        _header_line(header, path, number, text)
    if not header.data_start:
        raise CastFileError(str(path), "no *END* line: not a Sea-Bird .cnv file")
    if not header.columns:
        raise CastFileError(str(path), "the header declares no columns ('# name N = code: ...')")
    return header


def _find(codes: list[str], candidates) -> int | None:
    for code in candidates:
        if code in codes:
            return codes.index(code)
    return None


def _parse_fields(fields: list[str], used: list[int]) -> list[float] | None:
    try:
        values = [float(fields[i]) for i in used]
    except (ValueError, IndexError):
        return None
    return values if all(math.isfinite(v) or math.isnan(v) for v in values) else None


def _split_fixed(text: str, ncols: int) -> list[str] | None:
    """The row cut into SBE's 11-character fields, or None when it is not such a row (every field a number)."""
    body = text.rstrip()
    if not (FIELD_WIDTH * (ncols - 1) < len(body) <= FIELD_WIDTH * ncols):
        return None
    fields = [body[i * FIELD_WIDTH:(i + 1) * FIELD_WIDTH].strip() for i in range(ncols)]
    try:
        [float(f) for f in fields]
    except ValueError:
        return None
    return fields


def _read_rows(path: Path, lines: list[str], start: int, ncols: int, used: list[int], codes: list[str]):
    """(values per row for `used`, line numbers, bad rows as (line, reason), count of rows split by width)."""
    rows, numbers, bad, fixed = [], [], [], 0
    for number in range(start + 1, len(lines) + 1):
        text = lines[number - 1]
        fields = text.split()
        if not fields:
            continue
        values = _parse_fields(fields, used) if len(fields) == ncols else None
        if values is None:
            split = _split_fixed(text, ncols)
            values = _parse_fields(split, used) if split else None
            fixed += values is not None
        if values is None:
            bad.append((number, _why_bad(fields, ncols, used, codes)))
            continue
        rows.append(values)
        numbers.append(number)
    return rows, numbers, bad, fixed


def _why_bad(fields: list[str], ncols: int, used: list[int], codes: list[str]) -> str:
    if len(fields) != ncols:
        return f"{len(fields)} values, the header declares {ncols} columns"
    for i in used:
        try:
            float(fields[i])
        except ValueError:
            return f"column {codes[i]}: not a number: {fields[i]!r}"
    return "unreadable row"


@dataclass(frozen=True)
class _Choice:
    """The columns the cast is made of (indices into the row), by role."""

    pressure: int | None
    depth: int | None
    temperature: int | None
    salinity: int | None
    conductivity: int | None
    sound_speed: int | None
    flag: int | None


def _choose(path: Path, codes: list[str], sensor: str) -> tuple[_Choice, list[str]]:
    notes = []
    other = "primary" if sensor == "secondary" else "secondary"
    temperature = _find(codes, _TEMPERATURE[sensor])
    if temperature is None and sensor == "secondary":
        raise CastFileError(str(path), f"no secondary temperature ({'/'.join(_TEMPERATURE['secondary'])}); columns: {codes}")
    if temperature is None and _find(codes, _TEMPERATURE[other]) is not None:
        temperature = _find(codes, _TEMPERATURE[other])
        notes.append(f"no primary temperature: the secondary {codes[temperature]} used")
    choice = _Choice(
        pressure=_find(codes, _PRESSURE), depth=_find(codes, _DEPTH), temperature=temperature,
        salinity=_find(codes, _SALINITY[sensor]), conductivity=_find(codes, _CONDUCTIVITY[sensor]),
        sound_speed=_find(codes, _SOUND_SPEED[sensor]), flag=_find(codes, ("flag",)),
    )
    if choice.pressure is None and choice.depth is None:
        raise CastFileError(str(path), f"no depth ({'/'.join(_DEPTH)}) or pressure ({'/'.join(_PRESSURE)}) column; "
                            f"columns: {codes}")
    if choice.sound_speed is None and (choice.temperature is None or (choice.salinity is None and choice.conductivity is None)):
        raise CastFileError(str(path), "no sound speed column, and not temperature with salinity or conductivity to "
                            f"compute it; columns: {codes}")
    return choice, notes


def _temperature_its90(code: str, description: str, values: np.ndarray) -> np.ndarray:
    if code.endswith("F") or "deg F" in description:
        values = (values - 32.0) / 1.8
    if "68" in code or "IPTS-68" in description:
        values = values * ITS90_PER_IPTS68
    return values


def _conductivity_mscm(code: str, values: np.ndarray) -> np.ndarray:
    unit = next(u for u in ("uS/cm", "mS/cm", "S/m") if code.endswith(u))
    return values * _TO_MSCM[unit]


def _vertical(choice: _Choice, codes: list[str], column, notes: list[str]):
    """(pressure_dbar, depth_m) from the columns, each None when absent, in dbar and salt-water metres."""
    pressure = column(choice.pressure)
    if pressure is not None and codes[choice.pressure] in _PSI:
        pressure = pressure * PSI_TO_DBAR
        notes.append(f"{codes[choice.pressure]} psi -> dbar")
    depth = column(choice.depth)
    if depth is None:
        return pressure, None
    code = codes[choice.depth]
    if code.endswith("F") and code != "depF":
        depth = depth * FOOT_M
    if code.startswith("depF"):  # fresh-water depth: pressure x 1.019716, not a depth in sea water
        if pressure is None:
            pressure = depth / FRESH_WATER_M_PER_DBAR
            notes.append(f"pressure from the fresh-water depth {code} (/ {FRESH_WATER_M_PER_DBAR} m/dbar)")
        else:
            notes.append(f"fresh-water depth {code} ignored (pressure is there)")
        return pressure, None
    return pressure, depth


def _latitude(header: _Header, columns: dict[int, _Column], notes: list[str]) -> float | None:
    if header.latitude is not None:
        return header.latitude
    for column in columns.values():
        match = _DEPTH_LAT.search(column.description) if column.code.startswith("dep") else None
        if match:
            notes.append(f"latitude {match.group(1)} from the {column.code} column's description")
            return float(match.group(1))
    return None


def _is(values: np.ndarray, bad_flag: float) -> np.ndarray:
    return np.abs(values - bad_flag) <= 1e-6 * abs(bad_flag)


def _drop_flagged(table: np.ndarray, numbers: np.ndarray, choice: _Choice, used: list[int], bad_flag,
                  problems: list[str], notes: list[str]):
    """Remove rows whose flag is SBE's bad mark (the bad_flag value; 0 means good) or that hold bad_flag.

    Only bad_flag marks a scan bad: other flag values come from other processing (the Beaufort Sea casts of
    oce and castelao/seabird carry 222 on every row) and are kept, with a note.
    """
    keep = np.ones(len(table), dtype=bool)
    if choice.flag is not None:
        flag = table[:, used.index(choice.flag)]
        flagged = _is(flag, bad_flag) if bad_flag is not None else np.zeros(flag.size, dtype=bool)
        if np.any(flagged):
            problems.append(f"{np.count_nonzero(flagged)} row(s) flagged bad by SBE processing (flag = bad_flag) "
                            "removed")
        other = (flag != 0.0) & ~flagged
        if np.any(other):
            values = ", ".join(f"{v:g}" for v in np.unique(flag[other])[:5])
            notes.append(f"flag column holds {values} on {np.count_nonzero(other)} row(s): not SBE's bad mark, kept")
        keep &= ~flagged
    if bad_flag is not None:
        data = [used.index(i) for i in used if i != choice.flag]
        holds = np.any(_is(table[:, data], bad_flag), axis=1) & keep
        if np.any(holds):
            problems.append(f"{np.count_nonzero(holds)} row(s) holding bad_flag {bad_flag:g} removed")
        keep &= ~holds
    return table[keep], numbers[keep]


def load_cnv(path: str | Path, equation: str = "unesco", cast_id: str | None = None, *, sensor: str = "primary",
             downcast: bool = True, latitude_deg: float | None = None) -> Cast:
    """A Sea-Bird ``.cnv`` cast (see the module docstring for the columns, units and header lines it reads).

    Uses the file's sound speed when present, else computes it with `equation` from temperature and salinity
    (or conductivity). `sensor` picks the primary or secondary T/C/S sensors; `downcast` keeps only the
    down-cast of a raw record; `latitude_deg` stands in for a header without a position.

    Our own reader rather than python-ctd or pycnv: python-ctd brings pandas, matplotlib, scipy, chardet and
    pandas-flavor and guesses the encoding, decoding with errors replaced; pycnv is GPL-3 (this project is MIT)
    and brings pyproj, pytz, pyaml and matplotlib; neither converts psi or fresh-water depth, nor splits
    run-together fields by SBE's 11-character width, nor says which line of a file is wrong.
    """
    if sensor not in SENSORS:
        raise ValueError(f"sensor must be one of {SENSORS}, got {sensor!r}")
    text = read_text(path)
    path = text.path
    header = _read_header(path, text.lines)
    ncols = max(header.columns) + 1
    codes = [header.columns[i].code if i in header.columns else f"column{i}" for i in range(ncols)]
    choice, notes = _choose(path, codes, sensor)
    used = sorted({i for i in vars(choice).values() if i is not None})
    rows, numbers, bad, fixed = _read_rows(path, text.lines, header.data_start, ncols, used, codes)
    problems: list[str] = []
    account_bad_rows(path, bad, len(rows), problems)
    if not rows:
        raise CastFileError(str(path), "no data rows after the header")
    if fixed:
        notes.append(f"{fixed} row(s) with values run together split by the {FIELD_WIDTH}-character field width")
    table, line = _drop_flagged(np.asarray(rows, dtype=np.float64), np.asarray(numbers), choice, used,
                                header.bad_flag, problems, notes)
    if table.size == 0:
        raise CastFileError(str(path), "no data rows left: " + "; ".join(problems))

    def column(i):
        return None if i is None else table[:, used.index(i)]

    pressure, depth = _vertical(choice, codes, column, notes)
    temperature = column(choice.temperature)
    if temperature is not None:
        temperature = _temperature_its90(codes[choice.temperature], header.columns[choice.temperature].description,
                                         temperature)
    c = column(choice.sound_speed)
    if c is not None and codes[choice.sound_speed].startswith("svCF"):
        c = c * FOOT_M
    conductivity = column(choice.conductivity)
    salinity = column(choice.salinity)
    if salinity is None and conductivity is not None:
        conductivity = _conductivity_mscm(codes[choice.conductivity], conductivity)
    latitude = latitude_deg if latitude_deg is not None else _latitude(header, header.columns, notes)
    record = Record(line=line, pressure_dbar=pressure, depth_m=depth, temperature_c=temperature,
                    salinity_psu=salinity, c_mps=c, conductivity_mscm=conductivity if salinity is None else None)
    try:
        arrays, derived, found = build_cast_arrays(record, what=str(path), latitude=latitude, equation=equation,
                                                   downcast=downcast)
    except CastFileError as exc:
        if not problems:
            raise
        raise CastFileError(str(path), f"{exc.problem}; before that: {'; '.join(problems)}") from None
    columns = ", ".join(codes[i] for i in used)
    account = [f"{path.name} ({arrays['depth_m'].size} samples of {len(rows) + len(bad)} rows, columns {columns})",
               *([text.note] if text.note else []), *notes, *derived]
    return Cast(
        id=cast_id or path.stem, time=header.time, latitude_deg=latitude, longitude_deg=header.longitude,
        source=header.instrument, provenance="; ".join(account), warnings=tuple(problems + found), **arrays,
    )
