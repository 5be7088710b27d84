"""Preview of a reference that arrives only as scalar setpoints (``setpoint/angle`` streamed at
the sample rate, a teleoperation slider): extrapolated over the MPC horizon from its history.

Method: a least-squares parabola through the last ``mpc.reference_history`` seconds of
setpoints gives the value, rate and acceleration at the newest one; the acceleration is clipped
to ``mpc.reference_max_acceleration`` and the parabola continued from the newest setpoint. The
extrapolation starts again from a flat hold whenever

- a setpoint departs from what the history predicted by more than ``mpc.reference_step`` (a
  step: the jump itself is never extrapolated, so a step is never overshot by the preview),
- the newest setpoint is older than ``mpc.reference_stale`` (the stream stopped: hold it),
- the parabola misses a setpoint of its history by more than a quarter of that, or by more than
  5 % of the history's spread (a small step or a jerky, noisy stream inside the history),
- or fewer than three setpoints are known.

With three or more points on a constant reference every coefficient is zero, so a held or
stepped setpoint is previewed flat, exactly as without prediction.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from .params import POSITIVE, Spec, register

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
register(PREDICTION)


class ReferencePredictor:
    """Scalar setpoints in (time [s], angle [rad]); previewed angles out (module docstring)."""

    def __init__(self, history_s: float, max_acceleration: float, step: float, stale_s: float):
        self.configure(history_s, max_acceleration, step, stale_s)
        self.reset()

    @classmethod
    def from_values(cls, v) -> 'ReferencePredictor':
        return cls(v['mpc.reference_history'], v['mpc.reference_max_acceleration'],
                   v['mpc.reference_step'], v['mpc.reference_stale'])

    def configure(self, history_s: float, max_acceleration: float, step: float, stale_s: float) -> None:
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
        self.steps = 0

    def add(self, t: float, theta: float) -> None:
        """A setpoint ``theta`` [rad] for time ``t`` [s]. A second one for the newest time
        replaces it; a time before the newest restarts the history (a clock jump)."""
        if self.times and t == self.times[-1]:
            self.times.pop()
            self.values.pop()
        if self.times and (t < self.times[-1] or (
                self._fitted and abs(theta - float(self.predict(t))) > self.step)):
            if t > self.times[-1]:
                self.steps += 1
            self.reset_history()
        self.times.append(float(t))
        self.values.append(float(theta))
        while self.times[-1] - self.times[0] > self.history_s:
            self.times.popleft()
            self.values.popleft()
        self._fit()

    def reset_history(self) -> None:
        self.times.clear()
        self.values.clear()
        self._coef = (0.0, 0.0)
        self._fitted = False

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

    def predict(self, times) -> np.ndarray | float:
        """Previewed angle [rad] at ``times`` [s] (flat before the newest setpoint and when stale)."""
        if not self.times:
            raise RuntimeError('ReferencePredictor.predict before any setpoint')
        t_last, y_last = self.times[-1], self.values[-1]
        tau = np.maximum(np.asarray(times, dtype=float) - t_last, 0.0)
        if np.ndim(times) == 0:
            stale = float(tau) > self.stale_s
        else:
            stale = tau.size > 0 and float(tau[0]) > self.stale_s
        if stale:
            return np.full(np.shape(times), y_last) if np.ndim(times) else y_last
        v, h = self._coef
        out = y_last + v * tau + h * tau * tau
        return out if np.ndim(times) else float(out)
