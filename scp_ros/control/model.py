"""
The controller's linear model of the antagonistic SCP joint (eq. 1-6) and its steady-state maps.

State ``x = [theta, thetadot, dT1, dT2]`` (rad, rad/s, degC above ambient), input
``u = [P1, P2]`` (W). Heating bundle 2 increases theta (eq. 3: ``J thetaddot = (F2 - F1) r``).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
from scipy.linalg import expm

from ..config.spec import defaults_of, POSITIVE, real

# Controller's nominal model (Table I with the fixes of the design notes), SI units.
MODEL = [
    real('model.R', 3.4, 'ohm', POSITIVE, 1e4, 'electrical resistance of one bundle'),
    real('model.C_th', 7.81, 'J/degC', POSITIVE, 1e5, 'thermal mass of one bundle'),
    real('model.lambda', 0.651, 'W/degC', POSITIVE, 1e3,
         'heat conductivity to ambient (with fans)'),
    real('model.b', 176.49, 'N s/m', 0.0, 1e6, 'damping coefficient of one bundle'),
    real('model.k', 319.0, 'N/m', POSITIVE, 1e7, 'spring coefficient of one bundle at ambient'),
    real('model.kappa', 3.0, 'N/(m degC)', -1e4, 1e4,
         'change of bundle stiffness per degC; maps joint stiffness to the temperature sum'),
    real('model.c', 0.0798, 'N/degC', POSITIVE, 1e3, 'temperature effect on bundle force'),
    real('model.r', 0.025, 'm', POSITIVE, 10.0, 'pulley radius'),
    real('model.J', 1.2e-4, 'kg m^2', POSITIVE, 1e3, 'joint moment of inertia'),
    real('model.T_amb', 25.0, 'degC', -50.0, 100.0, 'ambient temperature'),
    real('model.T_max', 80.0, 'degC', -50.0, 400.0, 'maximum working temperature of a bundle'),
    real('model.V_supply', 30.0, 'V', POSITIVE, 1e4, 'supply voltage switched by the PWM stage'),
    real('model.P_max', 75.0, 'W', POSITIVE, 1e5, 'hardware power limit per bundle'),
]


@dataclass(frozen=True)
class ModelParams:
    """The controller's nominal model of one bundle pair and the joint (SI units, degC)."""

    R: float
    C_th: float
    lam: float  # 'lambda' in the params file
    b: float
    k: float
    kappa: float
    c: float
    r: float
    J: float
    T_amb: float
    T_max: float
    V_supply: float
    P_max: float

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> 'ModelParams':
        get = {**defaults_of(MODEL), **values}
        return cls(**{f.name: get['model.' + ('lambda' if f.name == 'lam' else f.name)]
                      for f in dataclasses.fields(cls)})

    def replace(self, **changes: float) -> 'ModelParams':
        return dataclasses.replace(self, **changes)


N_STATE = 4
N_INPUT = 2


def continuous_matrices(m: ModelParams) -> tuple[np.ndarray, np.ndarray]:
    """
    ``A_c, B_c`` of eq. 4 with the pulley kinematics ``x1 = x0 + r theta``, ``x2 = x0 - r theta``.

    ``J thetaddot = -2 b r^2 thetadot - 2 k r^2 theta + c r (dT2 - dT1)``, ``C_th dT_i' = P_i -
    lambda dT_i``.
    """
    A = np.zeros((N_STATE, N_STATE))
    B = np.zeros((N_STATE, N_INPUT))
    A[0, 1] = 1.0
    A[1, 0] = -2.0 * m.k * m.r**2 / m.J
    A[1, 1] = -2.0 * m.b * m.r**2 / m.J
    A[1, 2] = -m.c * m.r / m.J
    A[1, 3] = m.c * m.r / m.J
    A[2, 2] = A[3, 3] = -m.lam / m.C_th
    B[2, 0] = B[3, 1] = 1.0 / m.C_th
    return A, B


