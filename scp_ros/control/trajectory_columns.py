"""
The columns of a ``setpoint/trajectory`` (a JointTrajectory) that belong to a controller's joints.

As ros2_control's joint_trajectory_controller, a trajectory may carry any subset of the joints
(and columns of joints served elsewhere, ignored); it must name at least one of them. A column
``<joint>/stiffness`` or ``<joint>/temperature_offset`` (the old schedule encoding) is refused by
name: schedules go on ``setpoint/schedule``.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from ..layouts import SCHEDULE_QUANTITIES, SCHEDULE_TOPIC


def joint_columns(names: Sequence[str], times: Sequence[float],
                  positions: Sequence[Sequence[float]],
                  joints: Sequence[str]) -> dict[str, np.ndarray]:
    """
    Return ``{joint: angles [rad]}`` for each of ``joints`` named in ``names``.

    ``times`` [s] are the points' absolute times, ``positions`` a row per point with one value
    per name. Raises ValueError naming what is wrong (no joint of ours, no points, ragged rows,
    non-finite times, a schedule column).
    """
    names = list(names)
    mine = [j for j in joints if j in names]
    if not mine:
        wanted = repr(joints[0]) if len(joints) == 1 else f'any of {list(joints)}'
        raise ValueError(f'joint_names {names} do not contain {wanted}')
    if not len(positions):
        raise ValueError('no points')
    if any(len(row) != len(names) for row in positions):
        raise ValueError(f'every point needs {len(names)} positions')
    cols = np.array(positions, dtype=float).reshape(len(positions), len(names))
    if not np.all(np.isfinite(np.asarray(times, dtype=float))):
        raise ValueError('non-finite times')
    columns = {f'{j}/{k}' for j in joints for k in SCHEDULE_QUANTITIES}
    schedules = [n for n in names if n in columns]
    if schedules:
        raise ValueError(f'column {schedules[0]!r}: a stiffness or T_s schedule goes on '
                         f'{SCHEDULE_TOPIC}, not in the trajectory')
    return {j: cols[:, names.index(j)] for j in mine}
