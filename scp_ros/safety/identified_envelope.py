"""
Envelope of one bundle's true rise from the identified steady gain, per model of the box.

Once :class:`~scp_ros.safety.gain_identifier.GainIdentifier` has pinned a bundle's steady gain,
every rig of the tolerance box that is still possible is described by a handful of *vertex
models* ``tau x' = K P - x (1 + b x)``, ``x = dT + a`` the rise above the true room (``dT``
above ``safety.T_amb``), with

* ``(a, b)`` a vertex of the identification (an ambient error and a convection it has not ruled
  out) and ``K`` an end of its interval (upper ends for the highest rise, lower ends for the
  lowest),
* ``tau`` at both ends of that vertex's identified range (the box's until a transient narrows
  it) and between them.

Each vertex is stepped with its own *consistent* parameters, from every anchor (a past reading),
so the output of the thermal cap, which alternates between zero and full power from one sample
to the next, costs nothing: the interval arithmetic per sample of
:class:`~scp_ros.safety.thermal_box.ThermalBox` takes the fastest heating on the on-samples and
the slowest cooling on the off-samples and drifts away from every real rig. The highest and
lowest vertex (and the same through a sensor lag up to ``lag_max``) bound the reading.

Two uses:

* **envelope check**: a reading outside ``[lowest, highest]`` widened by the noise on two
  consecutive samples is a fault (a reading that lags, drifts down or is held still while the
  power let through says the bundle must move);
* **ceiling** (:meth:`IdentifiedEnvelope.power_ceiling`): the largest power for the next sample
  after which the highest vertex from every anchor younger than ``ceiling_window`` stays at or
  below a limit. An anchor older than a fault's onset keeps the true bundle below the limit
  while the envelope check collects its evidence, whatever the reading does meanwhile.

The per-sample work runs over bounds x anchors x vertices (the highest rise, the lowest and the
ceiling's highest, ``(3, anchor, vertex)``) in one compiled pass each (:func:`step_bounds`,
:func:`ceiling_power`); temperatures degC (rises), powers model W, s.
"""
from __future__ import annotations

import math

import numpy as np

from ..compiled import compiled

TAU_POINTS = 3   # time constants per model: both ends of the box and the geometric mean

# the ufunc's reduction called directly: ndarray.max adds a wrapper of ~2 us per call
_MAX = np.maximum.reduce


