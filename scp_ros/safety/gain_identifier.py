"""
Online identification of one bundle's steady gain from its own held history (no ROS).

The bundle obeys ``tau x' = K P - x (1 + b x)`` with ``x = dT + a`` its rise above the true
room (``dT`` above ``safety.T_amb``, ``a`` the ambient error, ``|a| <= T_amb_tolerance``),
``tau = C_th / lambda`` anywhere in the box, ``b`` in ``[0, convection_beta]`` and ``K`` the
steady gain [degC per model W]. Between two checkpoints the energy balance is
``tau (dT_1 - dT_0) = K E - integral of x (1 + b x) dt``: what happens between them does not
matter, only their ends. A rig held at a temperature for a while gives ``K`` to a few %, a
heating transient nothing (its interval is too wide to be used).

The ambient error and the convection are not known, so ``K`` is identified for each of a few
values of both (:data:`AMBIENT_POINTS` x the two ends of ``b``): spans at different mean powers
disagree about ``K`` unless ``a`` is right, so the intersection over spans also rules ambient
errors out.
"""
from __future__ import annotations

import numpy as np

from .energy_ledger import EnergyLedger, intersect_in_turn, keep_last, span

IDENT_STEP = 1.0      # s between the checkpoints
IDENT_MIN = 5.0       # s, shortest span compared
IDENT_SPAN = 60.0     # s, longest span compared
IDENT_END = 15        # readings averaged at each end of a span
IDENT_WIDTH = 1.25    # a span is used when its gain interval is at most this wide (hi / lo)
AMBIENT_POINTS = 5    # ambient errors identified, evenly over +-T_amb_tolerance
TAU_MIN_RISE = 3.0    # degC: a span with a rise (or fall) this large also tells tau

# the ufuncs' reductions called directly (ndarray.min and max add a wrapper)
_MIN, _MAX = np.minimum.reduce, np.maximum.reduce


