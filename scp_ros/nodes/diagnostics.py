"""Diagnostics on /diagnostics: levels, status messages, readiness and paced reports."""
from __future__ import annotations

import math
import time
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node


# Diagnostic levels as ints (the message constants are bytes); diagnostic_status converts.
OK, WARN, ERROR, STALE = (int.from_bytes(level, 'little') for level in (
    DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR, DiagnosticStatus.STALE))


def diagnostic_status(node: Node, level: int, message: str, values: dict[str, Any],
                      hardware_id: str = '') -> DiagnosticStatus:
    """One DiagnosticStatus named after the node's fully qualified name."""
    return DiagnosticStatus(level=bytes([level]), name=node.get_fully_qualified_name(),
                            message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])


def joint_diagnostic_status(node: Node, joint: str, level: int, message: str,
                            values: dict[str, Any], hardware_id: str = '') -> DiagnosticStatus:
    """One joint's DiagnosticStatus, named ``<node>: <joint>`` (one per joint served)."""
    status = diagnostic_status(node, level, message, values, hardware_id)
    status.name = f'{status.name}: {joint}'
    return status


def publish_diagnostics(node: Node, publisher, statuses: list[DiagnosticStatus]) -> None:
    msg = DiagnosticArray()
    msg.header.stamp = node.get_clock().now().to_msg()
    msg.status = statuses
    publisher.publish(msg)


class ReadyReporter:
    """
    Reports a node's readiness on /diagnostics (value ``ready``), at once when it turns true.

    ``plant_sim`` starts only when every node it waits for said so. ``ready()`` checks the node's
    own endpoints are matched (discovery under load can take seconds).
    """

    def __init__(self, node: Node, ready: Callable[[], bool], publish: Callable[[], None]):
        self.ready = ready
        self.publish = publish
        self.reported = False
        node.create_timer(0.1, self._check, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _check(self) -> None:
        if not self.reported and self.ready():
            self.reported = True
            self.publish()


class PacedDiagnostics:
    """
    Publishes a node's diagnostics about once per ``period`` s.

    Preferably right after the node's work for a sample (:meth:`after_sample`), so building the
    message never delays the next sample's path through the loop; a timer publishes when no samples
    flow.
    """

    IDLE_CHECK = 0.1   # s: a stalled loop delays diagnostics by at most this much

    def __init__(self, node: Node, publish: Callable[[], None], period: float = 1.0):
        self.publish = publish
        self.period = period
        self.last = -math.inf
        node.create_timer(self.IDLE_CHECK, self._idle,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def after_sample(self) -> None:
        if time.monotonic() - self.last >= self.period:
            self.now()

    def now(self) -> None:
        """Publish at once (a state change worth reporting without delay)."""
        self.last = time.monotonic()
        self.publish()

    def _idle(self) -> None:
        if time.monotonic() - self.last >= self.period + self.IDLE_CHECK:
            self.now()
