"""
One ``/clock`` subscription per clock topic for all the nodes of one process.

rclpy gives every node a time source with its own ``/clock`` subscription: composed, a lockstep
graph's clock message was taken, deserialized and handled once per node (three times per sample
for one joint). :func:`share_clocks` gives the nodes of one process one subscription per clock
topic (``/clock``, or ``<ns>/clock`` where it is remapped) that sets every one of their clocks.
Each node's ``use_sim_time`` still decides whether its clock follows, also when it is set while
the node runs: a node that does not use sim time is not fed.
"""
from __future__ import annotations

from typing import Callable, Sequence

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from rclpy.time_source import CLOCK_TOPIC, TimeSource
from rosgraph_msgs.msg import Clock

# rclpy's own time source subscribes with this QoS
CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)


class ClockFeed:
    """
    One subscription to a clock topic handing each message to the time sources following it.

    The subscription is on ``owner`` and exists while at least one time source follows.
    """

    def __init__(self, owner: Node, topic: str):
        self.owner = owner
        self.topic = topic
        self.followers: list[TimeSource] = []
        self.subscription: Subscription | None = None

    def follow(self, source: TimeSource) -> None:
        if source not in self.followers:
            self.followers.append(source)
        if self.subscription is None:
            self.subscription = self.owner.create_subscription(Clock, self.topic, self._on_clock,
                                                               CLOCK_QOS)

    def unfollow(self, source: TimeSource) -> None:
        if source in self.followers:
            self.followers.remove(source)
        if not self.followers and self.subscription is not None:
            self.owner.destroy_subscription(self.subscription)
            self.subscription = None

    def _on_clock(self, msg: Clock) -> None:
        for source in self.followers:
            source.clock_callback(msg)


class FedTimeSource(TimeSource):
    """A node's time source that a :class:`ClockFeed` sets instead of a subscription of its own."""

    def __init__(self, feed: ClockFeed, node: Node):
        self.feed = feed
        super().__init__(node=node)

    @TimeSource.ros_time_is_active.setter
    def ros_time_is_active(self, enabled: bool) -> None:
        TimeSource.ros_time_is_active.fset(self, enabled)
        if enabled:
            self.feed.follow(self)
        else:
            self.feed.unfollow(self)

    def _subscribe_to_clock_topic(self) -> None:
        """Subscribe nothing: the feed delivers the clock (rclpy calls this on enabling)."""

    def detach_node(self) -> None:
        self.feed.unfollow(self)
        super().detach_node()


def share_clocks(nodes: Sequence[Node], stop_rank: Callable[[Node], int]) -> list[ClockFeed]:
    """
    Give ``nodes`` one clock subscription per clock topic; return the feeds.

    Call before spinning. Each topic's subscription goes on the node of that topic that stops
    last (highest ``stop_rank``), so it is there for as long as any of them runs. Each node's
    own time source is replaced by a :class:`FedTimeSource` with the same clocks, time and
    ``use_sim_time``.
    """
    groups: dict[str, list[Node]] = {}
    for node in nodes:
        groups.setdefault(node.resolve_topic_name(CLOCK_TOPIC), []).append(node)
    feeds = []
    for topic, group in groups.items():
        feed = ClockFeed(max(group, key=stop_rank), topic)
        for node in group:
            _feed(node, feed)
        feeds.append(feed)
    return feeds


def _feed(node: Node, feed: ClockFeed) -> None:
    """Replace rclpy's time source of ``node`` (it is private to rclpy's Node) by a fed one."""
    own = node._time_source
    own.detach_node()
    node.remove_on_set_parameters_callback(own._on_parameter_event)
    fed = FedTimeSource(feed, node)
    fed._last_time_set = own._last_time_set
    for clock in own._associated_clocks:
        fed.attach_clock(clock)
    node._time_source = fed
