"""argparse types the commands share: whole numbers with a least value and finite positive numbers,
refused with a message that says why (``--steps: must be >= 1, got 0``)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def int_at_least(least: int) -> Callable[[str], int]:
    """An argparse ``type``: the text as an int, ArgumentTypeError if it is not one or is below ``least``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < least:
            raise argparse.ArgumentTypeError(f"must be >= {least}, got {value}")
        return value

    parse.__name__ = f"int >= {least}"
    return parse


def positive_float(text: str) -> float:
    """An argparse ``type``: the text as a float, ArgumentTypeError unless it is finite and > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be finite and > 0, got {text}")
    return value
