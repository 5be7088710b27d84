"""
Bridge core (no ROS): one raw device frame -> a calibrated joint sample in SI units.

Used by the ``sensor_bridge`` node for every backend and by the offline runner, so both see
exactly the same angle, velocity estimate and temperatures.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

from .calibration import Calibration, calibration_from_values
from .velocity import VelocityEstimator
from ..config.spec import Spec
from ..control.joint_sample import JointSample
from ..layouts import DeviceSample, LayoutError

BRIDGE = [
    Spec('bridge.counts_per_rev', int, 2048, 'encoder counts per joint revolution', '', 1, 2**30),
    Spec('bridge.angle_offset', float, 0.0, 'subtracted from the scaled encoder angle', 'rad',
         -10.0, 10.0),
    Spec('bridge.angle_sign', float, 1.0, '+1 or -1: encoder direction against REP-103 theta', '',
         -1.0, 1.0),
    Spec('bridge.temperature_gain_1', float, 1.0, 'IR 1 reading -> degC gain', '', -100.0, 100.0),
    Spec('bridge.temperature_gain_2', float, 1.0, 'IR 2 reading -> degC gain', '', -100.0, 100.0),
    Spec('bridge.temperature_offset_1', float, 0.0, 'IR 1 offset added after the gain', 'degC',
         -500.0, 500.0),
    Spec('bridge.temperature_offset_2', float, 0.0, 'IR 2 offset added after the gain', 'degC',
         -500.0, 500.0),
    Spec('bridge.temperature_variance', float, 0.0225,
         'variance reported on the temperature topics', 'degC^2', 0.0, 1e4),
    Spec('bridge.velocity_accel_sigma', float, 0.2, 'process noise of the velocity Kalman filter',
         'rad/s^2', 1e-6, 1e6),
]


class FrameError(ValueError):
    """A device frame that cannot be trusted (wrong size, non-finite values)."""


class SampleProcessor:
    """Calibration + velocity estimate for a stream of ``[t, counts, ir1, ir2]`` frames."""

    def __init__(self, calibration: Calibration, Ts: float, accel_sigma: float = 0.2):
        self.calibration = calibration
        self.velocity = VelocityEstimator(Ts, calibration.angle_resolution, accel_sigma)

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> 'SampleProcessor':
        return cls(calibration_from_values(values), 1.0 / values['sample_rate'],
                   values['bridge.velocity_accel_sigma'])

    def process(self, frame: Sequence[float]) -> JointSample:
        """Calibrate one ``device/sample`` frame (:class:`~scp_ros.layouts.DeviceSample`)."""
        try:
            values = DeviceSample.values_of(frame)
        except LayoutError as exc:
            raise FrameError(f'device frame: {exc}') from None
        if not all(math.isfinite(x) for x in values):
            raise FrameError(f'device frame has non-finite values: {list(frame)}')
        t, counts, ir_1, ir_2 = values   # DeviceSample's fields, in wire order
        cal = self.calibration
        theta = cal.angle(counts)
        return JointSample(t, theta, self.velocity.update(t, theta),
                           cal.temperature(0, ir_1), cal.temperature(1, ir_2))
