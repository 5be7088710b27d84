"""
Joint velocity from a quantised encoder, as the bridge computes it.

Raw differencing of a 2048-count encoder at 25 Hz jumps by 0.077 rad/s per count; instead a
constant-velocity Kalman filter (position, velocity) with the encoder's quantisation noise as
measurement noise gives a smooth, lag-limited estimate.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import solve_discrete_are


class VelocityEstimator:
    """
    Steady-state constant-velocity Kalman filter on ``theta`` samples.

    ``resolution`` is one encoder count [rad] (measurement noise ``resolution^2 / 12``);
    ``accel_sigma`` [rad/s^2] is the white-acceleration process noise that sets bandwidth.
    """

    def __init__(self, Ts: float, resolution: float, accel_sigma: float = 0.2):
        self.Ts = Ts
        F = np.array([[1.0, Ts], [0.0, 1.0]])
        G = np.array([[0.5 * Ts**2], [Ts]])
        Q = G @ G.T * accel_sigma**2
        Rm = max(resolution, 1e-9) ** 2 / 12.0
        # steady-state prediction covariance: the filter's discrete algebraic Riccati equation
        Pp = solve_discrete_are(F.T, np.array([[1.0], [0.0]]), Q, np.array([[Rm]]))
        K = Pp[:, 0] / (Pp[0, 0] + Rm)
        self.F = F
        self.gain = K
        self._k0, self._k1 = float(K[0]), float(K[1])
        self.reset()

    def reset(self) -> None:
        self._x: tuple[float, float] | None = None
        self.last_t: float | None = None

    @property
    def x(self) -> np.ndarray | None:
        """Filter state ``[theta, thetadot]`` (None before the first sample)."""
        return None if self._x is None else np.array(self._x)

    def update(self, t: float, theta: float) -> float:
        """
        Feed the sample at time ``t`` [s]; returns the velocity estimate [rad/s].

        Plain floats: a 2-state filter costs more in numpy calls than in arithmetic.
        """
        if self._x is None or self.last_t is None or not math.isfinite(theta):
            self._x = (theta if math.isfinite(theta) else 0.0, 0.0)
        else:
            p, v = self._x
            steps = max(1, round((t - self.last_t) / self.Ts))
            p += steps * self.Ts * v          # F^steps x: constant velocity
            innovation = theta - p
            self._x = (p + self._k0 * innovation, v + self._k1 * innovation)
        self.last_t = t
        return self._x[1]
