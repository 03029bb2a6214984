"""Command-line values for the `python -m tools.bench.*` benchmarks: argparse `type`s that
refuse what is outside a bound, so a bad value is a one-line usage error, not a traceback
or an hour-long run."""

from __future__ import annotations

import argparse
from collections.abc import Callable


def bounded(kind: type[int] | type[float], low: float, high: float) -> Callable[[str], float]:
    """An argparse `type` that reads `kind` and refuses what is outside [low, high] (and NaN,
    which no bound holds)."""

    def read(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"not a{'n integer' if kind is int else ' number'}: {text!r}"
            ) from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{text} is outside [{low:g}, {high:g}]")
        return value

    return read
