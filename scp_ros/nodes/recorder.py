"""``recorder``: every topic of one joint (plus ``/clock`` and ``/diagnostics``) into a rosbag2
bag with MCAP storage, written with the ``rosbags`` library (``ros2 bag info``, Foxglove and
PlotJuggler open it). Messages are stored as received (serialized CDR), stamped with the node's
clock (sim time in lockstep). The bag's custom metadata keeps the run's parameters, so
``plot BAG`` can rebuild the offline runner's log and metrics. A callback that raises (a write
that failed) is reported (ERROR on /diagnostics) and stops the node with exit code 1, closing
the bag (:class:`~scp_ros.nodes.common.GuardedNode`, 'exit'): a bag with holes must not look whole.
"""
from __future__ import annotations

import json
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState, Temperature
from std_msgs.msg import Float64, Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from ..params import ParamError
from .common import (COMMAND_QOS, OK, GuardedNode, ReadyReporter, SchemaParameters,
                     diagnostic_status, publish_diagnostics)

# Relative names resolve in the node's namespace.
TOPICS = {
    'joint_states': JointState,
    'bundle_1/temperature': Temperature,
    'bundle_2/temperature': Temperature,
    'setpoint/angle': Float64,
    'setpoint/stiffness': Float64,
    'setpoint/temperature_offset': Float64,
    'setpoint/trajectory': JointTrajectory,
    'pwm_cmd': Float64MultiArray,
    'device/pwm': Float64MultiArray,
    'device/sample': Float64MultiArray,
    'sim/ground_truth': Float64MultiArray,
    'controller/state': Float64MultiArray,
    '/clock': ClockMsg,
    '/diagnostics': DiagnosticArray,
}
# Streams the graph publishes with STREAM_PUB_QOS (transient local): a late match replays their
# history, so a run is recorded from its first sample. The others (setpoints, which `ros2 topic
# pub` offers volatile, and /diagnostics) are recorded volatile.
STREAMS = ('joint_states', 'bundle_1/temperature', 'bundle_2/temperature', 'pwm_cmd', 'device/pwm',
           'device/sample', 'sim/ground_truth', 'controller/state', '/clock')
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
OTHER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                       reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def ros_type_name(cls) -> str:
    module = cls.__module__.split('.')[0]
    return f'{module}/msg/{cls.__name__}'


class Recorder(GuardedNode):
    ON_CALLBACK_ERROR = 'exit'   # no heating output of its own; a broken run must not look whole

    def __init__(self):
        super().__init__('recorder')
        self.params = SchemaParameters(self, ['', 'model', 'plant', 'mpc', 'sim', 'recorder'])
        path = Path(self.params['recorder.path'])
        if path.exists():
            raise ParamError(f"parameter 'recorder.path': {path} exists already; a bag is never overwritten")
        typestore = get_typestore(Stores.ROS2_JAZZY)
        self.writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.writer.set_custom_data('scp_ros.values', json.dumps(self.params.values, sort_keys=True))
        self.writer.set_custom_data('scp_ros.namespace', self.get_namespace())
        self.counts: dict[str, int] = {}
        self.subs = {}
        for topic, cls in TOPICS.items():
            sub = self.create_subscription(cls, topic, lambda data, t=topic: self._on(t, data),
                                           STREAM_QOS if topic in STREAMS else OTHER_QOS, raw=True)
            self.subs[topic] = sub
            name = sub.topic_name
            conn = self.writer.add_connection(name, ros_type_name(cls), typestore=typestore)
            self._conns = getattr(self, '_conns', {})
            self._conns[topic] = conn
            self.counts[topic] = 0
        self.get_logger().info(f'recording {len(TOPICS)} topics into {path}')
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', COMMAND_QOS)
        self.create_timer(1.0, self._diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.ready_reporter = ReadyReporter(self, self.ready, self._diagnostics)

    def ready(self) -> bool:
        """The run's main streams are matched (the rest replay their history when matched)."""
        return all(self.subs[t].get_publisher_count() > 0
                   for t in ('sim/ground_truth', 'joint_states', 'controller/state'))

    def _diagnostics(self) -> None:
        level, message = self.guard_status(OK, 'recording')
        publish_diagnostics(self, self.pub_diag, [diagnostic_status(
            self, level, message, {'messages': sum(self.counts.values()), 'ready': self.ready(),
                                   **{f'count.{t}': c for t, c in self.counts.items()},
                                   **self.guard_values()})])

    def publish_guard_diagnostics(self) -> None:
        self._diagnostics()

    def _on(self, topic: str, data: bytes) -> None:
        self.writer.write(self._conns[topic], self.get_clock().now().nanoseconds, data)
        self.counts[topic] += 1

    def safe_stop(self) -> None:
        """Close the bag (writes the metadata) as the node's last action."""
        if self.writer is not None:
            self.writer.close()
            self.writer = None
            self.get_logger().info(f'bag closed: {sum(self.counts.values())} messages')


def main(args=None) -> int:
    from .common import run
    return run(Recorder, args)


if __name__ == '__main__':
    raise SystemExit(main())
