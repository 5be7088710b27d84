"""
Checkpoints of one bundle's energy balance, for the online identifications (no ROS).

Per trusted sample the ledger integrates the model energy the layer let through (``E``) and
the integrals of the rise and its square (``L0``, ``L2``); every ``step`` samples it takes a
checkpoint at the centre of the mean of the last ``end`` readings. Between two checkpoints the
balance of a bundle ``tau x' = K P - x (1 + b x)`` (``x = dT + a``) then needs only their ends:
:func:`span` returns it with what the noise, the sensor lag and the power's timing allow on it,
from every older checkpoint to a new one at once.
"""
from __future__ import annotations

import math

import numpy as np


class EnergyLedger:
    """Checkpoints ``(k, mean rise, rate, P_edge, E, L0, L2)`` every ``step`` samples."""

    def __init__(self, cfg, step: int, end: int, keep: int):
        self.Ts = cfg.Ts
        self.step, self.end, self.keep = step, end, keep
        self.e_end = cfg.noise_k * cfg.noise / math.sqrt(end)
        self.e_rate = cfg.noise_k * cfg.noise * math.sqrt(2.0 / end) / (end * cfg.Ts)
        self._points = np.zeros((keep, 7))
        self.restart()

    def restart(self) -> None:
        """Forget every checkpoint (the output is not known for a sample)."""
        self.k = 0
        self.E = self.L0 = self.L2 = 0.0
        self.recent: list[tuple[float, float, float, float, float]] = []  # (dT, P_hi, E, L0, L2)
        self.count = 0

    @property
    def points(self) -> np.ndarray:
        """Return the kept checkpoints, oldest first, one per row."""
        return self._points[:self.count]

    def take(self, dT: float, P_hi: float, P_mean: float | None) -> tuple | None:
        """As :meth:`add`; ``P_mean`` None (unknown: a stall, the device held off) starts anew."""
        if P_mean is None:
            self.restart()
            return None
        return self.add(dT, P_hi, P_mean)

    def add(self, dT: float, P_hi: float, P_mean: float) -> tuple | None:
        """
        Take one trusted sample; return the new checkpoint, if this sample makes one.

        ``dT`` [degC] is the rise read after the layer's output averaged ``P_mean`` [model W]
        (at most ``P_hi``) since the previous reading. The new checkpoint is appended to
        ``points`` after the caller has compared it with the older ones.
        """
        Ts = self.Ts
        if self.recent:
            self.E += Ts * P_mean
            prev = self.recent[-1][0]
            self.L0 += 0.5 * Ts * (prev + dT)
            self.L2 += 0.5 * Ts * (prev * prev + dT * dT)
        self.k += 1
        self.recent.append((dT, P_hi, self.E, self.L0, self.L2))
        m = self.end
        if len(self.recent) > 2 * m:
            del self.recent[0]
        if self.k % self.step or len(self.recent) < 2 * m:
            return None
        r = self.recent
        y = sum(q[0] for q in r[-m:]) / m
        rate = (y - sum(q[0] for q in r[:m]) / m) / (m * Ts)
        c = r[-1 - m // 2]                       # the centre of the end mean
        P_edge = max(q[1] for q in r[-m // 2 - 2:-m // 2 + 1])
        return (self.k - m // 2, y, rate, P_edge, c[2], c[3], c[4])

    def keep_point(self, point: tuple) -> None:
        """Append ``point`` to the checkpoints, dropping the oldest beyond ``keep``."""
        self.count = keep_last(self._points, self.count, point)


def keep_last(rows: np.ndarray, count: int, row) -> int:
    """
    Append ``row`` after the first ``count`` rows of ``rows``; return the new count.

    When all rows are in use the oldest (the first) is dropped: ``rows`` keeps the newest, oldest
    first.
    """
    if count == len(rows):
        rows[:-1] = rows[1:]
        count -= 1
    rows[count] = row
    return count + 1


def span(cfg, ledger: EnergyLedger, a: np.ndarray, b: np.ndarray, p0: np.ndarray,
         p1: tuple) -> tuple:
    """
    Return the energy balance from each checkpoint (row) of ``p0`` to checkpoint ``p1``.

    ``(d, slack, L, L_slack, E_lo, E_hi, d_lag)``, one entry per row: the change of the end
    means and what noise and lag allow on it, the loss integral ``integral of x (1 + b x)`` per
    vertex ``(a, b)`` (a row each) and its allowance, the energy let through (known to one
    sample at each end), and the lag's allowance on the change when the same lag shifts both
    ends.
    """
    dk, d, dr, _, E, L0, L2 = np.subtract(p1, p0).T     # p1 minus each row of p0
    r0, P0, (_, _, r1, P1, _, _, _) = p0[:, 2], p0[:, 3], p1
    T = (cfg.Ts * dk)[:, None]
    noise = math.sqrt(2.0) * ledger.e_end
    slack = noise + cfg.lag_max * (abs(r0) + abs(r1) + 2.0 * ledger.e_rate)
    d_lag = noise + cfg.lag_max * (abs(dr) + 2.0 * ledger.e_rate)
    L_slack = cfg.lag_max * (abs(d) + slack) + cfg.noise_k * cfg.noise * cfg.Ts * np.sqrt(dk)
    L0, L2 = L0[:, None], L2[:, None]
    L = L0 + a * T + b * (L2 + 2.0 * a * L0 + a * a * T)
    P = cfg.Ts * (P0 + P1)
    return d, slack, L, L_slack, E - P, E + P, d_lag


def span_rows(cfg, ledger: EnergyLedger, a: tuple, b: tuple, p0: list, p1: tuple):
    """
    Yield :func:`span` row by row in plain floats: the same operations, so the same results.

    ``p0`` is a list of checkpoints (tuples), ``a``, ``b`` the vertices as tuples of floats;
    each item is ``(d, slack, L, L_slack, E_lo, E_hi, d_lag)`` with ``L`` a tuple per vertex.
    For a handful of rows and vertices this costs a fraction of numpy's calls.
    """
    Ts, lag = cfg.Ts, cfg.lag_max
    noise = math.sqrt(2.0) * ledger.e_end
    e_rate2 = 2.0 * ledger.e_rate
    n_L = cfg.noise_k * cfg.noise * Ts
    vertices = tuple(zip(a, b, [2.0 * x for x in a], [x * x for x in a]))
    r1, P1 = p1[2], p1[3]
    for q in p0:
        dk, d, dr = p1[0] - q[0], p1[1] - q[1], p1[2] - q[2]
        E, L0, L2 = p1[4] - q[4], p1[5] - q[5], p1[6] - q[6]
        T = Ts * dk
        slack = noise + lag * (abs(q[2]) + abs(r1) + e_rate2)
        d_lag = noise + lag * (abs(dr) + e_rate2)
        L_slack = lag * (abs(d) + slack) + n_L * math.sqrt(dk)
        L = tuple(L0 + x * T + y * (L2 + x2 * L0 + xx * T) for x, y, x2, xx in vertices)
        P = Ts * (q[3] + P1)
        yield d, slack, L, L_slack, E - P, E + P, d_lag


def intersect_in_turn(lo: np.ndarray, hi: np.ndarray, los: np.ndarray, his: np.ndarray,
                      allowed: np.ndarray | bool = True) -> tuple[np.ndarray, np.ndarray]:
    """
    Intersect the intervals ``[lo, hi]`` with each row of ``[los, his]`` in turn.

    A row after which no ``allowed`` interval would be left (``lo <= hi``) is not taken; the
    rows after it are. Return the intersection.
    """
    while len(los):
        cum_lo = np.maximum(lo, np.maximum.accumulate(los, axis=0))
        cum_hi = np.minimum(hi, np.minimum.accumulate(his, axis=0))
        left = ((cum_lo <= cum_hi) & allowed).any(axis=1)
        taken = len(los) if left.all() else int(left.argmin())   # up to the first left out
        if taken:
            lo, hi = cum_lo[taken - 1], cum_hi[taken - 1]
        los, his = los[taken + 1:], his[taken + 1:]
    return lo, hi
