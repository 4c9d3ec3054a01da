"""From a file's columns to a cast: clean the record, keep the down-cast, derive what the file lacks.

Every reader (Sea-Bird, RBR, generic CSV) hands a `Record` (columns in SI-style units, in record order, with
the file line of each sample) to `build_cast`, which in this order

1. reads slightly negative surface pressures and depths (down to -`SURFACE_CLIP_DBAR`) as 0: a pressure sensor
   at the surface reads a few tenths below zero, and those samples are real water;
2. derives practical salinity from conductivity when the file has none (TEOS-10, `gsw.SP_from_C`);
3. removes samples with a value outside `PLAUSIBLE` (sentinels such as 99 degC or 1999 PSU, a sensor out of
   the water) and counts them per variable, with their values and lines, in the cast's warnings;
4. keeps the down-cast (`downcast_indices`): the samples of the last descent to the deepest one (a surface
   soak before it left out), each deeper than every one before it (what Sea-Bird's loop edit does to pressure reversals);
   a record that is already monotone is kept whole;
5. fills in depth (Saunders 1981 at the cast's latitude) and sound speed (`sound_speed_from_tsp`), and reports
   each input outside the sound speed equation's range, for this cast.

Binning onto the 1 m and EOF depth grids is the TDA's preprocessing (`topside.tda.ingest.preprocess`), the same
for every source.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, fields, replace

import numpy as np

from onboard.acoustics import SoundSpeedRangeWarning, depth_to_pressure, outside_validity, pressure_to_depth

from ..errors import CastFileError
from .cast import DEFAULT_LATITUDE_DEG, sound_speed_from_tsp

__all__ = ["Record", "build_cast_arrays", "account_bad_rows", "downcast_indices", "PLAUSIBLE", "SURFACE_CLIP_DBAR",
           "salinity_from_conductivity"]

SURFACE_CLIP_DBAR = 2.0
#: A rise larger than this (dbar, or m) before the deepest sample is a turn-around, not surface heave.
TURN_DBAR = 1.0
#: Values outside these ranges are not sea water measurements (sentinels, sensors in air or failed): removed.
PLAUSIBLE = {
    "pressure_dbar": (-SURFACE_CLIP_DBAR, 11000.0),
    "depth_m": (-SURFACE_CLIP_DBAR, 11000.0),
    "temperature_c": (-2.5, 40.0),  # sea water freezes above -2.2 degC below 40 PSU
    "salinity_psu": (0.0, 42.0),
    "c_mps": (1380.0, 1700.0),
}
_SHOWN = 5  # values and lines listed per warning


@dataclass(frozen=True)
class Record:
    """One cast's columns as read: any may be None; `line` is the file line (or sample number) of each sample.

    `conductivity_mscm` is used only to derive salinity when `salinity_psu` is None.
    """

    line: np.ndarray
    pressure_dbar: np.ndarray | None = None
    depth_m: np.ndarray | None = None
    temperature_c: np.ndarray | None = None
    salinity_psu: np.ndarray | None = None
    c_mps: np.ndarray | None = None
    conductivity_mscm: np.ndarray | None = None

    def take(self, index) -> "Record":
        """The samples at `index` (a mask or indices), every column alike."""
        return replace(self, **{f.name: getattr(self, f.name)[index] for f in fields(self)
                                if getattr(self, f.name) is not None})

    @property
    def size(self) -> int:
        return int(self.line.size)

    @property
    def vertical(self) -> np.ndarray | None:
        """Pressure, else depth: the record's vertical coordinate (None if it has neither)."""
        return self.pressure_dbar if self.pressure_dbar is not None else self.depth_m


def account_bad_rows(path, bad: list[tuple[int, str]], good: int, problems: list[str]) -> None:
    """Count the unreadable rows `bad` ((line, reason) pairs) in `problems`, naming the first three, or refuse.

    One garbled row in a field file is a transmission or editing slip, and the rest of the cast is still the
    cast: it is skipped and said. When bad rows outnumber the `good` ones the file is not what its header says,
    and CastFileError names the first bad line rather than building a cast from the remainder.
    """
    if not bad:
        return
    if len(bad) > good:
        line, reason = bad[0]
        raise CastFileError(str(path), f"{reason} ({len(bad)} of {len(bad) + good} rows unreadable)", line)
    listed = "; ".join(f"line {line}: {reason}" for line, reason in bad[:3])
    problems.append(f"{len(bad)} unreadable row(s) skipped ({listed}" + (", ..." if len(bad) > 3 else "") + ")")