class IdentifiedEnvelope:
    """
    Bounds of one bundle's true rise from every anchor, per vertex of the identified model.

    ``cfg`` is the monitor's :class:`~scp_ros.safety.monitor_config.MonitorConfig`, ``box`` its
    :class:`~scp_ros.safety.thermal_box.ThermalBox`, ``anchors`` how many anchors are kept and
    ``a``, ``b`` the ambient errors [degC] and convections [1/degC] of the identification's
    vertices (:class:`~scp_ros.safety.gain_identifier.GainIdentifier`).
    """

    def __init__(self, cfg, box, anchors: int, a: np.ndarray, b: np.ndarray):
        self.Ts = cfg.Ts
        self.n_anchor = cfg.noise_k * cfg.noise / 2.0     # the anchor is a mean of 4 readings
        # the ceiling starts from the same noise allowance and the nominal lag (a lag up to
        # lag_max would hold every heating transient back; it shows in the envelope check)
        self.n_ceiling = self.n_anchor
        self.ceiling_lag = cfg.sensor_lag + 1.5 * cfg.Ts
        self.alpha = 1.0 - math.exp(-cfg.Ts / cfg.lag_max) if cfg.lag_max > 0.0 else 1.0
        self.lag = cfg.lag_max
        self.size = anchors
        # per bound (highest, lowest, the ceiling's highest) and vertex, as the passes read them
        self.a, self.b = (np.tile(np.repeat(c, TAU_POINTS), (3, 1)) for c in (a, b))
        self.tau = np.tile(np.geomspace(box.tau_lo, box.tau_hi, TAU_POINTS), len(a))
        # where each vertex's time constants lie between its range's ends (0: the lower end)
        self._f = np.tile(np.linspace(0.0, 1.0, TAU_POINTS), len(a))
        self.gain: np.ndarray | None = None
        self.reset()

    def reset(self) -> None:
        """Forget every anchor and the gain."""
        n, m = self.size, len(self.tau)
        self.t0 = np.full(n, -math.inf)
        # the true rise's highest and lowest bound and the ceiling's highest rise, then the
        # lagged reading's highest and lowest bound
        self.x = np.zeros((3, n, m))
        self.hi, self.lo, self.top = self.x
        self.y = np.zeros((2, n, m))
        self.yhi, self.ylo = self.y
        self.used = np.zeros(n, dtype=bool)
        self.count = 0     # slots used: they fill in turn from 0
        self.next = 0
        self.gain = None

    def set_gain(self, gain: np.ndarray | None, tau: np.ndarray) -> None:
        """
        Take the identification: ``gain[j] = (K_lo, K_hi)``, ``tau[j] = (tau_lo, tau_hi)`` [s].

        An empty interval rules vertex ``j`` out; one vertex at least must be left
        (ValueError). A gain of None forgets the anchors.
        """
        if gain is None:
            if self.gain is not None:
                self.reset()
            return
        self.gain = gain
        self.K_lo = np.repeat(gain[:, 0], TAU_POINTS)
        self.K_hi = np.repeat(gain[:, 1], TAU_POINTS)
        t_lo, t_hi = np.repeat(tau[:, 0], TAU_POINTS), np.repeat(tau[:, 1], TAU_POINTS)
        live = (self.K_lo <= self.K_hi) & (t_lo <= t_hi)
        if not live.any():
            raise ValueError('identified envelope: the identification leaves no vertex with '
                             'both a gain and a time constant (it must keep one)')
        # geometric steps between the ends (both ends included)
        self.tau = np.where(live, t_lo * (np.maximum(t_hi, t_lo) / t_lo) ** self._f, self.tau)
        self.live = live
        self.K = np.stack((self.K_hi, self.K_lo, self.K_hi))   # per bound of x and vertex
        # the compiled passes' per-vertex constants: Ts / tau (multiplied, not divided), the
        # ceiling's 1 / K (K at least 1e-9) and tau / Ts
        self._Ts_tau = self.Ts / self.tau
        self._inv_K_ceiling = 1.0 / np.maximum(self.K_hi, 1e-9)
        self._tau_Ts = self.tau / self.Ts
        # the identified rate's live vertices
        self._rate_hi_live = (self.K_hi[live], self.a[0, live], self.b[0, live],
                              self.tau[live])

    def gain_range(self) -> tuple[float, float]:
        """Return the lowest and highest steady gain [degC/W] not ruled out (for evidence)."""
        return float(self.K_lo[self.live].min()), float(self.K_hi[self.live].max())

    def _rate(self, K: np.ndarray, dT: np.ndarray, P) -> np.ndarray:
        """Return ``dT'`` per bound and vertex at rise ``dT`` [degC above ``safety.T_amb``]."""
        x = dT + self.a
        return (K * P - x * (1.0 + self.b * x)) / self.tau

    def anchor(self, t: float, dT: float, P_hi: float, P_lo: float, shift: float) -> None:
        """
        Start an anchor at ``t`` [s] from the mean rise ``dT`` [degC].

        The true rise is ahead of the reading by up to the slowest lag times its rate, at most
        the rate under ``P_hi`` and at least under ``P_lo`` [model W] (the extremes of the last
        samples); ``shift`` [degC] allows the power's timing (one sample) at the upper end.
        """
        if self.gain is None:
            return
        k = self.next
        self.next = (k + 1) % self.size
        self.count = min(self.count + 1, self.size)
        start = np.repeat([[dT + self.n_anchor], [dT - self.n_anchor], [dT + self.n_ceiling]],
                          len(self.tau), axis=1)
        hi, lo, top = start
        rate = self._rate(self.K, start, np.array([[P_hi], [P_lo], [P_hi]]))
        self.hi[k] = hi + self.lag * np.maximum(rate[0], 0.0) + shift
        self.top[k] = top + self.ceiling_lag * np.maximum(rate[2], 0.0)
        self.lo[k] = lo + self.lag * np.minimum(rate[1], 0.0)
        self.yhi[k] = hi
        self.ylo[k] = lo
        self.t0[k] = t
        self.used[k] = True

    def step(self, P_lo: float, P_hi: float) -> tuple[float, float, float] | None:
        """
        Advance every anchor by one sample under a power in ``[P_lo, P_hi]`` [model W].

        Return the lowest and highest reading (rise) a healthy sensor can show now and the time
        of the anchor that gives the lower one, or None without anchors (:func:`step_bounds`).
        """
        if self.gain is None or not self.count:
            return None
        return step_bounds(self.x, self.y, self.a, self.b, self.K, self._Ts_tau, self.live,
                           self.used, self.t0, P_lo, P_hi, self.alpha)

    def power_ceiling(self, t: float, window: float, dT_limit: float) -> float:
        """
        Return the largest power [model W] for the next sample under the ceiling (inf: none).

        After it, the highest vertex of every anchor younger than ``window`` s stays at or below
        ``dT_limit`` [degC above ``safety.T_amb``]; none of them is trusted more than another
        (``window`` 0: off; :func:`ceiling_power`).
        """
        if self.gain is None or window <= 0.0:
            return math.inf
        return ceiling_power(self.top, self.a[2], self.b[2], self._inv_K_ceiling, self._tau_Ts,
                             self.live, self.t0, t, window, dT_limit)

    def rate_hi(self, P: float, dT: float) -> float | None:
        """
        Return the highest ``dT'`` [degC/s] of the identified rigs at rise ``dT`` under ``P``.

        ``dT`` above ``safety.T_amb``, ``P`` model W; None while the gain is not identified
        (then only the box holds).
        """
        if self.gain is None:
            return None
        K, a, b, tau = self._rate_hi_live
        x = dT + a
        return float(_MAX((K * P - x * (1.0 + b * x)) / tau))