class GainIdentifier:
    """
    Identify one bundle's steady gain ``K = g / lambda`` [degC per model W] online.

    Checkpoints every ``IDENT_STEP`` s, spans between them from ``IDENT_MIN`` to ``IDENT_SPAN``
    s. ``E`` is the time integral of the layer's own output, known up to one sample at each end
    (the ``(P_lo, P_hi)`` interval of every sample would be far too wide at the thermal cap,
    whose output changes every sample). The ends are means of ``IDENT_END`` readings, allowed
    ``noise_k`` sigmas and the sensor lag (``lag_max`` times the rate seen at each end).

    ``gain`` is None or an array ``(len(a), 2)``: the ``(K_lo, K_hi)`` interval for each vertex
    ``(a[j], b[j])`` intersected over every usable span ending in the last ``IDENT_SPAN`` s
    (``K_lo > K_hi``: that ambient error and convection are ruled out). An intersection that
    leaves no vertex with both a gain and a time constant keeps the gain identified before it,
    and sets ``refuted``: no rig of the box fits the energy balance of the trusted history (a
    reading held still while the energy let through must have moved the bundle), which the
    monitor takes as a sensor fault.

    Once ``K`` is known, a span whose ends differ by ``TAU_MIN_RISE`` or more (a heating or
    cooling transient) tells each vertex's time constant, ``tau = (K E - integral) / (dT_1 -
    dT_0)``: ``tau[j] = (tau_lo, tau_hi)`` is the box's range intersected with every such span
    since the last reset (empty: that vertex is ruled out too).
    """

    def __init__(self, cfg, box):
        self.cfg, self.box = cfg, box
        self.min_age = IDENT_MIN / cfg.Ts
        self.keep = max(1, int(round(IDENT_SPAN / IDENT_STEP)))
        self.ledger = EnergyLedger(cfg, max(1, int(round(IDENT_STEP / cfg.Ts))), IDENT_END,
                                   self.keep)
        ambient = np.linspace(-cfg.T_amb_tolerance, cfg.T_amb_tolerance, AMBIENT_POINTS)
        self.a = np.repeat(ambient, 2)
        self.b = np.tile([0.0, box.beta], AMBIENT_POINTS)
        self._results = np.empty((self.keep, len(self.a), 2))   # (checkpoint, vertex, lo/hi)
        self.reset()

    def reset(self) -> None:
        """Forget everything (a restart or reset of the monitor)."""
        self.gain: np.ndarray | None = None
        self.count = 0       # checkpoints' intervals kept in _results, oldest first
        self.tau = np.tile([self.box.tau_lo, self.box.tau_hi], (len(self.a), 1))
        self.version = 0     # counts the changes of gain and tau
        self.refuted = False
        self.ledger.restart()

    def add(self, dT: float, P_hi: float, P_mean: float | None) -> None:
        """
        Take one trusted sample.

        ``dT`` [degC] is the rise read after the layer's output averaged ``P_mean`` [model W]
        (at most ``P_hi``) since the previous reading; None (not known: a stall, the device held
        off) starts the checkpoints anew, the results are kept.
        """
        point = self.ledger.take(dT, P_hi, P_mean)
        if point is None:
            return
        self.version += 1
        old = self.ledger.points
        old = old[point[0] - old[:, 0] >= self.min_age]
        d, slack, L, L_slack, E_lo, E_hi, _ = span(self.cfg, self.ledger, self.a, self.b, old,
                                                   point)
        found = self._intervals(d, slack, L, L_slack, E_lo, E_hi)
        if self.gain is not None:
            self._time_constant(d, slack, L, L_slack, E_lo, E_hi)
        self.ledger.keep_point(point)
        if found is not None:
            self._take(found)

    def _take(self, found: np.ndarray) -> None:
        """
        Add a checkpoint's intervals to the last ``keep`` and intersect them into ``gain``.

        The intersection is taken only where a vertex keeps both a gain and a time constant
        (a result leaving the window can bring back a vertex whose ``tau`` a transient ruled
        out meanwhile); otherwise the gain identified before stays and ``refuted`` is set.
        """
        self.count = keep_last(self._results, self.count, found)
        kept = self._results[:self.count]
        g = _meet(kept[:, :, 0], kept[:, :, 1])
        if ((g[:, 0] <= g[:, 1]) & (self.tau[:, 0] <= self.tau[:, 1])).any():
            self.gain = g
        else:
            self.refuted = True

    def _intervals(self, d, slack, L, L_slack, E_lo, E_hi) -> np.ndarray | None:
        """
        Return the ``(K_lo, K_hi)`` of every vertex, intersected over the usable spans (rows).

        None: no span is used (a span's interval is used when all its vertices' are narrow).
        """
        ok = E_lo > 0.0
        d, slack, L, L_slack, E_lo, E_hi = (x[ok] for x in (d, slack, L, L_slack, E_lo, E_hi))
        tl, th = self.box.tau_lo, self.box.tau_hi
        lo = L - L_slack[:, None] + np.minimum(tl * (d - slack), th * (d - slack))[:, None]
        hi = L + L_slack[:, None] + np.maximum(tl * (d + slack), th * (d + slack))[:, None]
        E_lo, E_hi = E_lo[:, None], E_hi[:, None]
        used = ~((lo <= 0.0) | (hi / E_lo > IDENT_WIDTH * lo / E_hi)).any(axis=1)
        if not used.any():
            return None
        return _meet((lo / E_hi)[used], (hi / E_lo)[used])

    def _time_constant(self, d, slack, L, L_slack, E_lo, E_hi) -> None:
        """
        Narrow each vertex's ``tau`` by the spans (rows) with a large change (a transient).

        A span after which no vertex would be left is not taken (the envelope decides).
        """
        ok = (abs(d) >= TAU_MIN_RISE) & (abs(d) > slack) & (E_lo >= 0.0)
        if not ok.any():
            return
        d, slack, L, L_slack, E_lo, E_hi = (x[ok] for x in (d, slack, L, L_slack, E_lo, E_hi))
        K_lo, K_hi = self.gain[:, 0], self.gain[:, 1]
        # tau (dT_1 - dT_0) = K E - L, every term known within its allowance
        N_lo = K_lo * E_lo[:, None] - L - L_slack[:, None]
        N_hi = K_hi * E_hi[:, None] - L + L_slack[:, None]
        d_lo, d_hi = (d - slack)[:, None], (d + slack)[:, None]
        r = (N_lo / d_lo, N_lo / d_hi, N_hi / d_lo, N_hi / d_hi)
        lowest = np.minimum(np.minimum(r[0], r[1]), np.minimum(r[2], r[3]))
        highest = np.maximum(np.maximum(r[0], r[1]), np.maximum(r[2], r[3]))
        self.tau[:, 0], self.tau[:, 1] = intersect_in_turn(
            self.tau[:, 0], self.tau[:, 1], lowest, highest, K_lo <= K_hi)


def _meet(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Intersect gain intervals ``(interval, vertex)`` vertex by vertex (empty: lo > hi)."""
    return np.stack((_MAX(lo, 0), _MIN(hi, 0)), axis=1)
