"""What every topside figure says about itself: axis limits that fit the data, times in UTC. No matplotlib here.

Operators read these figures on the ice and in reports afterwards, next to logs stamped in UTC; a local time
without its zone, or an axis fixed for one Arctic cast (1425-1465 m/s) that hides a temperate one (~1500 m/s),
has misled before (issue 18). So limits come from the plotted values, and titles give the time in UTC with the
local clock in brackets.
"""

from __future__ import annotations

from datetime import datetime, timezone

import numpy as np

__all__ = ["padded_limits", "utc_label", "utc_span_label"]


def padded_limits(*values, margin: float = 0.05, min_span: float = 1.0, include=()) -> tuple[float, float]:
    """(low, high) around every finite value given (and `include`), widened by `margin` of the span each side.

    `min_span` (in the data's unit) keeps a flat profile from collapsing the axis to nothing. With no finite value
    at all the span is centred on 0, so a figure of an empty ranking still draws.
    """
    finite = [np.asarray(v, dtype=np.float64).ravel() for v in values] + [np.asarray(include, dtype=np.float64).ravel()]
    data = np.concatenate(finite) if finite else np.empty(0)
    data = data[np.isfinite(data)]
    if not data.size:
        return -0.5 * min_span, 0.5 * min_span
    low, high = float(data.min()), float(data.max())
    if high - low < min_span:
        centre = 0.5 * (low + high)
        low, high = centre - 0.5 * min_span, centre + 0.5 * min_span
    pad = margin * (high - low)
    return low - pad, high + pad


def utc_label(time: datetime | None) -> str:
    """'2020-03-09 14:05 UTC (06:05 AKDT local)' for an aware time; a naive time is said to have no zone."""
    if time is None:
        return "time unknown"
    if time.tzinfo is None or time.utcoffset() is None:
        return f"{time:%Y-%m-%d %H:%M} (time zone not recorded, so not converted to UTC)"
    utc = time.astimezone(timezone.utc)
    local = time.strftime("%H:%M %Z").strip()
    if time.utcoffset().total_seconds() == 0:
        return f"{utc:%Y-%m-%d %H:%M} UTC"
    return f"{utc:%Y-%m-%d %H:%M} UTC ({local} local)"


def utc_span_label(times) -> str:
    """'2013-03-01 06:00 to 2013-04-30 18:00 UTC' for an array of datetime64 (taken as UTC, as the readers store)."""
    times = np.asarray(times, dtype="datetime64[s]")
    known = times[~np.isnat(times)]
    if not known.size:
        return "times unknown"
    first, last = (str(t).replace("T", " ")[:16] for t in (known.min(), known.max()))
    return f"{first} UTC" if first == last else f"{first} to {last} UTC"
