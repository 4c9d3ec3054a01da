"""Errors of the hardware simulator."""


class HwsimError(Exception):
    """Root of hwsim errors."""


class ScenarioError(HwsimError):
    """A scenario or modem configuration is invalid; the message names the file and the key."""

    def __init__(self, path: str, key: str, problem: str):
        super().__init__(f"{path}: {key}: {problem}" if key else f"{path}: {problem}")
        self.path, self.key, self.problem = path, key, problem
