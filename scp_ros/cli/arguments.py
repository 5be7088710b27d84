"""Argument types the command-line tools share (argparse ``type=``)."""
from __future__ import annotations

import argparse
import math


def positive_seconds(text: str) -> float:
    """Parse a duration [s]: a finite number above 0 (else the usage error names it)."""
    try:
        seconds = float(text)
    except ValueError:
        seconds = math.nan
    if not (math.isfinite(seconds) and seconds > 0):
        raise argparse.ArgumentTypeError(
            f'must be a positive number of seconds, not {text!r}')
    return seconds
