"""
The simulator's nonlinear truth plant (design notes, "Truth plant") and its integrator.

Per bundle ``i``: ``C_i dT_i' = P_i - lambda_i dT_i (1 + beta dT_i)`` and
``F_i = b_i xdot_i + k0_i x_i + c_i dT_i + kappa dT_i (x_i - x0)`` with ``x1 = x0 + r theta``,
``x2 = x0 - r theta``; joint ``J thetaddot = (F2 - F1) r + tau_g cos(theta)``.

The mechanical part is stiff (poles near -1.8 and -1840 1/s). The integrator is an exponential
Euler step: the linear part is propagated exactly (``e^{A h}``), the small nonlinear remainder
(stiffening, gravity, convection) enters as a held forcing. With ``nominal`` the remainder is
zero and the plant equals the ZOH model to rounding error.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from .plant_params import PlantParams
from ..layouts import GroundTruth


def _exp_and_integral(A: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """``e^{A h}`` and ``int_0^h e^{A s} ds`` from one augmented exponential."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = A
    M[:n, n:] = np.eye(n)
    E = expm(M * h)
    return E[:n, :n], E[:n, n:]


class TruthPlant:
    """State ``[theta, thetadot, dT1, dT2]``; input duties held over one sample of ``Ts`` s."""

    def __init__(self, p: PlantParams, Ts: float, substeps: int = 8):
        if substeps < 1:
            raise ValueError('substeps must be at least 1')
        self.p = p
        self.Ts = Ts
        self.h = Ts / substeps
        self.substeps = substeps
        b1, b2 = p.bundles
        r, J = p.r, p.J
        A = np.zeros((4, 4))
        A[0, 1] = 1.0
        A[1, 0] = -(b1.k0 + b2.k0) * r**2 / J
        A[1, 1] = -(b1.b + b2.b) * r**2 / J
        A[1, 2] = -b1.c * r / J
        A[1, 3] = b2.c * r / J
        A[2, 2] = -b1.lam / b1.C_th
        A[3, 3] = -b2.lam / b2.C_th
        self.A = A
        self.E, self.G = _exp_and_integral(A, self.h)
        self._E_rows, self._G_rows = self.E.tolist(), self.G.tolist()
        self._inv_C = np.array([1.0 / b1.C_th, 1.0 / b2.C_th])
        self._pretension_torque = (b2.k0 - b1.k0) * p.x0 * r
        self._has_remainder = not p.nominal and (
            p.kappa != 0.0 or p.gravity_torque != 0.0 or p.convection_beta != 0.0
            or self._pretension_torque != 0.0)
        self.reset()

    def reset(self) -> None:
        self.x = np.array([self.p.theta_init, 0.0, 0.0, 0.0])
        self.k = 0  # samples taken; t = k Ts exactly, with no accumulated rounding

    @property
    def t(self) -> float:
        return self.k * self.Ts

    def powers(self, duty) -> np.ndarray:
        """Return the true heating powers [W] for duties in [0, 1] (true resistances)."""
        return np.array(self._powers(duty))

    def _powers(self, duty) -> tuple[float, float]:
        V2 = self.p.V_supply ** 2
        b1, b2 = self.p.bundles
        return (min(max(float(duty[0]), 0.0), 1.0) * V2 / b1.R,
                min(max(float(duty[1]), 0.0), 1.0) * V2 / b2.R)

    def _remainder(self, theta: float, dT1: float, dT2: float) -> tuple[float, float, float]:
        """
        Return the nonlinear terms left out of ``A`` as ``(thetaddot, dT1', dT2')`` contributions.

        They are stiffening, gravity, pretension and convection.
        """
        p = self.p
        torque = (-p.kappa * p.r**2 * (dT1 + dT2) * theta + p.gravity_torque * math.cos(theta)
                  + self._pretension_torque)
        b1, b2 = p.bundles
        beta = p.convection_beta
        return (torque / p.J, -b1.lam * beta * dT1 * dT1 / b1.C_th,
                -b2.lam * beta * dT2 * dT2 / b2.C_th)

    def step(self, duty) -> np.ndarray:
        """
        Advance one sample with ``duty`` (already PWM-quantised by the caller) held.

        Each substep is ``x <- E x + G (forcing + remainder(x))`` written out in floats: with a
        4-state system numpy's per-call cost would be most of the work.
        """
        P1, P2 = self._powers(duty)
        q1, q2 = P1 * self._inv_C[0], P2 * self._inv_C[1]   # forcing [0, 0, q1, q2]
        (E0, E1, E2, E3), G = self._E_rows, self._G_rows
        x0, x1, x2, x3 = self.x.tolist()
        r1 = r2 = r3 = 0.0
        for _ in range(self.substeps):
            if self._has_remainder:
                r1, r2, r3 = self._remainder(x0, x2, x3)
            g2, g3 = q1 + r2, q2 + r3
            x0, x1, x2, x3 = (
                E0[0] * x0 + E0[1] * x1 + E0[2] * x2 + E0[3] * x3
                + G[0][1] * r1 + G[0][2] * g2 + G[0][3] * g3,
                E1[0] * x0 + E1[1] * x1 + E1[2] * x2 + E1[3] * x3
                + G[1][1] * r1 + G[1][2] * g2 + G[1][3] * g3,
                E2[0] * x0 + E2[1] * x1 + E2[2] * x2 + E2[3] * x3
                + G[2][1] * r1 + G[2][2] * g2 + G[2][3] * g3,
                E3[0] * x0 + E3[1] * x1 + E3[2] * x2 + E3[3] * x3
                + G[3][1] * r1 + G[3][2] * g2 + G[3][3] * g3,
            )
        self.x = np.array([x0, x1, x2, x3])
        self.k += 1
        return self.x

    @property
    def temperatures(self) -> np.ndarray:
        """Absolute bundle temperatures [degC]."""
        return self.p.T_amb + self.x[2:]

    def joint_stiffness(self) -> float:
        """
        Return the true joint stiffness of the muscles [N m/rad].

        ``r^2 (k01 + k02 + kappa (dT1 + dT2))``.
        """
        p = self.p
        return p.r**2 * (p.bundles[0].k0 + p.bundles[1].k0 + p.kappa * (self.x[2] + self.x[3]))

    def ground_truth(self) -> list[float]:
        """Return the true state as on ``sim/ground_truth`` (layouts.GroundTruth)."""
        T1, T2 = self.temperatures
        return GroundTruth(t=self.t, theta=float(self.x[0]), thetadot=float(self.x[1]),
                           T1=float(T1), T2=float(T2), stiffness=self.joint_stiffness()).to_array()
