"""The root of the daemon's errors, `DaemonError` (an `OnboardError`). The errors themselves live beside the code that
raises them: `ConfigError` (config.py), `StateError` and its kin (state.py), `InstanceError` (instance.py),
`NavigationError` (navigation.py), `ChiSquareError` (chisquare.py), `RangingError` (ranging.py), `RecorderError`
(recorder.py), `StatusReplyError` (sockets.py)."""

from __future__ import annotations

from ..errors import OnboardError

__all__ = ["DaemonError"]


class DaemonError(OnboardError):
    """Root of every error of `onboard.daemon`."""
