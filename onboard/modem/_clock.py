"""The modem's UTC as a function of the host's session clock, fitted to recent anchors, robust to late lines.

The host needs the modem's time between the modem's reports: to stamp outgoing messages, to check the time of a
dead-reckoning velocity, and to start a data cycle inside its own TDMA slot. Anchors are pairs (modem UTC, session
clock) from two sources:
- fine: a received packet's `$CACST` TOA (µs) against the session time its `$CARXP` came in (the start of the packet);
- coarse: a `$CATMQ`/`$CATMG` report, good to the second only (and answered half a second after the query).
Fine anchors win when there are any. The rate (modem seconds per session second) is fitted, so the clock stays right
if the two clocks run at different rates: host clock drift in the field, hwsim's speed factor in a simulation.

Why a robust fit: a line can reach the host late, never early. A port that stalls, or a host starved of CPU, delivers
everything held back in one burst, all stamped with the session time of the read: those anchors lie *later* than the
truth, by up to the length of the stall. A least-squares line through them is dragged late (and its rate bent), and
the vehicle then transmits in the beacons' slots. So the fit is a lower envelope: a first rate from the median of the
pairwise slopes (Theil-Sen, robust to a burst among the anchors), then, repeatedly, the anchors whose session time
lies more than `late_tolerance_s` after the earliest-arrival envelope (the smallest offset at that rate) are left out
as late and the rate is refitted by least squares over the rest. The line through those anchors is the clock.

Trust: `hold_reason(at_s)` says why the clock may not time a transmission at session time `at_s` (None when it may):
fine anchors only, at least `min_trusted` of them used, the newest used no older than `max_age_s` of modem time, and
the prediction's uncertainty (`uncertainty_s`: `sigmas` standard errors of the fitted line at `at_s`, from the spread
of the anchors used, at least `jitter_floor_s`, and the distance from their mean) within `max_uncertainty_s`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from statistics import median

__all__ = ["ModemClock", "ClockFit"]


@dataclass(frozen=True)
class ClockFit:
    """A fitted line: the modem's UTC is `utc0_s + rate * (t - t0_s)` at session time t."""

    utc0_s: float
    t0_s: float
    rate: float  # modem seconds per session second
    fine: bool  # fitted to TOA anchors (else to clock reports)
    used: int  # anchors the line rests on
    late: int  # anchors left out as late (a burst)
    sigma_s: float  # spread of the used anchors about the line, session s
    t_mean_s: float  # mean session time of the used anchors
    t_sxx: float  # sum of squared deviations of their session times (0: one anchor, or all at once)
    newest_utc_s: float  # the newest used anchor's modem time

    def utc(self, at_s: float) -> float:
        return self.utc0_s + self.rate * (at_s - self.t0_s)

    def session_time(self, utc_s: float) -> float:
        return self.t0_s + (utc_s - self.utc0_s) / self.rate


