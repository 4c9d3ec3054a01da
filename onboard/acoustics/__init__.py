"""The acoustic core: sound speed equations, Virtual Ocean EOF files, profiles, the ray tracer and group velocity.

Import the public names from here (``from onboard.acoustics import Medium, trace_arrivals``); the modules behind
them are private. Names load on first use, so importing the package (or its errors) does not start numba.
"""

from __future__ import annotations

import importlib

_MODULES = {
    "soundspeed": ("SoundSpeedRangeWarning", "mackenzie", "unesco", "del_grosso", "depth_to_pressure",
                   "pressure_to_depth", "EQUATIONS", "outside_validity"),
    "vofile": ("EofSet", "read_vo_file", "write_vo_file", "NonOrthonormalEofWarning"),
    "profile": ("SoundSpeedProfile", "Interpolation", "INTERPOLATIONS", "harmonic_mean_speed"),
    "raytrace": ("TraceConfig", "Medium", "Arrivals", "RayPaths", "RayTable", "trace_arrivals", "build_ray_table",
                 "trace_arrivals_batch", "ARRIVAL_MODES", "trace_paths", "timefronts", "thorp_db_per_km",
                 "launch_fan_deg"),
    "gvel": ("GroupVelocityConfig", "GroupVelocityEstimate", "estimate_group_velocity", "receiver_grid",
             "bounce_means", "CRITERIA"),
    "errors": ("AcousticsError", "VirtualOceanFileError", "ProfileError", "GeometryError", "RayTraceConfigError"),
    "_checks": ("check_depth", "check_positive"),
}
_WHERE = {name: module for module, names in _MODULES.items() for name in names}
__all__ = sorted(_WHERE)


def __getattr__(name: str):
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value  # the next look-up is an ordinary one
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
