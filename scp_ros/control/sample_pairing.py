"""
Pairing each ``joint_states`` sample with both bundles' temperatures of the same stamp.

The three streams arrive on separate topics in any order. Each bundle keeps its newest readings
[degC] by stamp [ns]; a stream whose stamp does not advance (a device reboot, a second source)
restarts its buffer, since what it holds is of another clock. The newest joint sample is held
until both its temperatures are in (:meth:`SamplePairing.ready`); one whose temperatures do not
come in time is taken with the newest of each, stale when they are missing or older than a
timeout.
"""
from __future__ import annotations

from typing import Any


class SamplePairing:
    """The two temperature streams, looked up by a sample's stamp (module docstring)."""

    def __init__(self, keep: int = 20):
        self.keep = keep                  # readings kept per bundle
        self.buffers: list[dict[int, float]] = [{}, {}]       # stamp ns -> degC
        self.newest: list[tuple[int, float] | None] = [None, None]
        self.pending: tuple[int, Any] | None = None            # stamp ns, the joint sample

    def hold(self, ns: int, joint: Any) -> None:
        """Hold the joint sample ``joint`` stamped ``ns`` until its temperatures are in."""
        self.pending = (ns, joint)

    def ready(self) -> bool:
        """Tell whether a joint sample is held and both its temperatures are in."""
        return self.pending is not None and self.complete(self.pending[0])

    def take(self, timeout_s: float) -> tuple[int, Any, float, float, bool, bool]:
        """
        Release the held sample: ``(ns, joint, T1, T2, paired, stale)``.

        Paired: both readings carry its stamp; otherwise the newest of each
        (:meth:`newest_pair`, stale past ``timeout_s`` [s]).
        """
        ns, joint = self.pending
        self.pending = None
        if self.complete(ns):
            T1, T2 = self.paired(ns)
            return ns, joint, T1, T2, True, False
        T1, T2, stale = self.newest_pair(ns, timeout_s)
        return ns, joint, T1, T2, False, stale

    def add(self, i: int, ns: int, temperature: float) -> None:
        """Take bundle ``i``'s (0 or 1) reading [degC] stamped ``ns``."""
        buf = self.buffers[i]
        newest = self.newest[i]
        if newest is not None and ns <= newest[0]:
            buf.clear()
        buf[ns] = temperature
        if len(buf) > self.keep:
            del buf[min(buf)]
        self.newest[i] = (ns, temperature)

    def complete(self, ns: int) -> bool:
        """Tell whether both bundles have a reading stamped ``ns``."""
        return ns in self.buffers[0] and ns in self.buffers[1]

    def paired(self, ns: int) -> tuple[float, float]:
        """Return both readings [degC] stamped ``ns`` (see :meth:`complete`)."""
        return self.buffers[0][ns], self.buffers[1][ns]

    def newest_pair(self, ns: int, timeout_s: float) -> tuple[float, float, bool]:
        """
        Return the newest reading of each bundle [degC] for a sample stamped ``ns``.

        The flag says they are stale: one is missing (NaN then) or older than ``timeout_s``.
        """
        a, b = self.newest
        if a is None or b is None:
            return float('nan'), float('nan'), True
        age = ns * 1e-9 - min(a[0], b[0]) * 1e-9
        return a[1], b[1], age > timeout_s

    def drop_after(self, ns: int) -> None:
        """Forget the readings stamped after ``ns`` (the sample clock broke: another clock's)."""
        for i, buf in enumerate(self.buffers):
            for stamp in [s for s in buf if s > ns]:
                del buf[stamp]
            if self.newest[i] is not None and self.newest[i][0] > ns:
                self.newest[i] = None
