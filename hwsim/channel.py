"""The acoustic channel between two nodes, computed with the vehicle's own ray tracer.

For a transmission the channel traces the arrivals at the receiver (truth profile, true geometry), turns each into
an in-band SNR with the sonar equation, and detects one: the first arrival above the detection threshold, or the
strongest; that arrival sets the time of arrival, while frames decode with the SNR of the whole multipath. Transmission loss is -20 log10 of the ray amplitude (spherical/cylindrical spreading and caustics
from the beams, fluid-bottom reflection loss and Thorp absorption at the carrier); noise is the spectrum level plus
10 log10(bandwidth). Shadow zones give no arrival and so no reception. Arrival tables are cached per (source depth,
receiver depth, range bin); a delay inside a bin is moved by the horizontal slowness of its ray.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

import numpy as np

from onboard.acoustics.raytrace import Medium, TraceConfig, trace_arrivals

from .scenario import ChannelSpec


@dataclass(frozen=True)
class Reception:
    """The detected arrival of one transmission at one receiver (true quantities, no timing noise)."""

    delay_s: float
    snr_db: float  # in-band SNR of the whole multipath (what the demodulator works with)
    detected_snr_db: float  # SNR of the arrival that was detected (that sets the time of arrival)
    amplitude: float
    bounces: int
    arrival_angle_deg: float
    range_m: float
    arrivals_total: int


class AcousticChannel:
    def __init__(self, medium: Medium, spec: ChannelSpec):
        self.medium = medium
        self.spec = spec
        self.trace_config = TraceConfig(num_rays=spec.rays, frequency_hz=spec.frequency_hz)
        self.noise_db = spec.noise_spectrum_level_db + 10.0 * math.log10(spec.bandwidth_hz)
        self._cache: dict = {}
        self.traces = 0
        self.cache_hits = 0

    def _arrivals(self, source_depth_m: float, receiver_depth_m: float, range_m: float):
        bin_m = self.spec.range_bin_m
        key = (round(source_depth_m, 3), round(receiver_depth_m, 3), int(round(range_m / bin_m)))
        cached = self._cache.get(key)
        if cached is None:
            centre = max(key[2] * bin_m, 1.0)
            arrivals = trace_arrivals(self.medium, source_depth_m, [centre], [receiver_depth_m], self.trace_config)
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

    def propagate(self, tx_xy, tx_depth_m: float, rx_xy, rx_depth_m: float) -> Reception | None:
        range_m = math.hypot(rx_xy[0] - tx_xy[0], rx_xy[1] - tx_xy[1])
        if range_m < 1.0:
            range_m = 1.0
        centre, arrivals, slowness = self._arrivals(tx_depth_m, rx_depth_m, range_m)
        if len(arrivals) == 0:
            return None
        delays = arrivals.delay_s + slowness * (range_m - centre)
        with np.errstate(divide="ignore"):
            loss_db = -20.0 * np.log10(np.maximum(arrivals.amplitude, 1e-300))
        snr = self.spec.source_level_db - loss_db - self.noise_db
        detectable = np.flatnonzero(snr >= self.spec.detection_threshold_db)
        if detectable.size == 0:
            return None
        if self.spec.detection == "first":
            pick = detectable[np.argmin(delays[detectable])]
        else:
            pick = detectable[np.argmax(snr[detectable])]
        total_db = self.spec.source_level_db - self.noise_db + 10.0 * math.log10(float(np.sum(arrivals.amplitude**2)))
        return Reception(float(delays[pick]), total_db, float(snr[pick]), float(arrivals.amplitude[pick]), int(arrivals.bounces[pick]),
                         float(arrivals.arrival_angle_deg[pick]), range_m, len(arrivals))

    def toa_error_s(self, rng: random.Random) -> float:
        """Timing error of a detection: Gaussian with the Micro-Modem 2's mean and standard deviation."""
        return rng.gauss(self.spec.toa_error_mean_us, self.spec.toa_error_std_us) * 1e-6


def frame_success_probability(snr_db: float, snr50_db: float, width_db: float) -> float:
    return 1.0 / (1.0 + math.exp(-(snr_db - snr50_db) / max(width_db, 1e-6)))
