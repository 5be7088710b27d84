"""
The temperature-sum target from the joint's T_s or stiffness setpoint.

The paper's form is ``K |theta_d| + T_s`` [degC above ambient]; a stiffness setpoint [N m/rad]
maps through the model (:func:`scp_ros.control.model.temperature_sum_for_stiffness`). A value
is clamped to what is reachable at the reference's angles when it is taken
(:mod:`scp_ros.control.feasibility`), whether it comes as a scalar or from a schedule (the
controller takes a schedule's value when it changes).
"""
from __future__ import annotations

import math

import numpy as np

from . import model as mdl
from .feasibility import clamp_stiffness, clamp_temperature_offset
from .model import ModelParams
from ..compiled import compiled


class SumTarget:
    """The T_s / stiffness setpoint in force and the sum target it gives (module docstring)."""

    def __init__(self, model: ModelParams, K: float):
        self.model = model
        self.K = K                                  # degC/rad, the paper's gain
        self.stiffness: float | None = None         # N m/rad, clamped; None: T_s is in force
        self.T_s = 0.0                              # degC, clamped
        self.taken: tuple[str, float] | None = None   # the newest (kind, value) as given
        # stiffness / r^2 - 2 k [N/m]: the stiffness setpoint's sum is this over kappa (0: none)
        self.stiffness_term = 0.0
        self._kappa_one = model.replace(kappa=1.0)   # the model whose sum is that numerator

    def check(self, kind: str) -> None:
        """Raise ValueError if setpoints of ``kind`` cannot set the sum (stiffness, kappa 0)."""
        if kind == 'stiffness' and self.model.kappa == 0.0:
            raise ValueError('stiffness setpoint: model.kappa is 0, so the temperature sum does '
                             'not set the joint stiffness; use a temperature offset (T_s) instead')

    def take(self, kind: str, value: float, limited: ModelParams, theta: float,
             dT_max: float | None = None) -> str | None:
        """
        Make ``value`` of ``kind`` the setpoint, clamped to what is reachable at ``theta``.

        ``limited`` is the model with ``T_max - margin`` (``dT_max`` its largest rise [degC],
        when the caller has it), ``theta`` [rad] the largest angle of the reference; return the
        clamp's warning, if any.
        """
        self.taken = (kind, value)
        if kind == 'stiffness':
            self.stiffness, warning = clamp_stiffness(limited, theta, value)
            # temperature_sum_for_stiffness's numerator: the same floats, over kappa 1 exactly
            self.stiffness_term = mdl.temperature_sum_for_stiffness(self._kappa_one,
                                                                    self.stiffness)
        else:
            self.T_s, warning = clamp_temperature_offset(limited, theta, value, dT_max)
            self.stiffness = None
            self.stiffness_term = 0.0
        return warning

    def at(self, theta_ref: np.ndarray, kappa: float) -> np.ndarray:
        """
        Return the sum target [degC above ambient] at each angle [rad] with stiffening ``kappa``.

        A ``T_s`` stands for the stiffness the model gives its sum; with a kappa estimate the sum
        is rescaled so that stiffness is reached: ``S' = S model.kappa / kappa``.
        """
        return self.at_and_model(theta_ref, kappa)[0]

    def at_and_model(self, theta_ref: np.ndarray, kappa: float) -> tuple[np.ndarray, np.ndarray]:
        """Return :meth:`at` with ``kappa`` and with ``model.kappa`` (:func:`sum_target_into`)."""
        theta_ref = np.ascontiguousarray(theta_ref, dtype=float)
        s, s_model = np.empty_like(theta_ref), np.empty_like(theta_ref)
        sum_target_into(theta_ref, self.stiffness is not None, self.stiffness_term, self.K,
                        self.T_s, kappa, self.model.kappa, s, s_model)
        return s, s_model

    def stiffness_command(self, theta_ref: float) -> float:
        """Return the joint stiffness [N m/rad] the setpoint stands for at ``theta_ref`` [rad]."""
        m = self.model
        return stiffness_command_at(math.nan if self.stiffness is None else self.stiffness,
                                    self.K, self.T_s, m.r, m.k, m.kappa, float(theta_ref))


@compiled('void(float64[::1], boolean, float64, float64, float64, float64, float64, float64[::1], '
          'float64[::1])')
def sum_target_into(theta_ref, by_stiffness, stiffness_term, K, T_s, kappa, kappa_model, s,
                    s_model):
    """
    Write the sum target [degC] at each angle with ``kappa`` into ``s``, ``kappa_model``'s too.

    ``by_stiffness``: ``stiffness_term / kappa`` (:attr:`SumTarget.stiffness_term`); else
    the paper's ``K |theta| + T_s``, times ``kappa_model / kappa`` for ``s`` (exactly the same
    sum when the two are equal, a model kappa of 0 too).
    """
    ratio = 1.0 if kappa == kappa_model else kappa_model / kappa
    for i in range(theta_ref.shape[0]):
        if by_stiffness:
            s[i] = stiffness_term / kappa
            s_model[i] = stiffness_term / kappa_model
        else:
            s_model[i] = K * abs(theta_ref[i]) + T_s
            s[i] = s_model[i] * ratio


_joint_stiffness_of = compiled('float64(float64, float64, float64, float64)')(
    mdl.joint_stiffness_of)


@compiled('float64(float64, float64, float64, float64, float64, float64, float64)')
def stiffness_command_at(stiffness, K, T_s, r, k, kappa, theta):
    """
    Return the joint stiffness [N m/rad] a setpoint stands for at the angle ``theta`` [rad].

    The stiffness setpoint itself (nan: there is none), else the stiffness of the paper's sum
    ``K |theta| + T_s`` [degC] (:func:`~scp_ros.control.model.joint_stiffness_of`).
    """
    if not math.isnan(stiffness):
        return stiffness
    return _joint_stiffness_of(r, k, kappa, K * abs(theta) + T_s)