class ModemClock:
    """The modem's UTC as a function of the session's clock, fitted to TOA anchors (see the module docstring):
    `anchor` a TOA, then ask `utc`, `session_time`, `uncertainty_s`, and `hold_reason` (why a transmit window
    must not trust it yet)."""

    def __init__(self, max_anchors: int = 32, span_s: float = 60.0, min_span_s: float = 0.05,
                 late_tolerance_s: float = 0.02, min_trusted: int = 3, max_age_s: float = 120.0,
                 max_uncertainty_s: float = 0.4, jitter_floor_s: float = 0.002, sigmas: float = 4.0):
        self.fine: deque[tuple[float, float]] = deque(maxlen=max_anchors)
        self.coarse: deque[tuple[float, float]] = deque(maxlen=max_anchors)
        self.span_s, self.min_span_s = span_s, min_span_s
        self.late_tolerance_s = late_tolerance_s  # session s after the envelope beyond which an anchor is late
        self.min_trusted, self.max_age_s, self.max_uncertainty_s = min_trusted, max_age_s, max_uncertainty_s
        self.jitter_floor_s, self.sigmas = jitter_floor_s, sigmas
        self.late_anchors = 0  # fine anchors found late (each counted once), over the clock's life
        self._late_seen: set[tuple[float, float]] = set()
        self._fit: ClockFit | None = None
        self._stale = True

    def anchor(self, utc_s: float, at_s: float, fine: bool) -> None:
        """The modem's clock read `utc_s` at session time `at_s` (or earlier: a line is never early)."""
        if not (math.isfinite(utc_s) and math.isfinite(at_s)):
            return
        anchors = self.fine if fine else self.coarse
        if anchors and at_s < anchors[-1][1]:
            return  # out of order: ignore rather than bend the fit
        anchors.append((utc_s, at_s))
        self._stale = True

    def _anchors(self) -> list[tuple[float, float]]:
        anchors = list(self.fine or self.coarse)
        if not anchors:
            return []
        newest = anchors[-1][1]
        return [a for a in anchors if newest - a[1] <= self.span_s]

    def fitted(self) -> ClockFit | None:
        """The current line (refitted after new anchors), or None before any anchor."""
        if self._stale:
            anchors = self._anchors()
            self._fit = _robust_fit(anchors, bool(self.fine), self.late_tolerance_s, self.min_span_s) if anchors else None
            self._stale = False
            if self._fit is not None and self._fit.fine:
                self._count_late(anchors)
        return self._fit

    def _count_late(self, anchors: list[tuple[float, float]]) -> None:
        fit = self._fit
        late = {a for a in anchors if a[1] - fit.session_time(a[0]) > self.late_tolerance_s}
        self.late_anchors += len(late - self._late_seen)
        self._late_seen = (self._late_seen | late) & set(anchors)

    def utc(self, at_s: float) -> float | None:
        """The modem's UTC at session time `at_s`, or None before any anchor."""
        fit = self.fitted()
        return None if fit is None else fit.utc(at_s)

    def session_time(self, utc_s: float) -> float | None:
        """The session time at which the modem's clock reads `utc_s` (inverse of `utc`)."""
        fit = self.fitted()
        return None if fit is None else fit.session_time(utc_s)

    @property
    def rate(self) -> float | None:
        fit = self.fitted()
        return None if fit is None else fit.rate

    def uncertainty_s(self, at_s: float) -> float:
        """How far (modem s) the true UTC at session time `at_s` may plausibly lie from `utc(at_s)`; inf without a
        line that rests on two or more anchors spread in time."""
        fit = self.fitted()
        if fit is None or fit.used < 2 or fit.t_sxx <= 0.0:
            return math.inf
        leverage = 1.0 / fit.used + (at_s - fit.t_mean_s) ** 2 / fit.t_sxx
        return fit.rate * self.sigmas * max(fit.sigma_s, self.jitter_floor_s) * math.sqrt(leverage)

    def hold_reason(self, at_s: float) -> str | None:
        """Why the clock may not time a transmission at session time `at_s`, or None when it may."""
        fit = self.fitted()
        if fit is None or not fit.fine:
            return "no TOA anchors yet (clock reports are good to the second only)"
        if fit.used < self.min_trusted:
            return f"{fit.used} TOA anchor(s) usable, {self.min_trusted} needed"
        age_s = fit.utc(at_s) - fit.newest_utc_s
        if age_s > self.max_age_s:
            return f"the newest usable TOA anchor is {age_s:.0f} s old (max {self.max_age_s:g} s)"
        uncertainty = self.uncertainty_s(at_s)
        if uncertainty > self.max_uncertainty_s:
            return f"the clock is uncertain by {uncertainty:.3f} s (max {self.max_uncertainty_s:g} s)"
        return None

    def health(self, at_s: float) -> dict:
        """For the status report: the fit's anchors, rate, uncertainty now and why transmissions wait (if they do)."""
        fit = self.fitted()
        return {"clock_anchors_used": fit.used if fit else 0, "clock_anchors_late_now": fit.late if fit else 0,
                "clock_late_anchors": self.late_anchors, "clock_rate": fit.rate if fit else None,
                "clock_uncertainty_s": self.uncertainty_s(at_s), "clock_hold": self.hold_reason(at_s)}

    def clear(self) -> None:
        self.fine.clear()
        self.coarse.clear()
        self._late_seen.clear()
        self._fit, self._stale = None, True


