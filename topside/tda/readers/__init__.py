"""Cast file readers: Sea-Bird ``.cnv``, RBR ``.rsk``, the ICEX20 ``ctd_casts.csv`` and declared CSV columns.

Every reader returns a `Cast` (samples in SI-style units, position, time, provenance and this cast's warnings)
through the same cleaning (`profile.build_cast_arrays`): surface pressures clipped, salinity from conductivity,
sentinels removed and counted, the down-cast kept, depth and sound speed filled in. Text files are read in
UTF-8, Windows-1252 or Latin-1 (`text.read_text`).
"""

from .cast import DEFAULT_LATITUDE_DEG, SOUND_SPEED_EQUATIONS, Cast, sound_speed_from_tsp
from .cnv import SENSORS, load_cnv
from .profile import PLAUSIBLE, Record, build_cast_arrays, downcast_indices
from .rsk import RSK_INSTALL, load_rsk
from .table import GENERIC_FIELDS, ICEX20_ZONE, load_casts_csv, load_generic_csv, select_cast
from .text import TextFile, read_text

__all__ = [
    "Cast", "SOUND_SPEED_EQUATIONS", "DEFAULT_LATITUDE_DEG", "sound_speed_from_tsp", "load_cnv", "SENSORS",
    "load_rsk", "RSK_INSTALL", "load_casts_csv", "load_generic_csv", "select_cast", "GENERIC_FIELDS",
    "ICEX20_ZONE", "PLAUSIBLE", "Record", "build_cast_arrays", "downcast_indices", "TextFile", "read_text",
]
