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
- the newest setpoint is older than ``mpc.reference_stale`` (the stream stopped: hold it),
- the parabola misses a setpoint of its history by more than a quarter of that, or by more than
  5 % of the history's spread (a small step or a jerky, noisy stream inside the history),
- or fewer than three setpoints are known.

Setpoints that cross a graph may arrive late (a stalled publisher sends a burst; in lockstep
the clock then says the wrong sample): one that lies on the recent parabola at an earlier time
since the newest setpoint is put in at that time, and a single one off the curve is dropped
when the next is back on it.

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

    def add(self, t: float, theta: float) -> None:
        """
        Add a setpoint ``theta`` [rad] for time ``t`` [s].

        A second one for the newest time replaces it; a time before the newest restarts the history
        (a clock jump).

        A setpoint off the parabola (by more than the fit tolerance ``step / 4``) that lies on it
        at an earlier time since the newest setpoint (at most ``history_s`` or ``stale_s`` back)
        was delayed on its way and is put in at that time. Any other is held flat at once but
        kept apart: if the next one departs too it was a step (the history restarts from both),
        if the next one is back on the parabola it was one mistimed or wrong setpoint (a sample
        late through the graph) and is dropped.
        """
        t, theta = float(t), float(theta)
        if self._departed is not None and t == self._departed[0]:
            self._departed = None                     # replaced by a newer value for its time
        elif self.times and t == self.times[-1] and self._departed is None:
            self.times.pop()
            self.values.pop()
        newest = self._departed[0] if self._departed is not None else (
            self.times[-1] if self.times else -np.inf)
        if t < newest:
            self.reset_history()
        elif (self._fitted and self._departed is None
              and abs(theta - float(self._parabola(t))) > 0.25 * self.step
              and self._time_on_parabola(theta, t) is not None):
            self.retimed += 1                         # arrived late: its own time goes in
            self._append(self._time_on_parabola(theta, t), theta)
            return
        elif self._fitted and abs(theta - float(self._parabola(t))) > self.step:
            if self._departed is None:
                self._departed = (t, theta)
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

    def _append(self, t: float, theta: float) -> None:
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

    def _fit(self) -> None:
        self._coef = (0.0, 0.0)
        self._fitted = False
        if len(self.times) < 3:
            return
        tau = np.asarray(self.times) - self.times[-1]
        y = np.asarray(self.values) - self.values[-1]
        # parabola through the newest point: y = v tau + h tau^2 (least squares on the rest)
        A = np.column_stack([tau, tau * tau])
        (v, h), *_ = np.linalg.lstsq(A, y, rcond=None)
        miss = float(np.max(np.abs(A @ np.array([v, h]) - y)))
        if miss > 0.25 * self.step or miss > 0.05 * float(np.ptp(y)):
            return                      # not a smooth stream (a small step inside): hold flat
        self._fitted = True
        h_max = 0.5 * self.max_acceleration
        self._coef = (float(v), float(min(max(h, -h_max), h_max)))

    def _parabola(self, t):
        """Evaluate the fitted parabola continued from the newest setpoint of the history."""
        v, h = self._coef
        tau = np.maximum(np.asarray(t, dtype=float) - self.times[-1], 0.0)
        return self.values[-1] + v * tau + h * tau * tau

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
        if np.ndim(times) == 0:
            stale = float(tau) > self.stale_s
        else:
            stale = tau.size > 0 and float(tau[0]) > self.stale_s
        if stale or self._departed is not None:
            return np.full(np.shape(times), y_last) if np.ndim(times) else y_last
        out = self._parabola(times)
        return out if np.ndim(times) else float(out)
