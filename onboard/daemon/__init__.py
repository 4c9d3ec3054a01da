"""The vehicle daemon: modem session, environment state, ranging, navigation and recording.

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
from .state import Decision
from .state import EnvironmentKeeper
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

# --- the Micro-Modem driver: a sans-I/O session (session.py, transitions.py, events.py) behind a serial loop (link.py)
from .errors import LocalProtocolError, ModemError, SendError, SessionConfigError  # noqa: E402
from .events import (ClockReport, CommandFailed, Connected, Disconnected, ErrorReport, Event, HandshakeFailed,  # noqa: E402
                     MalformedLine, ModemNotResponding, ModemRebooted, RawLine, Ready, Reception, RxFrame, SendDone,
                     SendFailed, SrcMismatch, UndecodableFrame, UnknownSentence)
from .link import SerialLink  # noqa: E402
from .session import COUNTERS, RATES, ModemSession, Priority  # noqa: E402
from .session_config import SessionConfig, TxWindow  # noqa: E402
from .transitions import Link, Rx, Tx  # noqa: E402

__all__ += [
    "ModemSession", "SessionConfig", "TxWindow", "Priority", "RATES", "COUNTERS", "Link", "Tx", "Rx", "SerialLink",
    "ModemError", "SessionConfigError", "SendError", "LocalProtocolError",
    "Event", "Connected", "Disconnected", "Ready", "HandshakeFailed", "SrcMismatch", "ClockReport", "ModemRebooted",
    "CommandFailed", "ModemNotResponding", "ErrorReport", "SendDone", "SendFailed", "Reception", "RxFrame",
    "UndecodableFrame", "MalformedLine", "UnknownSentence", "RawLine",
]

# --- ranging: OWTT -> range inside a time budget, on the Virtual Ocean's cached ray tables (ranging.py)
from .ranging import FALLBACKS, REASONS, RangeRecord, RangeRequest, RangeRequestError, Ranger, RangerStats, RangingError  # noqa: E402

__all__ += ["Ranger", "RangeRequest", "RangeRecord", "RangerStats", "RangingError", "RangeRequestError", "FALLBACKS",
            "REASONS"]
