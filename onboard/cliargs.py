"""Argument types and helpers the `vo` subcommands share (argparse), so that each package's cli.py checks its values
the same way. Plain standard library: building a parser must stay cheap."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

__all__ = ["number", "POSITIVE", "NON_NEGATIVE", "PROBABILITY", "FINITE", "weights", "data_dir"]


def number(kind, test, what: str):
    """An argparse type: `kind(text)` that passes `test`, else an argparse error saying what was expected."""
    def convert(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not test(value):
            raise argparse.ArgumentTypeError(f"{text!r}: must be {what}")
        return value
    return convert


POSITIVE = number(float, lambda v: math.isfinite(v) and v > 0, "a positive number")
NON_NEGATIVE = number(float, lambda v: math.isfinite(v) and v >= 0, "a number >= 0")
PROBABILITY = number(float, lambda v: 0.0 <= v <= 1.0, "a probability between 0 and 1")
FINITE = number(float, math.isfinite, "a finite number")


def weights(text: str) -> list[float]:
    """`--weights w1,...,wK` (argparse type): the list, or a usage error naming the value that is not a number."""
    values = []
    for item in text.split(","):
        if item.strip():
            try:
                values.append(float(item))
            except ValueError:
                raise argparse.ArgumentTypeError(f"not a number: {item.strip()!r} (want w1,...,wK in m/s)") from None
    return values


def data_dir(args) -> Path:
    """`--data DIR`, else $VO_DATA_DIR, else the ICEX20 copy packaged with onboard."""
    from .fielddata import default_data_dir

    return Path(args.data) if args.data else default_data_dir()
