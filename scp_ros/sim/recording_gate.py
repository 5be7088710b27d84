"""
Lockstep's wait for a recorder: hold the next sample while the recording is too far behind.

A lockstep run goes as fast as the loop; a recorder on a loaded machine may not keep up and would
lose samples (a ROS subscription drops what its queue cannot hold). plant_sim asks the gate
before each sample; the recorder tells it how many samples it has written.
"""
from __future__ import annotations


class RecordingGate:
    """Decide per sample: go on, hold, or give up holding (the recorder stopped taking in)."""

    def __init__(self, lag: int, timeout: float):
        self.lag = int(lag)            # samples the recorder may be behind (0: never hold)
        self.timeout = float(timeout)  # s (monotonic) one sample may be held at most
        self.recorded = 0
        self.held_since: float | None = None
        self.holds = 0
        self.timeouts = 0

    def check(self, published: int, now: float) -> str:
        """Return 'go', 'hold' or 'late' for the next sample after ``published`` ones."""
        if not self.lag or published - self.recorded <= self.lag:
            self.held_since = None
            return 'go'
        if self.held_since is None:
            self.held_since = now
            self.holds += 1
            return 'hold'
        if now - self.held_since < self.timeout:
            return 'hold'
        self.held_since = None
        self.timeouts += 1
        return 'late'
