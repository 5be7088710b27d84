"""
Preview of a reference that arrives only as scalar setpoints.

The setpoints are ``setpoint/angle`` streamed at the sample rate (a teleoperation slider); the
preview is extrapolated over the MPC horizon from their history.

Method: a least-squares parabola through the last ``mpc.reference_history`` seconds of
setpoints gives the value, rate and acceleration at the newest one; the acceleration is clipped
to ``mpc.reference_max_acceleration`` and the parabola continued from the newest setpoint. The
extrapolation starts again from a flat hold whenever

- a setpoint departs from what the history predicted by more than ``mpc.reference_step`` and
  the next one does too (a step: the jump itself is never extrapolated, so a step is never
  overshot by the preview; the first departing setpoint is already held flat),
- the newest setpoint is older than ``mpc.reference_stale`` (the stream stopped: hold it), or,
  for a stream whose bursts in the last ``_STALL_MEMORY_S`` filled longer gaps, older than
  1.25 times the longest such gap (at most ``mpc.reference_history``): a publisher that stalls
  and catches up is previewed through its stalls, not held flat in each,
- the parabola misses a setpoint of its history by more than a quarter of that, or by more than
  5 % of the history's spread (a small step or a jerky, noisy stream inside the history),
- or fewer than three setpoints are known.

Setpoints that cross a graph may arrive late (a stalled publisher sends a burst; in lockstep
the clock then says the wrong sample): one that lies on the recent parabola at an earlier time
since the newest setpoint is put in at that time, and a single one off the curve is dropped
when the next is back on it. Several for the same time are a burst, the backlog of a publisher
that stalled: they are put in as consecutive samples one stream period apart, right after the
setpoint before them or ending at their time, or only the first of them (later samples timed
by a lockstep clock that had not advanced), whichever the parabola fits (no longer one value
replacing the others, which a curve through the gap took for steps).

With three or more points on a constant reference every coefficient is zero, so a held or
stepped setpoint is previewed flat, exactly as without prediction.
"""
from __future__ import annotations

from collections import deque
import math

import numpy as np

from ..config.spec import POSITIVE, Spec

PREDICTION = [
    Spec('mpc.reference_prediction', bool, True, 'extrapolate scalar angle setpoints over the '
         'horizon from their history (never while a trajectory is received)', dynamic=True),
    Spec('mpc.reference_history', float, 0.5, 'length of setpoint history the extrapolation fits',
         's', 0.05, 60.0, dynamic=True),
    Spec('mpc.reference_max_acceleration', float, 0.05, 'largest angular acceleration the '
         'extrapolation may assume', 'rad/s^2', 0.0, 1e3, dynamic=True),
    Spec('mpc.reference_step', float, 5e-4, 'departure from the predicted setpoint taken as a '
         'step: the history restarts and the preview holds flat (a fit residual above a quarter '
         'of it also holds the preview flat)', 'rad', POSITIVE, 10.0, dynamic=True),
    Spec('mpc.reference_stale', float, 0.2, 'age of the newest setpoint beyond which the preview '
         'holds it flat', 's', POSITIVE, 60.0, dynamic=True),
]


_STALL_MEMORY_S = 5.0    # s: how long a burst lengthens the stale limit


