"""The `Cast` every reader returns, and the sound speed it carries when the file has none.

A cast keeps its samples as recorded (after the reader's cleaning), where it was taken, and two accounts of
itself: `provenance`, one line saying which file, rows, columns and equations made it, and `warnings`, what the
reader found wrong with this cast (sentinel values removed, bad rows skipped, an equation outside its range).
Warnings belong to the cast, not to the session, so that the second cast an operator loads is checked as
carefully as the first.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime

import numpy as np

from onboard.acoustics import del_grosso, depth_to_pressure, mackenzie, pressure_to_depth, unesco

__all__ = ["Cast", "SOUND_SPEED_EQUATIONS", "DEFAULT_LATITUDE_DEG", "sound_speed_from_tsp"]

SOUND_SPEED_EQUATIONS = ("unesco", "mackenzie", "del_grosso")
#: Latitude used for depth <-> pressure when the file gives none (0.2 % of depth at most; the provenance says so).
DEFAULT_LATITUDE_DEG = 45.0


@dataclass(frozen=True, eq=False)
class Cast:
    """One CTD cast: raw samples (as recorded; RBR casts mix down- and up-cast) and where they came from.

    `time` is timezone-aware when known. `temperature_c` / `salinity_psu` are None when the file has none.
    `source` is the instrument or file kind ("RBR", "XCTD", "SBE 19plus", "csv"); `provenance` is a
    one-line account of the file, rows and sound speed used, for reports; `warnings` lists what was wrong with
    this cast's data and what the reader did about it.
    """

    id: str
    time: datetime | None
    latitude_deg: float | None
    longitude_deg: float | None
    depth_m: np.ndarray
    c_mps: np.ndarray
    temperature_c: np.ndarray | None
    salinity_psu: np.ndarray | None
    source: str
    provenance: str
    number: int | None = None
    warnings: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        for name in ("depth_m", "c_mps", "temperature_c", "salinity_psu"):
            value = getattr(self, name)
            if value is not None:
                array = np.array(value, dtype=np.float64)
                array.flags.writeable = False
                object.__setattr__(self, name, array)
        object.__setattr__(self, "warnings", tuple(self.warnings))

    @property
    def num_samples(self) -> int:
        return int(self.depth_m.size)

    @property
    def max_depth_m(self) -> float:
        return float(np.max(self.depth_m)) if self.depth_m.size else 0.0

    @property
    def min_depth_m(self) -> float:
        return float(np.min(self.depth_m)) if self.depth_m.size else 0.0

    def time_label(self) -> str:
        """'2020-03-09 06:05 AKDT', or 'time unknown'."""
        return self.time.strftime("%Y-%m-%d %H:%M %Z").strip() if self.time else "time unknown"

    def label(self) -> str:
        """Short label for tables and figure titles: 'cast 2 (RBR, 2020-03-09 06:05 AKDT)'."""
        name = f"cast {self.number}" if self.number is not None else self.id
        return f"{name} ({self.source}, {self.time_label()})"

    def to_json(self) -> dict:
        """What a report needs to trust the cast: where and when, how it was read, and what was wrong with it."""
        return {
            "id": self.id, "number": self.number, "source": self.source,
            "time": self.time.isoformat() if self.time else None,
            "latitude_deg": self.latitude_deg, "longitude_deg": self.longitude_deg,
            "samples": self.num_samples, "min_depth_m": self.min_depth_m, "max_depth_m": self.max_depth_m,
            "provenance": self.provenance, "warnings": list(self.warnings),
        }


def sound_speed_from_tsp(temperature_c, salinity_psu, depth_m=None, pressure_dbar=None,
                         latitude_deg: float | None = None, equation: str = "unesco") -> np.ndarray:
    """Sound speed (m/s) from temperature (deg C), practical salinity and depth (m) or pressure (dbar).

    UNESCO and Del Grosso take pressure, Mackenzie takes depth; the other is converted (Saunders 1981) at
    `latitude_deg`, or 45 deg when unknown.
    """
    if equation not in SOUND_SPEED_EQUATIONS:
        raise ValueError(f"unknown sound speed equation {equation!r}; choose one of {SOUND_SPEED_EQUATIONS}")
    lat = DEFAULT_LATITUDE_DEG if latitude_deg is None else float(latitude_deg)
    if depth_m is None and pressure_dbar is None:
        raise ValueError("sound speed needs depth or pressure")
    if equation == "mackenzie":  # takes depth; prefer the file's own depth over a converted one
        z = depth_m if depth_m is not None else pressure_to_depth(pressure_dbar, lat)
        return np.asarray(mackenzie(temperature_c, salinity_psu, z), dtype=np.float64)
    p = pressure_dbar if pressure_dbar is not None else depth_to_pressure(depth_m, lat)
    function = unesco if equation == "unesco" else del_grosso
    return np.asarray(function(temperature_c, salinity_psu, p), dtype=np.float64)
