"""Conversions between ROS time stamps and seconds."""
from __future__ import annotations

from builtin_interfaces.msg import Time


def to_seconds(stamp) -> float:
    """builtin_interfaces/Time or Duration -> seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def to_stamp(t: float) -> Time:
    """Seconds -> builtin_interfaces/Time (rounded to the nanosecond; before 0: negative sec)."""
    ns = int(round(t * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
