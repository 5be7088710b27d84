"""
The temperature-sum target from the joint's T_s or stiffness setpoint.

The paper's form is ``K |theta_d| + T_s`` [degC above ambient]; a stiffness setpoint [N m/rad]
maps through the model (:func:`scp_ros.control.model.temperature_sum_for_stiffness`). A value
is clamped to what is reachable at the reference's angles when it is taken
(:mod:`scp_ros.control.feasibility`), whether it comes as a scalar or from a schedule (the
controller takes a schedule's value when it changes).
"""
from __future__ import annotations

import numpy as np

from . import model as mdl
from .feasibility import clamp_stiffness, clamp_temperature_offset
from .model import ModelParams


class SumTarget:
    """The T_s / stiffness setpoint in force and the sum target it gives (module docstring)."""

    def __init__(self, model: ModelParams, K: float):
        self.model = model
        self.K = K                                  # degC/rad, the paper's gain
        self.stiffness: float | None = None         # N m/rad, clamped; None: T_s is in force
        self.T_s = 0.0                              # degC, clamped
        self.taken: tuple[str, float] | None = None   # the newest (kind, value) as given

    def check(self, kind: str) -> None:
        """Raise ValueError if setpoints of ``kind`` cannot set the sum (stiffness, kappa 0)."""
        if kind == 'stiffness' and self.model.kappa == 0.0:
            raise ValueError('stiffness setpoint: model.kappa is 0, so the temperature sum does '
                             'not set the joint stiffness; use a temperature offset (T_s) instead')

    def take(self, kind: str, value: float, limited: ModelParams, theta: float) -> str | None:
        """
        Make ``value`` of ``kind`` the setpoint, clamped to what is reachable at ``theta``.

        ``limited`` is the model with ``T_max - margin``, ``theta`` [rad] the largest angle of the
        reference; return the clamp's warning, if any.
        """
        self.taken = (kind, value)
        if kind == 'stiffness':
            self.stiffness, warning = clamp_stiffness(limited, theta, value)
        else:
            self.T_s, warning = clamp_temperature_offset(limited, theta, value)
            self.stiffness = None
        return warning

    def at(self, theta_ref: np.ndarray, kappa: float) -> np.ndarray:
        """
        Return the sum target [degC above ambient] at each angle [rad] with stiffening ``kappa``.

        A ``T_s`` stands for the stiffness the model gives its sum; with a kappa estimate the sum
        is rescaled so that stiffness is reached: ``S' = S model.kappa / kappa``.
        """
        if self.stiffness is not None:
            return np.full(np.shape(theta_ref), mdl.temperature_sum_for_stiffness(
                self.model.replace(kappa=kappa), self.stiffness))
        return self._offset_sum(theta_ref) * (self.model.kappa / kappa)

    def at_and_model(self, theta_ref: np.ndarray, kappa: float) -> tuple[np.ndarray, np.ndarray]:
        """
        Return :meth:`at` with ``kappa`` and with ``model.kappa`` (non-zero).

        For a ``T_s`` both come from one ``K |theta| + T_s`` (times ``model.kappa / model.kappa``,
        exactly 1, for the model's own).
        """
        if self.stiffness is not None:
            return self.at(theta_ref, kappa), self.at(theta_ref, self.model.kappa)
        s_model = self._offset_sum(theta_ref)
        return s_model * (self.model.kappa / kappa), s_model

    def _offset_sum(self, theta_ref: np.ndarray) -> np.ndarray:
        """Return the paper's ``K |theta| + T_s`` [degC] at each angle [rad]."""
        return self.K * np.abs(theta_ref) + self.T_s

    def stiffness_command(self, theta_ref: float) -> float:
        """Return the joint stiffness [N m/rad] the setpoint stands for at ``theta_ref`` [rad]."""
        if self.stiffness is not None:
            return self.stiffness
        return mdl.joint_stiffness(self.model, self.K * abs(theta_ref) + self.T_s)
