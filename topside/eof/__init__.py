"""Building Virtual Ocean EOF sets before deployment, the Beaufort Lens (duct) analysis, and benchmark profiles.

In memory by default; `build_on_dask` (module `scale`, imported only when asked) runs the same passes chunked by
profile on any Dask scheduler.
"""

from .build import BuildConfig, EofBuild, build_from_profiles, build_in_memory, choose_k, orient, project_weights
from .errors import BuildConfigError, EofError, InputFormatError, TooFewProfilesError, TrainingSetError
from .grid import ICEX20_LEVELS_M, grid_sound_speed
from .profiles import Profiles
from .qc import QcConfig, QcCounts, clean_profiles
from .argo import ArgoSource
from .readers import CsvSource, ItpSource, NetcdfSource, write_profiles_netcdf
from .sources import MultiSource, open_source
from .synthetic import SyntheticSource

__all__ = [
    "BuildConfig", "EofBuild", "build_from_profiles", "build_in_memory", "choose_k", "orient", "project_weights",
    "BuildConfigError", "EofError", "InputFormatError", "TooFewProfilesError", "TrainingSetError",
    "ICEX20_LEVELS_M", "grid_sound_speed", "Profiles", "QcConfig", "QcCounts", "clean_profiles",
    "ArgoSource", "CsvSource", "ItpSource", "MultiSource", "NetcdfSource", "open_source", "write_profiles_netcdf",
    "SyntheticSource",
]
