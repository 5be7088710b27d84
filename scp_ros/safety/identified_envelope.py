"""
Envelope of one bundle's true rise from the identified steady gain, per model of the box.

Once :class:`~scp_ros.plausibility.GainIdentifier` has pinned a bundle's steady gain, every rig
of the tolerance box that is still possible is described by a handful of *vertex models*
``tau x' = K_true P - x (1 + b x)``, ``x = dT + a`` the rise above the true room (``dT`` above
``safety.T_amb``, ``a`` the ambient error, ``|a| <= T_amb_tolerance``), with

* ``K`` an end of the identified interval for ``b = 0`` or ``b = beta`` (upper ends for the
  highest rise, lower ends for the lowest),
* ``K_true = K + a (1 + b (2 dT + a)) / P_m``: the identification absorbed the ambient error at
  the spans' mean power ``P_m`` (either end of their range),
* ``tau`` at both ends of the box and between them.

Each vertex is stepped with its own *consistent* parameters, from every anchor (a past reading),
so the output of the thermal cap, which alternates between zero and full power from one sample
to the next, costs nothing: the interval arithmetic per sample of
:class:`~scp_ros.plausibility.ThermalBox` takes the fastest heating on the on-samples and the
slowest cooling on the off-samples and drifts away from every real rig. The highest and lowest
vertex (and the same through a sensor lag up to ``lag_max``) bound the reading.

Two uses:

* **envelope check**: a reading outside ``[lowest, highest]`` widened by the noise on two
  consecutive samples is a fault (a reading that lags, drifts down or is held still while the
  power let through says the bundle must move);
* **ceiling** (:meth:`IdentifiedEnvelope.power_ceiling`): the largest power for the next sample
  after which the highest vertex from every anchor younger than ``ceiling_window`` stays at or
  below a limit. An anchor older than a fault's onset keeps the true bundle below the limit
  while the envelope check collects its evidence, whatever the reading does meanwhile.

Vectorised over anchors x vertices with numpy; temperatures degC (rises), powers model W, s.
"""
from __future__ import annotations

import math

import numpy as np

TAU_POINTS = 3   # time constants per model: both ends of the box and the geometric mean


