"""Errors raised by the acoustic core. Callers catch `AcousticsError`; subclasses say what went wrong."""

from __future__ import annotations

from ..errors import OnboardError


class AcousticsError(OnboardError):
    """Root of every error the acoustic core raises."""


class VirtualOceanFileError(AcousticsError):
    """A Virtual Ocean (EOF set) NetCDF file is missing, unreadable or malformed."""

    def __init__(self, path: str, problem: str):
        super().__init__(f"{path}: {problem}")
        self.path = path
        self.problem = problem


class ProfileError(AcousticsError):
    """A sound speed profile or weight vector is unusable (shape, NaN, non-monotonic depth...)."""


class GeometryError(AcousticsError):
    """A source, receiver or bottom geometry is outside the water column or otherwise impossible."""


class RayTraceConfigError(AcousticsError):
    """A ray tracer or group velocity setting is out of its meaningful range."""
