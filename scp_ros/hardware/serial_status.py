"""
What a serial device reports about itself, for the bridge's /diagnostics.

The device's own protections (its over-temperature trip, its duty ceiling) from a sample's
flags, and the link's state and counters as one status.
"""
from __future__ import annotations

from typing import Any

from . import protocol


def device_protection_status(flags: int, device: protocol.VersionFrame | None) -> tuple[int, str]:
    """
    Summarise what a sample's flags say about the device's own protections.

    Return a diagnostic level (0 OK, 1 WARN, 2 ERROR) and a message ('' when none acted).
    """
    tripped = [
        i for i, bit in ((1, protocol.FLAG_TRIP_1), (2, protocol.FLAG_TRIP_2)) if flags & bit
    ]
    if tripped:
        limit = f' at its {device.trip_c:.2f} degC limit' if device else ''
        return 2, (
            f'device over-temperature trip of bundle {" and ".join(map(str, tripped))}{limit}: '
            'both outputs off on the device, latched until a reset frame '
            '(refused while still hot) or a power cycle'
        )
    if flags & protocol.FLAG_CLAMPED:
        ceiling = f' {device.ceiling:g}' if device else ''
        return 1, f'device clamped a duty to its ceiling{ceiling}'
    return 0, ''


def serial_status(link, flags: int, device_counts: dict[str, Any], level: int, message: str,
                  last_error: str) -> tuple[int, str, dict[str, Any]]:
    """
    Return the bridge's level, message and values with the serial device's status folded in.

    ``link`` is the :class:`~scp_ros.hardware.serial_link.SerialLink`, ``flags`` the newest
    sample's device flags; the worse of the bridge's and the device's level wins, and a link
    that is not connected is ERROR (zero heating).
    """
    values = {'link_state': link.state, 'device': link.device.name if link.device else '',
              'device_flags': flags, **device_counts,
              'device_trip_limit': link.device_trip_limit, 'device_ceiling': link.device_ceiling,
              **{f'link.{k}': c for k, c in link.all_counters().items()}}
    d_level, d_message = device_protection_status(flags, link.device)
    if d_level > level or (d_level == level and d_level > 0):
        level, message = max(level, d_level), d_message
    if link.state != 'connected':
        level = 2
        message = f'device disconnected ({link.state}): zero heating; {last_error}'
    return level, message, values
