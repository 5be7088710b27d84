"""
Honest sample clocks: a stream's sample times must move forward by about one sample period.

A time that goes backwards (or repeats) means the source restarted or a second source publishes
on the same topic; a jump ahead of more than a few periods means samples were lost. Either way,
state paired across the two samples (buffers keyed by stamp, an estimator's previous sample) no
longer belongs together and is reset by the caller.
"""
from __future__ import annotations

import math


class SampleClock:
    """Checks each new sample time [s] against the previous one of the same stream."""

    def __init__(self, period: float, max_gap_periods: float):
        if not (period > 0.0 and math.isfinite(period)):
            raise ValueError(f'sample period must be positive and finite, got {period!r}')
        if not max_gap_periods > 1.0:
            raise ValueError(f'max_gap_periods must exceed 1, got {max_gap_periods!r}')
        self.period = float(period)
        self.max_gap = float(max_gap_periods) * self.period
        self.previous: float | None = None

    def reset(self) -> None:
        self.previous = None

    def check(self, t: float) -> str | None:
        """
        Take ``t`` as the newest sample time.

        Returns why it breaks the stream (backwards, repeated or a jump ahead of more than
        ``max_gap_periods`` periods), or None.
        """
        prev, self.previous = self.previous, t
        if prev is None:
            return None
        dt = t - prev
        if not math.isfinite(dt):
            return f'sample time {t!r} s after {prev!r} s is not usable'
        if dt <= 0.0:
            what = 'repeated' if dt == 0.0 else f'went back by {-dt:.3f} s'
            return f'sample time {what} ({prev:.3f} -> {t:.3f} s)'
        if dt > self.max_gap:
            return (
                f'sample time jumped ahead by {dt:.3f} s ({dt / self.period:.1f} sample periods, '
                f'more than {self.max_gap / self.period:g}; {prev:.3f} -> {t:.3f} s)'
            )
        return None