def zoh(A: np.ndarray, B: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation (eq. 6) via the exponential of the augmented matrix."""
    n, p = B.shape
    M = np.zeros((n + p, n + p))
    M[:n, :n] = A
    M[:n, n:] = B
    E = expm(M * Ts)
    return E[:n, :n], E[:n, n:]


@dataclass(frozen=True)
class DiscreteModel:
    """``x_{k+1} = A_d x_k + B_d u_k`` at sample time ``Ts``, with the model it came from."""

    A: np.ndarray
    B: np.ndarray
    Ts: float
    params: ModelParams

    @classmethod
    def from_params(cls, m: ModelParams, Ts: float) -> 'DiscreteModel':
        Ad, Bd = zoh(*continuous_matrices(m), Ts)
        return cls(Ad, Bd, Ts, m)

    def step(self, x: np.ndarray, u: np.ndarray, d: np.ndarray | None = None) -> np.ndarray:
        x_next = self.A @ x + self.B @ u
        return x_next if d is None else x_next + d


# --- steady-state maps -------------------------------------------------------------------------

def angle_gain(m: ModelParams) -> float:
    """Steady-state angle per degC of temperature difference, ``c / (2 k r)`` [rad/degC]."""
    return m.c / (2.0 * m.k * m.r)


def angle_from_temperature_difference(m: ModelParams, dT_diff: float) -> float:
    """Steady angle for ``dT2 - dT1`` [degC]: ``theta = c (dT2 - dT1) / (2 k r)`` [rad]."""
    return angle_gain(m) * dT_diff


def temperature_difference_for_angle(m: ModelParams, theta: float) -> float:
    """``dT2 - dT1`` [degC] that holds ``theta`` [rad] at steady state (no load)."""
    return theta / angle_gain(m)


def paper_K(m: ModelParams) -> float:
    """
    Return the paper's ``K = 2 k r / c`` [degC/rad].

    ``K |theta|`` is the least temperature sum that holds the angle ``theta``.
    """
    return 1.0 / angle_gain(m)


def joint_stiffness_of(r, k, kappa, temperature_sum):
    """Joint stiffness ``K_joint = r^2 (2 k + kappa (dT1 + dT2))`` [N m/rad] (compiled too)."""
    return r**2 * (2.0 * k + kappa * temperature_sum)


def joint_stiffness(m: ModelParams, temperature_sum: float) -> float:
    """:func:`joint_stiffness_of` with ``m``'s pulley, spring and stiffening."""
    return joint_stiffness_of(m.r, m.k, m.kappa, temperature_sum)


def temperature_sum_for_stiffness(m: ModelParams, stiffness: float) -> float:
    """Inverse of :func:`joint_stiffness`: ``dT1 + dT2`` [degC] giving ``stiffness`` [N m/rad]."""
    if m.kappa == 0.0:
        raise ValueError('model.kappa is 0: joint stiffness does not depend on temperature')
    return (stiffness / m.r**2 - 2.0 * m.k) / m.kappa


def power_of_duty(duty, V_supply, R):
    """Average heating power ``P = duty V_s^2 / R`` [W] (the controller's compiled step too)."""
    return duty * V_supply**2 / R


def duty_of_power(power, V_supply, R):
    """Duty (not clamped) of the average power ``power`` [W]: :func:`power_of_duty` inverted."""
    return power * R / V_supply**2


def power_from_duty(m: ModelParams, duty):
    """:func:`power_of_duty` with ``m``'s supply and resistance (a float for a float)."""
    if type(duty) is not float:
        duty = np.asarray(duty, dtype=float)
    return power_of_duty(duty, m.V_supply, m.R)


def duty_from_power(m: ModelParams, power):
    """Duty in [0, 1] (not clamped) that gives the average power ``power`` [W] (float: float)."""
    if type(power) is not float:
        power = np.asarray(power, dtype=float)
    return duty_of_power(power, m.V_supply, m.R)


def max_power(m: ModelParams) -> float:
    """Largest usable power per bundle: the hardware limit or full duty, whichever is lower."""
    return min(m.P_max, m.V_supply**2 / m.R)


def max_duty(m: ModelParams) -> float:
    """Duty of :func:`max_power`: ``min(1, P_max R / V_s^2)``."""
    return float(duty_from_power(m, max_power(m)))


def steady_temperature_rise(m: ModelParams, power: float) -> float:
    """``dT`` [degC] a constant power settles at: ``P / lambda``."""
    return power / m.lam


def steady_temperatures(
    m: ModelParams, theta: float, temperature_sum: float
) -> tuple[float, float]:
    """``(dT1, dT2)`` [degC] with the given sum that holds ``theta`` at steady state."""
    diff = temperature_difference_for_angle(m, theta)
    return 0.5 * (temperature_sum - diff), 0.5 * (temperature_sum + diff)


def max_temperature_rise(m: ModelParams) -> float:
    """Largest ``dT`` [degC] a bundle may have: below T_max and reachable with max power."""
    return min(m.T_max - m.T_amb, steady_temperature_rise(m, max_power(m)))


@dataclass(frozen=True)
class FeasibleRange:
    """What the bundles can hold at steady state within T_max (no load)."""

    theta_max: float          # rad, symmetric: |theta| <= theta_max
    sum_min: float            # degC, least temperature sum at this angle
    sum_max: float            # degC, largest temperature sum at this angle
    stiffness_min: float      # N m/rad at this angle
    stiffness_max: float      # N m/rad at this angle


def feasible_range(m: ModelParams, theta: float = 0.0) -> FeasibleRange:
    """
    Reachable angle, temperature sum and stiffness at ``theta``, both ``dT`` in ``[0, dT_max]``.

    ``|D| <= S <= 2 dT_max - |D|`` where ``D = dT2 - dT1``.
    """
    dT_max = max_temperature_rise(m)
    theta_max = angle_from_temperature_difference(m, dT_max)
    s_min, s_max = sum_range(m, theta)
    k_a, k_b = joint_stiffness(m, s_min), joint_stiffness(m, s_max)
    return FeasibleRange(theta_max, s_min, s_max, min(k_a, k_b), max(k_a, k_b))


def sum_range(m: ModelParams, theta: float, dT_max: float | None = None) -> tuple[float, float]:
    """
    Return the least and largest temperature sum [degC] that hold ``theta`` [rad].

    Both ``dT`` in ``[0, dT_max]``: ``|D| <= S <= 2 dT_max - |D|`` (nan, nan where ``|D|`` is
    beyond ``dT_max``); ``dT_max``: :func:`max_temperature_rise` of ``m``, when the caller has it.
    """
    if dT_max is None:
        dT_max = max_temperature_rise(m)
    D = abs(temperature_difference_for_angle(m, theta))
    if D > dT_max:
        return float('nan'), float('nan')
    return D, 2.0 * dT_max - D
