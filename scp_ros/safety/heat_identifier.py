"""
Online identification of one bundle's heating coefficient from its first seconds (no ROS).

A bundle obeys ``dT' = h P - x (1 + b x) / tau`` with ``h = g / C_th`` [degC/J of model
energy], ``x = dT + a`` its rise above the true room. Over a span of one to two seconds,
``dT_1 - dT_0 = h E - integral / tau`` with ``tau`` anywhere in the box: near ambient the loss
is small next to the heating, so the first seconds of heating from cold narrow ``h``, where the
box allows 0.69-1.56 x the model's (a hot-corner rig: 1.12-1.56 x after two seconds; the lower
end is what an ambient error allows: a bundle below a warmer room heats faster). The envelope of
the box then only takes the rigs with that ``h``: a reading that starts to lag while a fast
bundle heats from cold can no longer pass for a slow bundle.
"""
from __future__ import annotations

import numpy as np

from .energy_ledger import EnergyLedger, intersect_in_turn, span

HEAT_STEP = 0.2       # s between checkpoints
HEAT_END = 8          # readings averaged at each end
HEAT_MIN = 1.0        # s, shortest span
HEAT_MAX = 2.0        # s, longest span


class HeatIdentifier:
    """
    Identify one bundle's heating coefficient ``h`` online; ``heat = (h_lo, h_hi)`` [degC/J].

    It starts as the box's range and is the intersection of every span's interval since the
    last reset (a span that would leave nothing is not taken: the envelope decides).
    """

    def __init__(self, cfg, box):
        self.cfg, self.box = cfg, box
        step = max(1, int(round(HEAT_STEP / cfg.Ts)))
        self.ages = (HEAT_MIN / cfg.Ts, HEAT_MAX / cfg.Ts)
        self.ledger = EnergyLedger(cfg, step, HEAT_END, int(HEAT_MAX / HEAT_STEP) + 1)
        tol = cfg.T_amb_tolerance
        # the corners of ambient error and convection: the loss integral lies between them
        self.a = np.array([-tol, -tol, tol, tol])
        self.b = np.array([0.0, box.beta, 0.0, box.beta])
        self.reset()

    def reset(self) -> None:
        """Forget everything (a restart or reset of the monitor)."""
        self.heat = (self.box.g_lo / self.box.C_hi, self.box.g_hi / self.box.C_lo)
        self.ledger.restart()

    def add(self, dT: float, P_hi: float, P_mean: float | None) -> None:
        """Take one trusted sample (as :meth:`EnergyLedger.add`; None: not known, start anew)."""
        point = self.ledger.take(dT, P_hi, P_mean)
        if point is None:
            return
        old = self.ledger.points
        age = point[0] - old[:, 0]
        self._narrow(old[(self.ages[0] <= age) & (age <= self.ages[1])], point)
        self.ledger.keep_point(point)

    def _narrow(self, p0: np.ndarray, p1: tuple) -> None:
        """Narrow ``heat`` by the spans from each checkpoint (row) of ``p0`` to ``p1``, in turn."""
        d, _, L, L_slack, E_lo, E_hi, d_lag = span(self.cfg, self.ledger, self.a, self.b, p0, p1)
        ok = E_lo > 0.0
        if not ok.any():
            return
        d, L, L_slack, E_lo, E_hi, d_lag = (x[ok] for x in (d, L, L_slack, E_lo, E_hi, d_lag))
        tl, th = self.box.tau_lo, self.box.tau_hi
        L_lo, L_hi = L.min(axis=1) - L_slack, L.max(axis=1) + L_slack
        N_lo = d - d_lag + np.minimum(L_lo / tl, L_lo / th)
        N_hi = d + d_lag + np.maximum(L_hi / tl, L_hi / th)
        h_lo = np.where(N_lo > 0.0, N_lo / E_hi, N_lo / E_lo)
        h_hi = np.where(N_hi > 0.0, N_hi / E_lo, N_hi / E_hi)
        lo, hi = intersect_in_turn(np.array(self.heat[:1]), np.array(self.heat[1:]),
                                   h_lo[:, None], h_hi[:, None])
        self.heat = (float(lo[0]), float(hi[0]))
