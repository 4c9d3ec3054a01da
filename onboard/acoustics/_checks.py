"""Input checks shared by the public entries of the acoustic core. Private: callers get typed errors, never a NaN.

Every check names the argument it rejects (``source_depth_m must ...``), so that one line of error says what to fix.
Nothing here imports numba: the checks run before any kernel does, and a kernel never sees a value they refuse.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import GeometryError, ProfileError

#: Largest horizontal range (m) the tracer accepts: the unfolded ray tables keep travel times to well under a
#: microsecond up to here (float64 cumulative sums over the half-cycles), and no acoustic modem reaches further.
MAX_RANGE_M = 1.0e6

#: Most samples `Medium.from_profile` takes from a profile (bottom depth / grid step + 1): a 1000 km water column
#: at 1 m. A ray table holds a row per sample per ray, so a step that small would exhaust memory, not trace.
MAX_PROFILE_SAMPLES = 1_000_000


def number(value, name: str, unit: str = "", error: type[Exception] = GeometryError) -> float:
    """`value` as a finite float, else `error` naming `name`."""
    if isinstance(value, (bool, np.bool_)) or isinstance(value, (str, bytes)):
        raise error(f"{name} must be a number{_in(unit)}, got {value!r}")
    try:
        result = float(value)
    except (TypeError, ValueError):
        raise error(f"{name} must be a number{_in(unit)}, got {value!r}") from None
    if not math.isfinite(result):
        raise error(f"{name} must be finite, got {result!r}{_unit(unit)}")
    return result


def positive(value, name: str, unit: str = "", error: type[Exception] = GeometryError) -> float:
    """A finite number > 0."""
    result = number(value, name, unit, error)
    if not result > 0.0:
        raise error(f"{name} must be positive, got {result:g}{_unit(unit)}")
    return result


def non_negative(value, name: str, unit: str = "", error: type[Exception] = GeometryError) -> float:
    """A finite number >= 0."""
    result = number(value, name, unit, error)
    if result < 0.0:
        raise error(f"{name} must not be negative, got {result:g}{_unit(unit)}")
    return result


def depth(value, name: str, bottom_depth_m: float, open_interval: bool = False) -> float:
    """A depth in the water column: [0, bottom] m, or (0, bottom) m for a source (it must lie between boundaries)."""
    result = number(value, name, "m")
    inside = (0.0 < result < bottom_depth_m) if open_interval else (0.0 <= result <= bottom_depth_m)
    if not inside:
        low, high = ("(", ")") if open_interval else ("[", "]")
        raise GeometryError(f"{name} must lie in {low}0, {bottom_depth_m:g}{high} m (the water column), got {result:g} m")
    return result


def integer(value, name: str, minimum: int, error: type[Exception]) -> int:
    """An integer (Python or numpy) of at least `minimum`."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise error(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise error(f"{name} must be at least {minimum}, got {value}")
    return int(value)


def array(values, name: str, unit: str, low: float | None = None, high: float | None = None,
          strict_low: bool = False, strict_high: bool = False, error: type[Exception] = GeometryError) -> np.ndarray:
    """A non-empty 1-D float64 array of finite values within [low, high] (or open at either end)."""
    try:
        result = np.atleast_1d(np.asarray(values, dtype=np.float64))
    except (TypeError, ValueError):
        raise error(f"{name} must be numbers{_in(unit)}, got {values!r}") from None
    if result.ndim != 1 or result.size == 0:
        raise error(f"{name} must be a non-empty 1-D sequence, got shape {result.shape}")
    bad = np.flatnonzero(~np.isfinite(result))
    if bad.size:
        raise error(f"{name} must be finite, got {result[bad[0]]!r} at index {int(bad[0])}")
    if low is not None:
        below = result <= low if strict_low else result < low
        if np.any(below):
            raise error(f"{name} must be {'>' if strict_low else '>='} {low:g}{_unit(unit)}, got {result.min():g}"
                        f"{_unit(unit)}")
    if high is not None:
        above = result >= high if strict_high else result > high
        if np.any(above):
            raise error(f"{name} must be {'<' if strict_high else '<='} {high:g}{_unit(unit)}, got {result.max():g}"
                        f"{_unit(unit)}")
    return np.ascontiguousarray(result)


def profile_nodes(depth_m: np.ndarray, c_mps: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Profile nodes (1-D float64 arrays of equal length) as the tracer takes them: depth increasing strictly, both
    finite, else `ProfileError` naming the depth. Returns the nodes with repeated samples merged.

    Repeated depths. The same depth with the same sound speed is one sample logged twice (a CTD pausing at a
    depth, a file joined from two passes): the profile is a function of depth, so merging it changes nothing any
    interpolant or ray sees, and it is merged. The same depth with two different speeds is a step that the
    tracer's linear layers cannot represent and that no interpolant can pick a side of without inventing data:
    refused, naming the depth and both speeds (bin or average the cast first, as `topside.tda.preprocess` does).
    A depth that goes back up is refused likewise: the samples are out of order, and sorting them would hide a
    mixed-up file."""
    bad_depth = np.flatnonzero(~np.isfinite(depth_m))
    if bad_depth.size:
        i = int(bad_depth[0])
        after = f" (after {depth_m[i - 1]:g} m)" if i > 0 and np.isfinite(depth_m[i - 1]) else ""
        raise ProfileError(f"{what}: depth is {float(depth_m[i])!r} at level {i}{after}; depths must be finite numbers of m")
    bad_c = np.flatnonzero(~np.isfinite(c_mps))
    if bad_c.size:
        i = int(bad_c[0])
        raise ProfileError(f"{what}: sound speed is {float(c_mps[i])!r} at {depth_m[i]:g} m (level {i}); it must be a"
                           " finite number of m/s")
    steps = np.diff(depth_m)
    back = np.flatnonzero(steps < 0.0)
    if back.size:
        i = int(back[0])
        raise ProfileError(f"{what}: depth not strictly increasing at level {i + 1}: {depth_m[i]:g} m then"
                           f" {depth_m[i + 1]:g} m (the samples are out of order)")
    repeated = np.flatnonzero(steps == 0.0)
    if repeated.size:
        differ = repeated[c_mps[repeated] != c_mps[repeated + 1]]
        if differ.size:
            i = int(differ[0])
            raise ProfileError(f"{what}: depth not strictly increasing at level {i + 1}: two sound speeds at"
                               f" {depth_m[i]:g} m ({c_mps[i]:.6g} and {c_mps[i + 1]:.6g} m/s); a repeated depth is"
                               " merged only when its sound speed repeats too")
        keep = np.ones(depth_m.size, dtype=bool)
        keep[repeated + 1] = False
        depth_m, c_mps = depth_m[keep], c_mps[keep]
    return np.ascontiguousarray(depth_m), np.ascontiguousarray(c_mps)


def launch_angles(values, name: str = "angles_deg") -> np.ndarray:
    """Launch angles in degrees from the horizontal, strictly inside (-90, 90): a vertical ray has no range."""
    return array(values, name, "deg", -90.0, 90.0, strict_low=True, strict_high=True)


def _unit(unit: str) -> str:
    return f" {unit}" if unit else ""


def _in(unit: str) -> str:
    return f" (in {unit})" if unit else ""


# Exported through the package's door as check_depth / check_positive: the Virtual Ocean checks its arguments with the
# very rules (and messages) the acoustic core uses.
check_depth = depth
check_positive = positive