def _robust_fit(anchors: list[tuple[float, float]], fine: bool, tolerance_s: float, min_span_s: float) -> ClockFit:
    """The lower-envelope line through `anchors` (utc, session time), oldest first; see the module docstring."""
    if len(anchors) < 2 or anchors[-1][1] - anchors[0][1] < min_span_s:
        utc, at = anchors[-1]  # no spread in time to fit a rate: nominal rate through the newest
        return ClockFit(utc, at, 1.0, fine, 1, 0, 0.0, at, 0.0, utc)
    rate = _pairwise_rate(anchors, min_span_s)
    kept = anchors
    for _ in range(8):
        offsets = [t - u / rate for u, t in _centred(anchors)]
        earliest = min(offsets)
        now_kept = [a for a, o in zip(anchors, offsets) if o - earliest <= tolerance_s]
        if now_kept[-1][1] - now_kept[0][1] >= min_span_s and len(now_kept) >= 2:
            rate = _ls_rate(now_kept) or rate
        if now_kept == kept:
            break
        kept = now_kept
    return _line(kept, rate, fine, len(anchors) - len(kept))


def _centred(anchors: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Anchors as (utc - first utc, session time): UTC is some 1.6e9 s, so slopes and offsets keep their digits."""
    u0 = anchors[0][0]
    return [(u - u0, t) for u, t in anchors]


def _pairwise_rate(anchors: list[tuple[float, float]], min_span_s: float) -> float:
    """Theil-Sen: the median slope (utc per session s) of the anchor pairs at least `min_span_s` apart."""
    slopes = [(u2 - u1) / (t2 - t1) for i, (u1, t1) in enumerate(anchors) for u2, t2 in anchors[i + 1:]
              if t2 - t1 >= min_span_s]
    rate = median(slopes) if slopes else 1.0
    return rate if rate > 0 else 1.0


def _ls_rate(anchors: list[tuple[float, float]]) -> float | None:
    """The least-squares slope of utc on session time, or None if it is not positive."""
    centred = _centred(anchors)
    t_mean = sum(t for _, t in centred) / len(centred)
    u_mean = sum(u for u, _ in centred) / len(centred)
    sxx = sum((t - t_mean) ** 2 for _, t in centred)
    if sxx <= 0:
        return None
    rate = sum((t - t_mean) * (u - u_mean) for u, t in centred) / sxx
    return rate if rate > 0 else None


def _line(kept: list[tuple[float, float]], rate: float, fine: bool, late: int) -> ClockFit:
    """The line of slope `rate` through the mean of `kept`, anchored at the newest of them, with its spread."""
    centred = _centred(kept)
    n = len(kept)
    t_mean = sum(t for _, t in centred) / n
    u_mean = sum(u for u, _ in centred) / n
    residuals = [t - (t_mean + (u - u_mean) / rate) for u, t in centred]  # session s, positive: later than the line
    dof = n - 2
    sigma = math.sqrt(sum(r * r for r in residuals) / dof) if dof > 0 else 0.0
    t_newest = kept[-1][1]
    utc_newest = kept[0][0] + u_mean + rate * (t_newest - t_mean)
    return ClockFit(utc_newest, t_newest, rate, fine, n, late, sigma, t_mean,
                    sum((t - t_mean) ** 2 for _, t in centred), max(u for u, _ in kept))
