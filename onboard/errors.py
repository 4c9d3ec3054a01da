"""The root of every error the vehicle's software raises: `OnboardError`. `vo` prints one as one line (exit status 2);
anything else that escapes is a bug and shows its traceback.

Each room has its own branch: `AcousticsError` (acoustics/errors.py: files, profiles, geometry, the tracer, the field
data), `ModemError` (modem/errors.py: the driver's configuration and its callers' mistakes) and `DaemonError`
(daemon/errors.py: configuration, state, instance, navigation, ranging, the log).
"""

from __future__ import annotations

__all__ = ["OnboardError"]


class OnboardError(Exception):
    """Root of every error of the `onboard` package."""
