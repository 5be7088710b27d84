"""
Time delay estimation (paper eq. 11) with an optional first-order low-pass filter.

The one-step estimate ``d_{k-1} = x_k - A_d x_{k-1} - B_d u_{k-1}`` lumps every model error and
external disturbance of the last sample into a state-sized vector, which the MPC then holds over
its horizon (``d_hat_{k+i-1} = d_{k-1}``). On measured states the raw estimate carries the encoder
and IR noise, so it is smoothed by ``d_f <- d_f + alpha (d - d_f)`` (alpha = 1: raw). With a
``bound`` (:mod:`scp_ros.control.estimator_bounds`) a one-step estimate beyond what the physics
allows, or not finite, resets the estimator (counted in ``resets``, reason in ``reset_reason``):
the filtered estimate is a mix of one-step ones, so it stays inside the bound too. The per-sample
update is compiled (:func:`tde_step`) on the arrays the class keeps, so the controller's compiled
step runs the same code.
"""
from __future__ import annotations

import numpy as np

from ..compiled import assign_in_place, compiled

# tde_step's answers
NO_PAIR, UPDATED, BEYOND_BOUND = 0, 1, 2


@compiled('int64(float64[:, ::1], float64[::1], boolean[::1], float64[::1], float64[::1], '
          'float64[::1], float64[::1], float64[::1], float64[::1])')
def tde_step(AB, xu, has, x, alpha, bound, one_step, raw, estimate):
    """
    Eq. 11 for the measured state ``x``; return NO_PAIR, UPDATED or BEYOND_BOUND.

    ``xu = [x_{k-1}; u_{k-1}]`` with ``has`` saying which halves are given; with both the
    one-step estimate ``x - [A_d B_d] xu`` goes to ``one_step``; within ``bound`` (length 0:
    unbounded; nan is not within) it becomes ``raw`` and the filter moves ``estimate`` by
    ``alpha``; beyond it both are zeroed (the estimator reset). ``x`` is kept as ``x_{k-1}`` and
    the input is forgotten either way.
    """
    nx = x.shape[0]
    code = NO_PAIR
    if has[0] and has[1]:
        for i in range(nx):                  # x - [A_d B_d] xu: 4 x 6, cheaper than a BLAS call
            acc = 0.0
            for j in range(xu.shape[0]):
                acc += AB[i, j] * xu[j]
            one_step[i] = x[i] - acc
        within = True
        for i in range(bound.shape[0]):
            if not abs(one_step[i]) <= bound[i]:
                within = False
        if within:
            for i in range(nx):
                raw[i] = one_step[i]
                estimate[i] += alpha[i] * (one_step[i] - estimate[i])
            code = UPDATED
        else:
            raw[:] = 0.0
            estimate[:] = 0.0
            code = BEYOND_BOUND
    xu[:nx] = x
    has[0], has[1] = True, False
    return code


class TimeDelayEstimator:
    """Eq. 11 on a stream of (measured state, applied input) pairs, in the model's units."""

    def __init__(self, A: np.ndarray, B: np.ndarray, alpha=1.0, bound=None):
        self.A = np.asarray(A, dtype=float)
        self.B = np.asarray(B, dtype=float)
        nx = self.A.shape[0]
        self.AB = np.ascontiguousarray(np.hstack([self.A, self.B]))
        self.xu = np.zeros(self.AB.shape[1])    # [x_{k-1}; u_{k-1}]
        self.has = np.zeros(2, dtype=bool)      # which of the two is given
        self.one_step = np.zeros(nx)            # the latest one-step estimate, bounded or not
        self.raw = np.zeros(nx)
        self.estimate = np.zeros(nx)
        self.set_alpha(alpha)
        self.set_bound(bound)
        self.resets = 0
        self.reset_reason = ''

    def set_bound(self, bound) -> None:
        """Largest |one-step estimate| per state (None: unbounded)."""
        if bound is None:
            self.bound = None
            self._bound = np.zeros(0)
            return
        b = np.broadcast_to(np.asarray(bound, dtype=float), (self.A.shape[0],)).copy()
        if not np.all(b > 0.0):
            raise ValueError(f'TDE bound must be positive, got {bound!r}')
        self.bound = b
        assign_in_place(self, '_bound', b)

    def set_alpha(self, alpha) -> None:
        """
        Filter gain in (0, 1] per sample, one for all states or one per state.

        1 is the paper's raw estimate.
        """
        a = np.broadcast_to(np.asarray(alpha, dtype=float), (self.A.shape[0],)).copy()
        if not np.all((a > 0.0) & (a <= 1.0)):
            raise ValueError(f'TDE filter alpha must be in (0, 1], got {alpha!r}')
        assign_in_place(self, 'alpha', a)

    def reset(self) -> None:
        self.has[:] = False
        self.raw[:] = 0.0
        self.estimate[:] = 0.0

    @property
    def x_prev(self) -> np.ndarray | None:
        """Return the previous measured state (None: not given since a reset)."""
        return self.xu[:self.A.shape[0]] if self.has[0] else None

    @property
    def u_prev(self) -> np.ndarray | None:
        """Return the input applied since it (None: not given)."""
        return self.xu[self.A.shape[0]:] if self.has[1] else None

    def update(self, x: np.ndarray) -> np.ndarray:
        """
        Feed the measured state ``x_k``; returns the filtered estimate held over the horizon.

        The input of the previous sample must have been given with :meth:`applied`; without a
        previous (state, input) pair the estimate is kept as it is. The raw estimate is
        ``d_{k-1} = x_k - A_d x_{k-1} - B_d u_{k-1}``, one product with ``[A_d B_d]``. The
        estimate is one array, updated in place.
        """
        x = np.ascontiguousarray(x, dtype=float)
        if tde_step(self.AB, self.xu, self.has, x, self.alpha, self._bound, self.one_step,
                    self.raw, self.estimate) == BEYOND_BOUND:
            self.beyond_bound()
        return self.estimate

    def beyond_bound(self) -> None:
        """Count a reset :func:`tde_step` made for its one-step estimate and say why."""
        self.resets += 1
        self.reset_reason = (
            f'TDE one-step estimate {np.array2string(self.one_step, precision=4)} is '
            f'beyond what the physics allows '
            f'({np.array2string(self.bound, precision=4)}): estimator reset'
        )

    def applied(self, u: np.ndarray) -> None:
        """Record the input ``u_k`` that is held until the next sample."""
        u = np.asarray(u, dtype=float)
        record_input(self.xu, self.has, float(u[0]), float(u[1]))

    def invalidate(self) -> None:
        """Forget the last (state, input) pair (a sample could not be used); keep the estimate."""
        self.has[:] = False


@compiled('void(float64[::1], boolean[::1], float64, float64)')
def record_input(xu, has, u1, u2):
    """Record the two powers [W] held until the next sample into ``xu``'s input half."""
    xu[xu.shape[0] - 2], xu[xu.shape[0] - 1] = u1, u2
    has[1] = True
