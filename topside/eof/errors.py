"""Errors raised while building EOF sets or analysing ducts. Callers catch `EofError`."""

from __future__ import annotations

from ..errors import TopsideError


class EofError(TopsideError):
    """Root of every error raised by `topside.eof`."""


class InputFormatError(EofError):
    """A profile file is missing, unreadable or malformed; names the file, the line (if any) and the problem."""

    def __init__(self, path: str, problem: str, line: int | None = None):
        where = f"{path}:{line}" if line is not None else str(path)
        super().__init__(f"{where}: {problem}")
        self.path = str(path)
        self.line = line
        self.problem = problem


class TrainingSetError(EofError):
    """The profiles that survive quality control cannot support the requested EOF set (too few, no coverage...)."""


class BuildConfigError(EofError):
    """A build, duct or benchmark setting is outside its meaningful range; names the setting and the value."""

    def __init__(self, setting: str, value, problem: str):
        super().__init__(f"{setting} = {value!r}: {problem}")
        self.setting = setting
        self.value = value


#: What each profile-rejection rule means, for error messages and reports (keys of `QcCounts.rejected`).
REJECTION_RULES = {
    "duplicate_profile": "the same time, position and values as an earlier profile",
    "duplicate_values": "the same values as an earlier profile, at another time or position",
    "nonmonotonic_depth": "depths not increasing (with --nonmonotonic reject)",
    "no_valid_samples": "no sample with a sound speed left after quality control",
    "no_data_on_levels": "no data at any EOF level",
    "profile_coverage": "too few of the covered levels (min_profile_coverage)",
    "std_outlier": "beyond outlier_sigma standard deviations at a covered level",
}


def rejections_text(rejected: dict) -> str:
    """'duplicate_profile 1 (the same time ...), std_outlier 0 (...)': every rule, with the profiles it rejected."""
    names = list(REJECTION_RULES) + sorted(set(rejected) - set(REJECTION_RULES))
    return "; ".join(f"{name} {int(rejected.get(name, 0))} ({REJECTION_RULES.get(name, 'reader rule')})" for name in names)


class TooFewProfilesError(TrainingSetError):
    """Too few profiles survive the rules for the requested step; says how many each rule rejected.

    An operator who gave 40 casts and is told "1 left" needs to know whether duplicates, QC or coverage took the
    rest, to fix the input rather than guess.
    """

    def __init__(self, left: int, needed: int, profiles_in: int, rejected: dict, what: str = "profile(s) left"):
        super().__init__(f"{left} {what} of the {profiles_in} read; need at least {needed}. Profiles rejected by"
                         f" rule: {rejections_text(rejected)}")
        self.left = left
        self.needed = needed
        self.profiles_in = profiles_in
        self.rejected = dict(rejected)
