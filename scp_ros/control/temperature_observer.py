"""
Model-based smoothing of the measured bundle temperatures before they enter the MPC.

Per bundle, with the ZOH heat model and the TDE's thermal disturbance estimate: ``predicted = a
dT_hat + b P_prev + d_T``, then ``dT_hat = predicted + L (measured - predicted)``. ``L = 1`` passes
the reading through unchanged (no observer). A gain below 1 averages the IR noise without the lag
of a plain low-pass filter, because the prediction carries the known heating; with the TDE term the
estimate has no steady-state bias. With a ``bound``
(:func:`scp_ros.control.estimator_bounds.observer_bound`) an estimate further from its reading than
a healthy observer gets, or not finite, restarts the observer from the readings (counted in
``resets``, reason in ``reset_reason``).
"""
from __future__ import annotations

import numpy as np


class TemperatureObserver:
    def __init__(self, a, b, gain: float = 1.0, bound: float | None = None):
        self.a = np.asarray(a, dtype=float)
        self.b = np.asarray(b, dtype=float)
        self._a, self._b = self.a.tolist(), self.b.tolist()
        self.set_gain(gain)
        self.bound = bound
        self.resets = 0
        self.reset_reason = ''
        self.reset()

    def set_gain(self, gain: float) -> None:
        if not (0.0 < gain <= 1.0):
            raise ValueError(f'temperature observer gain must be in (0, 1], got {gain!r}')
        self.gain = float(gain)

    def reset(self) -> None:
        self._estimate: tuple[float, float] | None = None

    @property
    def estimate(self) -> np.ndarray | None:
        """Return the latest estimate [degC above ambient] (None: restarts from the readings)."""
        return None if self._estimate is None else np.array(self._estimate)

    def update(self, measured, power_prev, d_T=None) -> np.ndarray:
        """
        Temperatures above ambient [degC] for this sample.

        ``power_prev`` [W] is the input held since the last sample (None: restart from the
        reading); as :meth:`update_pair`, as an array.
        """
        y1, y2 = measured
        return np.array(self.update_pair(float(y1), float(y2), power_prev, d_T))

    def update_pair(self, y1: float, y2: float, power_prev, d_T=None) -> tuple[float, float]:
        """
        Return the temperatures above ambient [degC] for the readings ``y1``, ``y2`` [degC].

        ``power_prev``: the two powers [W] held since the last sample (None: restart from the
        readings), ``d_T`` the TDE's thermal estimate (None: 0). Plain floats for the two
        bundles: numpy's per-call cost would be most of the work.
        """
        if self._estimate is None or power_prev is None:
            self._estimate = (y1, y2)
            return self._estimate
        d1, d2 = (0.0, 0.0) if d_T is None else d_T
        (a1, a2), (b1, b2), g = self._a, self._b, self.gain
        e1, e2 = self._estimate
        pred1 = a1 * e1 + b1 * float(power_prev[0]) + float(d1)
        pred2 = a2 * e2 + b2 * float(power_prev[1]) + float(d2)
        e1, e2 = pred1 + g * (y1 - pred1), pred2 + g * (y2 - pred2)
        off1, off2 = abs(e1 - y1), abs(e2 - y2)
        if self.bound is not None and not (off1 <= self.bound and off2 <= self.bound):
            self.resets += 1                                    # nan fails too
            self.reset_reason = (
                f'temperature observer estimate {[e1, e2]} is {max(off1, off2):.4g} degC off '
                f'the readings {[y1, y2]}, more than a healthy observer can be '
                f'({self.bound:.4g} degC): restarted from the readings'
            )
            e1, e2 = y1, y2
        self._estimate = (e1, e2)
        return self._estimate
