"""
``recorder``: every topic of the graph into a rosbag2 bag, in splits a crash cannot spoil.

The namespace's topics (each joint's ``<joint>/...`` ones too, with ``joints``), plus ``/clock``
and ``/diagnostics``, go into a bag with MCAP storage in splits
of ``recorder.max_bag_duration`` (:mod:`scp_ros.experiments.split_bag`), so a crash loses at most
the split in
progress (``bag_finish BAG`` completes such a bag; ``ros2 bag info``, Foxglove and PlotJuggler open
it). Messages are stored as received (serialized CDR).

QoS as rosbag2 does it: each topic is subscribed once a publisher is discovered, volatile, and
reliable only when every publisher offers reliable (a best-effort driver is recorded best
effort); the offered profiles go into the bag's metadata. The graph's start-up handshake (the
recorder reports ``ready`` once its streams are matched) makes a lockstep run complete.

Log times: the node's clock, plus, in sim time, the wall-clock time at which the recorder
started, so Foxglove shows a lockstep run at the date it ran (header stamps stay sim time; the
offset is kept as custom data ``scp_ros.log_time_offset_ns``). A write error (full disk, folder
removed) stops the recording: the finished splits stay, the subscriptions go (nothing piles up
in memory) and the diagnostics say ERROR with the error; the node stays up and reports. Any other
exception in a callback stops the node with exit code 1, closing the bag
(:class:`~scp_ros.nodes.runtime.GuardedNode`, 'exit'): a bag with holes must not look whole.
"""
from __future__ import annotations

import json
from pathlib import Path
import time
from typing import Sequence

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState, Temperature
from std_msgs.msg import Float64, Float64MultiArray, UInt64
from trajectory_msgs.msg import JointTrajectory

from .diagnostics import diagnostic_status, ERROR, OK, publish_diagnostics, ReadyReporter
from .node_parameters import SchemaParameters
from .qos import COMMAND_QOS
from .runtime import GuardedNode
from ..config.spec import ParamError
from ..experiments.split_bag import SplitBagWriter
from ..layouts import (ARRAY_LAYOUTS, ControllerState, GroundTruth, RECORDER_PROGRESS_TOPIC,
                       SCHEDULE_TOPIC)

# Relative names resolve in the node's namespace. Each joint's own topics (``<joint>/`` before
# them with ``joints``), then the robot's.
JOINT_TOPICS = {
    'bundle_1/temperature': Temperature,
    'bundle_2/temperature': Temperature,
    'setpoint/angle': Float64,
    'setpoint/stiffness': Float64,
    'setpoint/temperature_offset': Float64,
}
JOINT_SCHEDULE_TOPICS = {SCHEDULE_TOPIC: Float64MultiArray}
ROBOT_TOPICS = {
    # pwm_cmd, device/sample, sim/ground_truth, controller/state, and device/pwm (as pwm_cmd)
    **{layout.TOPIC: Float64MultiArray for layout in ARRAY_LAYOUTS},
    'device/pwm': Float64MultiArray,
    '/clock': ClockMsg,
    '/diagnostics': DiagnosticArray,
}


def topics_of(joints: Sequence[str]) -> dict[str, type]:
    """Return the graph's topics and their types for ``joints`` (empty: one joint, no prefix)."""
    def per_joint(table: dict[str, type]) -> dict[str, type]:
        return ({f'{j}/{t}': cls for j in joints for t, cls in table.items()} if joints
                else dict(table))
    return {'joint_states': JointState, **per_joint(JOINT_TOPICS),
            'setpoint/trajectory': JointTrajectory, **per_joint(JOINT_SCHEDULE_TOPICS),
            **ROBOT_TOPICS}


# The run's main streams: matched before the recorder reports ready.
MAIN_STREAMS = (GroundTruth.TOPIC, 'joint_states', ControllerState.TOPIC)
PROGRESS_EVERY = 10      # sim/ground_truth messages written between two recorder/progress
DISCOVERY_PERIOD = 0.1   # s (wall): how often unsubscribed topics look for a publisher


def ros_type_name(cls) -> str:
    module = cls.__module__.split('.')[0]
    return f'{module}/msg/{cls.__name__}'


