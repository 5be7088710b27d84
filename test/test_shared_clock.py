"""
The nodes of one process share one subscription per clock topic (scp_ros.nodes.shared_clock).

Every node's clock follows its clock topic, a namespace remapped to ``<ns>/clock`` its own,
and each node's ``use_sim_time`` still decides, also when set while running. In-process nodes
in their own ROS domain (test/ros_domains.py), localhost only.
"""
from __future__ import annotations

import os
import time

import pytest
import ros_domains

pytestmark = [pytest.mark.ros, pytest.mark.timeout(60)]
DOMAIN = ros_domains.claim()


def check_shared_clocks(domain: int) -> None:
    """Run the whole check in ROS domain ``domain`` (one context, stopped on return)."""
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock

    from scp_ros.nodes.shared_clock import CLOCK_QOS, share_clocks
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    sim = [Parameter('use_sim_time', value=True)]
    try:
        a, b, c = (rclpy.create_node(n, context=context, parameter_overrides=sim)
                   for n in ('a', 'b', 'c'))
        d = rclpy.create_node('d', namespace='/other', context=context, parameter_overrides=sim,
                              cli_args=['--ros-args', '-r', '/clock:=/other/clock'])
        nodes = [a, b, c, d]
        feeds = share_clocks(nodes, nodes.index)
        assert sorted((f.topic, f.owner.get_name()) for f in feeds) == [
            ('/clock', 'c'), ('/other/clock', 'd')]
        source = rclpy.create_node('source', context=context)
        pubs = {topic: source.create_publisher(Clock, topic, CLOCK_QOS)
                for topic in ('/clock', '/other/clock')}
        executor = SingleThreadedExecutor(context=context)
        for node in [*nodes, source]:
            executor.add_node(node)

        def now(node) -> float:
            return node.get_clock().now().nanoseconds * 1e-9

        def publish_until(times: dict, expect: dict) -> None:
            """Publish the clock topics' times until every node's clock reads as expected."""
            end = time.monotonic() + 10.0
            while time.monotonic() < end:
                for topic, t in times.items():
                    msg = Clock()
                    msg.clock.sec, msg.clock.nanosec = int(t), int(round(t % 1 * 1e9))
                    pubs[topic].publish(msg)
                executor.spin_once(timeout_sec=0.05)
                if all(expect[n](now(n)) for n in expect):
                    return
            pytest.fail(f'clocks {[(n.get_name(), now(n)) for n in expect]} after {times}')

        def at(t):
            return lambda x: abs(x - t) < 1e-6

        def wall(x):
            return abs(x - time.time()) < 5.0
        publish_until({'/clock': 12.5, '/other/clock': 7.0},
                      {a: at(12.5), b: at(12.5), c: at(12.5), d: at(7.0)})
        # one subscription per clock topic, not one per node
        assert source.count_subscribers('/clock') == 1
        assert source.count_subscribers('/other/clock') == 1
        # a node leaving sim time reads the wall clock, the others still follow
        b.set_parameters([Parameter('use_sim_time', value=False)])
        publish_until({'/clock': 20.0}, {a: at(20.0), b: wall, c: at(20.0)})
        # also when the node holding the subscription leaves sim time
        c.set_parameters([Parameter('use_sim_time', value=False)])
        publish_until({'/clock': 30.0}, {a: at(30.0), b: wall, c: wall})
        # nobody on sim time: no subscription; back on it: followed again
        a.set_parameters([Parameter('use_sim_time', value=False)])
        assert feeds[0].subscription is None and not feeds[0].followers
        b.set_parameters([Parameter('use_sim_time', value=True)])
        publish_until({'/clock': 40.0}, {a: wall, b: at(40.0), c: wall})
        assert source.count_subscribers('/clock') == 1
        executor.shutdown(timeout_sec=1.0)
        for node in [*nodes, source]:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_composed_nodes_follow_one_clock_subscription_per_clock_topic():
    check_shared_clocks(DOMAIN)
