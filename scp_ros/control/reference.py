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
from ..compiled import compiled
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
        self._largest = 0.0             # rad, the largest |angle| the ranges are judged at
        self._angles = np.zeros(offsets.shape)   # rad, the array window() writes
        self._table = (np.zeros(1), np.zeros(1))   # the trajectory's times [s] and angles [rad]

    def set_angle(self, theta: float, t: float | None = None) -> None:
        """
        Hold the scalar ``theta`` [rad] (it replaces a trajectory).

        With its time ``t`` [s] it joins the predictor's history and the preview is extrapolated.
        """
        self._trajectory = None
        self._theta = theta
        self._largest = abs(theta)
        if t is None:
            self.stop_predicting()
        else:
            self.predictor.add(t, theta)
            self._predicting = True

    def set_trajectory(self, trajectory: Trajectory) -> None:
        """Follow ``trajectory`` from the next window on (it replaces scalar setpoints)."""
        self.stop_predicting()
        self._trajectory = trajectory
        self._table = (np.ascontiguousarray(trajectory.times, dtype=float),
                       np.ascontiguousarray(trajectory.angles, dtype=float))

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
        """
        Return the angles [rad] at ``t`` [s] and over the horizon; a trajectory's are kept.

        The array is the reference's own, rewritten by the next window (the preview's excepted).
        """
        if self._predicting:
            return self.predictor.predict(t + self.offsets)
        refs = self._angles
        if self._trajectory is not None:
            self._largest = interpolate_window(t, self.offsets, *self._table, refs)
        else:
            refs.fill(self._theta)
        return refs

    @property
    def schedule(self) -> Schedule | None:
        """Return the temperature-offset / stiffness schedule in force (None: a scalar)."""
        return self._schedule

    @schedule.setter
    def schedule(self, schedule: Schedule | None) -> None:
        self._schedule = schedule
        if schedule is not None:
            self._schedule_table = (np.ascontiguousarray(schedule.times, dtype=float),
                                    np.ascontiguousarray(schedule.values, dtype=float))

    def scheduled(self, t: float) -> float:
        """Return the schedule's value at ``t`` [s], as ``Schedule.at`` gives it."""
        return interpolate_at(t, *self._schedule_table)

    def setpoint_at(self, t: float) -> float:
        """Return the angle setpoint [rad] at ``t`` [s]: the trajectory's, else the scalar."""
        if self._trajectory is not None:
            return float(self._trajectory.at(t))
        return self._theta

    @property
    def largest_angle(self) -> float:
        """Largest ``|angle|`` [rad] of the newest window (or the scalar setpoint)."""
        return self._largest


@compiled('float64(float64, float64[::1], float64[::1], float64[::1], float64[::1])')
def interpolate_window(t, offsets, times, angles, out):
    """
    Write the angles [rad] at ``t + offsets`` [s] into ``out`` (numpy's interp: flat beyond).

    Return the largest ``|angle|`` among them.
    """
    out[:] = np.interp(t + offsets, times, angles)
    largest = 0.0
    for i in range(out.shape[0]):
        largest = max(largest, abs(out[i]))
    return largest


@compiled('float64(float64, float64[::1], float64[::1])')
def interpolate_at(t, times, values):
    """Return the value at ``t`` of ``values`` at ``times`` (numpy's interp: flat beyond)."""
    return np.interp(t, times, values)
