"""``std_msgs`` messages of the :mod:`scp_ros.layouts` that need more than ``data``."""
from __future__ import annotations

from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout

from ..layouts import (ArrayLayout, pack_rows, pack_values, Schedule, unpack_rows,
                       unpack_values)


def fill_rows(msg: Float64MultiArray, rows, joints) -> Float64MultiArray:
    """Fill ``msg`` in place with a row per joint (:func:`scp_ros.layouts.pack_rows`)."""
    return _fill(msg, *pack_rows(rows, joints))


def fill_values(msg: Float64MultiArray, rows, joints) -> Float64MultiArray:
    """Fill ``msg`` in place with a row of field values per joint (:func:`~.pack_values`)."""
    return _fill(msg, *pack_values(rows, joints))


def _fill(msg: Float64MultiArray, dims, data) -> Float64MultiArray:
    if len(msg.layout.dim) != len(dims):
        msg.layout.dim = [MultiArrayDimension(label=lb, size=n, stride=st) for lb, n, st in dims]
    msg.data = data
    return msg


def rows_of(msg: Float64MultiArray, layout: type[ArrayLayout], joints, topic: str = '') -> list:
    """Read one ``layout`` per joint from ``msg``; a wrong layout raises LayoutError naming it."""
    return unpack_rows(layout, _dims(msg), msg.data, joints, topic)


def values_of(msg: Float64MultiArray, layout: type[ArrayLayout], joints,
              topic: str = '') -> list[list[float]]:
    """Read a row of ``layout``'s field values per joint from ``msg`` (checked as rows_of)."""
    return unpack_values(layout, _dims(msg), msg.data, joints, topic)


def _dims(msg: Float64MultiArray) -> list[tuple[str, int, int]]:
    return [(d.label, int(d.size), int(d.stride)) for d in msg.layout.dim]


def schedule_message(schedule: Schedule) -> Float64MultiArray:
    """Return the ``setpoint/schedule`` message of ``schedule``."""
    dims = [MultiArrayDimension(label=label, size=size, stride=stride)
            for label, size, stride in schedule.dims()]
    return Float64MultiArray(layout=MultiArrayLayout(dim=dims, data_offset=0),
                             data=schedule.to_array())


def schedule_from_message(msg: Float64MultiArray) -> Schedule:
    """Read a ``setpoint/schedule`` message; a bad layout raises LayoutError naming it."""
    return Schedule.from_array(_dims(msg), msg.data, int(msg.layout.data_offset))
