"""
A simulated robot: one :class:`~scp_ros.sim.rig.SimulatedRig` per joint, stepped together.

What ``plant_sim`` does per joint, without ROS: each joint's rig from its own config
(``config.for_joint(j)``: its own plant values and seed), the duties it holds, the device's
output watchdog and the counts of refused duty rows. A single joint (``joints`` empty) is a robot
of one joint; every method then deals in one row, exactly the single-joint topics.

Per sample: :meth:`SimulatedRobot.frames` and :meth:`SimulatedRobot.ground_truth` give a row per
joint (the fields of :class:`~scp_ros.layouts.DeviceSample`, :class:`~scp_ros.layouts.GroundTruth`
in wire order), :meth:`SimulatedRobot.command` takes one ``device/pwm`` message read as a row of
:class:`~scp_ros.layouts.Duties` values per joint, and :meth:`SimulatedRobot.step` holds every
joint's duties for one sample.
"""
from __future__ import annotations

import math
from typing import Callable, Sequence, TYPE_CHECKING

import numpy as np

from .device_watchdog import DeviceWatchdog
from .rig import SimulatedRig

if TYPE_CHECKING:  # the config is built above this layer; only its type is used here
    from ..config.loader import JointConfig


class SimulatedJoint:
    """One joint of the robot: its rig, the duties it holds, its device watchdog, its counts."""

    def __init__(self, name: str, rig: SimulatedRig, device_timeout: float):
        self.name = name
        self.rig = rig
        self.watchdog = DeviceWatchdog(device_timeout)
        self.duty = np.zeros(2)
        self.bad_commands = 0   # device/pwm messages that gave this joint zero heating
        self.last_error = ''

    def command(self, row: Sequence[float] | None, now: float, why: str = '') -> str | None:
        """
        Hold ``row``'s duties from ``now`` [s] (monotonic); return why refused, else None.

        ``row``: the :class:`~scp_ros.layouts.Duties` values in wire order.

        ``None`` (the message could not be read, ``why``) or a non-finite duty: zero heating for
        this joint, counted.
        """
        error = None
        if row is None:
            error = why
        elif not all(math.isfinite(d) for d in row):
            error = f'device/pwm must be 2 finite duties, got {list(row)}'
        if error is None:
            self.duty = np.asarray(row, dtype=float)
        else:
            self.bad_commands += 1
            self.last_error = error
            self.duty = np.zeros(2)
        self.watchdog.command(self.duty, now)
        return error

    def zero(self, now: float) -> None:
        """Hold zero heating from ``now`` on (the held command is zero too)."""
        self.duty = np.zeros(2)
        self.watchdog.command(self.duty, now)


class SimulatedRobot:
    """
    Every joint's simulated rig, advanced one sample at a time in the order of ``joints``.

    ``joints`` is the params' ``joints`` (empty: one joint named ``joint_name``, the
    single-joint topics); :attr:`joints` is what the array topics' label lists.
    """

    def __init__(self, config: JointConfig, device_timeout: float,
                 disturbance: Callable[[float], np.ndarray] | None = None):
        self.joints: tuple[str, ...] = tuple(config.values['joints'])
        self.members = [SimulatedJoint(name, SimulatedRig(config.for_joint(name)), device_timeout)
                        for name in config.joint_names()]
        self.disturbance = disturbance
        self.Ts = self.members[0].rig.Ts
        self.bad_commands = 0   # device/pwm messages refused in part or whole

    @property
    def t(self) -> float:
        """Return the sim time [s] (every joint's rig keeps the same)."""
        return self.members[0].rig.t

    def command(self, rows: Sequence[Sequence[float]] | None, now: float,
                why: str = '') -> list[str]:
        """
        Take one ``device/pwm`` message, read as a row per joint, at ``now`` [s]; return errors.

        ``rows`` None: the message could not be read (``why``), every joint holds zero heating.
        A refused row zeroes only its joint. Each error names its joint when there are several.
        """
        errors = []
        for joint, row in zip(self.members, rows or [None] * len(self.members)):
            error = joint.command(row, now, why)
            if error is not None and rows is not None:
                errors.append(f'{joint.name}: {error}' if self.joints else error)
        if rows is None:
            errors.append(why)
        self.bad_commands += bool(errors)
        return errors

    def hold(self, now: float) -> list[str]:
        """
        Apply every joint's device watchdog at ``now`` [s]; return the joints that just expired.

        Wall clock only: in lockstep a sample waits for its command instead.
        """
        expired = []
        for joint in self.members:
            trips = joint.watchdog.trips
            joint.duty = joint.watchdog.duty(now)
            if joint.watchdog.trips != trips:
                expired.append(joint.name)
        return expired

    def zero(self, now: float) -> None:
        """Hold zero heating on every joint (a lockstep timeout, an exception)."""
        for joint in self.members:
            joint.zero(now)

    def step(self) -> None:
        """Hold every joint's duties for one sample, then add the disturbance (as offline)."""
        for joint in self.members:
            rig = joint.rig
            t = rig.t
            rig.apply(joint.duty)
            if self.disturbance is not None:
                rig.plant.x = rig.plant.x + self.disturbance(t)

    def frames(self, origin: float = 0.0) -> list[list[float]]:
        """Return each joint's DAQ frame now (DeviceSample values), its t shifted by ``origin``."""
        return [_shifted(joint.rig.frame(), origin) for joint in self.members]

    def ground_truth(self, origin: float = 0.0) -> list[list[float]]:
        """Return each joint's true state now (GroundTruth values), its t shifted by ``origin``."""
        return [_shifted(joint.rig.ground_truth(), origin) for joint in self.members]


def _shifted(row: list[float], origin: float) -> list[float]:
    """Return ``row`` (a fresh list of DeviceSample or GroundTruth values) with t += ``origin``."""
    row[0] += origin   # t [s] is the first field of both layouts
    return row