def _lines(lines: np.ndarray) -> str:
    shown = ", ".join(str(int(n)) for n in lines[:_SHOWN])
    return shown + (f" and {lines.size - _SHOWN} more" if lines.size > _SHOWN else "")


def _clip_surface(record: Record, notes: list[str]) -> Record:
    changes = {}
    for name in ("pressure_dbar", "depth_m"):
        values = getattr(record, name)
        if values is None:
            continue
        slightly_negative = (values < 0.0) & (values >= -SURFACE_CLIP_DBAR)
        if np.any(slightly_negative):
            changes[name] = np.where(slightly_negative, 0.0, values)
            notes.append(f"{np.count_nonzero(slightly_negative)} surface {name.split('_')[0]}(s) between "
                         f"{values[slightly_negative].min():g} and 0 read as 0")
    return replace(record, **changes) if changes else record


def salinity_from_conductivity(conductivity_mscm, temperature_c, pressure_dbar) -> np.ndarray:
    """Practical salinity (PSS-78) from conductivity (mS/cm), ITS-90 temperature and sea pressure: TEOS-10.

    gsw is the reference implementation of the standard and a topside dependency already (the duct analysis);
    it is imported here so that a topside install without it still reads files that carry salinity.
    """
    try:
        import gsw
    except ImportError:  # pragma: no cover - gsw is in the topside extra
        raise CastFileError("gsw", "salinity from conductivity needs TEOS-10: pip install 'virtual-ocean[topside]'") from None
    return np.asarray(gsw.SP_from_C(conductivity_mscm, temperature_c, pressure_dbar), dtype=np.float64)


def _derive_salinity(record: Record, latitude: float | None, notes: list[str]) -> Record:
    if record.salinity_psu is not None or record.conductivity_mscm is None or record.temperature_c is None:
        return record
    p = record.pressure_dbar
    if p is None:
        p = depth_to_pressure(record.depth_m, DEFAULT_LATITUDE_DEG if latitude is None else latitude)
    with np.errstate(invalid="ignore"):
        salinity = salinity_from_conductivity(record.conductivity_mscm, record.temperature_c, p)
    notes.append("salinity from conductivity (TEOS-10, gsw.SP_from_C)")
    return replace(record, salinity_psu=salinity)


def _screen(record: Record, problems: list[str]) -> Record:
    keep = np.ones(record.size, dtype=bool)
    for name, (low, high) in PLAUSIBLE.items():
        values = getattr(record, name)
        if values is None:
            continue
        bad = ~(np.isfinite(values) & (values >= low) & (values <= high)) & keep
        if np.any(bad):
            shown = ", ".join(f"{v:g}" for v in np.unique(values[bad])[:_SHOWN])
            problems.append(f"{np.count_nonzero(bad)} sample(s) with {name} outside {low:g}..{high:g} removed "
                            f"(values {shown}; line(s) {_lines(record.line[bad])})")
            keep &= ~bad
    return record.take(keep) if not np.all(keep) else record


def downcast_indices(vertical: np.ndarray) -> tuple[np.ndarray, str | None]:
    """Indices of the down-cast in a pressure (or depth) record, and a sentence saying what was left out.

    A monotone record (a bin-averaged file, one direction only) is kept whole: None. Otherwise: from the start
    of the last descent (after the last rise of more than `TURN_DBAR`, such as a surface soak) down to the
    deepest sample, each sample deeper than all before it (loops and pressure reversals, where the sensors
    sample their own wake, are dropped). A record whose deepest
    sample comes first (an up-cast only) is read upward the same way.
    """
    n = vertical.size
    step = np.diff(vertical)
    if n < 3 or np.all(step >= 0) or np.all(step <= 0):
        return np.arange(n), None
    deepest = int(np.argmax(vertical))
    direction = "down"
    if deepest < 2:  # nothing before the deepest: an up-cast record, read from the bottom
        order = np.arange(n)[deepest:][::-1]
        direction = "up"
    else:
        order = np.arange(deepest + 1)
    segment = vertical[order]
    start = _turnaround(segment)
    order, segment = order[start:], segment[start:]
    new_depth = np.r_[True, segment[1:] > np.maximum.accumulate(segment)[:-1]]
    kept = np.sort(order[new_depth])
    return kept, (f"{direction}-cast kept: {kept.size} of {n} samples, monotone from {segment.min():g} to "
                  f"{segment.max():g}; {n - kept.size} before it, after the deepest sample or in loops left out")