@compiled('float64(float64, float64)')
def _low(a, b):
    """Return the smaller of ``a``, ``b``, nan if either is (as numpy's minimum)."""
    return a if a != a or a < b else b


@compiled('UniTuple(float64, 3)(float64[:, :, ::1], float64[:, :, ::1], float64[:, ::1], '
          'float64[:, ::1], float64[:, ::1], float64[::1], boolean[::1], boolean[::1], '
          'float64[::1], float64, float64, float64)')
def step_bounds(x, y, a, b, K, Ts_tau, live, used, t0, P_lo, P_hi, alpha):
    """
    Step every bound of every anchor one sample; the reading's bounds now and the lower's anchor.

    ``x += (K P - xa (1 + b xa)) Ts / tau``, ``xa = x + a`` (``P_hi`` for the highest rise and
    the ceiling's, ``P_lo`` for the lowest; ``a``, ``b``, ``K`` per bound and vertex, ``Ts_tau``
    per vertex), the lagged readings ``y += alpha (x - y)``. Returns
    the largest over used anchors of the lowest reading over live vertices, the smallest of the
    highest, and the time ``t0`` of the anchor of the former (-inf / inf for an unused slot).
    """
    n, m = x.shape[1], x.shape[2]
    for row in range(3):
        P = P_lo if row == 1 else P_hi
        for k in range(n):
            for v in range(m):
                xa = x[row, k, v] + a[row, v]
                loss = (b[row, v] * xa + 1.0) * xa
                x[row, k, v] += (K[row, v] * P - loss) * Ts_tau[v]
    best_low, best_k, high_min = -math.inf, -1, math.inf
    for k in range(n):
        # branch-free over the vertices (so it vectorises); a nan among the live ones is counted
        # and makes both bounds nan, as numpy's minimum and maximum would
        low, high, nans = math.inf, -math.inf, 0
        for v in range(m):
            x0, x1 = x[0, k, v], x[1, k, v]
            y0 = y[0, k, v] + (x0 - y[0, k, v]) * alpha
            y1 = y[1, k, v] + (x1 - y[1, k, v]) * alpha
            y[0, k, v], y[1, k, v] = y0, y1
            lo_v = x1 if x1 < y1 else y1
            hi_v = x0 if x0 > y0 else y0
            lo_v = lo_v if live[v] else math.inf
            hi_v = hi_v if live[v] else -math.inf
            low = lo_v if lo_v < low else low
            high = hi_v if hi_v > high else high
            nans += live[v] * ((x0 != x0) + (x1 != x1) + (y0 != y0) + (y1 != y1))
        if nans:
            low, high = math.nan, math.nan
        if not used[k]:
            low, high = -math.inf, math.inf
        if best_k < 0 or low > best_low or (low != low and best_low == best_low):
            best_low, best_k = low, k
        high_min = _low(high_min, high)
    return best_low, high_min, t0[best_k]


@compiled('float64(float64[:, ::1], float64[::1], float64[::1], float64[::1], float64[::1], '
          'boolean[::1], float64[::1], float64, float64, float64)')
def ceiling_power(top, a, b, inv_K, tau_Ts, live, t0, t, window, dT_limit):
    """
    Return the largest power after which each live vertex of each young anchor stays in the limit.

    That is ``min (((dT_limit - x) tau / Ts + xa (1 + b xa)) / K)`` over the ceiling's rises
    ``top`` [degC], at least 0 (inf: no anchor younger than ``window`` s).
    """
    best, young, nans = math.inf, False, 0
    for k in range(top.shape[0]):
        if not t - t0[k] <= window:     # an unused slot starts at -inf: never young
            continue
        young = True
        for v in range(top.shape[1]):    # branch-free, so it vectorises
            xa = top[k, v] + a[v]
            room = (dT_limit - top[k, v]) * tau_Ts[v] + (b[v] * xa + 1.0) * xa
            power = room * inv_K[v] if live[v] else math.inf
            best = power if power < best else best
            nans += power != power
    if not young:
        return math.inf
    if nans or not best > 0.0:   # nan: 0, as Python's max(0.0, nan)
        return 0.0
    return best
