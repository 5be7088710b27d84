"""
The recorder node against ordinary ROS publishers.

Volatile and best-effort streams are recorded, a SIGKILL loses at most the split in progress, and a
write error stops the recording with ERROR on /diagnostics instead of raising in callbacks.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time

from graph_util import node_command, ros_env
import pytest
import ros_domains
from rosbags.rosbag2 import Reader

from scp_ros.experiments.split_bag import finish_bag, PARTIAL, SplitBagWriter

DOMAIN = ros_domains.claim(2)


def _tester(domain: int):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('tester', context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    return rclpy, ctx, node, executor


def _spin(executor, seconds: float, until=None) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)
        if until is not None and until():
            return


def _start_recorder(tmp_path, domain: int, bag, **params) -> subprocess.Popen:
    env = ros_env(domain)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    log = open(tmp_path / 'recorder.log', 'w')
    return subprocess.Popen(node_command('recorder', ns='/scp',
                                         params={'recorder.path': str(bag), **params}),
                            env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()


def test_split_writer_keeps_every_finished_split_readable(tmp_path):
    from rosbags.typesys import get_typestore, Stores
    ts = get_typestore(Stores.ROS2_JAZZY)
    writer = SplitBagWriter(tmp_path / 'bag', 1.0, {'k': 'v'})
    writer.add_topic('/x', 'std_msgs/msg/Float64')
    raw = ts.serialize_cdr(ts.types['std_msgs/msg/Float64'](data=1.0), 'std_msgs/msg/Float64')
    for i in range(110):                       # 4.4 s of log time: 4 finished splits + 1 open
        writer.write('/x', 10**9 + i * 40_000_000, raw)
        if i in (30, 80):                      # mid-run, as after a SIGKILL: readable so far
            with Reader(tmp_path / 'bag') as reader:
                assert reader.message_count == 25 * (i // 25)
    assert len(writer.finished) == 4
    with Reader(tmp_path / 'bag') as reader:
        assert reader.message_count == 100
        assert reader.storage.metadata.custom == {'k': 'v'}
    writer.close()
    with Reader(tmp_path / 'bag') as reader:
        assert reader.message_count == 110
    assert not (tmp_path / 'bag' / PARTIAL).exists()
    with pytest.raises(FileExistsError):
        SplitBagWriter(tmp_path / 'bag', 1.0)


@pytest.mark.ros
def test_sigkill_after_20_s_of_a_volatile_best_effort_stream_leaves_most_of_it(tmp_path):
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState
    bag = tmp_path / 'run'
    rec = _start_recorder(tmp_path, DOMAIN, bag)
    rclpy, ctx, node, executor = _tester(DOMAIN)
    try:
        pub = node.create_publisher(JointState, '/scp/joint_states', qos_profile_sensor_data)
        _spin(executor, 20.0, until=lambda: pub.get_subscription_count() > 0)
        assert pub.get_subscription_count() > 0, (tmp_path / 'recorder.log').read_text()
        sent = 0
        start = time.monotonic()
        while time.monotonic() - start < 20.0:
            msg = JointState(name=['scp_joint'], position=[0.01 * sent], velocity=[0.0])
            pub.publish(msg)
            sent += 1
            _spin(executor, max(0.0, start + sent / 25.0 - time.monotonic()))
        os.killpg(rec.pid, signal.SIGKILL)
        rec.wait()
    finally:
        _stop(rec)
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    with Reader(bag) as reader:                # readable as the crash left it
        before = sum(c.msgcount for c in reader.connections if c.topic == '/scp/joint_states')
    splits, _ = finish_bag(bag)
    with Reader(bag) as reader:
        after = sum(c.msgcount for c in reader.connections if c.topic == '/scp/joint_states')
        qos = [
            c.ext.offered_qos_profiles
            for c in reader.connections
            if c.topic == '/scp/joint_states'
        ]
    print(f'SIGKILL after 20 s: {before} of {sent} messages readable as left, '
          f'{after} after bag_finish')
    assert sent >= 450
    assert before >= 0.6 * sent, (before, sent)
    assert after >= before and splits >= 3
    assert qos and qos[0] and qos[0][0].reliability.name == 'BEST_EFFORT'


@pytest.mark.ros
def test_write_error_stops_recording_with_an_error_and_the_node_lives(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64MultiArray

    from scp_ros.nodes.qos import COMMAND_QOS
    bag = tmp_path / 'run'
    domain = DOMAIN + 1
    rec = _start_recorder(tmp_path, domain, bag, **{'recorder.max_bag_duration': 0.5})
    rclpy, ctx, node, executor = _tester(domain)
    diags = []
    try:
        node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, COMMAND_QOS)
        pub = node.create_publisher(Float64MultiArray, '/scp/sim/ground_truth', COMMAND_QOS)
        _spin(executor, 20.0, until=lambda: pub.get_subscription_count() > 0)
        assert pub.get_subscription_count() > 0, (tmp_path / 'recorder.log').read_text()
        for i in range(25):
            pub.publish(Float64MultiArray(data=[i * 0.04, 0.0, 0.0, 25.0, 25.0, 0.4]))
            _spin(executor, 0.04)
        shutil.rmtree(bag)                      # the folder goes away under the recorder

        def stopped():
            for arr in diags:
                for s in arr.status:
                    if s.name == '/scp/recorder' and s.message.startswith('recording stopped'):
                        return s
            return None
        end = time.monotonic() + 20.0
        i = 25
        while time.monotonic() < end and stopped() is None:
            pub.publish(Float64MultiArray(data=[i * 0.04, 0.0, 0.0, 25.0, 25.0, 0.4]))
            i += 1
            _spin(executor, 0.04)
        status = stopped()
        assert status is not None, (tmp_path / 'recorder.log').read_text()
        assert status.level == b'\x02'
        assert rec.poll() is None, 'the recorder must stay up and report'
        end = time.monotonic() + 10.0          # it stopped taking messages in (the graph
        while time.monotonic() < end and pub.get_subscription_count():  # learns it late when busy)
            _spin(executor, 0.05)
        assert pub.get_subscription_count() == 0
    finally:
        _stop(rec)
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_a_rollover_reads_only_the_new_split(tmp_path, monkeypatch):
    """
    Read each finished split once, not again at every later rollover.

    Rereading them all made a long lockstep run's recorder fall behind its publishers (bags
    with 40-70 % of a 200 s run).
    """
    from rosbags.typesys import Stores, get_typestore

    from scp_ros.experiments import split_bag
    ts = get_typestore(Stores.ROS2_JAZZY)
    raw = ts.serialize_cdr(ts.types['std_msgs/msg/Float64'](data=1.0), 'std_msgs/msg/Float64')
    reads = []
    real = split_bag.split_info
    monkeypatch.setattr(split_bag, 'split_info', lambda p: reads.append(p.name) or real(p))
    writer = SplitBagWriter(tmp_path / 'bag', 1.0)
    writer.add_topic('/x', 'std_msgs/msg/Float64')
    for i in range(25 * 20):                   # 20 s of log time: 20 splits
        writer.write('/x', i * 40_000_000, raw)
    writer.close()
    assert len(writer.finished) == 20
    assert sorted(reads) == sorted(p.name for p in writer.finished)   # once each
    with Reader(tmp_path / 'bag') as reader:
        assert reader.message_count == 500
