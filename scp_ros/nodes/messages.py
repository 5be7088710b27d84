"""``std_msgs`` messages of the :mod:`scp_ros.layouts` that need more than ``data``."""
from __future__ import annotations

from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout

from ..layouts import ArrayLayout, pack_rows, Schedule, unpack_rows


def fill_rows(msg: Float64MultiArray, rows, joints) -> Float64MultiArray:
    """Fill ``msg`` in place with a row per joint (:func:`scp_ros.layouts.pack_rows`)."""
    dims, data = pack_rows(rows, joints)
    if len(msg.layout.dim) != len(dims):
        msg.layout.dim = [MultiArrayDimension(label=lb, size=n, stride=st) for lb, n, st in dims]
    msg.data = data
    return msg


def rows_of(msg: Float64MultiArray, layout: type[ArrayLayout], joints, topic: str = '') -> list:
    """Read one ``layout`` per joint from ``msg``; a wrong layout raises LayoutError naming it."""
    dims = [(d.label, int(d.size), int(d.stride)) for d in msg.layout.dim]
    return unpack_rows(layout, dims, msg.data, joints, topic)


def schedule_message(schedule: Schedule) -> Float64MultiArray:
    """Return the ``setpoint/schedule`` message of ``schedule``."""
    dims = [MultiArrayDimension(label=label, size=size, stride=stride)
            for label, size, stride in schedule.dims()]
    return Float64MultiArray(layout=MultiArrayLayout(dim=dims, data_offset=0),
                             data=schedule.to_array())


def schedule_from_message(msg: Float64MultiArray) -> Schedule:
    """Read a ``setpoint/schedule`` message; a bad layout raises LayoutError naming it."""
    dims = [(d.label, int(d.size), int(d.stride)) for d in msg.layout.dim]
    return Schedule.from_array(dims, msg.data, int(msg.layout.data_offset))
