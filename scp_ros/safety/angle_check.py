"""
The angle check of the plausibility monitor: the encoder against both readings (no ROS).

Over ``angle_window`` s the change of the encoder angle must match the change the readings
predict through the mechanical model, ``theta = c (dT2 - dT1) r / K`` with
``K = r^2 (2 k + kappa (dT1 + dT2))``, within the gain tolerance, a bundle mismatch bound and
``angle_tolerance``. Differences cancel a constant load torque: this is evidence independent of
the thermal parameters, but not of which sensor is wrong (both bundles stop). It starts
``ANGLE_SETTLE`` s after a start or reset, once the arm has settled under its load.
"""
from __future__ import annotations

import math

from .monitor_config import MonitorConfig

ANGLE_SETTLE = 3.0    # s after a start or reset before the angle check takes its first anchor


class AngleCheck:
    """Holds the encoder angle against the readings' temperature difference (every ``every``)."""

    def __init__(self, cfg: MonitorConfig, every: int):
        self.cfg = cfg
        tol = cfg.mech_tolerance
        self.gain_lo = cfg.c * (1.0 - tol) * cfg.r / ((1.0 + tol) * cfg.r * cfg.r)
        self.gain_hi = cfg.c * (1.0 + tol) * cfg.r / ((1.0 - tol) * cfg.r * cfg.r)
        self.alpha_mech = 1.0 - math.exp(-cfg.Ts / cfg.mech_tau) if cfg.mech_tau > 0.0 else 1.0
        self.alpha_filter = 1.0 - math.exp(-cfg.Ts / 0.5)
        self.angle_every = every
        self.angle_slots = max(1, int(round(cfg.angle_window / (every * cfg.Ts))))
        self.restart()

    def restart(self) -> None:
        """Forget the history (a start, reset or gap in the readings)."""
        self._theta_f = self._u_m = self._u_f = None
        self._angle_ring: list[tuple[float, float, float, float, float]] = []

    def check(self, t: float, samples: int, readings: tuple[float, float],
              theta: float) -> str | None:
        """
        Take sample number ``samples`` (since the start or reset) at ``t`` [s].

        ``readings`` [degC], ``theta`` [rad]. Return the evidence when the angle contradicts
        the readings, else None.
        """
        cfg = self.cfg
        dT1, dT2 = readings[0] - cfg.T_amb, readings[1] - cfg.T_amb
        S = dT1 + dT2
        K = 2.0 * cfg.k + cfg.kappa * S        # stiffness / r^2
        u = (dT2 - dT1) / K                    # theta = c r u / r^2 ... gains below
        if self._theta_f is None:
            self._theta_f, self._u_m, self._u_f = theta, u, u
        self._u_m += self.alpha_mech * (u - self._u_m)
        self._u_f += self.alpha_filter * (self._u_m - self._u_f)
        self._theta_f += self.alpha_filter * (theta - self._theta_f)
        if samples % self.angle_every or samples * cfg.Ts < ANGLE_SETTLE:
            return None
        ring = self._angle_ring
        ring.append((t, self._theta_f, self._u_f, dT1, dT2))
        if len(ring) <= self.angle_slots:
            return None
        t0, th0, u0, dT1_0, dT2_0 = ring.pop(0)
        d_theta = self._theta_f - th0
        du = self._u_f - u0
        lo, hi = sorted((self.gain_lo * du, self.gain_hi * du))
        # one bundle's c may differ from the other's by the mismatch (times the larger change of
        # a rise); the mechanical lag is known to within the tolerance (times the transient)
        slack = (cfg.bundle_mismatch * self.gain_hi * max(abs(dT1 - dT1_0), abs(dT2 - dT2_0)) / K
                 + cfg.angle_tolerance
                 + 2.0 * cfg.mech_tolerance * self.gain_hi * abs(u - self._u_m))
        if lo - slack <= d_theta <= hi + slack:
            return None
        deg = math.degrees
        return (f'sensors 1 and 2 disagree with the encoder: over {t - t0:.1f} s the angle moved '
                f'{deg(d_theta):+.2f} deg, the readings ({readings[0]:.2f}, '
                f'{readings[1]:.2f} degC) predict {deg(lo):+.2f} to {deg(hi):+.2f} deg '
                f'(+-{deg(slack):.2f} deg); one of them is wrong, which is not known: both off')
