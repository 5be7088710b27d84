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

from .energy_ledger import EnergyLedger, span_rows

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
        self.a = (-tol, -tol, tol, tol)
        self.b = (0.0, box.beta, 0.0, box.beta)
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
        t_min, t_max = self.ages
        self._narrow([q for q in self.ledger.points.tolist()
                      if t_min <= point[0] - q[0] <= t_max], point)
        self.ledger.keep_point(point)

    def _narrow(self, p0: list, p1: tuple) -> None:
        """
        Narrow ``heat`` by the spans from each checkpoint of ``p0`` to ``p1``, in turn.

        As :func:`~scp_ros.safety.energy_ledger.intersect_in_turn` (a span that would leave
        nothing is not taken), in plain floats: a handful of spans of four vertices each.
        """
        lo, hi = self.heat
        tl, th = self.box.tau_lo, self.box.tau_hi
        for d, _, L, L_slack, E_lo, E_hi, d_lag in span_rows(self.cfg, self.ledger, self.a,
                                                             self.b, p0, p1):
            if not E_lo > 0.0:
                continue
            L_lo, L_hi = min(L) - L_slack, max(L) + L_slack
            N_lo = d - d_lag + min(L_lo / tl, L_lo / th)
            N_hi = d + d_lag + max(L_hi / tl, L_hi / th)
            h_lo = N_lo / E_hi if N_lo > 0.0 else N_lo / E_lo
            h_hi = N_hi / E_lo if N_hi > 0.0 else N_hi / E_hi
            new_lo, new_hi = max(lo, h_lo), min(hi, h_hi)
            if h_lo <= h_hi and new_lo <= new_hi:    # (False for a NaN, as in numpy)
                lo, hi = new_lo, new_hi
        self.heat = (lo, hi)
