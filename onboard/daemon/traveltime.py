"""One-way travel time from a reception: TOA minus the beacon's PPS-synchronous transmit instant.

Both modems are PPS-disciplined and a beacon starts transmitting on a PPS edge, so OWTT = TOA - t_tx, where t_tx is
one of the instants its timing allows (`config.BeaconTiming`: a slot, phases in the cycle, or any PPS edge, per time
range). Which instant:
- with the transmit time the beacon wrote into its `BeaconPing` (1 ms resolution): the allowed instant nearest it;
- without one: the only allowed instant that gives a physically possible OWTT (below).

A reception is refused only when its ping time, its TOA and the geometry cannot all be true, and the reason says
which check failed:
- `slot_mismatch`: the ping's own time is more than `schedule.ping_tolerance_s` from every instant the beacon's
  timing allows (the ping and the schedule disagree on when it left);
- `owtt_out_of_range`: the OWTT from the chosen instant is not physical: not above 0 and at least the beacon's
  `min_owtt_s` (its distance to the nearest point of the vehicle's area at the fastest sound speed), or longer than
  `max_owtt_s` (the ranging's own limit: bounced paths make any tighter bound from d_max / c_min unsafe);
- `ambiguous_slot`: without a ping time, more than one allowed instant gives a physical OWTT;
- `no_slot`: no timing covers the time (before a beacon's first `slots` entry), or a beacon outside the table sent
  no ping time (outside the table, a beacon is taken to transmit on any PPS edge, which only its ping can choose).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .config import BeaconTiming, ScheduleConfig, TimingRule

__all__ = ["TravelTime", "TravelTimeRefused", "REFUSAL_REASONS", "owtt_from_toa", "slot_instant_before", "allowed_instants"]

REFUSAL_REASONS = ("no_slot", "slot_mismatch", "owtt_out_of_range", "ambiguous_slot")


@dataclass(frozen=True)
class TravelTime:
    owtt_s: float
    transmit_time_s: float  # POSIX seconds, UTC


@dataclass(frozen=True)
class TravelTimeRefused:
    reason: str  # one of REFUSAL_REASONS
    detail: str


def slot_instant_before(t_s: float, slot: int, schedule: ScheduleConfig) -> float:
    """The latest instant <= t_s at which a beacon in `slot` transmits."""
    phase = schedule.epoch_s + slot * schedule.slot_s
    return phase + math.floor((t_s - phase) / schedule.cycle_s) * schedule.cycle_s


def _rule_spans(timing: BeaconTiming):
    """Each rule with the end of its time range (the next rule's start; +inf for the last)."""
    ends = [rule.from_s for rule in timing.rules[1:]] + [math.inf]
    return zip(timing.rules, ends)


def _instants_of_rule(rule: TimingRule, begin_s: float, end_s: float, schedule: ScheduleConfig) -> list[float]:
    """The rule's instants in [begin_s, end_s] (a window of at most a minute or so: a handful of instants)."""
    if rule.phases_s is None:
        return [float(k) for k in range(math.ceil(begin_s), math.floor(end_s) + 1)]
    out = []
    for phase in rule.phases_s:
        base = schedule.epoch_s + phase
        first, last = math.ceil((begin_s - base) / schedule.cycle_s), math.floor((end_s - base) / schedule.cycle_s)
        out.extend(base + k * schedule.cycle_s for k in range(first, last + 1))
    return out


def allowed_instants(timing: BeaconTiming, begin_s: float, end_s: float, schedule: ScheduleConfig) -> list[float]:
    """Every transmit instant in [begin_s, end_s] that the beacon's timing allows, in time order."""
    out = []
    for rule, rule_end in _rule_spans(timing):
        low, high = max(begin_s, rule.from_s), min(end_s, rule_end)
        if low <= high:
            out.extend(t for t in _instants_of_rule(rule, low, high, schedule) if t < rule_end)
    return sorted(out)


def _nearest_instant(timing: BeaconTiming, t_s: float, schedule: ScheduleConfig) -> float | None:
    """The allowed instant nearest `t_s` (looked for within one cycle either side), or None if no rule covers `t_s`."""
    if t_s < timing.rules[0].from_s:
        return None
    reach = max(schedule.cycle_s, 1.0)
    candidates = allowed_instants(timing, t_s - reach, t_s + reach, schedule)
    return min(candidates, key=lambda t: abs(t - t_s)) if candidates else None


def _as_timing(slot, schedule: ScheduleConfig) -> BeaconTiming | None:
    """What the caller passed as the beacon's slot: a `BeaconTiming`, a slot number (the old form), or None."""
    if slot is None or isinstance(slot, BeaconTiming):
        return slot
    return BeaconTiming.single_slot(int(slot), schedule)


def owtt_from_toa(toa_s: float, slot: BeaconTiming | int | None, schedule: ScheduleConfig, ping_time_s: float | None = None,
                  max_owtt_s: float = 4.0, max_slot_mismatch_s: float | None = None) -> TravelTime | TravelTimeRefused:
    """The OWTT of a reception at `toa_s` (POSIX s) from a beacon with this timing (`BeaconSpec.timing`, or a slot
    number; None: not in the beacon table). `max_slot_mismatch_s` overrides `schedule.ping_tolerance_s`."""
    timing = _as_timing(slot, schedule)
    tolerance_s = schedule.ping_tolerance_s if max_slot_mismatch_s is None else max_slot_mismatch_s
    if timing is None:
        if ping_time_s is None:
            return TravelTimeRefused("no_slot", "beacon not in the table and no transmit time in the payload")
        timing = BeaconTiming.any_pps_edge()
    min_owtt_s = timing.min_owtt_s
    if ping_time_s is not None:
        t_tx = _nearest_instant(timing, ping_time_s, schedule)
        if t_tx is None:
            return TravelTimeRefused("no_slot", f"no timing of the beacon covers its ping time {ping_time_s:.3f}"
                                                f" ({timing.describe()})")
        if abs(t_tx - ping_time_s) > tolerance_s:
            return TravelTimeRefused("slot_mismatch", f"ping time {ping_time_s:.3f} is {ping_time_s - t_tx:+.3f} s from the"
                                                      f" nearest allowed instant ({timing.describe()}; tolerance"
                                                      f" {tolerance_s:g} s)")
    else:
        fits = [t for t in allowed_instants(timing, toa_s - max_owtt_s, toa_s - min_owtt_s, schedule) if t < toa_s]
        if not fits:
            return TravelTimeRefused("owtt_out_of_range", f"no allowed instant ({timing.describe()}) gives an OWTT in"
                                                          f" [{min_owtt_s:.3f}, {max_owtt_s:g}] s")
        if len(fits) > 1:
            return TravelTimeRefused("ambiguous_slot", f"{len(fits)} allowed instants give a physical OWTT"
                                                       f" ({', '.join(f'{toa_s - t:.3f}' for t in fits)} s) and the"
                                                       " ping has no transmit time")
        t_tx = fits[0]
    owtt = toa_s - t_tx
    if not (owtt > 0.0 and owtt >= min_owtt_s and owtt <= max_owtt_s):
        return TravelTimeRefused("owtt_out_of_range", f"OWTT {owtt:.6f} s outside (0, {max_owtt_s:g}] s or below the"
                                                      f" {min_owtt_s:.3f} s the geometry allows")
    return TravelTime(owtt, t_tx)
