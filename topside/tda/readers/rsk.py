"""RBR ``.rsk`` files (an SQLite database per deployment; the ICEX20 RBR casts came from an RBR Concerto).

Read with RBR's own `pyrsktools` (Apache-2.0), an optional topside extra: ``pip install 'virtual-ocean[rbr]'``.
It is not a plain topside dependency because it brings matplotlib and cmocean along, which the console does not
otherwise need. The reader takes sea pressure (derived from absolute pressure with the instrument's atmospheric
pressure when the file lacks it), temperature and salinity (derived from conductivity with TEOS-10 when absent)
and keeps the down-cast as for a Sea-Bird file.
"""

from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ..errors import CastFileError
from .cast import Cast
from .profile import Record, build_cast_arrays

__all__ = ["load_rsk", "RSK_INSTALL"]

RSK_INSTALL = "pip install 'virtual-ocean[rbr]' (or: pip install pyrsktools)"


def _pyrsktools(path: Path):
    try:
        import pyrsktools
    except ImportError:
        raise CastFileError(str(path), f"RBR .rsk files are read with RBR's pyrsktools, which is not installed: "
                            f"{RSK_INSTALL}") from None
    return pyrsktools


def _channel(data: np.ndarray, names: list[str], name: str) -> np.ndarray | None:
    return np.asarray(data[name], dtype=np.float64) if name in names else None


def _first_time(data: np.ndarray) -> datetime | None:
    if "timestamp" not in (data.dtype.names or ()) or data.size == 0:
        return None
    stamp = np.datetime64(data["timestamp"][0], "us").astype(datetime)
    return stamp.replace(tzinfo=timezone.utc) if isinstance(stamp, datetime) else None


def _read(path: Path):
    """(data, channel names, instrument label) with sea pressure and salinity derived where RBR's tools can."""
    pyrsktools = _pyrsktools(path)
    try:
        with pyrsktools.RSK(str(path)) as rsk:
            rsk.readdata()
            names = list(rsk.channelNames)
            if "sea_pressure" not in names and "pressure" in names:
                rsk.deriveseapressure()
            names = list(rsk.channelNames)
            if "salinity" not in names and {"conductivity", "temperature", "sea_pressure"} <= set(names):
                rsk.derivesalinity()
            instrument = getattr(rsk.instrument, "model", None) or "RBR"
            return rsk.data, list(rsk.channelNames), f"RBR {instrument}".replace("RBR RBR", "RBR")
    except CastFileError:
        raise
    except Exception as exc:  # pyrsktools raises sqlite3 and its own errors; one line for the operator
        raise CastFileError(str(path), f"not a readable RBR .rsk file ({type(exc).__name__}: {exc})") from None


def load_rsk(path: str | Path, equation: str = "unesco", cast_id: str | None = None, *,
             latitude_deg: float | None = None, longitude_deg: float | None = None, downcast: bool = True) -> Cast:
    """A cast from an RBR ``.rsk`` file (see the module docstring); `latitude_deg` for depth, as RBR files carry none."""
    path = Path(path)
    if not path.is_file():
        raise CastFileError(str(path), "no such file")
    data, names, instrument = _read(path)
    if data.size == 0:
        raise CastFileError(str(path), "no samples in the file")
    pressure = _channel(data, names, "sea_pressure")
    record = Record(line=np.arange(1, data.size + 1), pressure_dbar=pressure,
                    depth_m=_channel(data, names, "depth") if pressure is None else None,
                    temperature_c=_channel(data, names, "temperature"),
                    salinity_psu=_channel(data, names, "salinity"),
                    c_mps=_channel(data, names, "speed_of_sound"))
    if record.vertical is None:
        raise CastFileError(str(path), f"no pressure or depth channel; channels: {names}")
    arrays, notes, problems = build_cast_arrays(record, what=str(path), latitude=latitude_deg, equation=equation,
                                                downcast=downcast)
    account = [f"{path.name} ({arrays['depth_m'].size} of {data.size} samples, channels {', '.join(names)})", *notes]
    return Cast(
        id=cast_id or path.stem, time=_first_time(data), latitude_deg=latitude_deg, longitude_deg=longitude_deg,
        source=instrument, provenance="; ".join(account), warnings=tuple(problems), **arrays,
    )
