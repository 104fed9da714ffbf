"""argparse types the commands share: whole numbers with a least value, refused with a message that
says why (``--steps: must be >= 1, got 0``)."""

from __future__ import annotations

import argparse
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
