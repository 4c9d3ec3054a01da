"""`[twin]` of a scenario, read and checked: what the truth ocean and the field's errors are. Apart from twin.py so
that scenario.py can read it without the channel (which needs the scenario's ChannelSpec)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from .errors import ScenarioError

__all__ = ["TwinSpec", "parse_twin_spec"]


@dataclass(frozen=True)
class TwinSpec:
    """`[twin]` of a scenario: what the truth ocean and the field's errors are (units in the names)."""

    enabled: bool = True
    casts: tuple = (2, 3, 4, 5, 6, 7, 8, 9, 10)
    advection_speed_mps: float = 0.05
    advection_toward_deg: float = 270.0  # direction the water moves under the ice, clockwise from north
    state_step_s: float = 3600.0
    deep_taper_m: float = 300.0
    internal_wave_rms_mps: float = 0.0
    internal_wave_vertical_wavelength_m: float = 40.0
    internal_wave_min_wavelength_m: float = 1000.0
    internal_wave_max_wavelength_m: float = 10000.0
    internal_wave_min_period_s: float = 3600.0
    internal_wave_count: int = 16
    internal_wave_max_depth_m: float = 300.0
    truth_beams: int = 1001
    truth_max_angle_deg: float = 20.0
    truth_range_step_m: float = 10.0
    truth_max_range_m: float = 5000.0
    gps_sigma_east_m: float = 0.0
    gps_sigma_north_m: float = 0.0
    camp_gps_sigma_east_m: float = 0.0
    camp_gps_sigma_north_m: float = 0.0
    gps_correlation_s: float = 150.0
    drift_window_s: float = 7200.0
    depth_error_sigma_m: float = 0.0
    drift_from_record: bool = True  # live runs: buoys follow the record's smoothed tracks (same UTC)


def parse_twin_spec(raw, path: str) -> TwinSpec | None:
    """The `[twin]` table as a TwinSpec (None when absent or `enabled = false`); every bad value names its key."""
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise ScenarioError(path, "twin", f"must be a table, got {raw!r}")
    fields = {f.name: f for f in dataclasses.fields(TwinSpec)}
    unknown = set(raw) - set(fields)
    if unknown:
        raise ScenarioError(path, "twin", f"unknown key(s) {sorted(unknown)}; known: {sorted(fields)}")
    values = {}
    for key, value in raw.items():
        default = fields[key].default
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ScenarioError(path, f"twin.{key}", f"must be true or false, got {value!r}")
        elif isinstance(default, tuple):
            if not isinstance(value, list) or not all(isinstance(v, int) and 1 <= v <= 10 for v in value) or len(value) < 1:
                raise ScenarioError(path, f"twin.{key}", f"must be a list of ICEX20 cast numbers 1-10, got {value!r}")
            value = tuple(sorted(set(value)))
        elif isinstance(default, int):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ScenarioError(path, f"twin.{key}", f"must be a positive integer, got {value!r}")
        else:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ScenarioError(path, f"twin.{key}", f"must be a finite number, got {value!r}")
            value = float(value)
            if value < 0 and key != "advection_toward_deg":
                raise ScenarioError(path, f"twin.{key}", f"must not be negative, got {value}")
        values[key] = value
    spec = TwinSpec(**values)
    for key in ("state_step_s", "truth_range_step_m", "truth_max_range_m", "gps_correlation_s", "drift_window_s",
                "internal_wave_vertical_wavelength_m", "internal_wave_min_wavelength_m", "internal_wave_min_period_s"):
        if not getattr(spec, key) > 0:
            raise ScenarioError(path, f"twin.{key}", f"must be > 0, got {getattr(spec, key)}")
    if spec.internal_wave_max_wavelength_m < spec.internal_wave_min_wavelength_m:
        raise ScenarioError(path, "twin.internal_wave_max_wavelength_m", "must be >= internal_wave_min_wavelength_m")
    if not 0 < spec.truth_max_angle_deg < 89:
        raise ScenarioError(path, "twin.truth_max_angle_deg", f"must be in (0, 89) deg, got {spec.truth_max_angle_deg}")
    if spec.truth_beams < 2:
        raise ScenarioError(path, "twin.truth_beams", "needs at least 2 beams")
    return spec if spec.enabled else None