def _duration(d) -> QosTime:
    return QosTime(int(d.nanoseconds // 1_000_000_000), int(d.nanoseconds % 1_000_000_000))


def bag_qos(profile: QoSProfile) -> Qos:
    """Return an offered rclpy QoS profile as rosbags records it in the metadata."""
    return Qos(
        QosHistory(int(profile.history)),
        int(profile.depth),
        QosReliability(int(profile.reliability)),
        QosDurability(int(profile.durability)),
        _duration(profile.deadline),
        _duration(profile.lifespan),
        QosLiveliness(int(profile.liveliness)),
        _duration(profile.liveliness_lease_duration),
        bool(profile.avoid_ros_namespace_conventions),
    )


class Recorder(GuardedNode):
    ON_CALLBACK_ERROR = 'exit'   # no heating output of its own; a broken run must not look whole

    def __init__(self):
        super().__init__('recorder')
        self.params = SchemaParameters(self, ['', 'model', 'plant', 'mpc', 'sim', 'recorder'])
        path = Path(self.params['recorder.path'])
        if path.exists():
            raise ParamError(
                f"parameter 'recorder.path': {path} exists already; a bag is never overwritten"
            )
        sim_time = self.get_parameter('use_sim_time').value
        self.log_offset_ns = time.time_ns() if sim_time else 0
        self.writer = SplitBagWriter(path, self.params['recorder.max_bag_duration'], {
            'scp_ros.values': json.dumps(self.params.values, sort_keys=True),
            'scp_ros.namespace': self.get_namespace(),
            'scp_ros.log_time_offset_ns': str(self.log_offset_ns)})
        self.error = ''
        self.topics = topics_of(self.params.joints)
        self.counts = dict.fromkeys(self.topics, 0)
        self.subs = {}
        for topic, cls in self.topics.items():
            self.writer.add_topic(self.resolve_topic_name(topic), ros_type_name(cls))
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', COMMAND_QOS)
        # samples written so far, for a lockstep plant_sim that must not outrun the recording
        self.pub_progress = self.create_publisher(UInt64, RECORDER_PROGRESS_TOPIC, COMMAND_QOS)
        self.msg_progress = UInt64()
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.discovery = self.create_timer(DISCOVERY_PERIOD, self._discover, clock=wall)
        self._discover()
        self.get_logger().info(f'recording {len(self.topics)} topics into {path}')
        self.create_timer(1.0, self._diagnostics, clock=wall)
        self.ready_reporter = ReadyReporter(self, self.ready, self._diagnostics)

    def _discover(self) -> None:
        """Subscribe each topic whose publishers have appeared, with QoS they all can serve."""
        if self.writer is None:
            return
        for topic, cls in self.topics.items():
            if topic in self.subs:
                continue
            offered = [i.qos_profile for i in self.get_publishers_info_by_topic(
                self.resolve_topic_name(topic))]
            if not offered:
                continue
            reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                             reliability=ReliabilityPolicy.RELIABLE if reliable
                             else ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.VOLATILE)
            self.writer.set_qos(self.resolve_topic_name(topic), [bag_qos(q) for q in offered])
            self.subs[topic] = self.create_subscription(
                cls, topic, lambda data, t=topic: self._on(t, data), qos, raw=True)

    def ready(self) -> bool:
        """
        Tell whether the run's main streams are matched.

        They are volatile: nothing is replayed later.
        """
        return all(t in self.subs and self.subs[t].get_publisher_count() > 0 for t in MAIN_STREAMS)

    def _diagnostics(self) -> None:
        if self.error:
            level, message = ERROR, f'recording stopped: {self.error}'
        else:
            level, message = self.guard_status(OK, 'recording')
        publish_diagnostics(
            self,
            self.pub_diag,
            [
                diagnostic_status(
                    self,
                    level,
                    message,
                    {
                        'messages': sum(self.counts.values()),
                        'ready': self.ready(),
                        'splits': len(self.writer.finished) if self.writer else 'stopped',
                        **{f'count.{t}': c for t, c in self.counts.items()},
                        **self.guard_values(),
                    },
                )
            ],
        )

    def publish_guard_diagnostics(self) -> None:
        self._diagnostics()

    def _on(self, topic: str, data: bytes) -> None:
        if self.writer is None:
            return
        try:
            self.writer.write(self.resolve_topic_name(topic),
                              self.get_clock().now().nanoseconds + self.log_offset_ns, data)
        except Exception as exc:  # noqa: BLE001 - any write failure stops the recording
            self._stop_recording(exc)
            return
        self.counts[topic] += 1
        if topic == GroundTruth.TOPIC and self.counts[topic] % PROGRESS_EVERY == 0:
            self.msg_progress.data = self.counts[topic]
            self.pub_progress.publish(self.msg_progress)

    def _stop_recording(self, exc: Exception) -> None:
        """After a write error: keep the finished splits, drop the rest, take nothing more in."""
        self.error = f'{type(exc).__name__}: {exc}'
        self.get_logger().error(
            f'recording stopped after {sum(self.counts.values())} messages '
            f'({len(self.writer.finished)} finished splits kept): {self.error}'
        )
        self.writer.abort()
        self.writer = None
        for sub in self.subs.values():
            self.destroy_subscription(sub)
        self.subs.clear()
        self.destroy_timer(self.discovery)
        self._diagnostics()

    def safe_stop(self) -> None:
        """Close the bag (the last split and the metadata) as the node's last action."""
        if self.writer is not None:
            try:
                self.writer.close()
            except Exception as exc:  # noqa: BLE001 - report, keep the finished splits
                self._stop_recording(exc)
                return
            self.get_logger().info(f'bag closed: {sum(self.counts.values())} messages in '
                                   f'{len(self.writer.finished)} splits')
            self.writer = None


def main(args=None) -> int:
    from .runtime import refuse_arguments, run
    refuse_arguments('recorder', __doc__, args)
    return run(Recorder, args)


if __name__ == '__main__':
    raise SystemExit(main())