class IdentifiedEnvelope:
    """
    Bounds of one bundle's true rise from every anchor, per vertex of the identified model.

    ``cfg`` is the monitor's :class:`~scp_ros.plausibility.MonitorConfig`, ``box`` its
    :class:`~scp_ros.plausibility.ThermalBox`; ``anchors`` is how many anchors are kept.
    """

    def __init__(self, cfg, box, anchors: int):
        self.Ts = cfg.Ts
        self.n_anchor = cfg.noise_k * cfg.noise / 2.0     # the anchor is a mean of 4 readings
        # the ceiling starts from two sigmas of that mean and the nominal lag, as the bound of
        # the cap does: being wrong costs a fraction of a degC for a sample, not a false trip
        self.n_ceiling = cfg.noise
        self.ceiling_lag = cfg.sensor_lag + 1.5 * cfg.Ts
        self.alpha = 1.0 - math.exp(-cfg.Ts / cfg.lag_max) if cfg.lag_max > 0.0 else 1.0
        self.lag = cfg.lag_max
        self.size = anchors
        tol = cfg.T_amb_tolerance
        taus = np.geomspace(box.tau_lo, box.tau_hi, TAU_POINTS)
        # vertex layout: (b end) x (ambient sign) x (P_m end) x tau
        grid = np.array([(e, a, m, tau) for e in (0, 1) for a in (-tol, tol) for m in (0, 1)
                         for tau in taus])
        self.end = grid[:, 0].astype(int)
        self.b = np.where(self.end == 1, box.beta, 0.0)
        self.a = grid[:, 1]
        self.m_end = grid[:, 2].astype(int)
        self.tau = grid[:, 3]
        self.gain: tuple[float, ...] | None = None
        self.reset()

    def reset(self) -> None:
        """Forget every anchor."""
        n, m = self.size, len(self.tau)
        self.t0 = np.full(n, -math.inf)
        self.hi = np.zeros((n, m))
        self.top = np.zeros((n, m))       # the ceiling's highest rise
        self.lo = np.zeros((n, m))
        self.yhi = np.zeros((n, m))
        self.ylo = np.zeros((n, m))
        self.used = np.zeros(n, dtype=bool)
        self.next = 0
        self.gain = None

    def set_gain(self, gain: tuple[float, ...] | None) -> None:
        """Take the identified gain (None: forget the anchors, there is nothing to bound)."""
        if gain is None:
            if self.gain is not None:
                self.reset()
            return
        self.gain = gain
        self.K_hi = np.where(self.end == 1, gain[3], gain[1])
        self.K_lo = np.where(self.end == 1, gain[2], gain[0])
        self.P_m = np.maximum(np.where(self.m_end == 1, gain[5], gain[4]), 1e-6)

    def _rate(self, K: np.ndarray, x: np.ndarray, P: float) -> np.ndarray:
        """Return ``dT'`` per vertex at rise ``x`` (above ``safety.T_amb``) under power ``P``."""
        a, b = self.a, self.b
        xa = x + a
        K_true = np.maximum(K + a * (1.0 + b * (2.0 * x + a)) / self.P_m, 0.0)
        return (K_true * P - xa * (1.0 + b * xa)) / self.tau

    def anchor(self, t: float, dT: float, P: float, shift: float) -> None:
        """
        Start an anchor at ``t`` [s] from the mean rise ``dT`` [degC] read under power ``P``.

        The true rise is ahead of the reading by up to the slowest lag times its rate; ``shift``
        [degC] allows the power's timing (one sample) at the upper end.
        """
        if self.gain is None:
            return
        k = self.next
        self.next = (k + 1) % self.size
        hi = np.full(len(self.tau), dT + self.n_anchor)
        lo = np.full(len(self.tau), dT - self.n_anchor)
        self.hi[k] = hi + self.lag * np.maximum(self._rate(self.K_hi, hi, P), 0.0) + shift
        top = np.full(len(self.tau), dT + self.n_ceiling)
        self.top[k] = top + self.ceiling_lag * np.maximum(self._rate(self.K_hi, top, P), 0.0)
        self.lo[k] = lo + self.lag * np.minimum(self._rate(self.K_lo, lo, P), 0.0)
        self.yhi[k] = hi
        self.ylo[k] = lo
        self.t0[k] = t
        self.used[k] = True

    def step(self, P_lo: float, P_hi: float) -> tuple[float, float, float] | None:
        """
        Advance every anchor by one sample under a power in ``[P_lo, P_hi]`` [model W].

        Return the lowest and highest reading (rise) a healthy sensor can show now and the time
        of the anchor that gives the lower one, or None without anchors.
        """
        if self.gain is None or not self.used.any():
            return None
        Ts, al = self.Ts, self.alpha
        self.hi += Ts * self._rate(self.K_hi, self.hi, P_hi)
        self.top += Ts * self._rate(self.K_hi, self.top, P_hi)
        self.lo += Ts * self._rate(self.K_lo, self.lo, P_lo)
        self.yhi += al * (self.hi - self.yhi)
        self.ylo += al * (self.lo - self.ylo)
        u = self.used
        low = np.minimum(self.lo[u], self.ylo[u]).min(axis=1)
        high = np.maximum(self.hi[u], self.yhi[u]).max(axis=1)
        j = int(np.argmax(low))
        return float(low[j]), float(high.min()), float(self.t0[u][j])

    def power_ceiling(self, t: float, window: float, dT_limit: float) -> float:
        """
        Return the largest power [model W] for the next sample under the ceiling (inf: none).

        After it, the highest vertex of every anchor younger than ``window`` s stays at or below
        ``dT_limit`` [degC above ``safety.T_amb``]; none of them is trusted more than another.
        """
        if self.gain is None:
            return math.inf
        young = self.used & (t - self.t0 <= window)
        if not young.any():
            return math.inf
        x = self.top[young]
        a, b = self.a, self.b
        xa = x + a
        K_true = np.maximum(self.K_hi + a * (1.0 + b * (2.0 * x + a)) / self.P_m, 1e-9)
        # x + Ts (K_true P - xa (1 + b xa)) / tau <= limit
        room = (dT_limit - x) * self.tau / self.Ts + xa * (1.0 + b * xa)
        return max(0.0, float((room / K_true).min()))
