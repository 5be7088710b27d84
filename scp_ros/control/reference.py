"""
The joint's reference as one control step sees it: the horizon's angles and the schedule.

The angle is a held scalar setpoint, a stream of scalar setpoints with their times (previewed
by :class:`~scp_ros.control.reference_predictor.ReferencePredictor`), or a
:class:`~scp_ros.control.setpoints.Trajectory` of absolute times; the newest of them counts.
At each sample time ``t`` the step takes :meth:`Reference.sample`: the angles at ``t`` and over
the horizon (``t + offsets``) and the value of a :class:`~scp_ros.layouts.Schedule` of the
temperature offset or stiffness at ``t``, in one compiled call. The ``mpc_controller`` node
and the offline runner hand their setpoints to the same object, so both run the same reference
sample for sample.
"""
from __future__ import annotations

import math

import numpy as np

from .reference_predictor import ReferencePredictor
from .setpoints import Trajectory
from ..compiled import compiled, entry_point
from ..layouts import Schedule


# the table of no trajectory / no schedule: times and values without rows
NO_TABLE = (np.zeros(0), np.zeros(0))


class Reference:
    """Angle setpoints and the temperature-offset / stiffness schedule (module docstring)."""

    def __init__(self, offsets: np.ndarray, predictor: ReferencePredictor):
        self.offsets = np.ascontiguousarray(offsets, dtype=float)   # s: now, then the horizon
        self.predictor = predictor
        self.schedule: Schedule | None = None
        self._trajectory: Trajectory | None = None
        self._theta = 0.0               # rad, the newest scalar setpoint
        self._predicting = False
        self._largest = 0.0             # rad, the largest |angle| the ranges are judged at
        self._angles = np.zeros(self.offsets.shape)   # rad, the array sample() writes
        self._table = NO_TABLE          # the trajectory's times [s] and angles [rad]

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

    def sample(self, t: float) -> tuple[np.ndarray, float]:
        """
        Return the angles [rad] at ``t`` [s] and over the horizon, and the schedule's value.

        A trajectory's window is kept (:attr:`largest_angle`); the array is the reference's
        own, rewritten by the next sample (the preview's excepted). The value is the
        schedule's at ``t``, as ``Schedule.at`` gives it (nan without a schedule).
        """
        if self._predicting:     # float64, contiguous: the compiled step reads it unchecked
            refs = np.ascontiguousarray(self.predictor.predict(t + self.offsets), dtype=float)
            scheduled = interpolate_at(t, *self._schedule_table) if self._schedule else math.nan
            return refs, scheduled
        following = self._trajectory is not None
        largest, scheduled = _interpolate_sample(t, self.offsets, following, self._theta,
                                                 *self._table, self._angles,
                                                 *self._schedule_table)
        if following:
            self._largest = largest
        return self._angles, scheduled

    @property
    def schedule(self) -> Schedule | None:
        """Return the temperature-offset / stiffness schedule in force (None: a scalar)."""
        return self._schedule

    @schedule.setter
    def schedule(self, schedule: Schedule | None) -> None:
        self._schedule = schedule
        self._schedule_table = (NO_TABLE if schedule is None else (
            np.ascontiguousarray(schedule.times, dtype=float),
            np.ascontiguousarray(schedule.values, dtype=float)))

    def setpoint_at(self, t: float) -> float:
        """Return the angle setpoint [rad] at ``t`` [s]: the trajectory's, else the scalar."""
        if self._trajectory is not None:
            return float(self._trajectory.at(t))
        return self._theta

    @property
    def largest_angle(self) -> float:
        """Largest ``|angle|`` [rad] of the newest window (or the scalar setpoint)."""
        return self._largest


@compiled('UniTuple(float64, 2)(float64, float64[::1], boolean, float64, float64[::1], '
          'float64[::1], float64[::1], float64[::1], float64[::1])')
def interpolate_sample(t, offsets, following, theta, times, angles, out, s_times, s_values):
    """
    Write the angles [rad] at ``t + offsets`` [s] into ``out``: ``theta``, or ``following``.

    Following, the trajectory ``angles`` at ``times`` (numpy's interp: flat beyond). Return the
    largest ``|angle|`` written and the schedule ``s_values`` at ``t`` (nan: no rows).
    """
    largest = abs(theta)
    if following:
        out[:] = np.interp(t + offsets, times, angles)
        largest = 0.0
        for i in range(out.shape[0]):
            largest = max(largest, abs(out[i]))
    else:
        out[:] = theta
    scheduled = np.interp(t, s_times, s_values) if s_times.shape[0] else math.nan
    return largest, scheduled


@compiled('float64(float64, float64[::1], float64[::1])')
def interpolate_at(t, times, values):
    """Return the value at ``t`` of ``values`` at ``times`` (numpy's interp: flat beyond)."""
    return np.interp(t, times, values)


# the per-sample call (every argument is the reference's own, of the signature above)
_interpolate_sample = entry_point(interpolate_sample)
