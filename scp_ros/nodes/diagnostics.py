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
    Reports a node's readiness on /diagnostics (value ``ready``), at once each time it turns true.

    ``plant_sim`` starts only when every node it waits for says so in its newest status.
    ``ready()`` checks the node's own endpoints are matched (discovery under load can take
    seconds); it can turn false again before the start (a subscriber discovered, not yet matched).
    """

    def __init__(self, node: Node, ready: Callable[[], bool], publish: Callable[[], None]):
        self.ready = ready
        self.publish = publish
        self.reported = False
        node.create_timer(0.1, self._check, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _check(self) -> None:
        ready = self.ready()
        if ready and not self.reported:
            self.publish()
        self.reported = ready


class AwaitedNodes:
    """The nodes a start waits for, by fully qualified name, and which say ``ready`` now."""

    def __init__(self, names):
        self.names = set(names)
        self.ready: set[str] = set()

    def take(self, msg: DiagnosticArray) -> None:
        """Take each awaited node's newest ``ready`` value from one /diagnostics message."""
        for status in msg.status:
            if status.name not in self.names:
                continue
            for kv in status.values:
                if kv.key == 'ready':
                    if kv.value == 'True':
                        self.ready.add(status.name)
                    else:
                        self.ready.discard(status.name)

    def all_ready(self) -> bool:
        """Tell whether every awaited node's newest status said ready."""
        return self.ready == self.names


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
