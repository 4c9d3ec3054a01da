"""The modem driver's exception family. Remote trouble (line noise, a silent modem) is never raised: it becomes an
event and a counter. `ModemError`s are raised for a bad configuration or a request no modem could carry;
`LocalProtocolError` for a state machine used wrongly (a bug)."""

from __future__ import annotations

from ..errors import OnboardError


class ModemError(OnboardError):
    """Root of the modem driver's errors."""


class SessionConfigError(ModemError, ValueError):
    """The session configuration is invalid; `key` names the offending setting."""

    def __init__(self, key: str, message: str):
        super().__init__(f"modem config {key}: {message}")
        self.key = key


class SendError(ModemError, ValueError):
    """A `send()` request the modem cannot carry (rate, frame count or size, destination)."""


class LocalProtocolError(RuntimeError):
    """The session was asked to do something its state does not allow (our bug, or a caller's), never line noise.
    Deliberately not a `ModemError`: it is outside the package's root, so `vo` shows its traceback."""


__all__ = ["ModemError", "SessionConfigError", "SendError", "LocalProtocolError"]
