"""
Model-based smoothing of the measured bundle temperatures before they enter the MPC.

Per bundle, with the ZOH heat model and the TDE's thermal disturbance estimate: ``predicted = a
dT_hat + b P_prev + d_T``, then ``dT_hat = predicted + L (measured - predicted)``. ``L = 1`` passes
the reading through unchanged (no observer). A gain below 1 averages the IR noise without the lag
of a plain low-pass filter, because the prediction carries the known heating; with the TDE term the
estimate has no steady-state bias. With a ``bound``
(:func:`scp_ros.control.estimator_bounds.observer_bound`) an estimate further from its reading than
a healthy observer gets, or not finite, restarts the observer from the readings (counted in
``resets``, reason in ``reset_reason``). The per-sample update is compiled (:func:`observe_pair`)
on the state array the class keeps, so the controller's compiled step runs the same code.
"""
from __future__ import annotations

import math

import numpy as np

from ..compiled import compiled

# the state array: the estimate of both bundles, whether there is one, the estimate before a
# restart (for the reason); the constants: per-bundle a and b, the gain, the bound (inf: none)
_E1, _E2, _VALID, _OFF1, _OFF2 = range(5)
_A1, _A2, _B1, _B2, _GAIN, _BOUND = range(6)


@compiled('boolean(float64[::1], float64[::1], float64, float64, float64, float64, float64, '
          'float64, boolean)')
def observe_pair(s, c, y1, y2, p1, p2, d1, d2, restart):
    """
    One sample of the observer on its state ``s`` and constants ``c``; True if it restarted.

    Readings ``y`` [degC above ambient], the powers ``p`` [W] held since the last sample, the
    TDE's thermal estimate ``d`` [degC per sample]. ``restart`` (or no estimate yet): the
    estimate is the readings. An estimate further than the bound from its reading, or not finite,
    restarts from the readings (True; the estimate it had is kept in ``s[_OFF1:_OFF2 + 1]``).
    """
    if restart or s[_VALID] == 0.0:
        s[_E1], s[_E2], s[_VALID] = y1, y2, 1.0
        return False
    g = c[_GAIN]
    pred1 = c[_A1] * s[_E1] + c[_B1] * p1 + d1
    pred2 = c[_A2] * s[_E2] + c[_B2] * p2 + d2
    e1, e2 = pred1 + g * (y1 - pred1), pred2 + g * (y2 - pred2)
    if not (abs(e1 - y1) <= c[_BOUND] and abs(e2 - y2) <= c[_BOUND]):   # nan fails too
        s[_OFF1], s[_OFF2] = e1, e2
        s[_E1], s[_E2] = y1, y2
        return True
    s[_E1], s[_E2] = e1, e2
    return False


class TemperatureObserver:
    """The observer of the module docstring on both bundles (``a``, ``b`` per bundle)."""

    def __init__(self, a, b, gain: float = 1.0, bound: float | None = None):
        self.a = np.asarray(a, dtype=float)
        self.b = np.asarray(b, dtype=float)
        self.constants = np.array([self.a[0], self.a[1], self.b[0], self.b[1], 1.0, math.inf])
        self.state = np.zeros(5)
        self.set_gain(gain)
        self.bound = bound
        self.resets = 0
        self.reset_reason = ''

    def set_gain(self, gain: float) -> None:
        if not (0.0 < gain <= 1.0):
            raise ValueError(f'temperature observer gain must be in (0, 1], got {gain!r}')
        self.gain = float(gain)
        self.constants[_GAIN] = self.gain

    @property
    def bound(self) -> float | None:
        """Largest healthy |estimate - reading| [degC] (None: restarted only when not finite)."""
        b = float(self.constants[_BOUND])
        return None if b == math.inf else b

    @bound.setter
    def bound(self, bound: float | None) -> None:
        self.constants[_BOUND] = math.inf if bound is None else float(bound)

    def reset(self) -> None:
        self.state[_VALID] = 0.0

    @property
    def estimate(self) -> np.ndarray | None:
        """Return the latest estimate [degC above ambient] (None: restarts from the readings)."""
        return self.state[_E1:_E2 + 1].copy() if self.state[_VALID] else None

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
        readings), ``d_T`` the TDE's thermal estimate (None: 0).
        """
        restart = power_prev is None
        p1, p2 = (0.0, 0.0) if restart else (float(power_prev[0]), float(power_prev[1]))
        d1, d2 = (0.0, 0.0) if d_T is None else (float(d_T[0]), float(d_T[1]))
        if observe_pair(self.state, self.constants, y1, y2, p1, p2, d1, d2, restart):
            self.restarted(y1, y2)
        return float(self.state[_E1]), float(self.state[_E2])

    def restarted(self, y1: float, y2: float) -> None:
        """Count a restart :func:`observe_pair` made at the readings ``y`` and say why."""
        e1, e2 = float(self.state[_OFF1]), float(self.state[_OFF2])
        self.resets += 1
        bound = 'no bound: not finite' if self.bound is None else f'{self.bound:.4g} degC'
        self.reset_reason = (
            f'temperature observer estimate {[e1, e2]} is {max(abs(e1 - y1), abs(e2 - y2)):.4g} '
            f'degC off the readings {[y1, y2]}, more than a healthy observer can be '
            f'({bound}): restarted from the readings'
        )