class ReferencePredictor:
    """Scalar setpoints in (time [s], angle [rad]); previewed angles out (module docstring)."""

    def __init__(self, history_s: float, max_acceleration: float, step: float, stale_s: float):
        self.configure(history_s, max_acceleration, step, stale_s)
        self.reset()

    @classmethod
    def from_values(cls, v) -> 'ReferencePredictor':
        return cls(v['mpc.reference_history'], v['mpc.reference_max_acceleration'],
                   v['mpc.reference_step'], v['mpc.reference_stale'])

    def configure(self, history_s: float, max_acceleration: float, step: float,
                  stale_s: float) -> None:
        self.history_s = float(history_s)
        self.max_acceleration = float(max_acceleration)
        self.step = float(step)
        self.stale_s = float(stale_s)

    def reset(self) -> None:
        """Forget the history (a trajectory arrived, or prediction was switched off)."""
        self.times: deque[float] = deque()
        self.values: deque[float] = deque()
        self._coef = (0.0, 0.0)      # rate [rad/s], half the acceleration [rad/s^2] at the newest
        self._fitted = False         # the history is a smooth stream the parabola follows
        self._departed: tuple[float, float] | None = None   # a setpoint off the parabola, held
        self.steps = 0
        self.outliers = 0
        self.retimed = 0
        self.bursts = 0              # times for which more than one setpoint came
        self._burst: list[float] = []    # the setpoints given for the newest time, oldest first
        self._burst_tag = -math.inf      # that time [s]
        self._burst_start = -math.inf    # time of the history's newest setpoint before them [s]
        self._periods: deque[float] = deque(maxlen=25)   # recent gaps between times [s]
        self._stalls: deque[tuple[float, float]] = deque()   # (time, gap [s]) of recent bursts

    def add(self, t: float, theta: float) -> None:
        """
        Add a setpoint ``theta`` [rad] for time ``t`` [s].

        A time before the newest restarts the history (a clock jump). More setpoints for the
        newest time are a burst (:meth:`_add_to_burst`): a stalled publisher delivering its
        backlog at once, oldest first.

        A setpoint off the parabola (by more than the fit tolerance ``step / 4``) that lies on it
        at an earlier time since the newest setpoint (at most ``history_s`` or ``stale_s`` back)
        was delayed on its way and is put in at that time. Any other is held flat at once but
        kept apart: if the next one departs too it was a step (the history restarts from both),
        if the next one is back on the parabola it was one mistimed or wrong setpoint (a sample
        late through the graph) and is dropped.
        """
        t, theta = float(t), float(theta)
        if self._burst and t == self._burst_tag:
            self._add_to_burst(theta)
            return
        if math.isfinite(self._burst_tag) and t > self._burst_tag:
            self._periods.append(t - self._burst_tag)
        newest = self._departed[0] if self._departed is not None else (
            self.times[-1] if self.times else -np.inf)
        if t < newest:
            self.reset_history()
        elif (self._fitted and self._departed is None
              and abs(theta - float(self._parabola(t))) > 0.25 * self.step
              and self._time_on_parabola(theta, t) is not None):
            self.retimed += 1                         # arrived late: its own time goes in
            self._append(self._time_on_parabola(theta, t), theta, tag=t)
            return
        elif self._fitted and abs(theta - float(self._parabola(t))) > self.step:
            if self._departed is None:
                self._departed = (t, theta)
                self._start_burst(t, theta)
                return
            self.steps += 1                           # two in a row off the parabola: a step
            first = self._departed
            self.reset_history()
            self.times.append(first[0])
            self.values.append(first[1])
        elif self._departed is not None:
            self.outliers += 1
            self._departed = None
        self._append(t, theta)

    def _start_burst(self, tag: float, theta: float) -> None:
        """Note the first setpoint for a new time ``tag`` (and the history's newest before it)."""
        self._burst_start = self.times[-1] if self.times else -math.inf
        self._burst_tag = tag
        self._burst = [theta]

    def _add_to_burst(self, theta: float) -> None:
        """
        Add one more setpoint for the newest time: its burst is timed again as a whole.

        The ``n`` setpoints given for one time ``t`` after the history's newest at ``t_0`` are
        the values of ``n`` consecutive samples that a stalled publisher sent at once, one
        stream period ``P`` apart (the shortest recent gap between times; at most ``(t - t_0) /
        n``, so they fit in the gap). They go in right after ``t_0`` (the publisher catching up
        in order) or ending at ``t`` (its backlog was cut, or it is up to date), or only the
        first goes in, at ``t`` (the others are of later samples, timed by a clock that had not
        advanced yet): the first of these the parabola through the history fits within its
        tolerance, else the one it fits best. So the parabola is fitted to where the reference
        was, never to ``n`` values at one instant; a step among them leaves a history the
        parabola misses, held flat. Without a setpoint before the burst the newest replaces the
        others.
        """
        self._burst.append(theta)
        self._departed = None
        while self.times and self.times[-1] > self._burst_start:
            self.times.pop()
            self.values.pop()
        if len(self._burst) == 2:
            self.bursts += 1
            self._stalls.append((self._burst_tag, self._burst_tag - self._burst_start))
        if not self.times:
            self._burst = self._burst[-1:]
            self._append(self._burst_tag, theta, keep_burst=True)
            return
        t, t0, n = self._burst_tag, self._burst_start, len(self._burst)
        period = min(self._periods) if self._periods else math.inf
        spacing = min(period, (t - t0) / n)
        candidates = ((tuple(t0 + (i + 1) * spacing for i in range(n)), tuple(self._burst)),
                      (tuple(t - (n - 1 - i) * spacing for i in range(n)), tuple(self._burst)),
                      ((t,), (self._burst[0],)))
        hist_t, hist_v = list(self.times), list(self.values)
        misses = [_parabola_fit(hist_t + list(c[0]), hist_v + list(c[1]), self.history_s)[2]
                  for c in candidates]
        fits = [i for i, miss in enumerate(misses) if miss <= 0.25 * self.step]
        times, values = candidates[fits[0] if fits else int(np.argmin(misses))]
        for tt, v in zip(times[:-1], values[:-1]):
            self.times.append(tt)
            self.values.append(v)
        self._append(times[-1], values[-1], keep_burst=True)

    def _append(self, t: float, theta: float, keep_burst: bool = False,
                tag: float | None = None) -> None:
        """Put ``theta`` in at ``t`` (given for the time ``tag``, default ``t``) and refit."""
        if not keep_burst:
            self._start_burst(t if tag is None else tag, theta)
        self.times.append(t)
        self.values.append(theta)
        while self.times[-1] - self.times[0] > self.history_s:
            self.times.popleft()
            self.values.popleft()
        self._fit()

    def _time_on_parabola(self, theta: float, t: float) -> float | None:
        """
        Return the time at which the parabola passes through ``theta``, or None.

        The time lies between the newest setpoint and ``t``; the tolerance is ``step / 4``. A
        setpoint that lies on the recent curve, only later than its value, was delayed on its way
        (a stalled publisher sending a burst), not a step. Only earlier times qualify, so a step
        ahead of the curve is never taken for one.
        """
        v, h = self._coef
        t0, y0 = self.times[-1], self.values[-1]
        span = t - t0
        if span <= 0.0 or span > max(self.stale_s, self.history_s):
            return None
        dy = theta - y0
        disc = v * v + 4.0 * h * dy           # h r^2 + v r - dy = 0, roots in the stable form
        if disc < 0.0 or (v == 0.0 and h == 0.0):
            return None
        q = -0.5 * (v + math.copysign(math.sqrt(disc), v))
        roots = [-dy / q] if q != 0.0 else []
        if h != 0.0:
            roots.append(q / h)
        for r in sorted(roots):
            if 0.0 < r < span and abs(theta - float(self._parabola(t0 + r))) <= 0.25 * self.step:
                return t0 + r
        return None

    def reset_history(self) -> None:
        self.times.clear()
        self.values.clear()
        self._coef = (0.0, 0.0)
        self._fitted = False
        self._departed = None
        self._burst = []

    def _fit(self) -> None:
        self._coef = (0.0, 0.0)
        self._fitted = False
        if len(self.times) < 3:
            return
        v, h, miss = _parabola_fit(self.times, self.values, self.history_s)
        if miss > 0.25 * self.step or miss > 0.05 * float(np.ptp(self.values)):
            return                      # not a smooth stream (a small step inside): hold flat
        self._fitted = True
        h_max = 0.5 * self.max_acceleration
        self._coef = (float(v), float(min(max(h, -h_max), h_max)))

    def _parabola(self, t):
        """Evaluate the fitted parabola continued from the newest setpoint of the history."""
        v, h = self._coef
        tau = np.maximum(np.asarray(t, dtype=float) - self.times[-1], 0.0)
        return self.values[-1] + v * tau + h * tau * tau

    def stale_after(self, t_last: float) -> float:
        """
        Return the age [s] of the newest setpoint beyond which the preview holds it.

        ``stale_s``, or 1.25 times the longest gap a burst filled in the ``_STALL_MEMORY_S``
        before ``t_last`` (at most ``history_s``): a stream that stalled and caught up lately is
        expected to catch up again.
        """
        while self._stalls and self._stalls[0][0] < t_last - _STALL_MEMORY_S:
            self._stalls.popleft()
        longest = max((gap for _, gap in self._stalls), default=0.0)
        return max(self.stale_s, min(1.25 * longest, self.history_s))

    def predict(self, times) -> np.ndarray | float:
        """
        Previewed angle [rad] at ``times`` [s].

        It is flat before the newest setpoint, when stale and while a departed setpoint waits for
        the next one.
        """
        if not self.times and self._departed is None:
            raise RuntimeError('ReferencePredictor.predict before any setpoint')
        if self._departed is not None:
            t_last, y_last = self._departed
        else:
            t_last, y_last = self.times[-1], self.values[-1]
        tau = np.maximum(np.asarray(times, dtype=float) - t_last, 0.0)
        stale_s = self.stale_after(t_last)
        if np.ndim(times) == 0:
            stale = float(tau) > stale_s
        else:
            stale = tau.size > 0 and float(tau[0]) > stale_s
        if stale or self._departed is not None:
            return np.full(np.shape(times), y_last) if np.ndim(times) else y_last
        out = self._parabola(times)
        return out if np.ndim(times) else float(out)


def _parabola_fit(times, values, history_s: float) -> tuple[float, float, float]:
    """
    Least-squares parabola through the newest of the last ``history_s`` s of setpoints.

    Return ``(v, h, miss)``: ``y = y_newest + v tau + h tau^2`` with ``tau`` the time since the
    newest [s], and the largest miss [rad] of a setpoint (0 with fewer than three).
    """
    tau = np.asarray(times, dtype=float) - times[-1]
    keep = tau >= -history_s
    tau = tau[keep]
    y = np.asarray(values, dtype=float)[keep] - values[-1]
    if tau.size < 3:
        return 0.0, 0.0, 0.0
    A = np.column_stack([tau, tau * tau])
    (v, h), *_ = np.linalg.lstsq(A, y, rcond=None)
    return float(v), float(h), float(np.max(np.abs(A @ np.array([v, h]) - y)))
