"""
The joint's reference as one control step sees it: the horizon's angles and the schedule.

The angle is a held scalar setpoint, a stream of scalar setpoints with their times (previewed
by :class:`~scp_ros.control.reference_predictor.ReferencePredictor`), or a
:class:`~scp_ros.control.setpoints.Trajectory` of absolute times; the newest of them counts.
At each sample time ``t`` the step takes :meth:`Reference.window`: the angles at ``t`` and over
the horizon (``t + offsets``). A :class:`~scp_ros.layouts.Schedule` of the temperature
offset or stiffness is looked up at ``t``. The ``mpc_controller`` node and the offline runner
hand their setpoints to the same object, so both run the same reference sample for sample.
"""
from __future__ import annotations

import numpy as np

from .reference_predictor import ReferencePredictor
from .setpoints import Trajectory
from ..layouts import Schedule


class Reference:
    """Angle setpoints and the temperature-offset / stiffness schedule (module docstring)."""

    def __init__(self, offsets: np.ndarray, predictor: ReferencePredictor):
        self.offsets = offsets          # s: now, then each sample of the horizon
        self.predictor = predictor
        self.schedule: Schedule | None = None
        self._trajectory: Trajectory | None = None
        self._theta = 0.0               # rad, the newest scalar setpoint
        self._predicting = False
        self._window = np.zeros(1)      # rad, the angles the reachable ranges are judged at

    def set_angle(self, theta: float, t: float | None = None) -> None:
        """
        Hold the scalar ``theta`` [rad] (it replaces a trajectory).

        With its time ``t`` [s] it joins the predictor's history and the preview is extrapolated.
        """
        self._trajectory = None
        self._theta = theta
        self._window = np.array([theta])
        if t is None:
            self.stop_predicting()
        else:
            self.predictor.add(t, theta)
            self._predicting = True

    def set_trajectory(self, trajectory: Trajectory) -> None:
        """Follow ``trajectory`` from the next window on (it replaces scalar setpoints)."""
        self.stop_predicting()
        self._trajectory = trajectory

    def stop_predicting(self) -> None:
        """Forget the scalar history: the newest scalar is held flat."""
        if self._predicting:
            self.predictor.reset()
        self._predicting = False

    @property
    def predicting(self) -> bool:
        """Tell whether the preview is extrapolated from scalar setpoints now."""
        return self._predicting

    def angles(self, times: np.ndarray) -> np.ndarray:
        """Return the angle reference [rad] at ``times`` [s]."""
        if self._predicting:
            return self.predictor.predict(times)
        if self._trajectory is not None:
            return self._trajectory.at(times)
        return np.full(np.shape(times), self._theta)

    def window(self, t: float) -> np.ndarray:
        """Return the angles [rad] at ``t`` [s] and over the horizon; a trajectory's are kept."""
        refs = self.angles(t + self.offsets)
        if self._trajectory is not None:
            self._window = refs
        return refs

    def setpoint_at(self, t: float) -> float:
        """Return the angle setpoint [rad] at ``t`` [s]: the trajectory's, else the scalar."""
        if self._trajectory is not None:
            return float(self._trajectory.at(t))
        return self._theta

    @property
    def largest_angle(self) -> float:
        """Largest ``|angle|`` [rad] of the newest window (or the scalar setpoint)."""
        return max(map(abs, self._window.tolist()))
