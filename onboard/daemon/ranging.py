"""One-way travel time -> range inside a hard time budget, off the caller's thread.

The serial loop hands each OWTT to a `Ranger` (`submit`) and collects finished records without blocking
(`poll`, with `next_deadline` telling it when to look again). A worker thread evaluates the OWTT against the
Virtual Ocean's cached ray tables with the chosen bounce criterion (NBC by default); the numba kernels release
the GIL, so the loop keeps running meanwhile. Every accepted request yields exactly one `RangeRecord`, in
submission order:

- the estimate, if it was ready within the budget and had arrivals;
- otherwise a fallback, flagged with its `reason`: ``"budget"`` the moment the budget ran out, ``"no_arrivals"``
  when the receiver grid got no arrival (a shadow zone), ``"error"`` if the estimate raised (a bug: the message
  is in `error`). The fallback speed is the last good group velocity on that link (``fallback="last_link"``),
  else the harmonic-mean sound speed of the ocean between the source and receiver depths (``"harmonic"``).

A result that comes back after its fallback went out is not emitted, but it still refreshes the link's last good
velocity (unless a newer request already did). A request whose budget ran out before the worker reached it is
not computed at all, so a backlog never builds up behind a slow one.

Time comes from the `clock` given to the Ranger (time.monotonic by default); `poll(now)` may pass it in.

Ray tables before they are needed: the first OWTT from a source depth would otherwise build that depth's ray table
inside its budget (30-45 ms idle, several times that on a loaded CPU). `prebuild(ocean, source_depths_m)` builds them
on a thread of its own, off the serial loop and off the ranging worker (the daemon calls it at start and after each
environment update, with every configured beacon depth). A request that needs a table being built waits for that
build rather than starting a second one (`RayTableCache`), and still settles within its budget like any other.

Priority: the ranging worker asks the OS for more CPU priority than the rest of the process, so that an OWTT is
turned into a range promptly on a loaded machine. Tried in order, per thread (Linux: by the thread's native id):
`SCHED_RR` priority `RT_PRIORITY` (needs CAP_SYS_NICE or an RLIMIT_RTPRIO of at least that, e.g. systemd's
`LimitRTPRIO=`), then nice `NICE` (needs CAP_SYS_NICE or RLIMIT_NICE, systemd's `LimitNICE=`), then the lowest nice
RLIMIT_NICE allows. When none is permitted the worker runs at the process's priority; nothing fails. What was
obtained is `RangerStats.priority` (in the daemon's health report). The prebuild thread keeps the normal priority,
so building tables never delays a range of a table already built.
"""

from __future__ import annotations

import math
import numbers
import os
import queue
import resource
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from ..acoustics.gvel import CRITERIA, GroupVelocityConfig, GroupVelocityEstimate
from ..ocean import VirtualOcean
from .errors import DaemonError

__all__ = ["Ranger", "RangeRequest", "RangeRecord", "RangerStats", "RangingError", "RangeRequestError",
           "FALLBACKS", "REASONS"]

FALLBACKS = ("last_link", "harmonic")
REASONS = ("budget", "no_arrivals", "error")
RT_PRIORITY = 1  # SCHED_RR: above every normal thread, below the kernel's own real-time threads
NICE = -10


class RangingError(DaemonError):
    """Root of the errors of the ranging stage."""


class RangeRequestError(RangingError, ValueError):
    """A range request is unusable; the message names the field and its value."""


@dataclass(frozen=True)
class RangeRequest:
    """One OWTT to turn into a range. Depths in m (positive down), times in s, ranges in m.

    `seed_range_m` is the horizontal range the navigation expects (q_hat); None when it has no estimate yet, and
    the OWTT times the fallback speed seeds the estimate. `toa_time_s` (the reception time the OWTT came from) is
    carried into the record untouched."""

    beacon_id: int
    source_depth_m: float
    receiver_depth_m: float
    owtt_s: float
    ocean: VirtualOcean
    seed_range_m: float | None = None
    toa_time_s: float = math.nan
    seed_sigma_m: float = 0.0  # 1-sigma of seed_range_m along the line of sight (0: taken as exact, the thesis' NBC)

    def __post_init__(self) -> None:
        if not isinstance(self.ocean, VirtualOcean):
            raise RangeRequestError(f"ocean must be a VirtualOcean, got {type(self.ocean).__name__}")
        if isinstance(self.beacon_id, bool) or not isinstance(self.beacon_id, numbers.Integral) or self.beacon_id < 0:
            raise RangeRequestError(f"beacon_id must be a non-negative integer, got {self.beacon_id!r}")
        bottom = self.ocean.bottom_depth_m
        source = _number(self.source_depth_m, "source_depth_m")
        if not 0.0 < source < bottom:
            raise RangeRequestError(f"source_depth_m must lie in (0, {bottom:g}) m, got {source:g} m")
        receiver = _number(self.receiver_depth_m, "receiver_depth_m")
        if not 0.0 <= receiver <= bottom:
            raise RangeRequestError(f"receiver_depth_m must lie in [0, {bottom:g}] m, got {receiver:g} m")
        if not _number(self.owtt_s, "owtt_s") > 0.0:
            raise RangeRequestError(f"owtt_s must be positive, got {self.owtt_s!r} s")
        if self.seed_range_m is not None and not _number(self.seed_range_m, "seed_range_m") > 0.0:
            raise RangeRequestError(f"seed_range_m must be positive or None, got {self.seed_range_m!r} m")
        if isinstance(self.toa_time_s, bool) or not isinstance(self.toa_time_s, numbers.Real):
            raise RangeRequestError(f"toa_time_s must be a number of seconds, got {self.toa_time_s!r}")
        if not _number(self.seed_sigma_m, "seed_sigma_m") >= 0.0:
            raise RangeRequestError(f"seed_sigma_m must be >= 0, got {self.seed_sigma_m!r} m")


