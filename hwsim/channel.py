"""The acoustic channel between two nodes, computed with the vehicle's own ray tracer.

For a transmission the channel traces the eigenrays from the source to the receiver (truth profile, true geometry)
and returns the whole multipath (`Multipath`): each arrival's delay and transmission loss. Transmission loss is
-20 log10 of the ray amplitude (spherical/cylindrical spreading and caustics from the beams, fluid-bottom reflection
loss and Thorp absorption at the carrier) plus `ice_reflection_loss_db` per surface bounce (the tracer's surface is a
perfect reflector; rough sea ice scatters a few dB away at 10 kHz on each bounce). Shadow zones have no eigenray and give `None`. What a receiver makes of
the multipath (noise, fading, detection, decoding) is `receiver.py`'s business.

Arrival tables are cached per (source depth, receiver depth, range bin); a delay inside a bin is moved by the
horizontal slowness of its ray (dtau/dr = cos(theta_source) / c_source along an eigenray), which is exact to first
order: over a 5 m bin the second-order error is below 0.1 us at ICEX20 ranges.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

import numpy as np

from onboard.acoustics import Medium, RayTable, TraceConfig, build_ray_table

from .scenario import ChannelSpec


@dataclass(frozen=True)
class Multipath:
    """Every eigenray of one source-receiver geometry, sorted by delay (true quantities, no timing noise)."""

    delay_s: np.ndarray
    loss_db: np.ndarray  # transmission loss of each arrival, dB re 1 m
    amplitude: np.ndarray  # after the ice reflection loss
    bounces: np.ndarray  # surface + bottom
    arrival_angle_deg: np.ndarray
    range_m: float  # horizontal range
    slant_range_m: float

    def __len__(self) -> int:
        return int(self.delay_s.size)

    @property
    def first_delay_s(self) -> float:
        return float(self.delay_s[0])

    @property
    def total_loss_db(self) -> float:
        """Transmission loss of the incoherent sum of all arrivals (the energy the demodulator can gather)."""
        return -10.0 * math.log10(float(np.sum(self.amplitude**2)))

    @property
    def spread_s(self) -> float:
        """Last minus first arrival delay."""
        return float(self.delay_s[-1] - self.delay_s[0])


@dataclass(frozen=True)
class Reception:
    """The arrival a modem times, at the scenario's nominal noise (what `AcousticChannel.propagate` returns)."""

    delay_s: float
    snr_db: float  # in-band SNR of the whole multipath
    detected_snr_db: float  # SNR of the arrival that sets the time of arrival
    amplitude: float
    bounces: int
    arrival_angle_deg: float
    range_m: float
    arrivals_total: int


def band_noise_db(spec: ChannelSpec) -> float:
    """Ambient noise in the band, dB re 1 uPa^2: the spectrum level NL(f) = NL(fc) + slope log10(f/fc) integrated
    from fc - B/2 to fc + B/2 (closed form of the power law)."""
    fc, band = spec.frequency_hz, spec.bandwidth_hz
    low, high = fc - band / 2.0, fc + band / 2.0
    exponent = spec.noise_slope_db_per_decade / 10.0  # NL in linear units goes as f**exponent
    if abs(exponent + 1.0) < 1e-9:
        integral = fc * math.log(high / low)
    else:
        integral = (high ** (exponent + 1.0) - low ** (exponent + 1.0)) / ((exponent + 1.0) * fc**exponent)
    return spec.noise_spectrum_level_db + 10.0 * math.log10(integral)