def _turnaround(segment: np.ndarray) -> int:
    """Where the last descent to the deepest sample starts: after the last rise of more than `TURN_DBAR`
    (a surface soak: down to 10 m, back up to 1 m, then the cast), at the shallowest sample after it."""
    later_min = np.minimum.accumulate(segment[::-1])[::-1]  # shallowest from each sample to the deepest
    rises = np.flatnonzero(segment[:-1] > later_min[1:] + TURN_DBAR)
    low = int(rises[-1]) + 1 if rises.size else 0
    rest = segment[low:]
    return low + int(np.flatnonzero(rest == rest.min())[-1])


def _sound_speed(record: Record, depth: np.ndarray, latitude, equation: str, what: str,
                 problems: list[str]) -> np.ndarray:
    if record.temperature_c is None or record.salinity_psu is None:
        raise CastFileError(what, "no sound speed column, and temperature and salinity are not both present to compute it")
    lat = DEFAULT_LATITUDE_DEG if latitude is None else latitude
    if equation == "mackenzie":
        z_or_p = depth
    else:
        z_or_p = record.pressure_dbar if record.pressure_dbar is not None else depth_to_pressure(depth, lat)
    problems.extend(outside_validity(equation, record.temperature_c, record.salinity_psu, z_or_p))
    with warnings.catch_warnings():  # reported per cast just above, not once per session
        warnings.simplefilter("ignore", SoundSpeedRangeWarning)
        return sound_speed_from_tsp(record.temperature_c, record.salinity_psu, depth_m=depth,
                                    pressure_dbar=record.pressure_dbar, latitude_deg=latitude, equation=equation)


def build_cast_arrays(record: Record, *, what: str, latitude: float | None, equation: str = "unesco",
                      downcast: bool = True) -> tuple[dict, list[str], list[str]]:
    """Clean `record` and fill in depth and sound speed (steps 1-5 of the module docstring).

    Returns (arrays for `Cast`: depth_m, c_mps, temperature_c, salinity_psu; notes for the provenance; warnings).
    `what` names the file in errors.
    """
    if record.vertical is None:
        raise CastFileError(what, "no depth or pressure column")
    notes: list[str] = []
    problems: list[str] = []
    record = _clip_surface(record, notes)
    record = _derive_salinity(record, latitude, notes)
    record = _screen(record, problems)
    if record.size == 0:
        raise CastFileError(what, "no sample left: " + "; ".join(problems))
    if downcast:
        kept, note = downcast_indices(record.vertical)
        if note:
            record = record.take(kept)
            notes.append(note)
    assumed = "" if latitude is not None else f" at an assumed {DEFAULT_LATITUDE_DEG:g} deg latitude"
    depth = record.depth_m
    if depth is None:
        depth = np.asarray(pressure_to_depth(record.pressure_dbar,
                                                        DEFAULT_LATITUDE_DEG if latitude is None else latitude))
        notes.append(f"depth from pressure (Saunders 1981{assumed})")
    if record.c_mps is not None:
        c = record.c_mps
        notes.append("sound speed from the file")
    else:
        c = _sound_speed(record, depth, latitude, equation, what, problems)
        from_depth = equation != "mackenzie" and record.pressure_dbar is None
        notes.append(f"sound speed computed with {equation}" + (f" (pressure from depth{assumed})" if from_depth else ""))
    arrays = {"depth_m": np.asarray(depth, dtype=np.float64), "c_mps": np.asarray(c, dtype=np.float64),
              "temperature_c": record.temperature_c, "salinity_psu": record.salinity_psu}
    return arrays, notes, problems
