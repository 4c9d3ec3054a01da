"""Readers for the plain ICEX20 field files (CSV): modem events, CTD casts and tabulated profiles.

They live onboard because topside (the replay, the TDA) and hwsim (the simulated ocean) both read them, and those
two never import each other. The experiment's constants are in `onboard.icex20`.

Where the files live: the `--data` option of the CLI, else the environment variable ``VO_DATA_DIR``, else the copy
shipped inside this package (``onboard/data/icex20``, with its README, provenance and citation), so a clone or an
installation anywhere has the data.
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .acoustics.errors import AcousticsError
from .acoustics.profile import SoundSpeedProfile

__all__ = [
    "FieldDataError",
    "ModemEvent",
    "CtdCast",
    "default_data_dir",
    "PACKAGED_DATA_DIR",
    "read_modem_events",
    "read_ctd_casts",
    "read_profile_csv",
]


class FieldDataError(AcousticsError):
    """A field data file is missing or has a malformed row; the message names file, row and column."""


#: The ICEX20 files shipped as package data (see PROVENANCE.md there).
PACKAGED_DATA_DIR = Path(__file__).resolve().parent / "data" / "icex20"


def default_data_dir() -> Path:
    """The ICEX20 data folder: ``$VO_DATA_DIR`` if set, else the packaged copy."""
    env = os.environ.get("VO_DATA_DIR")
    if env:
        return Path(env)
    return PACKAGED_DATA_DIR


@dataclass(frozen=True)
class ModemEvent:
    """One received beacon-to-beacon transmission with GPS ground truth (see the data README)."""

    event: int
    utc_time: str
    experiment: int
    tx_node: str
    rx_node: str
    tx_depth_m: float
    rx_depth_m: float
    tx_x_m: float
    tx_y_m: float
    rx_x_m: float
    rx_y_m: float
    owtt_s: float
    gps_range_m: float
    virtual_ocean: str  # "baseline" or "weighted": the profile the onboard Virtual Ocean ran
    insitu_range_m: float | None
    insitu_delay_s: float | None
    insitu_gvel_mps: float | None
    insitu_gvel_std_mps: float | None


def _rows(path: Path):
    if not path.is_file():
        raise FieldDataError(f"{path}: no such file (set VO_DATA_DIR or pass --data)")
    with path.open(newline="") as handle:
        for number, row in enumerate(csv.DictReader(handle), start=2):
            yield number, row


def _number(path: Path, line: int, row: dict, column: str, optional: bool = False):
    text = row.get(column)
    if text is None:
        raise FieldDataError(f"{path}: missing column {column!r}")
    text = text.strip()
    if text == "" and optional:
        return None
    try:
        return float(text)
    except ValueError:
        raise FieldDataError(f"{path}:{line}: column {column!r} is not a number: {text!r}") from None


def read_modem_events(path: str | Path) -> list[ModemEvent]:
    """The ICEX20 beacon-to-beacon record (`modem_events.csv`), one `ModemEvent` per reception, in file order;
    `FieldDataError` names the file, row and column of a malformed value."""
    path = Path(path)
    events = []
    for line, row in _rows(path):
        num = lambda col, optional=False: _number(path, line, row, col, optional)  # noqa: E731
        events.append(
            ModemEvent(
                event=int(num("event")),
                utc_time=row["utc_time"],
                experiment=int(num("experiment")),
                tx_node=row["tx_node"],
                rx_node=row["rx_node"],
                tx_depth_m=num("tx_depth_m"),
                rx_depth_m=num("rx_depth_m"),
                tx_x_m=num("tx_x_m"),
                tx_y_m=num("tx_y_m"),
                rx_x_m=num("rx_x_m"),
                rx_y_m=num("rx_y_m"),
                owtt_s=num("owtt_s"),
                gps_range_m=num("gps_range_m"),
                virtual_ocean=row["virtual_ocean"].strip(),
                insitu_range_m=num("insitu_range_m", True),
                insitu_delay_s=num("insitu_delay_s", True),
                insitu_gvel_mps=num("insitu_gvel_mps", True),
                insitu_gvel_std_mps=num("insitu_gvel_std_mps", True),
            )
        )
    return events


@dataclass(frozen=True, eq=False)
class CtdCast:
    """Raw samples of one CTD cast (depth not necessarily monotonic: RBR casts mix down- and up-casts)."""

    cast: int
    instrument: str
    local_time_akt: str
    depth_m: np.ndarray
    temperature_c: np.ndarray
    salinity_psu: np.ndarray
    sound_speed_mps: np.ndarray


def read_ctd_casts(path: str | Path) -> dict[int, CtdCast]:
    """The ICEX20 CTD casts file (`ctd_casts.csv`), by cast number; `FieldDataError` names a bad row."""
    path = Path(path)
    columns: dict[int, dict] = {}
    for line, row in _rows(path):
        cast = int(_number(path, line, row, "cast"))
        entry = columns.setdefault(cast, {"instrument": row["instrument"], "time": row["local_time_akt"],
                                          "depth_m": [], "temperature_c": [], "salinity_psu": [], "sound_speed_mps": []})
        for key in ("depth_m", "temperature_c", "salinity_psu", "sound_speed_mps"):
            entry[key].append(_number(path, line, row, key))
    return {
        cast: CtdCast(cast, e["instrument"], e["time"], *(np.asarray(e[k]) for k in ("depth_m", "temperature_c", "salinity_psu", "sound_speed_mps")))
        for cast, e in sorted(columns.items())
    }


def read_profile_csv(path: str | Path, name: str | None = None) -> SoundSpeedProfile:
    """A profile from a CSV with columns depth_m, sound_speed_mps (e.g. `ssp_hycom.csv`)."""
    path = Path(path)
    depth, speed = [], []
    for line, row in _rows(path):
        depth.append(_number(path, line, row, "depth_m"))
        speed.append(_number(path, line, row, "sound_speed_mps"))
    return SoundSpeedProfile(np.asarray(depth), np.asarray(speed), name or path.stem)
