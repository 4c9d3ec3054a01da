"""The vehicle daemon: environment state, ranging, navigation and recording, on the Micro-Modem driver
(`onboard.modem`).

One door: import the public names from here (`from onboard.daemon import EnvironmentKeeper`).
Each name is on its own line so that parallel additions merge cleanly.
"""

from .navigation import NavCounters
from .navigation import NavEstimate
from .navigation import NavigationError
from .navigation import Navigator
from .navigation import NavigatorConfig
from .navigation import RangeUpdate
from .navigation import horizontal_from_slant
from .recorder import KINDS
from .recorder import LogFormatError
from .recorder import LogReader
from .recorder import Record
from .recorder import RecordKind
from .recorder import Recorder
from .recorder import RecorderError
from .recorder import TailStatus
from .keeper import Decision
from .keeper import EnvironmentKeeper
from .state import EnvironmentState
from .state import EofSetDirectoryError
from .state import StateError
from .state import StateFileError
from .state import StateResumeError
from .state import StateStore
from .state import load_eof_sets
from .state import sequence_is_newer
from .state import weight_bounds
from .state import weights_hash16

__all__ = [
    "KINDS",
    "LogFormatError",
    "LogReader",
    "Record",
    "RecordKind",
    "Recorder",
    "RecorderError",
    "TailStatus",
    "NavCounters",
    "NavEstimate",
    "NavigationError",
    "Navigator",
    "NavigatorConfig",
    "RangeUpdate",
    "horizontal_from_slant",
    "Decision",
    "EnvironmentKeeper",
    "EnvironmentState",
    "EofSetDirectoryError",
    "StateError",
    "StateFileError", "StateResumeError",
    "StateStore",
    "load_eof_sets",
    "sequence_is_newer",
    "weight_bounds",
    "weights_hash16",
]

# --- ranging: OWTT -> range inside a time budget, on the Virtual Ocean's cached ray tables (ranging.py)
from .ranging import FALLBACKS, REASONS, RangeRecord, RangeRequest, RangeRequestError, Ranger, RangerStats, RangingError  # noqa: E402

__all__ += ["Ranger", "RangeRequest", "RangeRecord", "RangerStats", "RangingError", "RangeRequestError", "FALLBACKS",
            "REASONS"]

# --- the vehicle file (config.py): every table checked, every bad value a ConfigError naming its key
from .config import ConfigError, DaemonConfig, EnvironmentConfig, load_config  # noqa: E402

__all__ += ["ConfigError", "DaemonConfig", "EnvironmentConfig", "load_config"]
