"""QoS of the graph (REP-2003) and a subscription that follows its publishers' reliability."""
from __future__ import annotations

from typing import Callable

from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


# REP-2003. Publishers of streams: reliable and volatile, so `ros2 topic echo`, rosbag2 and
# Foxglove get live data, not a replay; the depth covers a subscriber that lags for a while.
STREAM_PUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.VOLATILE)
# Subscriptions of the control loop start reliable (the graph's own publishers: lossless in
# lockstep once the start-up handshake has matched them) and follow their publishers, so a
# best-effort driver (SensorDataQoS) is taken too: see StreamSubscription.
SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
# Commands and setpoints: reliable, volatile: what `ros2 topic pub` offers by default.
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)


class StreamSubscription:
    """
    A stream subscription whose reliability follows its publishers.

    As rosbag2's recorder does: reliable while every publisher offers reliable, best effort as soon
    as one offers only best effort (a reliable subscription would not match it at all). Checked
    every ``FOLLOW_PERIOD`` s on the wall clock; switching recreates the subscription.
    """

    FOLLOW_PERIOD = 0.5

    def __init__(self, node: Node, msg_type, topic: str, callback, depth: int = 5):
        self.node, self.msg_type, self.topic, self._callback = node, msg_type, topic, callback
        self.depth = depth
        self.resolved = node.resolve_topic_name(topic)
        self.reliable = True
        self.sub = self._create()
        node.create_timer(self.FOLLOW_PERIOD, self._follow,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _create(self):
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.depth,
                         reliability=ReliabilityPolicy.RELIABLE if self.reliable
                         else ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)
        # no middleware-event handlers: following the publishers is this class's QoS handling,
        # and rclpy's EventsExecutor raised InvalidHandle out of spin_once (the node died) when
        # an incompatible-QoS event was still queued for the subscription a switch destroyed
        return self.node.create_subscription(
            self.msg_type, self.topic, self._callback, qos,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))

    def _follow(self) -> None:
        offered = [i.qos_profile.reliability
                   for i in self.node.get_publishers_info_by_topic(self.resolved)]
        if not offered:
            return
        reliable = all(r == ReliabilityPolicy.RELIABLE for r in offered)
        if reliable != self.reliable:
            self.reliable = reliable
            self.node.destroy_subscription(self.sub)
            self.sub = self._create()
            kind = 'reliable' if reliable else 'best effort'
            self.node.get_logger().info(f'{self.resolved}: subscribed {kind} '
                                        'to match its publishers')

    def get_publisher_count(self) -> int:
        return self.sub.get_publisher_count()

    @property
    def callback(self) -> Callable:
        """Return the callback as the executor calls it (through the node's guard, if any)."""
        return self.sub.callback
