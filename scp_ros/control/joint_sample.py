"""The controller's input: one calibrated, time-stamped sample of the joint (SI units, degC)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class JointSample:
    """One calibrated sample: time [s], angle [rad], velocity [rad/s], temperatures [degC]."""

    t: float
    theta: float
    thetadot: float
    T1: float
    T2: float
