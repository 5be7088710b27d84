"""
Time delay estimation (paper eq. 11) with an optional first-order low-pass filter.

The one-step estimate ``d_{k-1} = x_k - A_d x_{k-1} - B_d u_{k-1}`` lumps every model error and
external disturbance of the last sample into a state-sized vector, which the MPC then holds over
its horizon (``d_hat_{k+i-1} = d_{k-1}``). On measured states the raw estimate carries the encoder
and IR noise, so it is smoothed by ``d_f <- d_f + alpha (d - d_f)`` (alpha = 1: raw). With a
``bound`` (:mod:`scp_ros.control.estimator_bounds`) a one-step estimate beyond what the physics
allows, or not finite, resets the estimator (counted in ``resets``, reason in ``reset_reason``):
the filtered estimate is a mix of one-step ones, so it stays inside the bound too.
"""
from __future__ import annotations

import operator

import numpy as np


class TimeDelayEstimator:
    """Eq. 11 on a stream of (measured state, applied input) pairs, in the model's units."""

    def __init__(self, A: np.ndarray, B: np.ndarray, alpha=1.0, bound=None):
        self.A = np.asarray(A, dtype=float)
        self.B = np.asarray(B, dtype=float)
        self._AB = np.hstack([self.A, self.B])
        # [x_{k-1}; u_{k-1}]: x_prev and u_prev are views of it once given
        self._xu = np.empty(self._AB.shape[1])
        self._x_view, self._u_view = self._xu[:self.A.shape[0]], self._xu[self.A.shape[0]:]
        self.set_alpha(alpha)
        self.set_bound(bound)
        self.resets = 0
        self.reset_reason = ''
        self.reset()

    def set_bound(self, bound) -> None:
        """Largest |one-step estimate| per state (None: unbounded)."""
        if bound is None:
            self.bound = None
            return
        b = np.broadcast_to(np.asarray(bound, dtype=float), (self.A.shape[0],)).copy()
        if not np.all(b > 0.0):
            raise ValueError(f'TDE bound must be positive, got {bound!r}')
        self.bound = b
        self._bound = b.tolist()

    def set_alpha(self, alpha) -> None:
        """
        Filter gain in (0, 1] per sample, one for all states or one per state.

        1 is the paper's raw estimate.
        """
        a = np.broadcast_to(np.asarray(alpha, dtype=float), (self.A.shape[0],)).copy()
        if not np.all((a > 0.0) & (a <= 1.0)):
            raise ValueError(f'TDE filter alpha must be in (0, 1], got {alpha!r}')
        self.alpha = a
        self._alpha = a.tolist()     # the same gains as floats for the per-sample update

    def reset(self) -> None:
        self.x_prev: np.ndarray | None = None
        self.u_prev: np.ndarray | None = None
        self.raw = np.zeros(self.A.shape[0])
        self.estimate = np.zeros(self.A.shape[0])
        self._estimate = self.estimate.tolist()

    @property
    def thermal_estimate(self) -> tuple[float, float]:
        """Return the estimate's two temperature entries [degC per sample] as floats."""
        return self._estimate[2], self._estimate[3]

    def update(self, x: np.ndarray) -> np.ndarray:
        """
        Feed the measured state ``x_k``; returns the filtered estimate held over the horizon.

        The input of the previous sample must have been given with :meth:`applied`; without a
        previous (state, input) pair the estimate is kept as it is. The raw estimate is
        ``d_{k-1} = x_k - A_d x_{k-1} - B_d u_{k-1}``, one product with ``[A_d B_d]``.
        """
        x = np.asarray(x, dtype=float)
        if self.x_prev is not None and self.u_prev is not None:
            raw = x - self._AB.dot(self._xu)
            raw_values = raw.tolist()
            if self.bound is not None and not self._within_bound(raw_values):
                self.resets += 1
                self.reset_reason = (
                    f'TDE one-step estimate {np.array2string(raw, precision=4)} is '
                    f'beyond what the physics allows '
                    f'({np.array2string(self.bound, precision=4)}): estimator reset'
                )
                self.reset()
                self._keep_state(x)
                return self.estimate
            self.raw = raw
            self._estimate = [e + a * (r - e) for e, a, r in
                              zip(self._estimate, self._alpha, raw_values)]
            self.estimate = np.array(self._estimate)
        self._keep_state(x)
        self.u_prev = None
        return self.estimate

    def _keep_state(self, x: np.ndarray) -> None:
        """Keep a copy of ``x`` as ``x_prev`` (in the product's vector)."""
        self._x_view[:] = x
        self.x_prev = self._x_view

    def _within_bound(self, raw: list[float]) -> bool:
        """Tell whether every entry of ``raw`` is within the bound (nan is not)."""
        return all(map(operator.le, map(abs, raw), self._bound))

    def applied(self, u: np.ndarray) -> None:
        """Record the input ``u_k`` that is held until the next sample."""
        self._u_view[:] = u
        self.u_prev = self._u_view

    def invalidate(self) -> None:
        """Forget the last (state, input) pair (a sample could not be used); keep the estimate."""
        self.x_prev = None
        self.u_prev = None
