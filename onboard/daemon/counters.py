"""What the daemon did, counted: the `daemon` table of its health report."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

__all__ = ["DaemonCounters"]


@dataclass
class DaemonCounters:
    """One field per kind of event, each counted once as it happens. The pipeline's outcomes (`Refused.counter`,
    `NavStep.counter`) name the field they count in; `add` takes such a name and refuses one that is no field."""

    receptions: int = 0  # packets received, whatever they carried
    beacon_pings: int = 0  # BeaconPing messages among them
    owtt_unsynced: int = 0  # pings refused: the reception was not PPS-synchronised
    owtt_refused: int = 0  # pings refused for another reason (owtt_refusals in the health report says which)
    ranges_out: int = 0  # ranges made, one per OWTT that was not refused
    fallbacks: int = 0  # of which fallbacks (no ray arrival, or out of the time budget)
    nav_updates: int = 0  # ranges the filter used (fused, or part of a fix)
    nav_gated: int = 0  # ranges its innovation gate refused
    nav_unused: int = 0  # ranges not used otherwise (waiting for a first fix, stale, invalid)
    commands: int = 0  # environment commands received
    commands_accepted: int = 0  # of which applied and acked
    commands_rejected: int = 0  # of which refused (with an Ack saying why)
    acks_sent: int = 0  # Acks the modem transmitted
    acks_failed: int = 0  # Acks it could not
    status_sent: int = 0  # VehicleStatus messages transmitted
    status_failed: int = 0  # VehicleStatus messages it could not
    handler_errors: int = 0  # events whose handling raised (logged with the traceback; the daemon goes on)
    socket_messages: int = 0  # navigation-socket lines read
    socket_bad_depths: int = 0  # depth lines refused
    record_errors: int = 0  # log records that could not be written
    velocities_in: int = 0  # velocity lines used
    velocities_refused: int = 0  # velocity lines refused
    fixes_in: int = 0  # position fixes used
    fixes_refused: int = 0  # position fixes refused

    def add(self, name: str, n: int = 1) -> None:
        if name not in _NAMES:
            raise KeyError(f"no daemon counter {name!r} (counters: {', '.join(sorted(_NAMES))})")
        setattr(self, name, getattr(self, name) + n)

    def as_dict(self) -> dict[str, int]:
        return dataclasses.asdict(self)


_NAMES = frozenset(f.name for f in dataclasses.fields(DaemonCounters))
