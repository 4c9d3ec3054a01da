"""The position filter: an EKF on a constant-velocity model, fed beacon ranges, reset by least squares.

Frame and state: the camp's local frame, x east and y north in metres; state ``[x, y, vx, vy]`` (m, m/s). Depth is
not estimated: the depth sensor gives it, and it only enters through the ranges.

Ranges are **horizontal**: ``range_m`` is the horizontal distance between vehicle and beacon. That is what the
group velocity method produces (it scores arrivals on a receiver grid in horizontal range and depth), so the
daemon passes its ranges as they are. A 3-D slant range must first go through `horizontal_from_slant` with the two
known depths.

Model (Bar-Shalom, Li & Kirubarajan, *Estimation with Applications to Tracking and Navigation*, 6.2.2): white
acceleration noise of power spectral density ``q`` (m²/s³, `NavigatorConfig.accel_psd_m2ps3`) on each axis, so
over dt the process noise per axis is ``q [[dt³/3, dt²/2], [dt²/2, dt]]``. The range model is
``h(x) = |p - b|`` with Jacobian ``[(p - b)/|p - b|, 0, 0]``; the covariance update is Joseph's form.

Gating: a range is used only if its normalised innovation squared ``ν²/S`` is at most `gate_chi2` (default 10.83,
the chi-square quantile with one degree of freedom at p = 0.001, i.e. 3.3 sigma): a consistent filter loses one
good range in a thousand, and a 1500 m multipath blunder never passes.

Least squares (Gauss-Newton, started from the linear solution of the differenced range equations) runs on the
latest range per beacon inside the freshness window (`fresh_window_s`) when at least `min_fix_beacons` (3)
distinct beacons are fresh. Older ranges are carried to the newest time with the velocity estimate (zero before
initialisation, and for a reset) and their sigma grows by the velocity's uncertainty times their age. A fix counts only if its
residuals pass a chi-square test (p = 0.001, n - 2 degrees of freedom; with four or more beacons, leaving out one
range is tried if all together fail) and its 1-sigma horizontal uncertainty is below `max_fix_sigma_m`. It
initialises the filter, and resets it when `reset_after_gated` of the last `reset_window` ranges were gated and the fix disagrees
with the filter (chi-square, 2 dof, p = 0.001): the filter has diverged (a sharp turn, a bad start). If the fix
agrees, the gated ranges were the outliers and the filter is kept.

Velocity (dead reckoning): `update_velocity` takes the vehicle's own horizontal velocity (a DVL-aided INS, or
heading and speed through the water), x east and y north in m/s with a 1-sigma per axis, as a linear measurement
``H = [0 0 1 0; 0 0 0 1]``. A constant-velocity model lags a survey's turns by tens of metres between ranges, and a
seed q̂ that far off makes the nearest-bounce criterion pick a neighbouring bounce class; a velocity measurement
takes the turn out of the prediction. Velocities arrive every second or so, ranges seconds after their time of
arrival (the beacon's data packet comes after its timed cycle-init), so velocities are held for `velocity_hold_s`
and applied in time order just before the range they precede: the filter never has to run backwards.

Position fixes (`update_fix`): a GPS fix at the surface, a USBL fix relayed from topside, a buoy's own GPS, as
x, y in the camp frame with a 1-sigma per axis. A fix that agrees with the filter (chi-square, 2 dof, p = 0.001) is
fused as a linear measurement; one that disagrees resets the position to it (the filter had diverged), keeping the
velocity but not trusting it. A fix before the first range initialises the filter.

Recovering without three beacons: a range-only filter that hears one or two beacons can slide along their range
circles and then gate every range of a beacon it hears again. When `reset_after_gated` of the last `reset_window`
ranges were gated and no least-squares fix can settle the question, the covariance is multiplied by
`inflation_factor`: the filter admits it no longer knows where it is, the next ranges pass the gate and pull it back.

The horizontal 1-sigma uncertainty is ``sqrt(σx² + σy²)`` (DRMS), VehicleStatus.position_uncertainty.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from .chisquare import chi2_quantile
from .errors import DaemonError

__all__ = ["NavigatorConfig", "NavEstimate", "NavCounters", "RangeUpdate", "FixUpdate", "Navigator", "NavigationError",
           "horizontal_from_slant"]


class NavigationError(DaemonError, ValueError):
    """A navigation call was used wrongly (not initialised, bad configuration, bad beacon position)."""


def horizontal_from_slant(slant_m: float, vehicle_depth_m: float, beacon_depth_m: float) -> float:
    """Horizontal range from a 3-D slant range and the two depths (0 if the slant is shorter than the depth gap)."""
    dz = vehicle_depth_m - beacon_depth_m
    return math.sqrt(max(slant_m * slant_m - dz * dz, 0.0))


@dataclass(frozen=True)
class NavigatorConfig:
    """Every knob of the filter. Defaults suit an AUV at 1-2 m/s ranging every few seconds off beacons 1-3 km away."""

    # q: white-acceleration PSD per axis. sqrt(q * 30 s) = 0.39 m/s of velocity walk per 30 s cycle: enough to follow
    # a survey's 90-degree turns at 1.5 m/s without gating (box track: p95 9 m in the turn, 8 m straight, 3 m ranges).
    accel_psd_m2ps3: float = 5e-3
    gate_chi2: float = 10.83  # chi-square(1 dof) at p = 0.001
    fresh_window_s: float = 40.0  # ranges younger than this (relative to the newest) take part in least squares
    min_fix_beacons: int = 3
    speed_sigma_mps: float = 1.0  # 1-sigma of each velocity component when nothing is known about it
    max_fix_sigma_m: float = 50.0  # a least-squares fix less certain than this is not used (poor geometry)
    reset_after_gated: int = 3  # this many gated ranges among the last `reset_window` make a reset considered
    reset_window: int = 6
    max_lag_s: float = 2.0  # a range up to this much older than the filter time is applied at the filter time
    fix_p_value: float = 1e-3  # residual test of a least-squares fix
    history: int = 64  # ranges kept for least squares (bounded)
    velocity_interval_s: float = 10.0  # velocity samples are averaged over this long, then fused once
    velocity_hold_s: float = 15.0  # velocities wait this long for a late range before they are applied
    inflation_factor: float = 4.0  # covariance multiplier after repeated gating with no fix to reset from (2x sigma)

    def __post_init__(self) -> None:
        for name in ("accel_psd_m2ps3", "gate_chi2", "fresh_window_s", "speed_sigma_mps", "max_fix_sigma_m", "max_lag_s",
                     "velocity_interval_s", "velocity_hold_s", "inflation_factor"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise NavigationError(f"NavigatorConfig.{name} must be finite and > 0, got {value!r}")
        if self.min_fix_beacons < 3:
            raise NavigationError(f"NavigatorConfig.min_fix_beacons must be >= 3 (2-D position), got {self.min_fix_beacons}")
        if not 1 <= self.reset_after_gated <= self.reset_window or self.history < self.min_fix_beacons:
            raise NavigationError("NavigatorConfig needs 1 <= reset_after_gated <= reset_window and history >= min_fix_beacons")
        if not 0 < self.fix_p_value < 1:
            raise NavigationError(f"NavigatorConfig.fix_p_value must be in (0, 1), got {self.fix_p_value}")


@dataclass(frozen=True)
class NavEstimate:
    """The estimate at `t_s`: position (m), velocity (m/s), the 4x4 covariance of [x, y, vx, vy], DRMS sigma."""

    t_s: float
    x_m: float
    y_m: float
    vx_mps: float
    vy_mps: float
    covariance: np.ndarray
    sigma_h_m: float

    def range_to(self, beacon_xy_m) -> float:
        """Horizontal range (m) from this position to a beacon: the seed q̂ of the group velocity method."""
        return math.hypot(self.x_m - float(beacon_xy_m[0]), self.y_m - float(beacon_xy_m[1]))

    def range_sigma_to(self, beacon_xy_m) -> float:
        """1-sigma (m) of `range_to`: the position covariance along the line of sight (its DRMS on the beacon)."""
        dx, dy = self.x_m - float(beacon_xy_m[0]), self.y_m - float(beacon_xy_m[1])
        distance = math.hypot(dx, dy)
        if distance < 1e-6:
            return self.sigma_h_m
        u = np.array([dx, dy]) / distance
        return math.sqrt(max(float(u @ self.covariance[:2, :2] @ u), 0.0))


@dataclass
class NavCounters:
    """What the navigator did with its inputs, by outcome (each field says what it counts); they add up."""

    accepted: int = 0  # ranges fused by the EKF
    gated: int = 0  # ranges refused by the innovation gate
    stale: int = 0  # ranges older than the filter time by more than max_lag_s
    invalid: int = 0  # non-finite range or sigma, or sigma <= 0
    waiting: int = 0  # ranges kept before the first fix
    velocities: int = 0  # velocity averages fused
    velocities_refused: int = 0  # non-finite, out of time order, or older than the filter time
    velocities_superseded: int = 0  # averages held, then overtaken by a fix or a range at a later time
    fixes: int = 0  # least-squares fixes used (initialisations and resets)
    resets: int = 0  # of which resets of a diverged filter
    inflations: int = 0  # covariance inflations after repeated gating (no least-squares fix possible)
    position_fixes: int = 0  # external position fixes fused (GPS, USBL)
    position_fix_resets: int = 0  # external fixes that reset a filter they disagreed with (or initialised it)
    position_fixes_refused: int = 0  # non-finite, sigma <= 0, or older than the filter time


@dataclass(frozen=True)
class RangeUpdate:
    """What happened to one range, for the log: `outcome` is accepted, gated, stale, invalid, waiting or fix."""

    t_s: float
    beacon: object
    range_m: float
    sigma_m: float
    predicted_m: float | None
    nis: float | None
    outcome: str


@dataclass(frozen=True)
class FixUpdate:
    """What happened to one position fix: `outcome` is fused, reset, initialised or refused (`reason` says why)."""

    t_s: float
    x_m: float
    y_m: float
    sigma_m: float
    nis: float | None
    outcome: str
    reason: str = ""


@dataclass(frozen=True)
class _Range:
    t_s: float
    key: object
    bx: float
    by: float
    range_m: float
    sigma_m: float


@dataclass(frozen=True)
class _Fix:
    x: np.ndarray  # (2,)
    covariance: np.ndarray  # (2, 2)
    chi2: float
    used: int


class Navigator:
    """EKF + least squares; see the module docstring. Feed it in time order: `predict`, `update_range`."""

    def __init__(self, config: NavigatorConfig | None = None):
        self.config = config or NavigatorConfig()
        self.t_s: float | None = None
        self.x = np.zeros(4)
        self.P = np.eye(4)
        self.initialised = False
        self.counters = NavCounters()
        self.last_update: RangeUpdate | None = None
        self._recent_gated: deque[bool] = deque(maxlen=self.config.reset_window)  # outcome of the last ranges
        self._ranges: deque[_Range] = deque(maxlen=self.config.history)
        self._block: list[tuple[float, float, float, float]] = []  # (t_s, vx, vy, sigma) samples being averaged
        self._velocities: deque[tuple[float, float, float, float]] = deque()  # averages held, not yet fused
        self.last_velocity: tuple[float, float, float, float] | None = None  # the newest accepted, for a first fix

    # -- state

    def initialize(self, t_s: float, x_m: float, y_m: float, sigma_m: float, vx_mps: float = 0.0, vy_mps: float = 0.0,
                   sigma_v_mps: float | None = None, covariance=None) -> None:
        """Start from a known position (GPS at the surface, a fix): sigma per axis, or a full 4x4 covariance."""
        sigma_v = self.config.speed_sigma_mps if sigma_v_mps is None else sigma_v_mps
        self.x = np.array([x_m, y_m, vx_mps, vy_mps], dtype=float)
        if covariance is not None:
            self.P = np.array(covariance, dtype=float).reshape(4, 4)
        else:
            self.P = np.diag([sigma_m**2, sigma_m**2, sigma_v**2, sigma_v**2])
        if not (np.all(np.isfinite(self.x)) and np.all(np.isfinite(self.P))):
            raise NavigationError(f"initial state must be finite, got {self.x.tolist()}")
        self.t_s = float(t_s)
        self.initialised = True
        self._recent_gated.clear()

    def _transition(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        q = self.config.accel_psd_m2ps3
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        Q = np.zeros((4, 4))
        Q[0, 0] = Q[1, 1] = q * dt**3 / 3
        Q[0, 2] = Q[2, 0] = Q[1, 3] = Q[3, 1] = q * dt**2 / 2
        Q[2, 2] = Q[3, 3] = q * dt
        return F, Q

    def _propagated(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        dt = t_s - self.t_s
        if dt <= 0:
            return self.x.copy(), self.P.copy()
        F, Q = self._transition(dt)
        return F @ self.x, F @ self.P @ F.T + Q

    def predict(self, t_s: float) -> None:
        """Advance the filter to `t_s`. Earlier times are ignored (the filter never runs backwards)."""
        if not self.initialised:
            return
        if t_s > self.t_s:
            self.x, self.P = self._propagated(t_s)
            self.t_s = float(t_s)

    def estimate(self, t_s: float | None = None) -> NavEstimate:
        """The estimate propagated to `t_s` (default: the filter time), without changing the filter."""
        if not self.initialised:
            raise NavigationError("no estimate yet: the navigator is not initialised (needs a fix or initialize())")
        t = self.t_s if t_s is None else max(float(t_s), self.t_s)
        x, P = self._propagated(t)
        return NavEstimate(t, float(x[0]), float(x[1]), float(x[2]), float(x[3]), P,
                           math.sqrt(max(P[0, 0] + P[1, 1], 0.0)))

    # -- measurements

    def update_range(self, t_s: float, beacon_xy_m, range_m: float, sigma_m: float, beacon_id=None) -> bool:
        """Fuse one horizontal range (m, 1-sigma `sigma_m`) to a beacon at `beacon_xy_m` received at `t_s`.

        Returns True if the range changed the estimate (fused, or part of the fix that initialised or reset the
        filter). `last_update` says what happened; `counters` add up.
        """
        bx, by = (float(v) for v in beacon_xy_m)
        key = beacon_id if beacon_id is not None else (round(bx, 1), round(by, 1))
        if not (math.isfinite(range_m) and math.isfinite(sigma_m) and sigma_m > 0 and range_m >= 0
                and math.isfinite(bx) and math.isfinite(by) and math.isfinite(t_s)):
            return self._outcome(t_s, key, range_m, sigma_m, None, None, "invalid", False)
        if self.initialised and t_s < self.t_s - self.config.max_lag_s:
            return self._outcome(t_s, key, range_m, sigma_m, None, None, "stale", False)
        self._ranges.append(_Range(float(t_s), key, bx, by, float(range_m), float(sigma_m)))
        if not self.initialised:
            if self._try_fix(t_s, reset=False):
                return self._outcome(t_s, key, range_m, sigma_m, None, None, "fix", True)
            return self._outcome(t_s, key, range_m, sigma_m, None, None, "waiting", False)
        self._apply_velocities_until(t_s, close_open_average=True)
        self.predict(t_s)
        dx, dy = self.x[0] - bx, self.x[1] - by
        predicted = math.hypot(dx, dy)
        H = np.zeros(4)
        if predicted > 1e-6:
            H[0], H[1] = dx / predicted, dy / predicted
        else:  # on top of the beacon the direction is unknown: use none (no information, no blow-up)
            predicted = 0.0
        innovation = range_m - predicted
        S = float(H @ self.P @ H) + sigma_m**2
        nis = innovation**2 / S
        if nis > self.config.gate_chi2:
            self._recent_gated.append(True)
            if sum(self._recent_gated) >= self.config.reset_after_gated:
                if self._try_fix(t_s, reset=True):
                    return self._outcome(t_s, key, range_m, sigma_m, predicted, nis, "fix", True)
                self._inflate()
            return self._outcome(t_s, key, range_m, sigma_m, predicted, nis, "gated", False)
        K = self.P @ H / S
        self.x = self.x + K * innovation
        A = np.eye(4) - np.outer(K, H)
        self.P = A @ self.P @ A.T + np.outer(K, K) * sigma_m**2
        self._recent_gated.append(False)
        return self._outcome(t_s, key, range_m, sigma_m, predicted, nis, "accepted", True)

    def _inflate(self) -> None:
        """Repeated gating and no fix to reset from: widen the covariance (see the module docstring)."""
        self.P = self.P * self.config.inflation_factor
        self.counters.inflations += 1
        self._recent_gated.clear()

    def update_fix(self, t_s: float, x_m: float, y_m: float, sigma_m: float) -> FixUpdate:
        """Take one position fix (m east and north of the camp, 1-sigma `sigma_m` per axis) made at `t_s`."""
        values = (t_s, x_m, y_m, sigma_m)
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values) \
                or not sigma_m > 0:
            self.counters.position_fixes_refused += 1
            return FixUpdate(float("nan"), float("nan"), float("nan"), float("nan"), None, "refused",
                             "t_s, x_m, y_m and sigma_m must be finite numbers, sigma_m > 0")
        t_s, x_m, y_m, sigma_m = (float(v) for v in values)
        if not self.initialised:
            velocity = self._fresh_velocity(t_s)
            vx, vy = velocity[0] if velocity is not None else (0.0, 0.0)
            sigma_v = math.sqrt(velocity[1][0, 0]) if velocity is not None else None
            self.initialize(t_s, x_m, y_m, sigma_m, vx, vy, sigma_v)
            self.counters.position_fix_resets += 1
            return FixUpdate(t_s, x_m, y_m, sigma_m, None, "initialised")
        if t_s < self.t_s - self.config.max_lag_s:
            self.counters.position_fixes_refused += 1
            return FixUpdate(t_s, x_m, y_m, sigma_m, None, "refused", f"older than the filter time by {self.t_s - t_s:.1f} s")
        self._apply_velocities_until(t_s, close_open_average=True)
        self.predict(t_s)
        R = np.eye(2) * sigma_m**2
        innovation = np.array([x_m, y_m]) - self.x[:2]
        S = self.P[:2, :2] + R
        nis = float(innovation @ np.linalg.solve(S, innovation))
        if nis > chi2_quantile(1 - self.config.fix_p_value, 2):
            # The filter disagrees with where the vehicle is: it diverged. Start again from the fix; its velocity
            # came from the same diverged filter, so keep it but widen its uncertainty.
            self.x[:2] = (x_m, y_m)
            P = np.zeros((4, 4))
            P[:2, :2] = R
            P[2:, 2:] = np.maximum(self.P[2:, 2:], np.eye(2) * self.config.speed_sigma_mps**2)
            self.P = P
            self._recent_gated.clear()
            self.counters.position_fix_resets += 1
            return FixUpdate(t_s, x_m, y_m, sigma_m, nis, "reset")
        H = np.zeros((2, 4))
        H[0, 0] = H[1, 1] = 1.0
        K = np.linalg.solve(S, H @ self.P).T
        self.x = self.x + K @ innovation
        A = np.eye(4) - K @ H
        self.P = A @ self.P @ A.T + K @ R @ K.T
        self._recent_gated.clear()
        self.counters.position_fixes += 1
        return FixUpdate(t_s, x_m, y_m, sigma_m, nis, "fused")

    def update_velocity(self, t_s: float, vx_mps: float, vy_mps: float, sigma_mps: float) -> bool:
        """Take one velocity measurement (m/s east and north, 1-sigma `sigma_mps` per axis) made at `t_s`.

        Measurements are averaged over `velocity_interval_s` and each average is fused with the sensor's sigma: that
        sigma is the error that does not average out (heading, scale), so fusing every 1 Hz sample as independent
        would make the filter trust the velocity to a millimetre per second and stop listening to the ranges.
        Averages are held and fused in time order (module docstring). Returns False if the measurement was
        refused: not finite, sigma <= 0, older than the previous one, or older than the filter time."""
        values = (t_s, vx_mps, vy_mps, sigma_mps)
        if (not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values)
                or not sigma_mps > 0 or (self.last_velocity is not None and t_s < self.last_velocity[0])
                or (self.initialised and t_s < self.t_s)):
            self.counters.velocities_refused += 1
            return False
        sample = tuple(float(v) for v in values)
        self.last_velocity = sample
        if not self.initialised:
            return True  # nothing to fuse into yet; the newest one seeds the velocity of the first fix
        if self._block and t_s - self._block[0][0] >= self.config.velocity_interval_s:
            self._close_block(len(self._block))
        self._block.append(sample)
        self._apply_velocities_until(t_s - self.config.velocity_hold_s)
        return True

    def _close_block(self, count: int) -> None:
        """Average the first `count` held samples into one measurement, queued for fusion."""
        samples, self._block = np.array(self._block[:count]), self._block[count:]
        if len(samples):
            self._velocities.append(tuple(samples.mean(axis=0)))

    def _apply_velocities_until(self, t_s: float, close_open_average: bool = False) -> None:
        """Fuse the held velocity averages up to `t_s`. Before a range, the samples up to its time that are still
        being averaged are closed into one average first, so that they are not overtaken by it."""
        if close_open_average:
            self._close_block(sum(1 for sample in self._block if sample[0] <= t_s))
        while self._velocities and self._velocities[0][0] <= t_s:
            t_v, vx, vy, sigma = self._velocities.popleft()
            if t_v < self.t_s:  # overtaken by a fix or a range fused at a later time
                self.counters.velocities_superseded += 1
                continue
            self.predict(t_v)
            H = np.zeros((2, 4))
            H[0, 2] = H[1, 3] = 1.0
            R = np.eye(2) * sigma**2
            S = H @ self.P @ H.T + R
            K = np.linalg.solve(S, H @ self.P).T
            self.x = self.x + K @ (np.array([vx, vy]) - self.x[2:])
            A = np.eye(4) - K @ H
            self.P = A @ self.P @ A.T + K @ R @ K.T
            self.counters.velocities += 1

    def _outcome(self, t_s, key, range_m, sigma_m, predicted, nis, outcome: str, used: bool) -> bool:
        if outcome != "fix":
            setattr(self.counters, outcome, getattr(self.counters, outcome) + 1)
        self.last_update = RangeUpdate(float(t_s), key, float(range_m), float(sigma_m), predicted, nis, outcome)
        return used

    # -- least squares

    def _fresh(self, t_ref: float) -> list[_Range]:
        latest: dict[object, _Range] = {}
        for r in self._ranges:
            if t_ref - self.config.fresh_window_s <= r.t_s <= t_ref:
                if r.key not in latest or r.t_s >= latest[r.key].t_s:
                    latest[r.key] = r
        return list(latest.values())

    def _try_fix(self, t_ref: float, reset: bool) -> bool:
        ranges = self._fresh(t_ref)
        if len(ranges) < self.config.min_fix_beacons:
            return False
        dead_reckoning = self._fresh_velocity(t_ref)
        if self.initialised and not reset:
            x, P = self._propagated(t_ref)
            velocity, velocity_cov = x[2:], P[2:, 2:]
        elif dead_reckoning is not None:  # dead reckoning does not diverge with the acoustics
            velocity, velocity_cov = dead_reckoning
        else:  # nothing known, or a filter suspected of divergence: its velocity is not to be trusted either
            velocity, velocity_cov = np.zeros(2), np.eye(2) * self.config.speed_sigma_mps**2
        fix = self._best_fix(ranges, t_ref, velocity, velocity_cov)
        if fix is None:
            return False
        if reset:
            x, P = self._propagated(t_ref)
            # Reset only if the fix really disagrees with the filter; otherwise the gated ranges were the outliers.
            difference = fix.x - x[:2]
            d2 = float(difference @ np.linalg.solve(P[:2, :2] + fix.covariance, difference))
            if d2 <= chi2_quantile(1 - self.config.fix_p_value, 2):
                return False
            self.counters.resets += 1
        self.counters.fixes += 1
        P0 = np.zeros((4, 4))
        P0[:2, :2] = fix.covariance
        P0[2:, 2:] = velocity_cov if dead_reckoning is not None else np.eye(2) * self.config.speed_sigma_mps**2
        self.x = np.array([fix.x[0], fix.x[1], velocity[0], velocity[1]])
        self.P = P0
        self.t_s = float(t_ref)
        self.initialised = True
        self._recent_gated.clear()
        return True

    def _fresh_velocity(self, t_ref: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The newest velocity measurement and its covariance, if it is younger than `fresh_window_s`."""
        if self.last_velocity is None or abs(t_ref - self.last_velocity[0]) > self.config.fresh_window_s:
            return None
        _, vx, vy, sigma = self.last_velocity
        return np.array([vx, vy]), np.eye(2) * sigma**2

    def _best_fix(self, ranges: list[_Range], t_ref: float, velocity, velocity_cov) -> _Fix | None:
        fix = self._solve(ranges, t_ref, velocity, velocity_cov)
        if fix is not None or len(ranges) <= self.config.min_fix_beacons:
            return fix
        candidates = [self._solve(ranges[:i] + ranges[i + 1:], t_ref, velocity, velocity_cov) for i in range(len(ranges))]
        candidates = [c for c in candidates if c is not None]
        return min(candidates, key=lambda c: c.chi2) if candidates else None

    def _solve(self, ranges: list[_Range], t_ref: float, velocity, velocity_cov) -> _Fix | None:
        """Gauss-Newton on |p - q_i| = r_i, with q_i the beacon shifted by the vehicle's motion since the range."""
        age = np.array([t_ref - r.t_s for r in ranges])
        beacons = np.array([[r.bx, r.by] for r in ranges]) + np.outer(age, velocity)
        r = np.array([r.range_m for r in ranges])
        speed_var = float(np.trace(velocity_cov)) / 2
        weight = 1.0 / (np.array([g.sigma_m for g in ranges]) ** 2 + speed_var * age**2)
        # Linear start: subtracting the first equation from the others removes |p|^2.
        A = 2 * (beacons[1:] - beacons[0])
        b = r[0] ** 2 - r[1:] ** 2 + np.sum(beacons[1:] ** 2, axis=1) - np.sum(beacons[0] ** 2)
        try:
            p = np.linalg.lstsq(A, b, rcond=None)[0]
        except np.linalg.LinAlgError:
            return None
        for _ in range(20):
            d = p - beacons
            predicted = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-6)
            J = d / predicted[:, None]
            JtW = J.T * weight
            normal = JtW @ J
            if np.linalg.cond(normal) > 1e10:
                return None
            step = np.linalg.solve(normal, JtW @ (r - predicted))
            p = p + step
            if np.hypot(*step) < 1e-4:
                break
        d = p - beacons
        residual = r - np.hypot(d[:, 0], d[:, 1])
        J = d / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-6)[:, None]
        covariance = np.linalg.inv((J.T * weight) @ J)
        cost = float(np.sum(weight * residual**2))
        dof = len(ranges) - 2
        if cost > chi2_quantile(1 - self.config.fix_p_value, dof):
            return None
        if math.sqrt(covariance[0, 0] + covariance[1, 1]) > self.config.max_fix_sigma_m:
            return None
        return _Fix(p, covariance, cost, len(ranges))