class AcousticChannel:
    def __init__(self, medium: Medium, spec: ChannelSpec, range_bin_m: float | None = None):
        self.medium = medium
        self.spec = spec
        self.trace_config = TraceConfig(num_rays=spec.rays, frequency_hz=spec.frequency_hz)
        self.noise_db = band_noise_db(spec)
        self.range_bin_m = range_bin_m if range_bin_m is not None else spec.range_bin_m
        self._cache: dict = {}
        self._tables: dict[float, RayTable] = {}  # per source depth: each ray tabulated once, evaluated at any range
        self.traces = 0
        self.cache_hits = 0

    def _table(self, source_depth_m: float) -> RayTable:
        key = round(source_depth_m, 3)
        table = self._tables.get(key)
        if table is None:
            table = self._tables[key] = build_ray_table(self.medium, source_depth_m, self.trace_config)
        return table

    def _arrivals(self, source_depth_m: float, receiver_depth_m: float, range_m: float):
        bin_m = self.range_bin_m
        key = (round(source_depth_m, 3), round(receiver_depth_m, 3), int(round(range_m / bin_m)))
        cached = self._cache.get(key)
        if cached is None:
            centre = max(key[2] * bin_m, 1.0)
            # The onboard ray tables give trace_arrivals' values to the bit in a fraction of the time: a moving
            # vehicle needs a new range bin every few seconds, and a full trace each time left hwsim behind its clock.
            arrivals = self._table(source_depth_m).arrivals([centre], [receiver_depth_m])
            c_source = float(self.medium.sound_speed(source_depth_m))
            slowness = np.cos(np.radians(arrivals.launch_angle_deg)) / c_source
            cached = (centre, arrivals, slowness)
            if len(self._cache) > 20000:
                self._cache.clear()
            self._cache[key] = cached
            self.traces += 1
        else:
            self.cache_hits += 1
        return cached

    def trace(self, tx_xy, tx_depth_m: float, rx_xy, rx_depth_m: float, t_s: float | None = None, link=None) -> Multipath | None:
        """All eigenrays from a source at `tx_xy`, `tx_depth_m` to a receiver; None in a shadow zone. The ocean is
        frozen and range-independent here, so the packet's time `t_s` and its `link` (tx, rx node names) do not
        matter; the twin's channel (twin.py) uses them."""
        range_m = max(math.hypot(rx_xy[0] - tx_xy[0], rx_xy[1] - tx_xy[1]), 1.0)
        centre, arrivals, slowness = self._arrivals(tx_depth_m, rx_depth_m, range_m)
        if len(arrivals) == 0:
            return None
        delays = arrivals.delay_s + slowness * (range_m - centre)
        order = np.argsort(delays)
        ice_db = self.spec.ice_reflection_loss_db * arrivals.surface_bounces[order]
        amplitude = np.maximum(arrivals.amplitude[order] * 10.0 ** (-ice_db / 20.0), 1e-300)
        return Multipath(delays[order], -20.0 * np.log10(amplitude), amplitude, arrivals.bounces[order],
                         arrivals.arrival_angle_deg[order], range_m, math.hypot(range_m, rx_depth_m - tx_depth_m))

    def propagate(self, tx_xy, tx_depth_m: float, rx_xy, rx_depth_m: float) -> Reception | None:
        """The arrival a modem would time at the nominal noise (no fading): the first (or strongest) arrival above the
        detection threshold; None if nothing is detectable."""
        multipath = self.trace(tx_xy, tx_depth_m, rx_xy, rx_depth_m)
        if multipath is None:
            return None
        snr = self.spec.source_level_db - multipath.loss_db - self.noise_db
        pick = timed_arrival(snr, self.spec.detection_threshold_db, self.spec.detection)
        if pick is None:
            return None
        total_db = self.spec.source_level_db - self.noise_db - multipath.total_loss_db
        return Reception(float(multipath.delay_s[pick]), total_db, float(snr[pick]), float(multipath.amplitude[pick]),
                         int(multipath.bounces[pick]), float(multipath.arrival_angle_deg[pick]), multipath.range_m, len(multipath))

    def toa_error_s(self, rng: random.Random) -> float:
        """Timing error of a detection: Gaussian with the Micro-Modem 2's mean and standard deviation."""
        return rng.gauss(self.spec.toa_error_mean_us, self.spec.toa_error_std_us) * 1e-6


def timed_arrival(snr_db: np.ndarray, threshold_db: float, rule: str) -> int | None:
    """Index of the arrival that sets the time of arrival: the first (arrivals sorted by delay) or the strongest of
    those at or above the detection threshold; None if none is."""
    detectable = np.flatnonzero(snr_db >= threshold_db)
    if detectable.size == 0:
        return None
    if rule == "first":
        return int(detectable[0])
    return int(detectable[np.argmax(snr_db[detectable])])


def frame_success_probability(snr_db: float, snr50_db: float, width_db: float) -> float:
    return 1.0 / (1.0 + math.exp(-(snr_db - snr50_db) / max(width_db, 1e-6)))