def _number(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise RangeRequestError(f"{what} must be a finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class RangeRecord:
    """The range for one OWTT. Metres, seconds, m/s; `latency_s` runs from submit to when the record was settled
    (the estimate's completion, or the deadline for a budget fallback)."""

    sequence: int
    beacon_id: int
    toa_time_s: float
    owtt_s: float
    range_m: float
    group_velocity_mps: float
    group_velocity_std_mps: float  # NaN for a fallback
    criterion: str
    bounces: int  # the chosen bounce class; -1 for a fallback
    fallback: str | None  # None, "last_link" or "harmonic"
    reason: str | None  # None, "budget", "no_arrivals" or "error"
    latency_s: float
    profile_hash: str
    seed_range_m: float  # the q_hat the estimate used (NaN if none was made)
    source_depth_m: float
    receiver_depth_m: float
    error: str | None = None  # with reason "error": what the estimate raised
    ambiguity_m: float = 0.0  # spread of the bounce-class hypotheses about range_m (gvel's NBC with seed_sigma_m)
    class_probability: float = 1.0  # posterior of the chosen bounce class


@dataclass
class RangerStats:
    """Counters for the daemon's status report."""

    submitted: int = 0
    estimates: int = 0  # records from an estimate in time
    budget_fallbacks: int = 0
    no_arrival_fallbacks: int = 0
    errors: int = 0
    late_results: int = 0  # estimates that came back after their fallback
    skipped: int = 0  # requests whose budget ran out before the worker reached them
    tables_prebuilt: int = 0  # ray tables built (or found built) ahead of their first OWTT
    prebuild_errors: int = 0
    priority: str = "not set yet"  # what the worker got from the OS (see the module docstring)


@dataclass
class _Pending:
    request: RangeRequest
    submitted_s: float
    deadline_s: float


@dataclass
class _Outcome:
    sequence: int
    beacon_id: int
    estimate: GroupVelocityEstimate | None
    error: BaseException | None
    seed_range_m: float
    finished_s: float


@dataclass
class _Link:
    velocity_mps: float
    sequence: int


_STOP = object()


class Ranger:
    """Turns OWTTs into range records inside `budget_s`, on a worker thread; see the module docstring."""

    def __init__(self, budget_s: float = 1.0, criterion: str = "nbc", config: GroupVelocityConfig = GroupVelocityConfig(),
                 clock: Callable[[], float] = time.monotonic, on_ready: Callable[[], None] | None = None,
                 max_pending: int = 1024, raise_priority: bool = True):
        if not (isinstance(budget_s, (int, float)) and math.isfinite(budget_s) and budget_s > 0):
            raise RangingError(f"budget_s must be a positive number of seconds, got {budget_s!r}")
        if criterion not in CRITERIA:
            raise RangingError(f"criterion must be one of {CRITERIA}, got {criterion!r}")
        config.validate()
        self.budget_s = float(budget_s)
        self.criterion = criterion
        self.config = config
        self.max_pending = int(max_pending)
        self.stats = RangerStats()
        self._clock = clock
        self._on_ready = on_ready  # called on the worker thread when an outcome is ready (e.g. to wake a select)
        self._sequence = 0
        self._pending: dict[int, _Pending] = {}
        self._order: deque[int] = deque()
        self._outcomes: dict[int, _Outcome] = {}
        self._links: dict[int, _Link] = {}
        self._lock = threading.Lock()  # guards _done and _links, shared with the worker
        self._done: list[_Outcome] = []
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._closed = False
        self._raise_priority = raise_priority
        self._worker = threading.Thread(target=self._work, name="ranger", daemon=True)
        self._worker.start()
        self._prebuilds: queue.SimpleQueue = queue.SimpleQueue()
        self._prebuilds_open = 0  # prebuilds asked for and not finished (guarded by _prebuilt)
        self._prebuilt = threading.Condition()
        self._prebuilder = threading.Thread(target=self._prebuild_work, name="ranger-prebuild", daemon=True)
        self._prebuilder.start()

    # The caller's side ----------------------------------------------------------------------------------------

    def submit(self, request: RangeRequest, budget_s: float | None = None) -> int:
        """Accept one OWTT (never blocks); returns its sequence number. `budget_s` overrides the Ranger's budget."""
        if self._closed:
            raise RangingError("the ranger is closed")
        if not isinstance(request, RangeRequest):
            raise RangeRequestError(f"request must be a RangeRequest, got {type(request).__name__}")
        budget = self.budget_s if budget_s is None else budget_s
        if not (isinstance(budget, (int, float)) and math.isfinite(budget) and budget > 0):
            raise RangingError(f"budget_s must be a positive number of seconds, got {budget!r}")
        if len(self._pending) >= self.max_pending:
            raise RangingError(f"{len(self._pending)} requests are pending (max_pending {self.max_pending}):"
                               " is poll() being called?")
        now = self._clock()
        self._sequence += 1
        sequence = self._sequence
        self._pending[sequence] = _Pending(request, now, now + float(budget))
        self._order.append(sequence)
        self.stats.submitted += 1
        self._queue.put((sequence, request, now + float(budget)))
        return sequence

    def poll(self, now: float | None = None) -> list[RangeRecord]:
        """The records settled by `now` (default: the clock), in submission order. Never blocks."""
        now = self._clock() if now is None else now
        with self._lock:
            done, self._done = self._done, []
        for outcome in done:
            if outcome.sequence in self._pending:
                self._outcomes[outcome.sequence] = outcome
            else:  # its fallback already went out
                self.stats.late_results += 1
                self._remember(outcome)
        records = []
        while self._order:
            sequence = self._order[0]
            pending = self._pending[sequence]
            outcome = self._outcomes.get(sequence)
            if outcome is not None and outcome.finished_s <= pending.deadline_s:
                record = self._from_outcome(sequence, pending, outcome)
            elif now >= pending.deadline_s or outcome is not None:
                record = self._fallback(sequence, pending, "budget", pending.deadline_s, math.nan)
                self.stats.budget_fallbacks += 1
                if outcome is not None:
                    self.stats.late_results += 1
                    self._remember(outcome)
            else:
                break  # still in time and in flight; later requests wait for it, so the order holds
            self._order.popleft()
            del self._pending[sequence]
            self._outcomes.pop(sequence, None)
            records.append(record)
        return records

    def prebuild(self, ocean: VirtualOcean, source_depths_m) -> None:
        """Build the ray tables of `ocean` for these source depths in the background (never blocks). Depths outside
        the water column are skipped and counted as errors."""
        if self._closed:
            raise RangingError("the ranger is closed")
        depths = tuple(sorted({float(d) for d in source_depths_m}))
        with self._prebuilt:
            self._prebuilds_open += 1
        self._prebuilds.put((ocean, depths))

    def wait_prebuilt(self, timeout_s: float) -> bool:
        """Wait until every prebuild asked for so far is done; False on timeout. For tests and start-up figures."""
        with self._prebuilt:
            return self._prebuilt.wait_for(lambda: self._prebuilds_open == 0, timeout_s)

    def next_deadline(self) -> float | None:
        """When the oldest unsettled request runs out of budget (clock time), or None if none is pending."""
        return self._pending[self._order[0]].deadline_s if self._order else None

    @property
    def pending(self) -> int:
        """Requests submitted whose record has not been polled yet."""
        return len(self._pending)

    def last_velocity(self, beacon_id: int) -> float | None:
        """The last good group velocity (m/s) on the link from `beacon_id`, if any."""
        with self._lock:
            link = self._links.get(beacon_id)
        return None if link is None else link.velocity_mps

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the worker (an estimate in progress finishes first, up to `timeout_s`). Requests still pending
        settle as budget fallbacks on later polls."""
        if not self._closed:
            self._closed = True
            self._queue.put(_STOP)
            self._prebuilds.put(_STOP)
        self._worker.join(timeout_s)
        self._prebuilder.join(timeout_s)

    def __enter__(self) -> "Ranger":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # Records ----------------------------------------------------------------------------------------------------

    def _from_outcome(self, sequence: int, pending: _Pending, outcome: _Outcome) -> RangeRecord:
        latency = outcome.finished_s
        if outcome.error is not None:
            self.stats.errors += 1
            return self._fallback(sequence, pending, "error", latency, outcome.seed_range_m,
                                  f"{type(outcome.error).__name__}: {outcome.error}")
        estimate = outcome.estimate
        if estimate.fallback:  # no arrival on the receiver grid
            self.stats.no_arrival_fallbacks += 1
            return self._fallback(sequence, pending, "no_arrivals", latency, outcome.seed_range_m)
        self.stats.estimates += 1
        self._remember(outcome)
        request = pending.request
        return RangeRecord(sequence, request.beacon_id, request.toa_time_s, request.owtt_s, estimate.range_m,
                           estimate.group_velocity_mps, estimate.group_velocity_std_mps, self.criterion,
                           estimate.bounces, None, None, latency - pending.submitted_s, request.ocean.profile_hash,
                           outcome.seed_range_m, request.source_depth_m, request.receiver_depth_m, None,
                           estimate.ambiguity_m, estimate.class_probability)

    def _fallback(self, sequence: int, pending: _Pending, reason: str, settled_s: float, seed_range_m: float,
                  error: str | None = None) -> RangeRecord:
        request = pending.request
        speed, kind = self._fallback_speed(request)
        return RangeRecord(sequence, request.beacon_id, request.toa_time_s, request.owtt_s, speed * request.owtt_s,
                           speed, math.nan, self.criterion, -1, kind, reason, settled_s - pending.submitted_s,
                           request.ocean.profile_hash, seed_range_m, request.source_depth_m, request.receiver_depth_m,
                           error)

    def _fallback_speed(self, request: RangeRequest) -> tuple[float, str]:
        with self._lock:
            link = self._links.get(request.beacon_id)
        if link is not None:
            return link.velocity_mps, "last_link"
        return request.ocean.harmonic_mean_speed(request.source_depth_m, request.receiver_depth_m), "harmonic"

    def _remember(self, outcome: _Outcome) -> None:
        """Keep a good estimate as its link's last velocity, unless a newer request's already is."""
        estimate = outcome.estimate
        if estimate is None or estimate.fallback or not math.isfinite(estimate.group_velocity_mps):
            return
        with self._lock:
            link = self._links.get(outcome.beacon_id)
            if link is None or link.sequence < outcome.sequence:
                self._links[outcome.beacon_id] = _Link(estimate.group_velocity_mps, outcome.sequence)

    # The worker -------------------------------------------------------------------------------------------------

    def _prebuild_work(self) -> None:
        while True:
            item = self._prebuilds.get()
            if item is _STOP:
                return
            ocean, depths = item
            for depth in depths:
                try:
                    ocean.ray_table(depth, self.config.trace)
                except Exception:  # noqa: BLE001 - a depth that cannot be traced is the first OWTT's error to report
                    with self._lock:
                        self.stats.prebuild_errors += 1
                    continue
                with self._lock:
                    self.stats.tables_prebuilt += 1
            with self._prebuilt:
                self._prebuilds_open -= 1
                self._prebuilt.notify_all()

    def _work(self) -> None:
        self.stats.priority = _raise_thread_priority() if self._raise_priority else "normal (not asked)"
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            sequence, request, deadline_s = item
            if self._clock() > deadline_s:  # its fallback is due already: computing it would only add a backlog
                with self._lock:
                    self.stats.skipped += 1
                continue
            seed = math.nan
            try:
                seed = request.seed_range_m
                if seed is None:
                    seed = self._fallback_speed(request)[0] * request.owtt_s
                estimates = request.ocean.group_velocity(request.source_depth_m, request.receiver_depth_m, seed,
                                                         request.owtt_s, self.config, request.seed_sigma_m)
                outcome = _Outcome(sequence, request.beacon_id, estimates[self.criterion], None, seed, self._clock())
            except Exception as exc:  # noqa: BLE001 - a bug must not cost the record: it settles as a flagged fallback
                outcome = _Outcome(sequence, request.beacon_id, None, exc, seed, self._clock())
            with self._lock:
                self._done.append(outcome)
            if self._on_ready is not None:
                self._on_ready()


def _raise_thread_priority() -> str:
    """Ask for more CPU priority for the calling thread (see the module docstring); returns what was obtained."""
    tid = threading.get_native_id()
    try:
        os.sched_setscheduler(tid, os.SCHED_RR, os.sched_param(RT_PRIORITY))
        return f"SCHED_RR {RT_PRIORITY}"
    except (AttributeError, PermissionError, OSError):
        pass
    floor = 20 - resource.getrlimit(resource.RLIMIT_NICE)[0]  # the lowest nice RLIMIT_NICE allows (20 - limit)
    current = os.getpriority(os.PRIO_PROCESS, tid)
    for nice in (NICE, max(NICE, floor)):
        if nice >= current:
            continue
        try:
            os.setpriority(os.PRIO_PROCESS, tid, nice)
            return f"nice {nice}"
        except (PermissionError, OSError):
            continue
    return f"normal (nice {current}: a higher priority was not permitted)"
